"""Runtime decoupling: exactness at nodes through the quadrant symmetry, pseudoinverse, errors."""
import json
import math

from click.testing import CliRunner
import h5py
from hypothesis import example, given, reject, settings, strategies as st
import numpy as np
import pytest

import wrenchtab
from wrenchtab.cli.main import main
from wrenchtab.physics.rotation import euler_xyz, rotation_matrix
from wrenchtab.runtime.kernels import layout


DEG = math.pi / 180


def _nodes(tbl, rng, n):
    """Random valid Q1 grid nodes inside the central array's cell (x, y <= pitch / 2)."""
    axes = [tbl.axes[a] for a in tbl.axes]
    out = []
    while len(out) < n:
        i = [rng.integers(len(a)) for a in axes]
        p = np.zeros(6)
        p[:len(axes)] = [a[k] for a, k in zip(axes, i)]
        # the yaw axis spans exactly one period: its last node is its first one again, and the
        # runtime wraps yaw onto the first
        wraps = len(axes) == 6 and i[5] == len(axes[5]) - 1
        if p[0] <= 0.0381 and p[1] <= 0.0381 and not wraps and tbl.mover.lowest_points(p[None])[0] >= 0:
            out.append((p, i))
    return out


def test_exact_at_q1_nodes(tables, rng):
    for tbl in tables.values():
        with h5py.File(tbl.path) as f:
            K = f["K"][...]
        for p, i in _nodes(tbl, rng, 40):
            d = tbl.decouple(p)
            np.testing.assert_array_equal(d.K, K[tuple(i)])
            assert d.coils.tolist() == tbl.stator.active_coils(0.0, 0.0).tolist()


def _place(node, center, k, turns, period):
    """A physical pose whose exact Q1 equivalent is ``node``: rotated by k * 90 deg into another
    quadrant, about the array centre ``center``, with extra yaw of whole symmetry periods."""
    T = rotation_matrix(0, 0, k * math.pi / 2)
    pos = T[:2, :2] @ node[:2] + center
    R = T @ rotation_matrix(*node[3:]) @ rotation_matrix(0, 0, turns * (period or 0.0))
    return np.array([*pos, node[2], *euler_xyz(R)])


@pytest.mark.parametrize("mover", ["four_disc", "single_disc"])
def test_exact_through_quadrant_symmetry(tables, rng, mover):
    tbl = tables[mover]
    wm = wrenchtab.WrenchModel(tbl.mover, tbl.stator)
    xg, yg = tbl.stator.array_centers()
    nodes = [p for p, _ in _nodes(tbl, rng, 12)]
    z = tbl.axes["z"][-1]
    nodes.append(np.array([0.02, 0.03, z, 10 * DEG, 10 * DEG, 45 * DEG if mover == "four_disc" else 0.0]))
    nodes.append(np.array([0.03, 0.01, z, -10 * DEG, 10 * DEG, 0.0]))
    nodes.append(np.array([0.0, 0.02, z, -10 * DEG, -10 * DEG, 0.0]))  # on a quadrant boundary
    worst = 0.0
    for j, node in enumerate(nodes):
        for k in range(4):
            center = np.array([xg[(j + k) % len(xg)], yg[(2 * j + k) % len(yg)]])
            turns = (j + 3 * k) % 4 - 2 if mover == "four_disc" else j - 3  # yaw across the full turn
            pose = _place(node, center, k, turns, tbl.yaw_period)
            d = tbl.decouple(pose)
            assert d.coils.tolist() == tbl.stator.active_coils(pose[0], pose[1]).tolist()
            ref = wm.wrench_matrix(pose, d.coils)
            worst = max(worst, np.abs(d.K - ref).max() / np.abs(ref).max())
    assert worst <= 1e-9


def test_small_angle_omega_is_not_exact(tables):
    """The paper's Omega applied to (roll, pitch, yaw) misplaces combined roll and pitch."""
    tbl = tables["four_disc"]
    node = np.array([0.02, 0.03, 0.03, 10 * DEG, 10 * DEG, 45 * DEG])
    pose = _place(node, np.zeros(2), 1, 0, tbl.yaw_period)  # in Q2 of the central array
    q, _, _, k = tbl.q1_pose(pose)
    assert k == 1
    np.testing.assert_allclose(q, node, atol=1e-12)
    omega = np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 1]])  # paper eq. 24, Q2 -> Q1
    q_paper = omega @ pose[3:]
    q_paper[2] %= tbl.yaw_period
    wm = wrenchtab.WrenchModel(tbl.mover, tbl.stator)
    central = tbl.stator.active_coils(0, 0)
    K_exact = wm.wrench_matrix(node, central)
    K_paper = wm.wrench_matrix([*node[:3], *q_paper], central)
    assert np.abs(q_paper - node[3:]).max() > 0.5 * DEG
    assert np.abs(K_paper - K_exact).max() / np.abs(K_exact).max() > 1e-3


