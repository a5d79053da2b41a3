"""Coil-frame tables (thesis Section 4.3): one coil's wrench against its pose in the mover frame,
assembled for every coil of the rotating activation square. Checked against the direct model at
nodes, against an independent implementation (scipy) off the nodes, for the quarter-turn
symmetry, and for the activation rule (including the floor's edges)."""
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_lookup_reference import Reference

import wrenchtab
from wrenchtab.analysis.verify import sample_poses
from wrenchtab.physics.mover import ROW_NAMES
from wrenchtab.tables.builder import build
from wrenchtab.tables.spec import spec_from_dict


DEG = math.pi / 180


def _ax(a, b, st, u, interp="linear"):
    return dict(start=a, stop=b, step=st, units=u, interpolation=interp)


def _coil_spec(name, mover="halbach", xy=(0.0, 210.0, 30.0), yaw_interp="linear", extra=None):
    d = {"name": name, "kind": "coil", "mover": mover, "stator": "magfloor",
         "activation": {"side": 406.4, "units": "mm", "slots": 36},
         "model": {"field": "exact", "quadrature_order": [1, 1, 1]},
         "axes": {"x": _ax(*xy, "mm"), "y": _ax(*xy, "mm"), "z": _ax(-31.0, -14.0, 8.5, "mm"),
                  "roll": _ax(-2.0, 2.0, 2.0, "deg"), "pitch": _ax(-2.0, 2.0, 2.0, "deg"),
                  "yaw": _ax(0.0, 90.0, 22.5, "deg", yaw_interp)}}
    d.update(extra or {})
    return spec_from_dict(d)


@pytest.fixture(scope="module")
def coil_tables(tmp_path_factory):
    d = tmp_path_factory.mktemp("coil")
    out = {}
    for name, spec in (("linear", _coil_spec("hb_linear")), ("cubic", _coil_spec("hb_cubic", yaw_interp="cubic"))):
        build(spec, d / f"{name}.h5")
        out[name] = wrenchtab.load(d / f"{name}.h5")
    return out


def _direct(tbl):
    m = tbl.info["description"]["model"]
    return wrenchtab.WrenchModel(tbl.mover, tbl.stator.with_coil_positions(None),
                                 wrenchtab.FieldModel(m["field"], m["nodes_per_face"], tuple(m["quadrature_order"])))


def test_spec_records_the_quarter_turn_antisymmetry(coil_tables):
    tbl = coil_tables["linear"]
    assert tbl.kind == "coil" and tbl.n_coils == 36 and tbl.info["quarter_turn_sign"] == -1
    assert tbl.activation == pytest.approx((0.2032, 36))
    assert tbl.info["format_version"] == 3


def test_columns_equal_the_direct_model_when_the_coil_sits_on_a_node(coil_tables):
    """Place the mover so that one coil's pose in the mover frame is a table node, turned by k
    quarter turns (so the runtime has to undo the turn and the sign): its column is the direct
    model's."""
    tbl = coil_tables["linear"]
    wm = _direct(tbl)
    rng = np.random.default_rng(41)
    axes = [tbl.axes[a] for a in ("x", "y", "z", "roll", "pitch", "yaw")]
    stator = tbl.stator.coil_centers()
    checked = 0
    for trial in range(150):
        node = np.array([a[rng.integers(len(a) - (1 if d == 5 else 0))] for d, a in enumerate(axes)])
        # inside the square, and off the quadrant boundaries x = 0, y = 0 (there the other quarter
        # turn is as valid, and lands off the nodes when roll and pitch are both non-zero)
        if not (0 < node[0] <= 0.2032 and 0 < node[1] <= 0.2032):
            continue
        k = trial % 4
        T = Rotation.from_euler("z", k * math.pi / 2)
        c = T.apply(node[:3])
        Q = T * Rotation.from_euler("XYZ", node[3:6])
        R = Q.inv()
        j = int(rng.integers(len(stator)))
        p = stator[j] - R.apply(c)
        pose = np.array([*p, *R.as_euler("XYZ")])
        try:
            d = tbl.decouple(pose, clamp=True)  # the other coils may sit beyond the (tiny) table
        except wrenchtab.PoseError:
            continue
        m = int(np.flatnonzero(d.coils == j)[0])
        ref = wm.wrench_matrix(pose, coils=[j])[:, 0]
        assert np.abs(d.K[:, m] - ref).max() <= 1e-10 * np.abs(ref).max(), (trial, k)
        checked += 1
    assert checked >= 20, checked


