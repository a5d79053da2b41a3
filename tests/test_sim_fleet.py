"""Several movers in closed loop (``wrenchtab.sim.fleet``): the three allocations, the plant's
coupling of every coil to every mover, and the refusals."""
import numpy as np
import pytest

import wrenchtab
from wrenchtab.sim.experiments import HALBACH_Z
from wrenchtab.sim.fleet import FLEET_EXPERIMENTS, simulate_fleet
from wrenchtab.sim.trajectory import TrajectoryBuilder


def _hover(x, y):
    return TrajectoryBuilder([x, y, HALBACH_Z, 0, 0, 0]).hold(0.05).build("hover")


def test_movers_far_apart_fly_the_same_under_every_allocation(halbach_coil_table):
    """No coil in two active sets: the joint, separate and exclusive allocations are one and the same
    (each mover its own decoupling), bit for bit."""
    runs = [simulate_fleet(None, halbach_coil_table, allocation=a, trajectories=[_hover(-0.6, 0.0), _hover(0.6, 0.0)],
                           duration=0.02, noise="none", progress=False) for a in ("joint", "separate", "exclusive")]
    for r in runs:
        assert not r.lost and r.summary["cycles_with_shared_coils"] == 0 and len(r.t) == 20
    for r in runs[1:]:
        np.testing.assert_array_equal(r.actual, runs[0].actual)
        np.testing.assert_array_equal(r.currents, runs[0].currents)


def test_the_plant_takes_every_coil_its_maps_reach_for_a_turned_mover():
    """The plant's coils of a mover turn with it: at any yaw each is within the field maps' reach in
    the mover's frame (a square of the system's axes would put its corners beyond it), and every coil
    within PLANT_REACH of the turned mover's centre, in its frame, is taken."""
    from wrenchtab.physics.presets import get_mover, get_stator
    from wrenchtab.physics.wrench_model import WrenchModel
    from wrenchtab.sim.fleet import PLANT_REACH, coils_within
    st = get_stator("magfloor")
    wm = WrenchModel(get_mover("halbach"), st, progress=False)
    centers = st.coil_centers()
    checked = 0
    for yaw in np.radians([0.0, 10.0, 30.0, 45.0, 80.0, -60.0]):
        pose = np.array([0.05, -0.02, HALBACH_Z, 0.0, 0.0, yaw])
        near = coils_within(centers, pose, PLANT_REACH)
        c, s = np.cos(yaw), np.sin(yaw)
        d = centers[:, :2] - pose[:2]
        local = d @ np.array([[c, -s], [s, c]])           # R^T (c - p), x and y
        assert np.array_equal(near, np.abs(local).max(axis=1) <= PLANT_REACH)
        assert near.sum() >= 64
        wm.compute(pose[None], centers[near][None], serial=True, strict=False)   # raises beyond the maps
        checked += 1
        if yaw != 0.0:          # the system-axes square of the same size is not served
            square = np.abs(d).max(axis=1) <= PLANT_REACH
            with pytest.raises(wrenchtab.errors.PoseError, match="mover frame"):
                wm.compute(pose[None], centers[square][None], serial=True, strict=False)
    assert checked == 6


def test_shared_coils_change_the_currents_and_the_plant_couples_them(halbach_coil_table):
    """Two movers side by side 50 mm apart (where fleet-pass's movers pass): the activation squares
    share coils; the joint allocation's currents differ from the summed requests, and each
    allocation flies the first cycles."""
    d = 0.5 * (0.3302 + 0.05)
    pair = [_hover(0, 0.0381 + d), _hover(0, 0.0381 - d)]
    joint, sep = (simulate_fleet(None, halbach_coil_table, allocation=a, trajectories=pair, duration=0.015,
                                 noise="none", progress=False) for a in ("joint", "separate"))
    assert joint.summary["cycles_with_shared_coils"] == 15
    assert not joint.lost and not sep.lost
    assert np.abs(joint.currents[-1] - sep.currents[-1]).max() > 1e-3
    # the movers attract (50 mm apart, ~21 N) and the plant feels it: they drift toward each other
    # against their reference before the PIDs react
    assert joint.actual[-1, 0, 1] - joint.reference[-1, 0, 1] < 0 < joint.actual[-1, 1, 1] - joint.reference[-1, 1, 1]