@settings(max_examples=60, deadline=None)
@given(st.floats(-0.18, 0.18), st.floats(-0.18, 0.18), st.floats(0.024, 0.030),
       st.floats(-0.17, 0.17), st.floats(-0.17, 0.17), st.floats(-20.0, 20.0))
@example(0.0, 0.0, 0.02734375, 0.15625, 0.015625, 8.25)  # cond(K) = 2.4e4 (found by hypothesis)
def test_moore_penrose_identities(tables, x, y, z, roll, pitch, yaw):
    tbl = tables["four_disc"]
    pose = [x, y, z, roll, pitch, yaw]
    try:
        d = tbl.decouple(pose)
    except wrenchtab.OutOfTableError:  # a Q1 roll/pitch just beyond 10 degrees: hypothesis counts
        reject()                        # rejections and fails the test when too many are rejected
    K, P = d.K, d.K_pinv
    # K K+ = I in consistent units: entry (i, j) of K K+ carries the unit of row i over that of
    # row j (N per N m for a force row against a torque row), so compare S^-1 K K+ S with S the
    # rows' norms
    s = np.linalg.norm(K, axis=1)
    np.testing.assert_allclose((K @ P) * s[None, :] / s[:, None], np.eye(6), atol=1e-10)
    np.testing.assert_allclose(P @ K @ P, P, atol=1e-10 * np.abs(P).max())
    np.testing.assert_allclose(K @ P @ K, K, atol=1e-10 * np.abs(K).max())
    np.testing.assert_allclose((P @ K).T, P @ K, atol=1e-10)
    np.testing.assert_allclose(P, np.linalg.pinv(K), rtol=0, atol=1e-9 * np.abs(P).max())


def test_five_dof_mover_decouples_its_five_rows(tables):
    tbl = tables["single_disc"]
    d = tbl.decouple([0.05, -0.1, 0.03, 0.05, -0.02, 1.3])
    assert d.rows == ("Fx", "Fy", "Fz", "Tx", "Ty") and d.K_pinv.shape == (16, 5)
    np.testing.assert_allclose(d.K[:5] @ d.K_pinv, np.eye(5), atol=1e-10)
    np.testing.assert_array_equal(d.K, tbl.decouple([0.05, -0.1, 0.03, 0.05, -0.02, -2.0]).K)
    w = np.array([0.1, -0.2, 8.8, 0.01, 0.0])
    np.testing.assert_allclose(d.K[:5] @ d.currents(w), w, atol=1e-9)
    np.testing.assert_allclose(d.currents([*w, 5.0]), d.currents(w))  # Tz ignored for 5 rows
    with pytest.raises(ValueError, match="expected 5 finite values"):
        d.currents([1.0, 2.0])


def test_batched_and_buffer_paths_agree(tables, rng):
    tbl = tables["four_disc"]
    poses = np.column_stack([rng.uniform(-0.15, 0.15, (20, 2)), rng.uniform(0.025, 0.03, 20),
                             rng.uniform(-0.1, 0.1, (20, 2)), rng.uniform(-7, 7, 20)])
    many = tbl.decouple_many(poses)
    buf, ibuf = tbl.buffers()
    for p, c, K, P, s in zip(poses, many["coils"], many["K"], many["K_pinv"], many["status"]):
        d = tbl.decouple(p)
        assert s == 0
        np.testing.assert_array_equal(d.coils, c)
        np.testing.assert_array_equal(d.K, K)
        np.testing.assert_array_equal(d.K_pinv, P)
        buf[:6] = p
        assert tbl.decouple_into(buf, ibuf) == 0
        np.testing.assert_array_equal(buf[tbl.layout["K"]].reshape(6, 16), K)
        np.testing.assert_array_equal(buf[tbl.layout["K_pinv_T"]].reshape(6, 16).T, P)
        np.testing.assert_array_equal(ibuf[tbl.layout["coils"]], c)
        assert ibuf[tbl.layout["clamped"]] == 0 and not d.clamped


