"""Calibration (``wrenchtab.calibrate``): the fit recovers a machine's tolerances from wrench
records, says what it cannot identify, and refuses bad records."""
import csv
import json

from click.testing import CliRunner
import numpy as np
import pytest

from wrenchtab.calibrate import (CalibrationError, Observations, RecordError, calibrate, read_flight_log,
                                 read_load_cell, write_load_cell)
from wrenchtab.calibrate.fit import Problem
from wrenchtab.cli.main import main
from wrenchtab.errors import PoseError
from wrenchtab.physics.presets import get_mover, get_stator
from wrenchtab.physics.tolerances import Tolerances, perturb
from wrenchtab.physics.wrench_model import FieldModel, WrenchModel

MODEL = FieldModel(field="exact", quadrature_order=(3, 2, 3))   # the tests check the fit, not the quadrature
NOISE = np.array([0.005] * 3 + [2.5e-4] * 3)                     # N, N m: load-cell noise of the noisy cases


def _poses(rng, n, half=0.03):
    return np.column_stack([rng.uniform(-half, half, n), rng.uniform(-half, half, n), rng.uniform(0.018, 0.030, n),
                            rng.uniform(-0.08, 0.08, (n, 2)), rng.uniform(-np.pi, np.pi, n)])


def _load_cell(machine, n, seed, noise=None):
    """Records of ``machine`` (mover, stator): one random active coil per random pose."""
    rng = np.random.default_rng(seed)
    wm = WrenchModel(machine.mover, machine.stator, MODEL)
    poses = _poses(rng, n)
    coils, W, cur = np.empty(n, dtype=np.int64), np.empty((n, 6)), rng.uniform(-6, 6, n)
    for k in range(n):
        K, c = wm.wrench_matrix(poses[k], return_coils=True)
        j = rng.integers(len(c))
        coils[k], W[k] = c[j], K[:, j] * cur[k]
    if noise is not None:
        W += rng.standard_normal(W.shape) * noise
    return Observations(poses, coils[:, None], cur[:, None], W, np.full(n, "load-cell", dtype=object),
                        np.full(n, "synthetic", dtype=object))


def _truth_values(params, truth, nominal_mover, nominal_stator):
    """The machine's true deviation of each reported parameter (group, index, axis)."""
    out = []
    for p in params:
        a = "xyz".index(p["axis"]) if p["axis"] else -1
        if p["group"] == "remanence":
            out.append(truth.mover.magnets[p["index"]].remanence / nominal_mover.magnets[p["index"]].remanence - 1)
        elif p["group"] == "magnet-offset":
            out.append(truth.mover.magnets[p["index"]].center[a] - nominal_mover.magnets[p["index"]].center[a])
        else:
            out.append(truth.stator.coil_centers()[p["index"], a] - nominal_stator.coil_centers()[p["index"], a])
    return np.array(out)


def test_the_jacobian_is_the_derivative_of_the_residuals():
    mv, st = get_mover("four_disc"), get_stator("proto64")
    truth = perturb(mv, st, "typical", seed=2)
    prob = Problem(mv, st, _load_cell(truth, 30, seed=1), model=MODEL)
    x = np.random.default_rng(0).normal(0, 1, prob.n_free)
    J = prob.jacobian(x)
    h = 1e-3
    fd = np.column_stack([(prob.residuals(x + h * e) - prob.residuals(x - h * e)) / (2 * h) for e in np.eye(prob.n_free)])
    assert np.abs(J - fd).max() < 1e-5 * np.abs(fd).max()
    assert prob.gauge and prob.n_free == prob.n - 1


def test_load_cell_fit_recovers_the_parameters_within_their_standard_errors():
    mv, st = get_mover("four_disc"), get_stator("proto64")
    truth = perturb(mv, st, Tolerances(remanence=0.01, magnet_offset=1e-4, coil_xy=2e-4, coil_z=5e-4), seed=7)
    obs = _load_cell(truth, 400, seed=3, noise=NOISE)
    groups = ("remanence", "magnet-offset", "coil-position")
    cal = calibrate(mv, st, obs, groups, model=MODEL)
    ps = cal.report["parameters"]
    value = np.array([p["value"] for p in ps])
    sd = np.array([p["std_error"] for p in ps])
    true = _truth_values(ps, truth, mv, st)
    z = (value - true) / sd
    assert len(ps) + len(cal.report["not_fitted"]) == 4 + 12 + 3 * obs.used_coils.size
    assert len(cal.report["not_fitted"]) <= 4                  # (a corner coil's x, y: driven weakly)
    assert np.mean(np.abs(z) < 3.5) > 0.97 and 0.5 < np.sqrt(np.mean(z * z)) < 2.0
    scale = np.array([{"remanence": 0.01, "magnet-offset": 1e-4, "coil-position": 2e-4}[p["group"]] for p in ps])
    assert np.median(sd / scale) < 0.3             # the errors are small against the tolerances: the test can fail
    noise = cal.report["noise_estimate"]
    assert noise["Fx"] == pytest.approx(NOISE[0], rel=0.25) and noise["Tz"] == pytest.approx(NOISE[5], rel=0.25)