def test_refusals(halbach_coil_table, tables):
    with pytest.raises(wrenchtab.InputError, match="allocation"):
        simulate_fleet("fleet-pass", halbach_coil_table, allocation="shared", progress=False)
    with pytest.raises(wrenchtab.InputError, match="unknown fleet experiment"):
        simulate_fleet("fleet-fly", halbach_coil_table, progress=False)
    with pytest.raises(wrenchtab.TableError, match="coil-frame table"):
        simulate_fleet("fleet-pass", tables["four_disc"], progress=False)
    with pytest.raises(wrenchtab.InputError, match="feedforward_at = 'now'"):
        simulate_fleet("fleet-pass", halbach_coil_table, feedforward_at="now", progress=False)
    with pytest.raises(wrenchtab.InputError, match="at least two movers"):
        simulate_fleet(None, halbach_coil_table, trajectories=[_hover(0, 0)], progress=False)
    assert set(FLEET_EXPERIMENTS) == {"fleet-pass", "fleet-swap", "fleet-four"}


def test_cli_flies_one_trajectory_file_per_mover_and_builds_an_interaction_table(halbach_coil_table, tmp_path):
    from click.testing import CliRunner
    from wrenchtab.cli.main import main
    d = 0.5 * (0.3302 + 0.05)
    paths = []
    for k, y in enumerate((0.0381 + d, 0.0381 - d)):
        p = tmp_path / f"m{k}.csv"
        p.write_text(f"t_s,x_mm,y_mm,z_mm\n0,0,{y * 1e3},{HALBACH_Z * 1e3}\n0.05,0,{y * 1e3},{HALBACH_Z * 1e3}\n")
        paths += ["--trajectory", str(p)]
    r = CliRunner().invoke(main, ["simulate", "--table", halbach_coil_table.path, *paths, "--duration", "0.01",
                                  "--noise", "none", "--fleet-allocation", "exclusive", "--json", "-q"])
    assert r.exit_code == 0, r.output
    import json
    s = json.loads(r.output)
    assert s["allocation"] == "exclusive" and s["n_movers"] == 2 and not s["lost"]
    assert s["cycles_with_shared_coils"] == 10
    out = tmp_path / "pair.h5"
    r = CliRunner().invoke(main, ["build-interaction", "--mover", "four_disc", "--out", str(out), "--nodes", "4", "8",
                                  "4", "--clearance-mm", "5", "100", "-q"])
    assert r.exit_code == 0, r.output
    t = wrenchtab.InteractionTable.load(out)
    assert t.W.shape == (4, 8, 4, 6) and t.c_max == pytest.approx(0.1)


def test_the_plant_can_take_its_mover_mover_wrench_from_a_table(halbach_coil_table, tmp_path):
    """plant_interaction= a table: the plant pulls the movers with the table's wrench (a coarse Halbach
    table, order 1, which errs from the exact fields): not fed forward, the movers drift toward each
    other in proportion to the table's pull against the exact plant's."""
    from wrenchtab.runtime.interaction import InteractionTable
    from wrenchtab.physics.interaction import interaction_wrench
    from wrenchtab.sim.fleet import HALBACH_SIDE
    from wrenchtab.tables.interaction import build_interaction_table
    path = tmp_path / "hb_pair.h5"
    build_interaction_table("halbach", path=path, n_clearance=8, n_bearing=4, n_yaw=4, c_max=0.1, order=1,
                            progress=False)
    d = 0.5 * (HALBACH_SIDE + 0.06)
    pair = [_hover(0.0, 0.0381 + d), _hover(0.0, 0.0381 - d)]
    runs = [simulate_fleet(None, halbach_coil_table, trajectories=pair, duration=0.012, noise="none",
                           plant_interaction=pl, progress=False) for pl in (path, "exact")]
    assert not runs[0].lost and runs[0].summary["interaction"]["plant"] == str(path)
    pulled = [r.actual[-1, 0, 1] - r.reference[-1, 0, 1] for r in runs]   # mover 0, +y of mover 1
    p0, p1 = runs[0].reference[0, 0], runs[0].reference[0, 1]
    it = InteractionTable.load(path)
    f_table = it.wrench(p1, p0)[1]
    f_exact = interaction_wrench(it.source, p1, it.source, p0, 4)[1]
    assert f_table < 0 and f_exact < 0 and pulled[0] < 0 and pulled[1] < 0
    assert pulled[0] / pulled[1] == pytest.approx(f_table / f_exact, rel=0.2), (pulled, f_table, f_exact)