def test_hot_path_is_compiled_at_load(tables):
    """In a fresh process nothing is compiled before ``load``; after it every entry point of the
    hot path is (from Numba's cache or freshly), so the first control cycle does not compile."""
    import subprocess
    import sys
    code = ("import sys, wrenchtab\n"
            "from wrenchtab.runtime.kernels import lookup\n"
            "entries = (lookup.decouple_pose, lookup.decouple_packed, lookup.decouple_batch)\n"
            "before = [len(f.signatures) for f in entries]\n"
            "wrenchtab.load(sys.argv[1])\n"
            "print(before, [len(f.signatures) for f in entries])\n")
    r = subprocess.run([sys.executable, "-c", code, tables["four_disc"].path], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["[0,", "0,", "0]", "[1,", "1,", "1]"], r.stdout


@pytest.mark.parametrize("pose, status, match", [
    ([0.25, 0.0, 0.025, 0, 0, 0], layout.ERR_X_RANGE, "pose x = 0.25 m is beyond the outermost active array"),
    ([0.0, -0.3, 0.025, 0, 0, 0], layout.ERR_Y_RANGE, "pose y = -0.3 m is beyond the outermost"),
    ([0.0, 0.0, 0.035, 0, 0, 0], layout.ERR_Z_RANGE, r"pose z = 0.035 m is outside the table range \[0.02, 0.03\] m"),
    ([0.0, 0.0, 0.025, 0.2, 0, 0], layout.ERR_ROLL_RANGE,
     r"pose roll = 0.2 rad \(11.46 deg\) is outside the table's \+-0.1745 rad \(\+-10 deg\); angles are in radians"),
    ([0.01, 0.02, 0.025, 0, 0.2, 0], layout.ERR_PITCH_RANGE, r"pose pitch = 0.2 rad \(11.46 deg\) is outside"),
    ([0.01, -0.02, 0.025, 0, 0.2, 0], layout.ERR_ROLL_RANGE, r"pose pitch = 0.2 rad \(11.46 deg\) is outside"),
    ([0.01, -0.02, 0.025, 0, 5.0, 0], layout.ERR_ROLL_RANGE, r"pose pitch = 5 rad \(286.5 deg\) is outside the table's "
     r"\+-0.1745 rad \(\+-10 deg\); angles are in radians"),
    ([0.0, 0.0, 0.021, 0.17, 0.17, 0.3], layout.ERR_IMPOSSIBLE, "below the coil top"),
    ([0.0, float("nan"), 0.025, 0, 0, 0], layout.ERR_NONFINITE, "pose y = nan is not finite"),
    ([0.0, 0.0, 0.025, 0, 0, float("inf")], layout.ERR_NONFINITE, "pose yaw = inf is not finite"),
])
def test_bad_poses_give_a_status_and_an_error(tables, pose, status, match):
    tbl = tables["four_disc"]
    buf, ibuf = tbl.buffers()
    buf[:6] = pose
    assert tbl.decouple_into(buf, ibuf) == status
    with pytest.raises(wrenchtab.PoseError, match=match):
        tbl.decouple(pose)


def test_wrong_shapes_and_clamping(tables):
    tbl = tables["four_disc"]
    with pytest.raises(wrenchtab.PoseError, match=r"shape \(5,\)"):
        tbl.decouple([0, 0, 0.025, 0, 0])
    with pytest.raises(wrenchtab.PoseError, match=r"expected \(n, 6\)"):
        tbl.decouple_many([0, 0, 0.025, 0, 0, 0])
    clamped = tbl.decouple([0.0, 0.0, 0.035, 0, 0, 0], clamp=True)
    np.testing.assert_array_equal(clamped.K, tbl.decouple([0.0, 0.0, 0.030, 0, 0, 0]).K)
    with pytest.raises(wrenchtab.PoseError, match="below the coil top"):  # never clamped away
        tbl.decouple([0.0, 0.0, 0.021, 0.17, 0.17, 0.3], clamp=True)


def test_default_table_and_corrupt_tables(tables, tmp_path, monkeypatch):
    monkeypatch.setenv("WRENCHTAB_TABLE", tables["four_disc"].path)
    d = wrenchtab.decouple([0.01, 0.01, 0.025, 0, 0, 0.2])
    np.testing.assert_array_equal(d.K, tables["four_disc"].decouple([0.01, 0.01, 0.025, 0, 0, 0.2]).K)
    monkeypatch.setenv("WRENCHTAB_TABLE", str(tmp_path / "missing.h5"))
    with pytest.raises(wrenchtab.TableError, match="does not exist"):
        wrenchtab.decouple([0.01, 0.01, 0.025, 0, 0, 0.2])
    bad = tmp_path / "bad.h5"
    data = bytearray(open(tables["four_disc"].path, "rb").read())
    with h5py.File(tables["four_disc"].path) as f:
        off = f["K"].id.get_offset()
    data[off + 8000] ^= 0x40
    bad.write_bytes(bytes(data))
    with pytest.raises(wrenchtab.TableError, match="fails its integrity check"):
        wrenchtab.load(bad)


def test_cli_decouple(tables):
    path = tables["four_disc"].path
    r = CliRunner().invoke(main, ["decouple", path, "--pose", "0.01,0.02,0.025,0.05,0,0.4",
                                  "--wrench", "0,0,9.7,0,0,0", "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    d = tables["four_disc"].decouple([0.01, 0.02, 0.025, 0.05, 0, 0.4])
    assert out["coils"] == d.coils.tolist() and out["rows"] == list(d.rows)
    np.testing.assert_array_equal(out["K"], d.K)
    np.testing.assert_allclose(d.K @ np.array(out["currents_A"]), [0, 0, 9.7, 0, 0, 0], atol=1e-9)
    r = CliRunner().invoke(main, ["decouple", path, "--pose", "0,0,0.5,0,0,0"])
    assert r.exit_code == 2 and "outside the table range" in r.output
    r = CliRunner().invoke(main, ["decouple", path, "--pose", "0.01,0.02,0.025,0.05,0,0.4", "--wrench", "0,0,abc"])
    assert r.exit_code == 2 and "Traceback" not in r.output, r.output
    assert "--wrench = '0,0,abc'; expected 6 comma-separated numbers" in r.output
    r = CliRunner().invoke(main, ["decouple", path, "--pose", "0.01,0.02,0.025,0.05,0,0.4", "--wrench", "1,2"])
    assert r.exit_code == 2 and "has 2 values; expected 6" in r.output


def test_currents_under_limits_and_unlimited_yaw(tables):
    tbl = tables["four_disc"]
    d = tbl.decouple([0.01, 0.02, 0.025, 0.02, -0.03, 0.4])
    w = np.array([1.0, -0.5, 9.71, 0.05, 0.02, 0.01])
    np.testing.assert_array_equal(d.currents(w), d.K_pinv @ w)
    for method in ("pinv", "recalc", "optimal"):
        i = d.currents(w, limit=0.8, method=method)
        assert np.abs(i).max() <= 0.8 + 1e-12
    a = d.allocate(w, limit=0.8)
    assert a.method == "optimal" and a.status in ("saturated", "infeasible")
    if a.met:
        np.testing.assert_allclose(d.K @ a.currents, w, atol=1e-9)
    with pytest.raises(wrenchtab.InputError, match="method = 'best'") as e:
        d.currents(w, limit=9.0, method="best")
    assert not isinstance(e.value, wrenchtab.PoseError)  # PoseError is for poses only
    with pytest.raises(wrenchtab.InputError, match=r"wrench = \['a', 1\]; expected 6 finite values"):
        d.currents(["a", 1])
    # a measured yaw wrapped into (-pi, pi], unwrapped over two turns, decouples like the truth
    u = wrenchtab.YawUnwrapper()
    truth = np.linspace(0.0, 4 * math.pi, 200)
    wrapped = np.angle(np.exp(1j * truth))
    unwrapped = np.array([u(y) for y in wrapped])
    np.testing.assert_allclose(unwrapped, truth, atol=1e-12)
    for y, yt in zip(unwrapped[::37], truth[::37]):
        np.testing.assert_allclose(tbl.decouple([0.01, 0.02, 0.025, 0.0, 0.0, y]).K,
                                   tbl.decouple([0.01, 0.02, 0.025, 0.0, 0.0, yt]).K, rtol=0, atol=1e-12)


def test_decouple_out_reuses_the_result_and_matches_a_fresh_call(tables, halbach_coil_table):
    rng = np.random.default_rng(31)
    n = 0
    for t, base in ((tables["four_disc"], [0.0381, 0.0, 0.025, 0.0, 0.0, 0.0]),
                    (tables["single_disc"], [0.0381, 0.0, 0.03, 0.0, 0.0, 0.0]),
                    (halbach_coil_table, [0.1, 0.05, 0.02, 0.0, 0.0, 0.3])):
        d = t.decouple(base)
        K_id, P_id = id(d.K), id(d.K_pinv)
        for _ in range(20):
            p = np.array(base) + rng.uniform(-1, 1, 6) * [0.03, 0.03, 0.002, 0.01, 0.01, 1.0]
            try:
                fresh = t.decouple(p)
            except wrenchtab.PoseError:
                continue
            got = t.decouple(p, out=d)
            assert got is d and id(d.K) == K_id and id(d.K_pinv) == P_id
            np.testing.assert_array_equal(d.K, fresh.K)
            np.testing.assert_array_equal(d.K_pinv, fresh.K_pinv)
            np.testing.assert_array_equal(d.coils, fresh.coils)
            assert d.clamped == fresh.clamped and d.rows == fresh.rows
            n += 1
    assert n >= 40
    with pytest.raises(wrenchtab.InputError, match="a Decoupling this table returned"):
        tables["four_disc"].decouple([0.0381, 0.0, 0.025, 0.0, 0.0, 0.0], out=tables["single_disc"].decouple(
            [0.0381, 0.0, 0.03, 0.0, 0.0, 0.0]))