def test_calibrated_description_reproduces_the_machine_through_the_cli(tmp_path):
    mv, st = get_mover("four_disc"), get_stator("proto64")
    truth = perturb(mv, st, "typical+thesis", seed=11)
    wm = WrenchModel(truth.mover, truth.stator)          # the CLI fits with the default model
    rng = np.random.default_rng(4)
    n = 240
    poses = _poses(rng, n)
    coils, W, cur = np.empty(n, dtype=np.int64), np.empty((n, 6)), rng.uniform(-6, 6, n)
    for k in range(n):
        K, c = wm.wrench_matrix(poses[k], return_coils=True)
        j = k % len(c)
        coils[k], W[k] = c[j], K[:, j] * cur[k]
    rec = write_load_cell(tmp_path / "rec.csv", poses, coils, cur, W)
    out = tmp_path / "cal"
    r = CliRunner().invoke(main, ["calibrate", "--mover", "four_disc", "--stator", "proto64", "--load-cell", rec,
                                  "--out", str(out), "-q"])
    assert r.exit_code == 0, r.output
    assert "Jacobian rank 79" in r.output
    rep = json.loads((out / "report.json").read_text())
    assert rep["gauge"] and rep["residual_rms_after"]["Fz"] < 1e-6 * rep["residual_rms_before"]["Fz"]
    # the written descriptions load anywhere a preset does and give the machine's K
    pose = [0.012, -0.02, 0.022, 0.05, -0.03, 0.4]
    K_true, c = wm.wrench_matrix(pose, return_coils=True)
    K_cal = WrenchModel(str(out / "mover.toml"), str(out / "stator.toml")).wrench_matrix(pose, coils=c)
    K_nom = WrenchModel(mv, st).wrench_matrix(pose, coils=c)
    assert np.abs(K_cal - K_true).max() < 1e-6 * np.abs(K_true).max()
    assert np.abs(K_nom - K_true).max() > 1e-3 * np.abs(K_true).max()
    r = CliRunner().invoke(main, ["wrench", "--mover", str(out / "mover.toml"), "--stator", str(out / "stator.toml"),
                                  "--pose", ",".join(map(str, pose)), "--json"])
    assert r.exit_code == 0, r.output


def test_what_the_records_cannot_identify_is_refused():
    mv, st = get_mover("four_disc"), get_stator("proto64")
    one = _load_cell(perturb(mv, st, "typical", seed=1), 1, seed=5)
    n = 12   # the same pose and coil twelve times: 72 equations, rank 6 at most
    rep = Observations(np.repeat(one.poses, n, 0), np.repeat(one.coils, n, 0), np.linspace(1, 6, n)[:, None],
                       np.linspace(1, 6, n)[:, None] * one.wrench / one.currents, np.full(n, "load-cell", dtype=object),
                       np.full(n, "x", dtype=object))
    with pytest.raises(CalibrationError, match=r"the records identify \d+ of the 16 parameters .* not determined: "
                                               r"magnet \d"):
        calibrate(mv, st, rep, ("remanence", "magnet-offset"), model=MODEL)
    with pytest.raises(CalibrationError, match="6 equations for 16 parameters"):
        calibrate(mv, st, one, ("remanence", "magnet-offset"), model=MODEL)
    with pytest.raises(CalibrationError, match="coil-position already fits each coil's height"):
        calibrate(mv, st, one, ("coil-position", "coil-height"), model=MODEL)
    with pytest.raises(CalibrationError, match=r"parameter groups \['turns'\]"):
        calibrate(mv, st, one, "turns", model=MODEL)


def _write(path, header, rows):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return str(path)


