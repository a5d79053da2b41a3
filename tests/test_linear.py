"""The linear model (``wrenchtab.sim.linear``): the magnetic stiffness against finite differences
of the direct model and against what holds for any Lorentz-force mover, the decoupling gain, and
the closed loop of the linear model against the simulator's."""
import json

from click.testing import CliRunner
import numpy as np
import pytest

import wrenchtab
from wrenchtab.cli.main import main
from wrenchtab.physics.presets import get_stator
from wrenchtab.physics.wrench_model import FieldModel, WrenchModel
from wrenchtab.sim import TrajectoryBuilder, simulate
from wrenchtab.sim.controller import resolve_gains
from wrenchtab.sim.linear import closed_loop_step, linearize, magnetic_stiffness, step_figures


def _centre_pose(table, dx=0.005, dy=-0.004, z=0.022, yaw=0.1):
    xg, yg = table.stator.array_centers()
    return [float(xg[len(xg) // 2]) + dx, float(yg[len(yg) // 2]) + dy, z, 0.0, 0.0, yaw]


def test_stiffness_is_a_symmetric_traceless_hessian(tables):
    """The force on magnets in the coils' field is the gradient of their energy there, and that field
    is harmonic where the magnets are: the translational stiffness is symmetric with zero trace
    (Earnshaw); at a level pose the whole 6 x 6 is symmetric."""
    lin = linearize("four_disc", _centre_pose(tables["four_disc"]), table=tables["four_disc"])
    S = lin.stiffness
    scale = np.abs(S[:3, :3]).max()
    assert abs(np.trace(S[:3, :3])) <= 1e-6 * scale
    assert np.abs(S - S.T).max() <= 1e-4 * np.abs(S).max()
    assert scale > 10.0  # N/m: a real stiffness, not a zero matrix


def test_stiffness_matches_central_differences_of_the_direct_model():
    """The Halbach mover's stiffness as ``linearize`` computes it (the direct model, exact cuboid
    fields, Richardson-extrapolated central differences) against plain central differences of the
    direct model at other steps, for the four coils under one corner of the mover at the nominal
    6.5 mm gap; and the field maps' stiffness, which is within its own measured ~1.5e-3."""
    st = get_stator("magfloor")
    pose = np.array([0.01, -0.02, 0.0192, 0.004, -0.003, 0.3])
    coils = st.active_coils_at(pose)[:4]
    wmap = WrenchModel("halbach", st, FieldModel("map"), progress=False)
    wex = WrenchModel("halbach", st, FieldModel("exact"), progress=False)
    K = wmap.wrench_matrix(pose, coils)
    i = np.linalg.lstsq(K, np.array([0.0, 0.0, 10.0, 0.0, 0.0, 0.0]), rcond=None)[0]
    S = magnetic_stiffness(wex, pose, coils, i)
    xyz = st.coil_centers()[coils]
    F = np.empty((6, 6))
    for j, h in enumerate((1e-4, 1e-4, 1e-4, 1e-3, 1e-3, 1e-3)):
        e = np.zeros(6)
        e[j] = h
        Wp = wex.compute((pose + e)[None], xyz[None])[0] @ i
        Wm = wex.compute((pose - e)[None], xyz[None])[0] @ i
        F[:, j] = (Wp - Wm) / (2 * h)
    rel = np.abs(S - F).max() / np.abs(F).max()
    assert rel <= 1e-3, rel
    rel_map = np.abs(magnetic_stiffness(wmap, pose, coils, i) - F).max() / np.abs(F).max()
    assert rel_map <= 3e-3, rel_map


def test_exact_decoupling_cancels_the_stiffness(tables):
    """d(K K+)/dp = 0: with the model's own K+ the controller's re-decoupling (K G) is -S."""
    coarse = FieldModel("exact", quadrature_order=(3, 2, 3))
    lin = linearize("four_disc", _centre_pose(tables["four_disc"]), stator="proto64", model=coarse,
                    stiffness_model=coarse)
    S = lin.stiffness
    assert np.abs(lin.K @ lin.decoupling_gain + S).max() <= 1e-5 * np.abs(S).max()
    w = lin.K @ lin.currents
    assert w[2] == pytest.approx(lin.mass_matrix[0, 0] * 9.80665, rel=1e-12)


def test_linear_closed_loop_step_matches_the_simulator(tables):
    """A 0.2 mm x step at an array centre: the linear model under the same 1 kHz controller against
    the simulator (its response to the step minus its run without one), within 10 % of the step."""
    t = tables["four_disc"]
    pose = _centre_pose(t, z=0.022)
    lin = linearize("four_disc", pose, table=t)
    g = resolve_gains(None, t.mover, t.stator)
    step = np.zeros(6)
    step[0] = 2e-4
    tt, y = closed_loop_step(lin, g, step, duration=0.5)
    hold = 0.05
    r = simulate(trajectory=TrajectoryBuilder(pose).hold(hold).step(0.5, x=2e-4).build(), mover="four_disc",
                 table=t, progress=False)
    b = simulate(trajectory=TrajectoryBuilder(pose).hold(hold + 0.5).build(), mover="four_disc", table=t,
                 progress=False)
    k0 = int(round(hold * 1000))
    n = min(len(y), len(r.t) - k0)
    sim = r.actual[k0:k0 + n, 0] - b.actual[k0:k0 + n, 0]
    assert n >= 400
    assert np.abs(sim - y[:n, 0]).max() <= 0.1 * 2e-4
    fl, fs = step_figures(tt[:n], y[:n, 0], 2e-4), step_figures(tt[:n], sim, 2e-4)
    assert fl[0] == pytest.approx(fs[0], rel=0.1) and fl[2] == pytest.approx(fs[2], rel=0.1, abs=1.0)


def test_pade_delay_has_the_delays_phase(tables):
    """The 2nd-order Pade states delay a sine by the right phase at low frequency: |angle| = w tau."""
    lin = linearize("four_disc", _centre_pose(tables["four_disc"]), table=tables["four_disc"], delay=0.007)
    n = len(lin.coils)
    k = 2
    a = lin.A[12 + n:12 + n + k, 12 + n:12 + n + k]
    b = lin.A[12 + n:12 + n + k, 0]
    c = lin.C[0, 12 + n:12 + n + k]
    d = lin.C[0, 0]
    for w in (2.0, 20.0, 60.0):
        H = c @ np.linalg.solve(1j * w * np.eye(k) - a, b) + d
        assert abs(H) == pytest.approx(1.0, abs=1e-9)
        assert np.angle(H) == pytest.approx(-w * 0.007, abs=1e-3 * max(1.0, (w * 0.007) ** 5 * 1e3))


def test_cli_linearize_json_and_mat(tables, tmp_path):
    from scipy.io import loadmat
    t = tables["four_disc"]
    p = _centre_pose(t)
    r = CliRunner().invoke(main, ["linearize", "--mover", "four_disc", "--table", t.path, "--pose",
                                  ",".join(map(str, p)), "--json", "--mat", str(tmp_path / "lin.mat"),
                                  "--delay-ms", "3"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output.splitlines()[0])
    A = np.array(d["A"])
    assert A.shape == (12 + 16 + 12, 12 + 16 + 12) and len(d["states"]) == A.shape[0]
    m = loadmat(tmp_path / "lin.mat")
    np.testing.assert_array_equal(m["A"], A)
    np.testing.assert_array_equal(m["stiffness"], np.array(d["stiffness"]))
    r = CliRunner().invoke(main, ["linearize", "--mover", "four_disc", "--table", t.path, "--pose",
                                  "20mm,0,22mm,0,0,5deg"])
    assert r.exit_code == 0 and "magnetic stiffness" in r.output and "unstable poles" in r.output


def test_replace_rebuilds_the_matrices_from_the_changed_quantities(tables):
    lin = linearize("four_disc", _centre_pose(tables["four_disc"]), table=tables["four_disc"], delay=0.003)
    same = lin.replace()
    for name in ("A", "B", "C", "D"):
        np.testing.assert_array_equal(getattr(same, name), getattr(lin, name))
    n = len(lin.coils)
    slow = lin.replace(tau=2 * lin.tau, mass_matrix=2 * lin.mass_matrix)
    np.testing.assert_allclose(slow.A[12:12 + n, 12:12 + n], 0.5 * lin.A[12:12 + n, 12:12 + n], rtol=1e-14)
    np.testing.assert_allclose(slow.A[6:12, :6], 0.5 * lin.A[6:12, :6], rtol=1e-12, atol=1e-15)
    assert lin.replace(delay=0.0).A.shape[0] == 12 + n  # no delay states
    with pytest.raises(wrenchtab.InputError, match="replace"):
        lin.replace(gains=1)