class CoilReference:
    """The coil table's lookup written plainly: the rotating square with numpy, the quarter-turn
    reduction with scipy's Rotation, the node values interpolated by the array-table reference's
    tensor product (RegularGridInterpolator or 1-D CubicSpline), K+ by numpy.linalg.pinv."""

    def __init__(self, tbl):
        self.tbl = tbl
        self.interp = Reference(tbl)  # reads axes and node values from the file
        self.interp.period = math.pi / 2  # the coil's own quarter turn
        self.sign = tbl.info["quarter_turn_sign"]
        self.rows = [ROW_NAMES.index(r) for r in tbl.controlled_rows]

    def active(self, pose):
        R = Rotation.from_euler("XYZ", pose[3:6])
        c = R.inv().apply(self.tbl.stator.coil_centers() - pose[:3])
        idx = np.flatnonzero((np.abs(c[:, 0]) <= 0.2032) & (np.abs(c[:, 1]) <= 0.2032))
        return idx, c[idx], R

    def column(self, cm, R):
        """K's column (system frame) of a coil at cm in the frame of a mover turned by R."""
        k = 0 if cm[0] >= 0 and cm[1] >= 0 else 1 if cm[0] < 0 <= cm[1] else 2 if cm[0] < 0 else 3
        S = Rotation.from_euler("z", -k * math.pi / 2)
        q = S.apply(cm)
        angles = (S * R.inv()).as_euler("XYZ")
        node = np.array([q[0], q[1], q[2], angles[0], angles[1], angles[2] % (math.pi / 2)])
        W = self.interp.rgi(node[None])[0][:, 0]
        St = S.inv().as_matrix()
        W = self.sign ** k * np.concatenate([St @ W[:3], St @ W[3:]])
        Rm = R.as_matrix()
        return np.concatenate([Rm @ W[:3], Rm @ W[3:]])

    def mover_frame(self, pose):
        """Every stator coil's centre in the mover frame (n_stator, 3) and the mover's rotation."""
        R = Rotation.from_euler("XYZ", pose[3:6])
        return R.inv().apply(self.tbl.stator.coil_centers() - pose[:3]), R

    def decouple(self, pose):
        idx, c, R = self.active(pose)
        K = np.zeros((6, 36))
        for m, cm in enumerate(c):
            K[:, m] = self.column(cm, R)
        coils = np.full(36, -1)
        coils[:len(idx)] = idx
        return coils, K, np.linalg.pinv(K[self.rows])


@pytest.mark.parametrize("which", ["linear", "cubic"])
def test_coil_table_equals_an_independent_implementation_off_grid(coil_tables, which):
    tbl = coil_tables[which]
    ref = CoilReference(tbl)
    poses = sample_poses(tbl, 60, seed=42)
    many = tbl.decouple_many(poses)
    assert (many["status"] == 0).all()
    worst_k = worst_p = 0.0
    for p, coils, K, Kp in zip(poses, many["coils"], many["K"], many["K_pinv"]):
        c, Kr, Pr = ref.decouple(p)
        np.testing.assert_array_equal(coils, c)
        worst_k = max(worst_k, np.abs(K - Kr).max() / np.abs(Kr).max())
        worst_p = max(worst_p, np.abs(Kp - Pr).max() / np.abs(Pr).max())
    assert worst_k <= 1e-12, worst_k
    assert worst_p <= 1e-10, worst_p


def test_quarter_turn_antisymmetry_holds_off_grid(coil_tables):
    """The Halbach pattern is its own negative after a quarter turn: K(yaw + 90 deg) = -K(yaw),
    same coils (the square turns onto itself), to rounding, off the nodes."""
    tbl = coil_tables["cubic"]
    poses = sample_poses(tbl, 40, seed=43)
    for p in poses:
        a = tbl.decouple(p)
        b = tbl.decouple(p + [0, 0, 0, 0, 0, math.pi / 2])
        assert set(a.coils) == set(b.coils)
        order = [int(np.flatnonzero(b.coils == c)[0]) for c in a.coils if c >= 0]
        np.testing.assert_allclose(b.K[:, order], -a.K[:, :len(order)], rtol=0, atol=1e-12 * np.abs(a.K).max())