def test_bad_load_cell_records_are_refused_by_name(tmp_path):
    st = get_stator("proto64")
    head = "x_m,y_m,z_m,roll_rad,pitch_rad,yaw_rad,coil,current_A,Fx_N,Fy_N,Fz_N,Tx_Nm,Ty_Nm,Tz_Nm".split(",")
    good = [0.0, 0.0, 0.02, 0, 0, 0, 27, 1.0, 0, 0, 1.0, 0, 0, 0]
    with pytest.raises(RecordError, match="lacks the column.* Tz_Nm"):
        read_load_cell(_write(tmp_path / "a.csv", head[:-1], [good[:-1]]), st)
    with pytest.raises(RecordError, match="row 1, column Fz_N is nan"):
        read_load_cell(_write(tmp_path / "b.csv", head, [good[:10] + ["nan"] + good[11:]]), st)
    with pytest.raises(RecordError, match="names coil 64, which stator 'proto64' does not have"):
        read_load_cell(_write(tmp_path / "c.csv", head, [good[:6] + [64] + good[7:]]), st)
    with pytest.raises(RecordError, match="current_A = 0"):
        read_load_cell(_write(tmp_path / "d.csv", head, [good[:7] + [0.0] + good[8:]]), st)
    with pytest.raises(RecordError, match="column x_m = 'abc'"):
        read_load_cell(_write(tmp_path / "e.csv", head, [["abc"] + good[1:]]), st)
    with pytest.raises(RecordError, match="does not exist"):
        read_load_cell(tmp_path / "none.csv", st)
    obs = read_load_cell(_write(tmp_path / "f.csv", head, [good[:2] + [0.001] + good[3:]]), st)  # magnets in the coils
    with pytest.raises(PoseError, match="below the coil top"):
        calibrate("four_disc", st, obs, "remanence")
    obs = read_load_cell(_write(tmp_path / "g.csv", head, [[0.5] + good[1:]]), st)
    with pytest.raises(PoseError, match="is off stator 'proto64'"):
        calibrate("four_disc", st, obs, "remanence")


def _log(path, t, pose, coils, cur):
    head = ["t_s"] + [f"meas_{c}" for c in ("x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad")] + \
        [f"i{c}_A" for c in coils]
    return _write(path, head, [[a] + list(p) + list(i) for a, p, i in zip(t, pose, cur)])


def test_bad_flight_logs_are_refused_by_name(tmp_path):
    mv, st = get_mover("four_disc"), get_stator("proto64")
    n = 400
    t = np.arange(n) * 1e-3
    pose = np.tile([0.0, 0.0, 0.02, 0, 0, 0], (n, 1))
    active = st.active_coils_at(pose[0])
    cur = np.ones((n, 16))
    ok = read_flight_log(_log(tmp_path / "ok.csv", t, pose, active, cur), mv, st, smoothing=0.05, stride=0.01)
    assert len(ok) > 20 and np.allclose(ok.wrench[:, 2], mv.mass * 9.80665) and np.allclose(ok.wrench[:, [0, 1, 3, 4, 5]], 0)
    t2 = t.copy()
    t2[100] = t2[99]
    with pytest.raises(RecordError, match="time goes from 0.099 s to 0.099 s at row 101"):
        read_flight_log(_log(tmp_path / "a.csv", t2, pose, active, cur), mv, st)
    p2 = pose.astype(object)
    p2[5, 2] = "nan"
    with pytest.raises(RecordError, match="row 6, column meas_z_m is nan"):
        read_flight_log(_log(tmp_path / "b.csv", t, p2, active, cur), mv, st)
    with pytest.raises(RecordError, match="no coil current columns"):
        read_flight_log(_write(tmp_path / "c.csv", ["t_s"] + [f"meas_{c}" for c in ("x_m", "y_m", "z_m", "roll_rad",
                                                                                  "pitch_rad", "yaw_rad")],
                               [[a] + list(p) for a, p in zip(t, pose)]), mv, st)
    with pytest.raises(RecordError, match="lacks the column.* meas_yaw_rad"):
        read_flight_log(_write(tmp_path / "d.csv", ["t_s", "meas_x_m", "i3_A"], [[a, 0, 1] for a in t]), mv, st)
    cur2 = np.column_stack([cur, np.ones(n)])
    with pytest.raises(RecordError, match="coil 0 carries 1 A but is not active"):
        read_flight_log(_log(tmp_path / "e.csv", t, pose, list(active) + [0], cur2), mv, st)
    with pytest.raises(RecordError, match="expected at least"):
        read_flight_log(_log(tmp_path / "f.csv", t[:50], pose[:50], active, cur[:50]), mv, st)


