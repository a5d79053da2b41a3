"""Measured coil locations (thesis Section 4.4.2): wrench_matrix on a displaced stator, and the
runtime serving it from the ideal-array table by looking each column up at its coil-relative pose."""
import math

import numpy as np
import pytest

import wrenchtab
from wrenchtab.analysis.verify import sample_poses
from wrenchtab.export.c_export import export_c
from wrenchtab.physics.coil_positions import read_coil_positions
from wrenchtab.physics.rotation import euler_xyz, rotation_matrix
from wrenchtab.runtime.kernels import layout, lookup


def _rel(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def _node_pose(tbl, rng, center, k):
    """A physical pose whose exact Q1 equivalent about array centre ``center`` is a random valid
    grid node, reached through quadrant rotation k."""
    ax = [tbl.axes[a] for a in tbl.axes]
    while True:
        node = np.zeros(6)
        node[:len(ax)] = [a[rng.integers(len(a) - (1 if i == 5 else 0))] for i, a in enumerate(ax)]
        if node[0] <= 0.0381 and node[1] <= 0.0381 and tbl.mover.lowest_points(node[None])[0] > 0.001:
            break
    T = rotation_matrix(0, 0, k * math.pi / 2)
    pos = T[:2, :2] @ node[:2] + center
    return np.array([*pos, node[2], *euler_xyz(T @ rotation_matrix(*node[3:]))])


def test_wrench_matrix_uses_measured_positions(tables):
    """Shifting every coil by d is shifting the mover by -d (an independent physical identity)."""
    tbl = tables["four_disc"]
    ideal = tbl.stator
    d = np.array([0.0007, -0.0004, 0.0015])
    moved = ideal.with_coil_positions(ideal.coil_centers() + d)
    np.testing.assert_allclose(moved.coil_offsets()[5], d, rtol=0, atol=1e-16)
    pose = np.array([0.012, -0.03, 0.024, 0.05, -0.02, 0.7])
    K_moved = wrenchtab.wrench_matrix(tbl.mover, moved, pose)
    K_ref = wrenchtab.wrench_matrix(tbl.mover, ideal, pose - np.r_[d, 0, 0, 0])
    assert _rel(K_moved, K_ref) < 1e-12
    assert _rel(K_moved, wrenchtab.wrench_matrix(tbl.mover, ideal, pose)) > 1e-3


@pytest.mark.parametrize("mover", ["four_disc", "single_disc"])
def test_measured_runtime_exact_when_coil_relative_poses_are_nodes(tables, rng, mover):
    tbl = tables[mover]
    ideal = tbl.stator
    xg, yg = ideal.array_centers()
    # (a) every coil shifted alike: all columns sit on nodes at once
    d = np.array([0.0011, -0.0013, -0.0018])
    moved = ideal.with_coil_positions(ideal.coil_centers() + d)
    tbl.set_coil_positions(moved)
    try:
        assert tbl.measured
        for k in range(4):
            for center in ((xg[1], yg[2]), (xg[-1], yg[0])):
                p = _node_pose(tbl, rng, np.array(center), k) + np.r_[d, 0, 0, 0]
                direct = wrenchtab.wrench_matrix(tbl.mover, moved, p)
                assert _rel(tbl.decouple(p).K, direct) < 1e-9
        # (b) random offsets per coil (+-1 mm in x, y, +-2 mm in z): column m is exact when
        # the pose relative to coil m is a node
        off = np.column_stack([rng.uniform(-1e-3, 1e-3, (ideal.n_coils, 2)), rng.uniform(-2e-3, 2e-3, ideal.n_coils)])
        moved = ideal.with_coil_positions(ideal.coil_centers() + off)
        tbl.set_coil_positions(moved.coil_centers())
        checked = 0
        for _ in range(24):
            k = int(rng.integers(4))
            center = np.array([xg[rng.integers(len(xg))], yg[rng.integers(len(yg))]])
            node = _node_pose(tbl, rng, center, k)
            coils = ideal.active_coils(*center)
            m = int(rng.integers(len(coils)))
            p = node + np.r_[off[coils[m]], 0, 0, 0]
            if ideal.active_array(p[0], p[1])[2:] != tuple(center):
                continue
            try:
                dec = tbl.decouple(p)
            except wrenchtab.OutOfTableError:  # another coil's relative z is outside the table
                continue
            direct = wrenchtab.wrench_matrix(tbl.mover, moved, p, coils=[coils[m]])[:, 0]
            assert dec.coils[m] == coils[m]
            assert np.abs(dec.K[:, m] - direct).max() <= 1e-9 * np.abs(direct).max()
            checked += 1
        assert checked >= 8, f"only {checked} of 24 random cases were checkable"
    finally:
        tbl.set_coil_positions(None)
    assert not tbl.measured


def test_measured_runtime_off_grid_is_as_good_as_the_table(tables, rng):
    tbl = tables["four_disc"]
    ideal = tbl.stator
    off = np.column_stack([rng.uniform(-1e-3, 1e-3, (ideal.n_coils, 2)), rng.uniform(-2e-3, 2e-3, ideal.n_coils)])
    moved = ideal.with_coil_positions(ideal.coil_centers() + off)
    P = sample_poses(tbl, 60, seed=5, box={"x": (-0.11, 0.11), "y": (-0.11, 0.11), "z": (0.0225, 0.0275),
                                          "roll": (-0.1, 0.1), "pitch": (-0.1, 0.1), "yaw": (-3.1, 3.1)})
    plain = tbl.decouple_many(P)["K"]
    tbl.set_coil_positions(moved)
    try:
        cal = tbl.decouple_many(P)
    finally:
        tbl.set_coil_positions(None)
    assert (cal["status"] == 0).all()
    direct_moved = wrenchtab.wrench_matrix(tbl.mover, moved, P)
    direct_ideal = wrenchtab.wrench_matrix(tbl.mover, ideal, P)
    e_table = [_rel(a, b) for a, b in zip(plain, direct_ideal)]           # interpolation error
    e_cal = [_rel(a, b) for a, b in zip(cal["K"], direct_moved)]
    e_uncal = [_rel(a, b) for a, b in zip(plain, direct_moved)]
    assert np.median(e_cal) < 1.3 * np.median(e_table)
    assert np.median(e_cal) < np.median(e_uncal)


def test_measured_layout_keeps_the_table_and_goes_back(tables, rng):
    """Measured mode holds K coil-major (one cache line per coil and pose); the data are the same
    bits, the (poses, 6, n) view shows them unchanged, and going back to the ideal array gives
    the ideal runtime's results bit for bit."""
    tbl = tables["four_disc"]
    K0 = tbl.K.copy()
    P = sample_poses(tbl, 20, seed=11)
    before = tbl.decouple_many(P)
    ideal = tbl.stator
    for scale in (1.0, 0.5):  # measured -> measured keeps working, with the new offsets
        off = scale * np.column_stack([rng.uniform(-1e-3, 1e-3, (ideal.n_coils, 2)),
                                       rng.uniform(-2e-3, 2e-3, ideal.n_coils)])
        tbl.set_coil_positions(ideal.coil_centers() + off)
        try:
            np.testing.assert_array_equal(tbl.K, K0)
            packed = tbl.packed
            assert packed.coil_major
            koff = packed.koff
            assert (packed.coeffs.ctypes.data + packed.coeffs.itemsize * koff) % 64 == 0
            KC = packed.coeffs[koff:koff + K0.shape[0] * tbl.n_coils * lookup.KC_LANES]
            KC = KC.reshape(K0.shape[0], tbl.n_coils, lookup.KC_LANES)
            np.testing.assert_array_equal(KC[:, :, :6], K0.transpose(0, 2, 1))
            assert not KC[:, :, 6:].any()
            np.testing.assert_allclose(tbl.stator.coil_offsets(), off, rtol=0, atol=1e-15)
        except BaseException:
            tbl.set_coil_positions(None)
            raise
    tbl.set_coil_positions(None)
    pk = tbl.packed
    assert not pk.coil_major and (pk.coeffs.ctypes.data + pk.coeffs.itemsize * pk.koff) % 64 == 0
    np.testing.assert_array_equal(tbl.K, K0)
    after = tbl.decouple_many(P)
    for name in ("K", "K_pinv", "status", "coils"):
        np.testing.assert_array_equal(after[name], before[name])


def test_measured_positions_errors_and_limits(tables, tmp_path):
    tbl = tables["four_disc"]
    n = tbl.stator.n_coils
    with pytest.raises(wrenchtab.GeometryError, match=r"coil 9 is measured \+2.500 mm from its ideal x; this "
                                                      r"table serves offsets up to 1.900 mm in x and y"):
        tbl.set_coil_positions({9: tbl.stator.coil_centers()[9] + [0.0025, 0, 0]})
    with pytest.raises(wrenchtab.GeometryError, match=r"ideal z; this table serves offsets up to 5.000 mm in z"):
        tbl.set_coil_positions({3: tbl.stator.coil_centers()[3] + [0, 0, -0.006]})
    with pytest.raises(wrenchtab.GeometryError, match=r"shape \(3, 3\); expected \(64, 3\)"):
        tbl.set_coil_positions(np.zeros((3, 3)))
    with pytest.raises(wrenchtab.CoilIndexError, match="coil index 64 is outside"):
        tbl.set_coil_positions({n: (0, 0, 0)})
    assert not tbl.measured
    # the height range shrinks by the measured heights, and the error says so
    tbl.set_coil_positions({0: tbl.stator.coil_centers()[0] + [0, 0, 0.002]})
    try:
        p = [tbl.stator.array_centers()[0][0], tbl.stator.array_centers()[1][0], 0.0205, 0, 0, 0]
        buf, ibuf = tbl.buffers()
        buf[:6] = p
        assert tbl.decouple_into(buf, ibuf) == layout.ERR_Z_RANGE
        for bad, code in (([np.nan, 0, 0.025, 0, 0, 0], layout.ERR_NONFINITE), ([0, 0, 0.025, 0, 0, np.inf], layout.ERR_NONFINITE),
                          ([max(tbl.stator.array_centers()[0]) + 0.05, 0, 0.025, 0, 0, 0], layout.ERR_X_RANGE),
                          ([0, min(tbl.stator.array_centers()[1]) - 0.05, 0.025, 0, 0, 0], layout.ERR_Y_RANGE)):
            buf[:6] = bad
            assert tbl.decouple_into(buf, ibuf) == code, bad
        with pytest.raises(wrenchtab.PoseError, match="pose x = nan is not finite"):
            tbl.decouple([np.nan, 0, 0.025, 0, 0, 0])
        with pytest.raises(wrenchtab.OutOfTableError, match=r"measured heights, \[0.022, 0.03\] m"):
            tbl.decouple(p)
        with pytest.raises(wrenchtab.TableError, match="does not support measured coil positions"):
            export_c(tbl.path, tmp_path / "c", table=tbl)
    finally:
        tbl.set_coil_positions(None)


def test_coil_position_files(tables, tmp_path):
    st = tables["four_disc"].stator
    c = st.coil_centers()
    (tmp_path / "m.csv").write_text("coil,x_mm,y_mm,z_mm\n# measured 2026-12-01\n"
                                    f"3,{c[3, 0] * 1e3 + 0.5},{c[3, 1] * 1e3},0.25\n")
    (tmp_path / "m.toml").write_text(f'units = "m"\n[coils]\n3 = [{c[3, 0] + 0.0005}, {c[3, 1]}, 0.00025]\n')
    a = read_coil_positions(tmp_path / "m.csv")
    b = read_coil_positions(tmp_path / "m.toml")
    assert a.keys() == b.keys() == {3}
    np.testing.assert_allclose(a[3], b[3], atol=1e-15)
    off = st.with_coil_positions(a).coil_offsets()
    np.testing.assert_allclose(off[3], [0.0005, 0, 0.00025], atol=1e-15)
    assert not off[np.arange(st.n_coils) != 3].any()
    (tmp_path / "bad.csv").write_text("coil,x,y,z\n1,2,3,4\n")
    with pytest.raises(wrenchtab.GeometryError, match="expected coil,x_mm,y_mm,z_mm"):
        read_coil_positions(tmp_path / "bad.csv")
    (tmp_path / "bad.toml").write_text('units = "inch"\n[coils]\n1 = [0, 0, 0]\n')
    with pytest.raises(wrenchtab.GeometryError, match="units = 'inch'; expected 'm' or 'mm'"):
        read_coil_positions(tmp_path / "bad.toml")
    with pytest.raises(wrenchtab.GeometryError, match="does not exist"):
        read_coil_positions(tmp_path / "none.csv")
    # a measured stator round-trips through describe / from_dict
    from wrenchtab.physics.presets import stator_from_dict
    moved = st.with_coil_positions(a)
    again = stator_from_dict(moved.describe())
    np.testing.assert_array_equal(again.coil_centers(), moved.coil_centers())


def test_cli_coil_positions(tables, tmp_path):
    import json

    from click.testing import CliRunner

    from wrenchtab.cli.main import main
    tbl = tables["four_disc"]
    c = tbl.stator.coil_centers()[27]
    f = tmp_path / "m.csv"
    f.write_text(f"coil,x_m,y_m,z_m\n27,{c[0] - 0.0005},{c[1]},0.001\n")
    pose = "0.001,0.002,0.024,0,0,0.1"
    r = CliRunner().invoke(main, ["decouple", tbl.path, "--pose", pose, "--coil-positions", str(f), "--json"])
    assert r.exit_code == 0, r.output
    tbl.set_coil_positions(f)
    try:
        np.testing.assert_array_equal(json.loads(r.output)["K"], tbl.decouple([0.001, 0.002, 0.024, 0, 0, 0.1]).K)
    finally:
        tbl.set_coil_positions(None)
    r = CliRunner().invoke(main, ["wrench", "--mover", "four_disc", "--pose", pose, "--coil-positions", str(f),
                                  "--coils", "27", "--json"])
    assert r.exit_code == 0, r.output
    moved = tbl.stator.with_coil_positions(read_coil_positions(f))
    np.testing.assert_allclose(json.loads(r.output)["K"], wrenchtab.wrench_matrix(
        "four_disc", moved, [0.001, 0.002, 0.024, 0, 0, 0.1], coils=[27]), rtol=1e-14)
    r = CliRunner().invoke(main, ["decouple", tbl.path, "--pose", pose, "--coil-positions", str(tmp_path / "x.csv")])
    assert r.exit_code == 2 and "does not exist" in r.output


# ---- calibrated coil gains ----------------------------------------------------------------------

@pytest.mark.parametrize("which", ["four_disc", "coil"])
def test_coil_gains_scale_the_columns_and_pinv_follows(which, tables, halbach_coil_table, tmp_path):
    """K per ampere commanded: the table's column times the coil's gain (as the direct model of a
    stator with those gains), K+ the pseudoinverse of that K (numpy), the same on every entry point,
    together with a disabled coil, and bit for bit in the exported C decoupler."""
    import shutil
    from wrenchtab.export.c_export import TABLE_FILE, compile_check_tool, run_check_tool
    t = tables["four_disc"] if which == "four_disc" else halbach_coil_table
    pose = (np.array([0.0381, 0.0, 0.025, 0.0, 0.0, 0.1]) if which == "four_disc"
            else np.array([0.1, 0.05, 0.02, 0.0, 0.0, 0.3]))
    rng = np.random.default_rng(5)
    gains = 1.0 + 0.05 * rng.standard_normal(t.stator.n_coils)
    d0 = t.decouple(pose)
    rows = [wrenchtab.ROW_NAMES.index(r) for r in d0.rows]
    poses = pose + rng.uniform(-1, 1, (30, 6)) * [0.003, 0.003, 0.0005, 0.002, 0.002, 0.05]
    try:
        t.set_coil_gains(gains)
        assert np.array_equal(t.coil_gains, gains) and np.array_equal(t.stator.gains(), gains)
        d = t.decouple(pose)
        act = d.active
        np.testing.assert_array_equal(d.K[:, act], d0.K[:, act] * gains[d.coils[act]])
        ref = np.linalg.pinv(d.K[np.ix_(rows, np.flatnonzero(act))])
        assert np.abs(d.K_pinv[act] - ref).max() <= 1e-10 * np.abs(ref).max()
        w = np.array([0.1, -0.2, 5.0, 0.01, 0.0, 0.002])[rows]
        i = d.currents(w)
        np.testing.assert_allclose(d.K[rows] @ i, w, atol=1e-9)   # the wrench from commanded amperes
        many = t.decouple_many(poses)
        fail = [int(d.coils[act][2])]
        t.set_disabled_coils(fail)
        dd = t.decouple(pose)
        dead = np.isin(dd.coils, fail)
        assert np.all(dd.K[:, dead] == 0)
        np.testing.assert_array_equal(dd.K[:, ~dead], d.K[:, ~dead])
        if shutil.which("gcc") is not None:
            from wrenchtab.export.c_export import export_c
            export_c(t.path, tmp_path / "c", table=t)
            exe = compile_check_tool(tmp_path / "c")
            t.set_disabled_coils(())
            c = run_check_tool(exe, tmp_path / "c" / TABLE_FILE, poses, gains=gains)
            ok = many["status"] == 0
            assert ok.sum() >= 20
            np.testing.assert_array_equal(c["K"][ok], many["K"][ok])
            np.testing.assert_array_equal(c["K_pinv"][ok], many["K_pinv"][ok])
    finally:
        t.set_disabled_coils(())
        t.set_coil_gains(None)
    d1 = t.decouple(pose)
    np.testing.assert_array_equal(d1.K, d0.K)
    with pytest.raises(wrenchtab.WrenchtabError, match="coil gains have shape"):
        t.set_coil_gains(np.ones(3))
    with pytest.raises(wrenchtab.WrenchtabError, match="finite numbers > 0"):
        t.set_coil_gains(-np.ones(t.stator.n_coils))


def test_set_machine_takes_a_calibrated_stator_file(tables, tmp_path):
    from wrenchtab.base.toml_text import dumps
    from wrenchtab.physics.presets import get_stator
    t = tables["four_disc"]
    st = get_stator("proto64")
    c = st.coil_centers()
    c[27] += [2e-4, -1e-4, 5e-4]
    g = np.ones(st.n_coils)
    g[27] = 1.02
    cal = st.with_coil_positions(c).with_coil_gains(g)
    f = tmp_path / "stator.toml"
    f.write_text(dumps(cal.describe()))
    pose = [0.0381, 0.0, 0.025, 0.0, 0.0, 0.1]
    try:
        t.set_machine(str(f))
        assert t.measured and np.array_equal(t.coil_gains, g)
        d = t.decouple(pose)
        t.set_coil_gains(None)                      # the same measured positions, gains 1
        d2 = t.decouple(pose)
        np.testing.assert_array_equal(d.K, d2.K * g[d.coils])
        col = list(d.coils).index(27)
        assert d.K[2, col] == pytest.approx(1.02 * d2.K[2, col], rel=1e-15)
        t.set_coil_positions(None)
        assert np.abs(t.decouple(pose).K - d2.K).max() > 0   # the positions are applied too
    finally:
        t.set_coil_positions(None)
        t.set_coil_gains(None)
    with pytest.raises(wrenchtab.WrenchtabError, match="is not this table's"):
        t.set_machine("magfloor")