def test_activation_is_the_rotating_square_up_to_the_floors_edges(coil_tables):
    tbl = coil_tables["linear"]
    st = tbl.stator
    centers = st.coil_centers()
    rng = np.random.default_rng(44)
    counts = []
    half_x = 0.5 * (st.n_columns) * st.pitch
    half_y = 0.5 * (st.n_rows) * st.pitch
    for _ in range(300):
        pose = np.array([rng.uniform(-half_x, half_x), rng.uniform(-half_y, half_y), 0.025,
                         *rng.uniform(-1.5, 1.5, 2) * DEG, rng.uniform(-math.pi, math.pi)])
        yaw = pose[5]
        # the square in the mover frame, from the mover's full rotation
        Rm = Rotation.from_euler("XYZ", pose[3:6]).as_matrix()
        c = (centers - pose[:3]) @ Rm
        want = np.flatnonzero((np.abs(c[:, 0]) <= 0.2032) & (np.abs(c[:, 1]) <= 0.2032))
        d = tbl.decouple(pose, clamp=True)
        got = d.coils[d.coils >= 0]
        np.testing.assert_array_equal(got, want)
        assert not d.K[:, len(got):].any()
        counts.append(len(got))
        del yaw
    assert max(counts) == 36 and min(counts) < 20  # full sets inside, fewer at the floor's edges and corners
    with pytest.raises(wrenchtab.OutOfTableError, match=r"beyond the stator's coils"):
        tbl.decouple([half_x + 0.05, 0.0, 0.025, 0, 0, 0])


def test_at_most_36_coils_in_the_square_at_any_angle():
    """The 406.4 mm square holds at most 6 x 6 coil centres of the 76.2 mm grid, at every angle
    and offset (so 36 slots always suffice)."""
    pitch = 0.0762
    g = (np.arange(-6, 7) * pitch)
    X, Y = np.meshgrid(g, g)
    pts = np.column_stack([X.ravel(), Y.ravel()])
    rng = np.random.default_rng(45)
    best = 0
    for _ in range(4000):
        a = rng.uniform(0, math.pi / 2)
        off = rng.uniform(0, pitch, 2)
        R = np.array([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]])
        u = (pts - off) @ R.T
        best = max(best, int(((np.abs(u) <= 0.2032).all(axis=1)).sum()))
    assert best == 36


@pytest.mark.parametrize("which", ["linear", "cubic"])
def test_coil_table_c_export_is_bit_identical(coil_tables, which, tmp_path):
    import shutil
    if shutil.which("gcc") is None:
        pytest.skip("needs gcc")
    from wrenchtab.export.c_export import check_export, export_c
    tbl = coil_tables[which]
    export_c(tbl.path, tmp_path, table=tbl)
    res = check_export(tbl, tmp_path, n=200, seed=7)
    assert res["ok"] and res["status_mismatch"] == 0 and res["coil_mismatch"] == 0
    assert res["K_rel_max"] == 0.0 and res["K_pinv_rel_max"] == 0.0


def test_measured_coil_positions_are_native(coil_tables):
    """A coil table looks every coil up at its own pose, so measured positions need no extra
    layout: each column is the table's at that coil's measured place (checked against the same
    table with the stator moved by hand)."""
    tbl = coil_tables["linear"]
    ideal = tbl.stator
    rng = np.random.default_rng(46)
    off = np.column_stack([rng.uniform(-2e-3, 2e-3, (ideal.n_coils, 2)), rng.uniform(-2e-3, 2e-3, ideal.n_coils)])
    poses = sample_poses(tbl, 30, seed=47, box={"x": (-0.5, 0.5), "y": (-0.4, 0.4), "z": (0.018, 0.026),
                                                 "roll": (-0.01, 0.01), "pitch": (-0.01, 0.01), "yaw": (-3, 3)})
    ref = CoilReference(tbl)
    tbl.set_coil_positions(ideal.coil_centers() + off)
    try:
        assert tbl.measured
        ref.tbl = tbl  # the reference reads the measured centres from the table's stator
        many = tbl.decouple_many(poses)
        assert (many["status"] == 0).all()
        for p, coils, K in zip(poses, many["coils"], many["K"]):
            c, Kr, _ = ref.decouple(p)
            np.testing.assert_array_equal(coils, c)
            assert np.abs(K - Kr).max() <= 1e-12 * np.abs(Kr).max()
    finally:
        tbl.set_coil_positions(None)
    assert not tbl.measured