def test_the_flight_log_wrench_balance_is_what_the_plant_applied(tables, tmp_path):
    """The wrench a log's pose history implies (m a + m g, dL/dt) against the perturbed plant's own
    K at those poses times the currents its coils carried: the two sides of the balance computed
    independently."""
    from wrenchtab.sim import TrajectoryBuilder, simulate
    t = tables["four_disc"]
    tr = (TrajectoryBuilder([0.0, 0.0, 0.022, 0, 0, 0]).hold(0.3).move(0.08, 0.5, x=0.02)
          .move(0.5, 2.0, yaw=0.15).hold(0.2).build())
    r = simulate(trajectory=tr, mover="four_disc", table=t, plant_tolerances="typical", tolerance_seed=4,
                 progress=False)
    assert not r.lost
    log = r.write_csv(tmp_path / "log.csv")
    obs = read_flight_log(log, t.mover, t.stator, smoothing=0.06, stride=0.02)
    truth = perturb(t.mover, t.stator, "typical", 4)
    wm = WrenchModel(truth.mover, truth.stator)
    xyz = truth.stator.coil_centers()[np.maximum(obs.coils, 0)]
    K = wm.compute(obs.poses, xyz)                                      # (P, 6, S) per ampere carried
    carried = obs.currents * np.where(obs.coils >= 0, truth.stator.gains()[np.maximum(obs.coils, 0)], 0.0)
    w = np.einsum("prs,ps->pr", K, carried)
    weight = t.mover.mass * 9.80665
    assert len(obs) >= 40
    assert np.abs(w[:, :3] - obs.wrench[:, :3]).max() < 0.01 * weight
    assert np.abs(w[:, 3:] - obs.wrench[:, 3:]).max() < 0.01 * weight * 0.04
    assert np.abs(obs.wrench[:, 5]).max() > 0.002     # the yaw turn's torque is in the records


def test_a_parameter_the_records_do_not_determine_is_held_and_reported():
    """A coil driven only from far away (its wrench ~1e-4 of the others') cannot be placed: it is
    held at its starting value, listed in the report, and the rest is fitted as without it."""
    mv, st = get_mover("four_disc"), get_stator("proto64")
    truth = perturb(mv, st, Tolerances(remanence=0.01, coil_z=5e-4), seed=8)
    base = _load_cell(truth, 150, seed=9, noise=NOISE)
    wm = WrenchModel(truth.mover, truth.stator, MODEL)
    far = np.array([[0.0, 0.0, 0.022, 0, 0, 0], [0.01, 0.0, 0.022, 0, 0, 0.3]])
    W = np.array([wm.wrench_matrix(p, coils=[0])[:, 0] * 5.0 for p in far])
    obs = Observations(np.vstack([base.poses, far]), np.vstack([base.coils, [[0], [0]]]),
                       np.vstack([base.currents, [[5.0], [5.0]]]), np.vstack([base.wrench, W]),
                       np.concatenate([base.kind, ["load-cell"] * 2]), np.concatenate([base.source, ["x"] * 2]))
    cal = calibrate(mv, st, obs, ("remanence", "coil-height"), model=MODEL)
    held = [q["name"] for q in cal.report["not_fitted"]]
    assert held == ["coil 0 z offset"]
    assert cal.report["not_fitted"][0]["std_error_when_fitted"] > 5e-4
    assert cal.report["not_fitted"][0]["screened"] is True      # held by the linearised test, before the search
    assert cal.stator.coil_centers()[0, 2] == st.coil_centers()[0, 2]
    ref = calibrate(mv, st, base, ("remanence", "coil-height"), model=MODEL)
    a = {p["name"]: p["value"] for p in cal.report["parameters"]}
    b = {p["name"]: (p["value"], p["std_error"]) for p in ref.report["parameters"]}
    assert set(a) == set(b)
    assert all(abs(a[k] - v) < 0.2 * e for k, (v, e) in b.items())


def test_records_that_determine_nothing_are_refused_not_returned_unfitted():
    mv, st = get_mover("four_disc"), get_stator("proto64")
    obs = _load_cell(perturb(mv, st, "typical", 1), 20, seed=2, noise=np.array([3.0] * 3 + [0.15] * 3))
    with pytest.raises(CalibrationError, match="the records determine none of the"):
        calibrate(mv, st, obs, ("coil-gain",), model=MODEL)


