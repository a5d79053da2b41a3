"""The run-time mover-mover wrench from an interaction table, against the exact face-charge
integral of ``wrenchtab.physics.interaction`` (itself checked against magpylib in
test_interaction.py) at random relative poses between the table's nodes."""
from dataclasses import replace
import math

import numpy as np
import pytest

import wrenchtab
from wrenchtab.physics.interaction import interaction_wrench
from wrenchtab.physics.symmetry import quarter_turn_sign
from wrenchtab.runtime.fleet import Fleet
from wrenchtab.runtime.interaction import InteractionTable
from wrenchtab.tables.interaction import build_interaction_table, centre_distance, read_interaction_table

FOUR = wrenchtab.get_mover("four_disc")


def _alternating(mover):
    """four_disc with the magnetisation of two diagonal discs reversed: a quarter turn maps it onto
    itself reversed (sign -1)."""
    mags = list(mover.magnets)
    for k, m in enumerate(mags):
        if m.center[0] * m.center[1] > 0:
            mags[k] = replace(m, magnetization_axis=-np.asarray(m.magnetization_axis))
    return replace(mover, magnets=tuple(mags), name="four_disc_alternating")


def _skewed(mover):
    """The mover with its first magnet 20 % stronger and 6 mm off in x: no quarter-turn symmetry (the
    table spans a whole turn), a footprint off the mover's origin."""
    mags = list(mover.magnets)
    mags[0] = replace(mags[0], remanence=1.2 * mags[0].remanence, center=np.asarray(mags[0].center) + [0.006, 0, 0])
    return replace(mover, magnets=tuple(mags), name=mover.name + "_skewed")


@pytest.fixture(scope="module")
def four_table(tmp_path_factory):
    path = tmp_path_factory.mktemp("interaction") / "four_disc_pair.h5"
    build_interaction_table(FOUR, path=path, n_bearing=24, progress=False)   # (the default's 96: 4x the build)
    return InteractionTable.load(path)