def test_cli_decouple_prints_every_slot_and_verify_maps_the_floor(coil_tables, tmp_path):
    """`wrenchtab decouple` lists the 36 slots (empty ones as coil -1 with a zero column) with
    the currents for a wrench; the verify maps of a coil table are over the middle of the
    floor, where every pose is valid, and their hover currents are those of K+ of the direct
    model's K."""
    import json

    from click.testing import CliRunner

    from wrenchtab.analysis import verify as V
    from wrenchtab.cli.main import main
    tbl = coil_tables["linear"]
    pose = "0.01,0.02,0.022,0.001,-0.002,0.7"
    r = CliRunner().invoke(main, ["decouple", str(tbl.path), "--pose", pose, "--wrench", "0,0,60,0,0,0"])
    assert r.exit_code == 0, r.output
    lines = r.output.strip().splitlines()[1:]  # under a line saying what the columns are
    assert len(lines) == 1 + 36 and lines[0].split()[:3] == ["slot", "coil", "Fx"]
    d = tbl.decouple([float(v) for v in pose.split(",")])
    i = d.currents([0, 0, 60, 0, 0, 0])
    for m, line in enumerate(lines[1:]):
        f = line.replace("|", " ").split()
        assert int(f[0]) == m and int(f[1]) == d.coils[m]
        np.testing.assert_allclose([float(v) for v in f[2:8]], d.K[:, m], atol=6e-5)
        np.testing.assert_allclose([float(v) for v in f[8:14]], d.K_pinv[m], atol=6e-5)  # K+ row beside its column
        assert float(f[14]) == pytest.approx(i[m], abs=6e-5)  # the current lines up with its coil
    assert (d.coils == -1).sum() > 0  # at this yaw fewer than 36 coils are inside the square
    j = json.loads(CliRunner().invoke(main, ["decouple", str(tbl.path), "--pose", pose, "--json"]).output)
    assert len(j["coils"]) == 36 and np.array(j["K"]).shape == (6, 36)
    at = {"z": 0.022, "roll": 0.0, "pitch": 0.0, "yaw": math.radians(45)}
    x, y, maps = V.xy_maps(tbl, at, n=3)
    assert x[0] == pytest.approx(-2 * tbl.stator.pitch) and y[-1] == pytest.approx(2 * tbl.stator.pitch)
    assert np.isfinite(maps["hover_max_A"]).all() and np.isfinite(maps["error"]).all()
    wm = _direct(tbl)
    w = V.hover_wrench(tbl.mover, tbl.controlled_rows)
    pose_c = np.array([x[1], y[1], 0.022, 0.0, 0.0, math.radians(45)])
    dd = tbl.decouple(pose_c)
    act = dd.coils[dd.coils >= 0]
    Kd = wm.compute(pose_c[None], tbl.stator.coil_centers()[act][None])[0]
    i_ref = np.linalg.pinv(Kd) @ w
    assert maps["hover_max_A"][1, 1] == pytest.approx(np.abs(i_ref).max(), rel=0.05)
    files = V.write_plots(tbl, tmp_path, at, maps["error"].ravel(), n=3, limit=10.0)
    assert len(files) == 4 and all(Path(f).stat().st_size > 0 for f in files)
    bad = CliRunner().invoke(main, ["verify", str(tbl.path), "--samples", "1", "--current-limit", "-1"])
    assert bad.exit_code == 2 and "--current-limit" in bad.output


def test_face_gap_is_the_highest_point_of_the_coils_top_outline():
    """``coil_face_gaps`` against a brute-force outline: points on the rounded-square top edge,
    rotated by Q, the highest one."""
    from wrenchtab.tables.builder import coil_face_gaps
    spec = _coil_spec("gap")
    coil = spec.stator.coil
    a, r = coil.straight_half_length, coil.outer_corner_radius
    t = np.linspace(0, 2 * math.pi, 4001)
    corner = np.column_stack([np.cos(t), np.sin(t)]) * r
    outline = (corner + a * np.sign(corner)).T  # the rounded square: corner arcs moved out by a
    outline = np.vstack([outline, np.zeros(outline.shape[1])])
    zb = -0.0127  # the halbach preset's 25.4 mm cubes centred on z = 0
    rng = np.random.default_rng(49)
    nodes = np.column_stack([rng.uniform(0, 0.2, (50, 2)), rng.uniform(-0.03, -0.013, 50),
                             rng.uniform(-0.04, 0.04, (50, 2)), rng.uniform(0, math.pi / 2, 50)])
    got = coil_face_gaps(spec, nodes)
    for n, g in zip(nodes, got):
        Q = Rotation.from_euler("XYZ", n[3:6]).as_matrix()
        top = n[2] + (Q @ outline)[2].max()
        assert g == pytest.approx(zb - top, abs=1e-7)