def test_predicted_poses_advance_the_measurements_over_the_delay():
    """A mover measured ``delay`` late: moving at constant velocity the prediction is its pose now; at
    constant acceleration a it lags by a D (D + w Ts) / 2 (the velocity of the window is the one at
    its middle), in every axis, yaw included."""
    from wrenchtab.sim.controller import predicted_poses
    Ts, D, w = 1e-3, 7e-3, 5
    t = np.arange(40) * Ts
    p0 = np.array([0.1, -0.2, 0.03, 0.01, -0.02, 3.0])
    v = np.array([0.3, -0.1, 0.002, 0.05, 0.0, 0.7])
    a = np.array([2.5, 1.0, -0.3, 0.4, 0.2, -4.0])
    for acc, expected in ((0.0, 0.0), (1.0, a * D * (D + w * Ts) / 2)):
        def pose(s):
            return p0 + v * s[:, None] + 0.5 * acc * a * s[:, None] ** 2
        measured = pose(t - D)[:, None, :].repeat(2, axis=1)      # (T, 2 movers, 6)
        for k in (w, 17, 39):
            got = predicted_poses(measured, k, D, Ts, window=w)
            np.testing.assert_allclose(pose(t[k:k + 1])[0] - got[0], expected, rtol=1e-9, atol=1e-15)
            np.testing.assert_array_equal(got[0], got[1])
    np.testing.assert_array_equal(predicted_poses(measured, 0, D, Ts), measured[0])   # no velocity yet
    np.testing.assert_allclose(predicted_poses(measured, 2, D, Ts, window=w)[0],       # the window shortens
                               measured[2, 0] + (measured[2, 0] - measured[0, 0]) * D / (2 * Ts), rtol=1e-12)


def test_the_plant_holds_the_mover_mover_wrench_of_the_middle_of_the_period():
    """The poses the plant's held wrench is taken at are the movers' poses half the span on at their
    velocities (system-frame velocity, body rates): for a body moving at constant velocity and
    turning at a constant rate, the true poses at the span's middle."""
    from wrenchtab.sim.fleet import _mid_period
    from wrenchtab.sim.plant import RigidBody
    v, w, span = np.array([0.3, -0.2, 0.01]), np.array([0.0, 0.0, 0.7]), 1e-3
    p0 = np.array([[0.1, 0.2, 0.017, 0.0, 0.0, 0.4], [-0.3, 0.0, 0.017, 0.0, 0.0, -1.0]])
    states = [RigidBody.state(p, v * s, w * s) for p, s in zip(p0, (1.0, -1.0))]
    mid = _mid_period(p0, states, span)
    for j, s in enumerate((1.0, -1.0)):
        np.testing.assert_allclose(mid[j, :3], p0[j, :3] + 0.5 * span * s * v, rtol=0, atol=1e-15)
        np.testing.assert_allclose(mid[j, 3:], p0[j, 3:] + 0.5 * span * s * w, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(p0[0], [0.1, 0.2, 0.017, 0.0, 0.0, 0.4])      # the input is left as it was