def _random_pairs(mover_s, mover_t, n, seed, c_range=(0.01, 0.15)):
    """Level pose pairs at random clearance, bearing, relative yaw and source yaw (independent of the
    table: the centre distance is found from the clearance by root finding on the footprints)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        c, th, psi, ys = rng.uniform(*c_range), rng.uniform(-math.pi, math.pi), rng.uniform(-math.pi, math.pi), \
            rng.uniform(-math.pi, math.pi)
        r = centre_distance(mover_s, mover_t, c, th - ys, psi)
        sp = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), 0.02, 0.0, 0.0, ys])
        tp = np.array([sp[0] + r * math.cos(th), sp[1] + r * math.sin(th), 0.02, 0.0, 0.0, ys + psi])
        out.append((sp, tp))
    return out


def _errors(it, source, target, pairs):
    e = []
    for sp, tp in pairs:
        ref = interaction_wrench(source, sp, target, tp, order=6)
        got = it.wrench(sp, tp)
        scale = np.abs(ref[:3]).max()
        e.append([np.abs(got - ref)[:3].max() / scale, np.abs(got - ref)[3:].max() / (scale * 0.05)])
    return np.array(e)


def test_table_against_the_exact_wrench_between_nodes(four_table):
    pairs = _random_pairs(FOUR, FOUR, 60, seed=11)
    e = _errors(four_table, FOUR, FOUR, pairs)
    assert len(e) == 60
    # measured: force median 4.0e-4, max 1.1e-2 of the pair's largest force component; torque
    # median 1.1e-4 of that force x 50 mm
    assert np.median(e[:, 0]) < 2e-3 and e[:, 0].max() < 3e-2, (np.median(e[:, 0]), e[:, 0].max())
    assert np.median(e[:, 1]) < 1e-3, np.median(e[:, 1])
    # beyond the table's largest clearance the wrench counts as zero
    sp, tp = _random_pairs(FOUR, FOUR, 1, seed=3, c_range=(0.21, 0.3))[0]
    assert np.all(four_table.wrench(sp, tp) == 0.0)


def test_the_clearance_envelope_carries_the_steep_fall_with_clearance():
    """Bearing and relative yaw on nodes, clearance anywhere between 6 and 150 mm: only the clearance
    axis interpolates. Eight clearance nodes span 5-200 mm while the wrench falls by orders of
    magnitude; interpolated over the envelope the error is a small fraction of what interpolating the
    wrench itself gives (measured: envelope median 2.6e-4, max 1.4e-3; the wrench itself median
    4.8e-3, max 1.7e-2)."""
    it = InteractionTable(build_interaction_table(FOUR, n_clearance=8, n_bearing=8, n_yaw=4, progress=False))
    g = np.exp(it.log_g)
    assert np.all(np.diff(g) < 0) and g[0] / g[-1] > 100      # the envelope falls steeply and smoothly
    rng = np.random.default_rng(2)
    e = []
    for _ in range(20):
        c = rng.uniform(0.006, 0.15)
        th, psi = 0.5 * math.pi * rng.integers(0, 8) / 8, 0.5 * math.pi * rng.integers(0, 4) / 4
        r = centre_distance(FOUR, FOUR, c, th, psi)
        sp, tp = np.array([0, 0, 0.02, 0, 0, 0.0]), np.array([r * math.cos(th), r * math.sin(th), 0.02, 0, 0, psi])
        ref = interaction_wrench(FOUR, sp, FOUR, tp, order=6)
        e.append(np.abs(it.wrench(sp, tp) - ref)[:3].max() / np.abs(ref[:3]).max())
    assert len(e) == 20
    assert np.median(e) < 1e-3 and max(e) < 5e-3, (np.median(e), max(e))


@pytest.mark.parametrize("mv, sign", [(_alternating(FOUR), -1), (_skewed(wrenchtab.get_mover("single_disc")), 0)])
def test_symmetry_reductions_against_the_exact_wrench(mv, sign):
    """The quarter-turn relations (sign -1: the wrench flips under a quarter turn of either mover)
    and the whole-turn table of a mover without that symmetry."""
    assert quarter_turn_sign(mv) == sign
    tab = build_interaction_table(mv, n_clearance=12, n_bearing=24 if sign else 32, n_yaw=12 if sign else 16,
                                  progress=False)
    assert math.isclose(tab["period_rad"], math.pi / 2 if sign else 2 * math.pi)
    e = _errors(InteractionTable(tab), mv, mv, _random_pairs(mv, mv, 30, seed=5))
    # a wrong sign or turn in a reduction errs by the wrench itself (order 1); the coarse tables'
    # interpolation, measured: sign -1 median 2.4e-3, max 1.0e-2; no symmetry (32 bearings a turn)
    # median 1.3e-2, max 4.6e-2
    assert np.median(e[:, 0]) < 2.5e-2 and e[:, 0].max() < 8e-2, (np.median(e[:, 0]), e[:, 0].max())


def test_heights_and_tilts_are_not_axes_and_their_error_is_bounded(four_table):
    """A 1 mm height difference and 1 deg tilts: the table (level, one height) against the exact wrench."""
    rng = np.random.default_rng(8)
    e = []
    for sp, tp in _random_pairs(FOUR, FOUR, 20, seed=12, c_range=(0.02, 0.1)):
        tp = tp.copy()
        tp[2] += rng.uniform(-1e-3, 1e-3)
        tp[3:5] = rng.uniform(-1, 1, 2) * math.pi / 180
        ref = interaction_wrench(FOUR, sp, FOUR, tp, order=6)
        e.append(np.abs(four_table.wrench(sp, tp) - ref)[:3].max() / np.abs(ref[:3]).max())
    assert np.median(e) < 0.03 and max(e) < 0.15, (np.median(e), max(e))     # measured: median 1.3e-2, max 7.3e-2


def test_file_round_trip_and_resumed_build(tmp_path):
    path = tmp_path / "t.h5"
    calls = []

    def stop(done, total):
        calls.append(done)
        if done >= total // 2:
            raise KeyboardInterrupt

    kw = dict(n_clearance=6, n_bearing=8, n_yaw=6, c_max=0.1)
    with pytest.raises(KeyboardInterrupt):
        build_interaction_table(FOUR, path=path, progress=stop, **kw)
    assert not path.exists() and any((tmp_path / "t.h5.parts").glob("chunk_*.npy"))
    seen = []
    full = build_interaction_table(FOUR, path=path, progress=lambda d, t: seen.append(d), **kw)
    assert seen[0] >= full["W"].size // 6 // 2          # resumed: the first half was not recomputed
    assert not (tmp_path / "t.h5.parts").exists()
    fresh = build_interaction_table(FOUR, **kw, progress=False)
    np.testing.assert_array_equal(full["W"], fresh["W"])
    back = read_interaction_table(path)
    np.testing.assert_array_equal(back["W"], fresh["W"])
    assert InteractionTable(back).serves(FOUR, FOUR) and not InteractionTable(back).serves(FOUR, _skewed(FOUR))
    with pytest.raises(wrenchtab.InputError, match="yaw nodes"):
        build_interaction_table(_skewed(FOUR), n_yaw=6, progress=False)


def test_fleet_feeds_the_table_forward(tables, four_table):
    fd = tables["four_disc"]
    fleet = Fleet([fd, fd], clearance=0.01, interaction=four_table)
    sp, tp = _random_pairs(FOUR, FOUR, 1, seed=21, c_range=(0.015, 0.03))[0]
    sp[:2], tp[:2] = [0.0, 0.0], tp[:2] - sp[:2]
    sp[2] = tp[2] = 0.025
    poses = np.array([sp, tp])
    d = fleet.decouple(poses)
    W = np.array([four_table.wrench(tp, sp), four_table.wrench(sp, tp)])
    np.testing.assert_array_equal(d.interaction, W)
    np.testing.assert_array_equal(fleet.interaction(poses), W)
    # Newton's third law between the table's two readings (independent lookups)
    np.testing.assert_allclose(W[0, :3], -W[1, :3], rtol=0, atol=2e-3 * np.abs(W[:, :3]).max())
    w = np.array([[0, 0, 5.0, 0, 0, 0], [0, 0, 5.0, 0, 0, 0]])
    np.testing.assert_array_equal(d.currents(w), d.currents(w - W, interaction=False))
    assert np.abs(d.currents(w) - d.currents(w, interaction=False)).max() > 0
    m = fleet.decouple_into(poses)
    np.testing.assert_array_equal(fleet.buffers()["interaction"], W)
    assert m == d.coils.size
    with pytest.raises(wrenchtab.InputError, match="below the smallest clearance of the interaction table"):
        Fleet([fd, fd], clearance=0.002, interaction=four_table)
    with pytest.raises(wrenchtab.InputError, match="no interaction table serves mover 0"):
        Fleet([tables["single_disc"], fd], interaction=four_table)