def test_a_spec_beyond_the_models_reach_is_refused_before_the_build(tmp_path, monkeypatch):
    """A coil-table spec with nodes whose coil face lies beyond what the field model serves is an
    error before any work starts (no node is extrapolated)."""
    spec = _coil_spec("reach", extra={"axes": {"x": _ax(0.0, 210.0, 70.0, "mm"), "y": _ax(0.0, 210.0, 70.0, "mm"),
                                               "z": _ax(-31.0, -13.0, 3.0, "mm"),
                                               "roll": _ax(-2.0, 2.0, 2.0, "deg"), "pitch": _ax(-2.0, 2.0, 2.0, "deg"),
                                               "yaw": _ax(0.0, 90.0, 45.0, "deg")}})
    monkeypatch.setattr(wrenchtab.WrenchModel, "min_coil_depth", property(lambda self: 4e-3))
    out = tmp_path / "reach.h5"
    with pytest.raises(wrenchtab.TableError, match=r"spec 'reach': at the coil-frame node .* coil's top face .* "
                                                    r"beyond the field model's reach"):
        build(spec, out)
    assert not out.exists() and not Path(str(out) + ".parts").exists()


def _face_in_magnets_brute(mover, coil, node, n=120):
    """Independent check: sample the coil's top face (its rounded-square outline and a grid inside)
    and test every point against every magnet box."""
    a, r = coil.straight_half_length, coil.outer_corner_radius
    g = np.linspace(-(a + r), a + r, n)
    A, B = np.meshgrid(g, g)
    A, B = A.ravel(), B.ravel()
    keep = np.hypot(np.maximum(np.abs(A) - a, 0), np.maximum(np.abs(B) - a, 0)) <= r
    A, B = A[keep], B[keep]
    Q = Rotation.from_euler("XYZ", node[3:6]).as_matrix()
    P = node[:3] + A[:, None] * Q[:, 0] + B[:, None] * Q[:, 1]
    for m in mover.magnets:
        rot, half = m.kernel_frame()
        local = (P - m.center) @ rot
        if np.any(np.all(np.abs(local) < half - 1e-9, axis=1)):
            return True
    return False


def test_valid_marks_the_nodes_where_the_coil_cuts_a_magnet():
    """``coil_cuts_magnets`` (the exact clipping test behind a coil table's ``valid``) against
    dense sampling of the face, off the easy points: nodes near the mover's edges and corners,
    tilted, at heights around the magnets' bottom plane."""
    from wrenchtab.physics.contact import coil_cuts_magnets
    mover = wrenchtab.get_mover("halbach")
    coil = wrenchtab.get_stator("magfloor").coil
    rng = np.random.default_rng(52)
    nodes = np.column_stack([rng.uniform(0.10, 0.23, (400, 2)), rng.uniform(-0.0165, -0.009, 400),
                             rng.uniform(-0.04, 0.04, (400, 2)), rng.uniform(0, math.pi / 2, 400)])
    got = coil_cuts_magnets(mover, coil, nodes)
    want = np.array([_face_in_magnets_brute(mover, coil, n) for n in nodes])
    disagree = np.flatnonzero(got != want)
    # sampling at ~0.6 mm can miss a cut thinner than its step (face points inside a magnet by less
    # than the slope x step): only a few borderline nodes may differ, and only that way round
    assert len(disagree) <= 4 and not np.any(want[disagree] & ~got[disagree]), disagree
    assert 80 < want.sum() < 320  # both outcomes well represented


def test_simulation_drives_only_the_coils_of_filled_slots(coil_tables):
    """The thesis' yaw experiment starts at (0, 38.1, 19.2) mm, where the rotating square holds fewer
    than 36 coils: the empty slots (coil -1) carry no current and never reach the plant, with the
    table or with exact decoupling (which then uses the table's activation rule)."""
    tbl = coil_tables["linear"]
    start = np.array([0.0, 0.0381, 0.0192, 0.0, 0.0, 0.0])
    slots = tbl.decouple(start).coils
    assert (slots < 0).any() and (slots >= 0).sum() >= 20
    for decoupling in ("table", "exact"):
        r = wrenchtab.simulate("thesis-yaw", table=tbl.path, duration=0.004, decoupling=decoupling)
        assert not r.lost, r.lost
        used = np.asarray(r.summary["currents"]["coils_used"])
        assert used.min() >= 0 and set(used) <= set(slots[slots >= 0])