def test_calibrate_cli_errors_are_one_clean_line(tmp_path):
    runner = CliRunner()
    r = runner.invoke(main, ["calibrate", "--mover", "four_disc", "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "give at least one --flight-log" in r.output
    rec = write_load_cell(tmp_path / "r.csv", [[0.0, 0.0, 0.02, 0, 0, 0]], [27], [1.0], [[0, 0, 0.3, 0, 0, 0]])
    r = runner.invoke(main, ["calibrate", "--mover", "four_disc", "--load-cell", rec, "--fit", "turns",
                             "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and r.output.startswith("Error: parameter groups ['turns']") and "Traceback" not in r.output
    r = runner.invoke(main, ["calibrate", "--mover", "four_disc", "--load-cell", rec, "--floor-grid", "3",
                             "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "--floor-grid" in r.output and "expected two counts" in r.output
    r = runner.invoke(main, ["calibrate", "--help"])
    assert "Fx_N" in r.output and "(z only)" in r.output and "floor-height" in r.output and "damping" in r.output


def test_the_controller_flies_a_calibrated_stator_and_hands_the_table_back(tables):
    from wrenchtab.errors import TableError
    from wrenchtab.sim import TrajectoryBuilder, simulate
    t = tables["four_disc"]
    truth = perturb(t.mover, t.stator, Tolerances(coil_z=5e-4, coil_gain=0.05), seed=3)
    tr = TrajectoryBuilder([0.0, 0.0, 0.022, 0, 0, 0]).hold(0.12).build()
    kw = dict(trajectory=tr, mover="four_disc", table=t, plant_tolerances=Tolerances(coil_z=5e-4, coil_gain=0.05),
              tolerance_seed=3, progress=False)
    blind = simulate(**kw)
    known = simulate(**kw, calibration=(t.mover, truth.stator))
    assert known.summary["controller"]["calibration"]["mover"] == "four_disc"
    assert t.coil_gains is None and not t.measured                       # handed back as it came
    # knowing the gains, the controller's first command already carries the weight (the integrator's
    # share at the end of the hold is smaller)
    w = lambda r: np.abs(r.error[-20:, 2]).max()
    assert w(known) < w(blind)
    other = perturb(t.mover, t.stator, "typical", seed=1).mover
    with pytest.raises(TableError, match="expected a table built for the calibrated 'four_disc'"):
        simulate(**kw, calibration=(other, truth.stator))


def test_the_temperature_coefficient_is_fitted_from_records_at_several_temperatures(tmp_path):
    from dataclasses import replace
    mv, st = get_mover("four_disc"), get_stator("proto64")
    hot = replace(perturb(mv, st, Tolerances(remanence=0.01), seed=2).mover, temperature_coefficient=-1.1e-3)
    rng = np.random.default_rng(6)
    n = 120
    poses = _poses(rng, n)
    temps = rng.uniform(283.0, 318.0, n)
    coils, W, cur = np.empty(n, dtype=np.int64), np.empty((n, 6)), rng.uniform(-6, 6, n)
    for k in range(n):   # the machine's magnets at each record's temperature
        K, c = WrenchModel(hot.at_temperature(temps[k]), st, MODEL).wrench_matrix(poses[k], return_coils=True)
        coils[k], W[k] = c[k % len(c)], K[:, k % len(c)] * cur[k]
    W += rng.standard_normal(W.shape) * NOISE
    obs = read_load_cell(write_load_cell(tmp_path / "t.csv", poses, coils, cur, W, temps), st)
    assert np.allclose(obs.temperature, temps)
    cal = calibrate(mv, st, obs, ("remanence", "temperature-coefficient"), model=MODEL)
    p = {q["name"]: q for q in cal.report["parameters"]}["temperature coefficient"]
    assert abs(p["value"] + 1.1e-3) < 3.5 * p["std_error"] and p["std_error"] < 5e-5     # 1.1e-3 to a few %
    assert cal.mover.temperature_coefficient == pytest.approx(p["value"])
    assert get_mover(cal.write(tmp_path / "cal")["mover"]).temperature_coefficient == cal.mover.temperature_coefficient
    same = Observations(obs.poses, obs.coils, obs.currents, obs.wrench, obs.kind, obs.source, np.full(n, 300.0))
    with pytest.raises(CalibrationError, match="not determined: .*temperature coefficient"):
        calibrate(mv, st, same, ("remanence", "temperature-coefficient"), model=MODEL)
    with pytest.raises(CalibrationError, match="needs a temperature for every record"):
        calibrate(mv, st, _load_cell(perturb(mv, st, "typical", 1), 20, 1), ("temperature-coefficient",), model=MODEL)


def test_a_table_decouples_at_another_magnet_temperature(tables):
    from dataclasses import replace
    from wrenchtab.errors import GeometryError
    t = tables["four_disc"]
    pose = [0.0381, 0.0, 0.025, 0.0, 0.0, 0.1]
    d0 = t.decouple(pose)
    with pytest.raises(GeometryError, match="has no temperature_coefficient"):
        t.set_magnet_temperature(310.0)
    mover = t.mover
    try:
        t.mover = replace(mover, temperature_coefficient=-1e-3)
        t.set_magnet_temperature(313.15)                   # 20 K above the reference: 2 % less remanence
        d = t.decouple(pose)
        np.testing.assert_allclose(d.K, 0.98 * d0.K, rtol=1e-15, atol=0)
        K_hot = WrenchModel(t.mover.at_temperature(313.15), t.stator).wrench_matrix(pose, coils=d.coils)
        K_ref = WrenchModel(mover, t.stator).wrench_matrix(pose, coils=d.coils)
        np.testing.assert_allclose(K_hot, 0.98 * K_ref, rtol=1e-12, atol=1e-15)   # the model says the same
        assert t.magnet_temperature == 313.15
    finally:
        t.set_magnet_temperature(None)
        t.mover = mover
    np.testing.assert_array_equal(t.decouple(pose).K, d0.K)


def test_calibrate_rebuilds_a_table_from_the_calibrated_mover(tmp_path):
    import wrenchtab
    from wrenchtab.base.toml_text import dumps
    mv, st = get_mover("four_disc"), get_stator("proto64")
    truth = perturb(mv, st, Tolerances(remanence=0.02), seed=5)
    obs = _load_cell(truth, 60, seed=2)
    rec = write_load_cell(tmp_path / "r.csv", obs.poses, obs.coils[:, 0], obs.currents[:, 0], obs.wrench)
    ax = lambda a, b, s, u: dict(start=a, stop=b, step=s, units=u)
    spec = {"name": "tiny", "mover": "four_disc", "stator": "proto64",
            "model": {"field": "exact", "quadrature_order": [3, 2, 3]},
            "axes": {"x": ax(0.0, 40.0, 20.0, "mm"), "y": ax(0.0, 40.0, 20.0, "mm"), "z": ax(20.0, 30.0, 10.0, "mm"),
                     "roll": ax(-10.0, 10.0, 10.0, "deg"), "pitch": ax(-10.0, 10.0, 10.0, "deg"),
                     "yaw": ax(0.0, 90.0, 45.0, "deg")}}
    (tmp_path / "tiny.toml").write_text(dumps(spec))
    out = tmp_path / "cal"
    r = CliRunner().invoke(main, ["calibrate", "--mover", "four_disc", "--load-cell", rec, "--fit", "remanence",
                                  "--out", str(out), "--table-spec", str(tmp_path / "tiny.toml"), "-q"])
    assert r.exit_code == 0, r.output
    t = wrenchtab.load(out / "table.h5")
    assert t.mover.describe() == get_mover(out / "mover.toml").describe() != mv.describe()
    assert [m.remanence for m in t.mover.magnets] != [m.remanence for m in mv.magnets]
    rep = json.loads((out / "report.json").read_text())
    assert rep["files"]["table"] == str(out / "table.h5")


def test_a_flight_log_fit_finds_the_damping_the_moving_mover_felt(tables, tmp_path):
    """A plant with eddy-current damping: the coils supply m (a + g) + D v, so a flight log fitted
    without the damping is biased; the ``damping`` group recovers the plant's D on the axes the
    flight moves along (and holds, reported, the ones it does not)."""
    from wrenchtab.sim import TrajectoryBuilder, simulate
    t = tables["four_disc"]
    D = (40.0, 25.0, 60.0, 0.02, 0.02, 0.02)
    tr = (TrajectoryBuilder([0.0, 0.0, 0.022, 0, 0, 0]).hold(0.2).move(0.1, 1.0, x=0.02).move(0.1, 1.0, y=0.02)
          .move(0.05, 1.0, z=0.025).move(0.5, 2.0, yaw=0.15).move(0.1, 1.0, x=0.0).move(0.1, 1.0, y=0.0)
          .move(0.05, 1.0, z=0.022).hold(0.2).build())
    r = simulate(trajectory=tr, mover="four_disc", table=t, damping=D, progress=False)
    assert not r.lost
    obs = read_flight_log(r.write_csv(tmp_path / "log.csv"), t.mover, t.stator, smoothing=0.06, stride=0.02)
    assert np.abs(obs.velocity[:, :3]).max() > 0.05
    cal = calibrate(t.mover, t.stator, obs, ("coil-gain", "damping"))
    fitted = {p["axis"]: p for p in cal.report["parameters"] if p["group"] == "damping"}
    for k, axis in enumerate(("Fx", "Fy", "Fz")):
        p = fitted[axis]
        assert abs(p["value"] - D[k]) < max(4 * p["std_error"], 0.03 * D[k]), (axis, p, D[k])
        assert p["std_error"] < 0.1 * D[k]
    assert cal.report["damping"]["x_N_s_per_m"] == pytest.approx(fitted["Fx"]["value"])
    held = {q["axis"] for q in cal.report["not_fitted"] if q["group"] == "damping"}
    assert {"Fx", "Fy", "Fz"}.isdisjoint(held)
    with pytest.raises(CalibrationError, match="needs records of a moving mover"):
        calibrate(t.mover, t.stator, _load_cell(perturb(t.mover, t.stator, "typical", 1), 20, 1), ("damping",),
                  model=MODEL)


def test_magnetisation_tilts_are_recovered_within_their_standard_errors():
    """Each magnet's magnetisation tilted by about a degree (and its remanence off by 1 %): the
    fit's tilt components against the machine's, t_k = u_k . e / (e0 . e) for the true direction e."""
    from wrenchtab.physics.tolerances import tilt_basis
    mv, st = get_mover("four_disc"), get_stator("proto64")
    truth = perturb(mv, st, {"remanence": 0.01, "magnet_tilt": np.radians(1.0) / np.sqrt(2)}, seed=8)
    obs = _load_cell(truth, 250, seed=4, noise=NOISE)
    cal = calibrate(mv, st, obs, ("remanence", "magnet-tilt"), model=MODEL)
    ps = [p for p in cal.report["parameters"] if p["group"] == "magnet-tilt"]
    assert len(ps) == 8 and not cal.report["not_fitted"]
    z = []
    for p in ps:
        m0, mt = mv.magnets[p["index"]], truth.mover.magnets[p["index"]]
        u = tilt_basis(m0.magnetization_axis)[int(p["axis"][1]) - 1]
        true = u @ mt.magnetization_axis / (m0.magnetization_axis @ mt.magnetization_axis)
        assert abs(true) > 3 * p["std_error"] or abs(true) < 2e-3   # the tilts are resolved, not noise
        z.append((p["value"] - true) / p["std_error"])
    assert np.all(np.abs(z) < 4) and np.sqrt(np.mean(np.square(z))) < 2.0
    for a, b in zip(cal.mover.magnets, truth.mover.magnets):        # the written description is the machine's
        assert np.degrees(np.arccos(min(1.0, a.magnetization_axis @ b.magnetization_axis))) < 0.1
        assert a.remanence == pytest.approx(b.remanence, rel=2e-3)


def test_a_warped_floor_is_fitted_as_a_surface_and_written_into_the_stator(tmp_path):
    """Coil heights that follow a smooth floor (a 3 x 3 surface, +-2 mm) are recovered from a few
    parameters; the written stator carries the surface and reloads with the same coil positions."""
    from wrenchtab.physics.stator import FloorHeights
    mv, st = get_mover("four_disc"), get_stator("proto64")
    xs = np.array([-0.0762, 0.0, 0.0762])
    true = FloorHeights(xs, xs, [[0.0015, -0.0005, 0.0020], [0.0, 0.0010, -0.0015], [-0.0020, 0.0005, 0.0010]])
    machine = perturb(mv, st.with_floor_heights(true), {}, 0)
    obs = _load_cell(machine, 150, seed=9, noise=NOISE)
    flat = st.with_floor_heights(FloorHeights(xs, xs, np.zeros((3, 3))))    # the surveyed grid, heights unknown
    assert np.array_equal(flat.coil_centers(), st.coil_centers())
    P = Problem(mv, flat, obs, ("floor-height",), model=MODEL)
    J = P.jacobian(np.zeros(9))
    fd = np.column_stack([(P.residuals(1e-3 * e) - P.residuals(-1e-3 * e)) / 2e-3 for e in np.eye(9)])
    assert np.abs(J - fd).max() < 1e-5 * np.abs(fd).max()
    cal = calibrate(mv, flat, obs, ("floor-height",), model=MODEL)
    ps = cal.report["parameters"]
    assert len(ps) == 9 and not cal.report["not_fitted"]
    f = cal.stator.floor
    assert np.array_equal(f.x, xs) and np.abs(f.dz - true.dz).max() < 2e-4
    err = f.at(st.ideal_coil_centers()[obs.used_coils, :2]) - true.at(st.ideal_coil_centers()[obs.used_coils, :2])
    assert np.sqrt(np.mean(err ** 2)) < 1e-4          # 2 mm surface to 0.1 mm at the driven coils
    used = obs.used_coils
    dz = cal.stator.coil_centers()[used, 2] - machine.stator.coil_centers()[used, 2]
    assert np.abs(dz).max() < 3e-4
    back = get_stator(cal.write(tmp_path / "cal")["stator"])
    assert np.array_equal(back.coil_centers(), cal.stator.coil_centers()) and back.floor is not None
    # without a surveyed grid the surface's lines span the driven coils (3 x 3 by default)
    free = calibrate(mv, st, obs, ("floor-height",), model=MODEL, floor_grid=(2, 2))
    assert free.stator.floor.dz.shape == (2, 2) and np.ptp(free.stator.floor.x) > 0.1
    with pytest.raises(CalibrationError, match="give floor-height or one of"):
        calibrate(mv, st, obs, ("floor-height", "coil-height"), model=MODEL)


def test_a_flight_log_fit_finds_the_mass_and_centre_of_mass_or_says_it_cannot(tables, tmp_path):
    """A mover 3 % heavier than described with its centre of mass ~0.7 mm off the origin: the
    flight log's rigid-body balance finds both (the magnets and coils known); with the remanence
    free as well, a flight log alone cannot tell mass from field strength, and says so."""
    from wrenchtab.sim import TrajectoryBuilder, simulate
    t = tables["four_disc"]
    tol = {"mass": 0.03, "center_of_mass": 7e-4}
    truth = perturb(t.mover, t.stator, tol, 3)
    assert abs(truth.mover.mass / t.mover.mass - 1) > 0.005 and np.abs(truth.mover.center_of_mass[:2]).max() > 4e-4
    tr = (TrajectoryBuilder([0.0, 0.0, 0.022, 0, 0, 0]).hold(0.2).move(0.05, 1.0, x=0.02).move(0.05, 1.0, y=0.02)
          .move(0.05, 1.0, z=0.025).move(0.3, 2.0, yaw=0.1).hold(0.2).build())
    r = simulate(trajectory=tr, mover="four_disc", table=t, plant_tolerances=tol, tolerance_seed=3, progress=False)
    assert not r.lost
    obs = read_flight_log(r.write_csv(tmp_path / "log.csv"), t.mover, t.stator, smoothing=0.06, stride=0.02)
    cal = calibrate(t.mover, t.stator, obs, ("mass", "center-of-mass"))
    p = {q["name"]: q for q in cal.report["parameters"]}
    m = p["mover mass"]
    assert abs(m["value"] - (truth.mover.mass / t.mover.mass - 1)) < max(4 * m["std_error"], 1e-3)
    for a in "xy":
        q = p[f"centre of mass {a}"]
        true = truth.mover.center_of_mass["xyz".index(a)]
        assert abs(q["value"] - true) < max(4 * q["std_error"], 1e-4) and q["std_error"] < 2e-4
    assert cal.mover.mass == pytest.approx(truth.mover.mass, rel=2e-3)
    assert get_mover(cal.write(tmp_path / "cal")["mover"]).center_of_mass == pytest.approx(cal.mover.center_of_mass)
    with pytest.raises(CalibrationError, match="mass and remanence / coil-gain scale it together"):
        calibrate(t.mover, t.stator, obs, ("remanence", "mass"))
    with pytest.raises(CalibrationError, match="centre of mass from the magnets' common offset"):
        calibrate(t.mover, t.stator, obs, ("magnet-offset", "center-of-mass"))
    with pytest.raises(CalibrationError, match="needs flight-log records"):
        calibrate(t.mover, t.stator, _load_cell(truth, 20, 1), ("mass",), model=MODEL)
