"""Closed-loop simulation: the plant against closed forms, the loop against linear theory, the
experiments' trajectories against their written-down numbers, and bad input stopped early."""
import json
import math

from click.testing import CliRunner
import numpy as np
import pytest

import wrenchtab
from wrenchtab.cli.main import main
from wrenchtab.errors import InputError
from wrenchtab.physics.rotation import rotation_matrix
from wrenchtab.sim import EXPERIMENTS, Amplifier, RigidBody, TrajectoryBuilder, design_gains, get_experiment, simulate
from wrenchtab.sim.plant import G


DEG = math.pi / 180


# ---- plant: rigid body --------------------------------------------------------------------------

def test_state_pose_round_trip_and_rotation_convention(rng):
    body = RigidBody(1.0, (1e-3, 2e-3, 3e-3))
    for _ in range(20):
        pose = np.concatenate([rng.uniform(-0.1, 0.1, 3), rng.uniform(-1.2, 1.2, 2), rng.uniform(-3, 3, 1)])
        y = body.state(pose)
        np.testing.assert_allclose(body.pose(y), pose, atol=1e-12)
        np.testing.assert_allclose(body.rotation(y), rotation_matrix(*pose[3:]), atol=1e-14)


def test_no_wrench_falls_at_g():
    body = RigidBody(0.99, (0.0012, 0.0012, 0.0024))
    y = body.state([0.01, -0.02, 0.02, 0.1, -0.05, 0.3], velocity=(0.1, 0.0, 0.2))
    h, n = 5e-4, 400
    for _ in range(n):
        y = body.rk4_step(y, h, lambda stage, pose: np.zeros(6))
    t = h * n
    np.testing.assert_allclose(y[:3], [0.01 + 0.1 * t, -0.02, 0.02 + 0.2 * t - 0.5 * G * t * t], rtol=0, atol=1e-13)
    np.testing.assert_allclose(y[3:6], [0.1, 0.0, 0.2 - G * t], atol=1e-12)
    np.testing.assert_allclose(body.pose(y)[3:], [0.1, -0.05, 0.3], atol=1e-13)


def test_constant_wrench_gives_the_analytic_motion():
    m, inertia = 0.9, np.array([0.0006, 0.0008, 0.0012])
    body = RigidBody(m, inertia)
    pose0 = np.array([0.0, 0.0, 0.03, 0.1, -0.2, 0.3])
    R0 = rotation_matrix(*pose0[3:])
    F = np.array([0.3, -0.2, m * G + 0.5])
    Tz = 2e-4
    T = Tz * R0[:, 2]  # about the body z axis, constant in the system frame
    y = body.state(pose0)
    h, n = 1e-3, 500
    for _ in range(n):
        y = body.rk4_step(y, h, lambda stage, pose: np.concatenate([F, T]))
    t = h * n
    a = F / m - np.array([0, 0, G])
    np.testing.assert_allclose(y[:3], pose0[:3] + 0.5 * a * t * t, atol=1e-13)
    theta = 0.5 * Tz / inertia[2] * t * t          # rad: 5.2 rad in 0.5 s
    c, s = math.cos(theta), math.sin(theta)
    R_expected = R0 @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    np.testing.assert_allclose(body.rotation(y), R_expected, atol=1e-9)
    np.testing.assert_allclose(y[10:13], [0, 0, Tz / inertia[2] * t], atol=1e-9)


def test_linear_damping_decays_exponentially():
    m, inertia, c = 0.99, np.array([0.0012, 0.0012, 0.0024]), np.array([3.0, 0, 0, 0, 0, 0.01])
    body = RigidBody(m, inertia, gravity=0.0, damping=c)
    y = body.state([0, 0, 0.02, 0, 0, 0.4], velocity=(0.2, 0, 0), angular_velocity=(0, 0, 5.0))
    h, n = 1e-3, 300
    for _ in range(n):
        y = body.rk4_step(y, h, lambda stage, pose: np.zeros(6))
    t = h * n
    assert y[3] == pytest.approx(0.2 * math.exp(-c[0] / m * t), rel=1e-9)
    assert y[0] == pytest.approx(0.2 * m / c[0] * (1 - math.exp(-c[0] / m * t)), rel=1e-9)
    assert y[12] == pytest.approx(5.0 * math.exp(-c[5] / inertia[2] * t), rel=1e-8)


def test_torque_free_symmetric_top_precesses_analytically():
    I1, I3 = 0.0012, 0.0024
    body = RigidBody(0.99, (I1, I1, I3), gravity=0.0)
    w1, w3 = 2.0, 10.0
    y = body.state([0, 0, 0, 0.2, 0.1, 0.0], angular_velocity=(w1, 0.0, w3))
    L0 = body.rotation(y) @ (np.array([I1, I1, I3]) * y[10:13])
    h, n = 1e-3, 1000
    for _ in range(n):
        y = body.rk4_step(y, h, lambda stage, pose: np.zeros(6))
    t = h * n
    omega = (I3 - I1) / I1 * w3
    np.testing.assert_allclose(y[10:13], [w1 * math.cos(omega * t), w1 * math.sin(omega * t), w3], atol=1e-8)
    L = body.rotation(y) @ (np.array([I1, I1, I3]) * y[10:13])
    np.testing.assert_allclose(L, L0, atol=1e-12)


# ---- plant: amplifier ----------------------------------------------------------------------------

def _ode_current(amp, i0, c, t_end, dt=2e-8):
    """Explicit Euler of di/dt = clip((c - i)/tau, (-V - R i)/L, (V - R i)/L), independent of the
    closed form under test."""
    i = i0
    for _ in range(int(round(t_end / dt))):
        r = (c - i) / amp.tau
        lo = (-amp.voltage - amp.resistance * i) / amp.inductance
        hi = (amp.voltage - amp.resistance * i) / amp.inductance
        i += min(max(r, lo), hi) * dt
    return i


def test_amplifier_small_signal_is_the_756_hz_lag_and_large_steps_are_voltage_limited():
    amp = Amplifier(9.0)
    assert amp.tau == pytest.approx(1 / (2 * math.pi * 756.0))
    t = np.array([0.0, 1e-4, 3e-4, 1e-3])
    np.testing.assert_allclose(amp.currents(np.array([1.0]), np.array([1.2]), t)[:, 0],
                               1.2 - 0.2 * np.exp(-t / amp.tau), rtol=1e-14)
    for i0, c, t_end in ((2.0, -7.0, 1.2e-3), (-8.5, 9.0, 2.5e-3), (0.0, 5.0, 0.4e-3)):
        got = amp.currents(np.array([i0]), np.array([c]), np.array([t_end]))[0, 0]
        assert got == pytest.approx(_ode_current(amp, i0, c, t_end), abs=2e-5)
    # 5 A from rest: the voltage limit sets the slope, (73 V - R i) / 17 mH
    i = amp.currents(np.array([0.0]), np.array([5.0]), np.array([1e-5]))[0, 0]
    assert i == pytest.approx(73.0 / 0.017 * 1e-5, rel=1e-3)
    assert np.all(np.abs(amp.currents(np.zeros(2), np.array([12.0, -12.0]), np.array([1.0]))) <= 9.0)


def test_amplifier_5a_bandwidth_matches_the_thesis_measurement():
    """Thesis 3.3.2: -3 dB at 236 Hz for 5 A sines (slew-limited by the 73 V supply)."""
    amp = Amplifier(10.0)

    def gain(f, A=5.0, dt=2.5e-5):
        n = int(round(12 / f / dt))
        t = np.arange(n) * dt
        i, out = 0.0, np.empty(n)
        for k in range(n):
            i = amp.currents(np.array([i]), np.array([A * math.sin(2 * math.pi * f * t[k])]), np.array([dt]))[0, 0]
            out[k] = i
        m = t > 4 / f
        return 2 * np.hypot(np.mean(out[m] * np.sin(2 * math.pi * f * t[m])),
                            np.mean(out[m] * np.cos(2 * math.pi * f * t[m]))) / A
    lo, hi = 100.0, 600.0
    for _ in range(12):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if gain(mid) > 10 ** (-3 / 20) else (lo, mid)
    assert lo == pytest.approx(236.0, rel=0.05)


# ---- the closed loop -----------------------------------------------------------------------------

def test_currents_off_the_mover_falls_at_g_and_is_lost_when_it_touches():
    zero = {"kp": [0] * 6, "ki": [0] * 6, "kd": [0] * 6}
    r = simulate("paper-single-rollpitch", decoupling="exact", gains=zero, gravity_feedforward=0.0, duration=0.2)
    lost = r.summary["lost"]   # first: the z shut-off, 10 mm below the reference
    assert "|z - z_ref|" in lost["reason"] and lost["time_s"] == math.ceil(math.sqrt(2 * 0.010 / G) * 1e3) / 1e3
    r = simulate("paper-single-rollpitch", decoupling="exact", gains=zero, gravity_feedforward=0.0, duration=0.2,
                 limits={"z": 0.1})
    lost = r.summary["lost"]
    assert lost and "touched the coils" in lost["reason"]
    gap0 = 0.030 - 0.5 * 0.0127   # the disc's lower face
    assert lost["time_s"] == pytest.approx(math.sqrt(2 * gap0 / G), abs=1e-6)
    np.testing.assert_allclose(r.actual[:, 2], 0.030 - 0.5 * G * r.t ** 2, atol=1e-12)
    assert np.all(r.currents == 0)


def test_small_step_with_exact_decoupling_follows_the_second_order_response():
    fn, zeta, step = 3.0, 0.5, 0.001
    r = simulate(trajectory=TrajectoryBuilder([0.0, 0.0, 0.03, 0, 0, 0]).hold(0.1).step(0.8, x=step).build(),
                 mover="single_disc", decoupling="exact", natural_frequency=fn, damping_ratio=zeta,
                 integral_ratio=0.0, delay=0.0)
    assert not r.lost and r.summary["controller"]["derivative_kicks_removed"] >= 1
    t = r.t[r.t >= 0.1] - 0.1
    x = r.actual[r.t >= 0.1, 0] / step
    wn = 2 * math.pi * fn
    wd = wn * math.sqrt(1 - zeta ** 2)
    ta = np.linspace(0, 0.8, 80001)
    xa = 1 - np.exp(-zeta * wn * ta) * (np.cos(wd * ta) + zeta / math.sqrt(1 - zeta ** 2) * np.sin(wd * ta))

    def settling(tt, xx):
        return tt[np.flatnonzero(np.abs(xx - 1) > 0.02)[-1] + 1]
    assert x.max() - 1 == pytest.approx(math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2)), rel=0.10)
    assert settling(t, x) == pytest.approx(settling(ta, xa), rel=0.10)


def test_short_run_with_a_table_summary_log_plots_and_delay(tables, tmp_path):
    r = simulate("paper-four-translation", tables["four_disc"], duration=0.12, delay=0.003)
    s = r.summary
    assert not s["lost"] and s["decoupling"] == "table" and s["allocation"] == "pinv"
    assert set(s["tracking_error"]) == {"x", "y", "z", "roll", "pitch", "yaw"}
    assert s["tracking_error"]["x"]["max"] < 1e-3 and s["currents"]["peak_A"] <= 9.0
    assert s["plant"]["delay_s"] == pytest.approx(0.003) and s["integrator"]["step_s"] == pytest.approx(5e-4)
    # the controller sees the true pose three cycles late (no noise)
    np.testing.assert_array_equal(r.measured[3:, :3], r.actual[:-3, :3])
    json.loads(r.to_json())
    path = r.write_csv(tmp_path / "run.csv")
    lines = open(path).read().splitlines()
    assert len(lines) == 1 + 120 and lines[0].startswith("t_s,ref_x_m") and "status" in lines[0]
    files = r.write_plots(tmp_path / "plots")
    assert len(files) == 3 and all((tmp_path / "plots" / f.split("/")[-1]).stat().st_size > 1000 for f in files)


def test_yaw_through_180_degrees_is_unwrapped(tables):
    traj = (TrajectoryBuilder([0.0381, 0.0, 0.02, 0, 0, 175 * DEG])
            .move(180 * DEG, 720 * DEG, yaw=185 * DEG).hold(0.02).build())
    r = simulate(trajectory=traj, mover="four_disc", table=tables["four_disc"])
    assert not r.lost
    assert r.actual[-1, 5] > math.pi and r.measured[-1, 5] > math.pi   # continuous, not wrapped
    assert r.summary["tracking_error"]["yaw"]["max"] < 1 * DEG


@pytest.mark.slow
def test_integration_step_is_converged(tables):
    errs = []
    for n in (2, 4):
        r = simulate("paper-single-translation", tables["single_disc"], duration=0.4, substeps=n, params={"z": 0.03})
        errs.append(np.array([r.summary["tracking_error"][a]["max"] for a in ("x", "y", "z", "roll", "pitch")]))
    assert np.all(np.abs(errs[0] - errs[1]) <= 0.02 * errs[1])


def test_designed_gains_place_the_pd_pair():
    mv = wrenchtab.get_mover("four_disc")
    g = design_gains(mv, natural_frequency=6.0, damping_ratio=0.8)
    wn = 2 * math.pi * 6.0
    M = np.array([0.99, 0.99, 0.99, 0.0012, 0.0012, 0.0024])
    np.testing.assert_allclose(g.kp, M * wn ** 2)
    np.testing.assert_allclose(g.kd, 2 * 0.8 * M * wn)
    np.testing.assert_allclose(g.ki, M * wn ** 3 / 7)
    g1 = design_gains(wrenchtab.get_mover("single_disc"))
    assert g1.kp[5] == g1.ki[5] == g1.kd[5] == 0.0   # its yaw is free


# ---- experiments -------------------------------------------------------------------------------

def test_experiment_trajectories_are_what_they_say():
    ramp = get_experiment("thesis-ramp-x").trajectory()
    t = np.arange(0, ramp.duration + 1e-9, 1e-4)
    p = ramp(t)
    v = np.gradient(p[:, 0], t)
    assert ramp.duration == pytest.approx(1.7) and p[0, 0] == -0.2 and p[-1, 0] == pytest.approx(0.2)
    assert v.max() == pytest.approx(0.5, rel=1e-3) and np.gradient(v, t).max() == pytest.approx(2.5, rel=1e-2)
    assert p[0, 2] == pytest.approx(0.0192)
    step = get_experiment("thesis-step-x").trajectory()
    x = step(np.array([0.1999, 0.2, 0.9]))[:, 0]
    np.testing.assert_allclose(x, [0.0, 0.008, 0.008])
    for name, axis, size in (("thesis-step-z", 2, 0.001), ("thesis-step-yaw", 5, DEG)):  # thesis 6.3, Figs. 6.9, 6.11
        tr = get_experiment(name).trajectory()
        v = tr(np.array([0.1999, 0.2, 0.9]))
        np.testing.assert_allclose(v[:, axis] - v[0, axis], [0.0, size, size], atol=1e-15)
        assert tr.duration == pytest.approx(1.0) and v[0, 2] == pytest.approx(0.0192)
    yaw = get_experiment("thesis-yaw").trajectory()
    t = np.arange(0, yaw.duration + 1e-9, 1e-4)
    w = np.gradient(yaw(t)[:, 5], t)
    assert yaw(np.array([10.0]))[0, 5] == pytest.approx(2 * math.pi) and w.max() == pytest.approx(75 * DEG, rel=1e-3)
    assert yaw.duration == pytest.approx(6.05) and yaw.start[1] == pytest.approx(0.0381)
    four = get_experiment("paper-four-yaw").trajectory()
    t = np.arange(0, four.duration + 1e-9, 1e-4)
    assert np.gradient(four(t)[:, 5], t).max() == pytest.approx(math.pi, rel=1e-3)
    np.testing.assert_allclose(four.start, [0.0381, 0, 0.016, 0, 0, 0])
    sq = get_experiment("paper-four-translation").trajectory()
    corners = sq(np.array([0.0, 0.2 + 0.62, 0.2 + 1.24, 0.2 + 1.86, 10.0]))[:, :2]
    np.testing.assert_allclose(corners, [[-0.075, -0.075], [0.075, -0.075], [0.075, 0.075], [-0.075, 0.075],
                                         [-0.075, -0.075]], atol=1e-12)
    tilt = get_experiment("paper-four-rollpitch").trajectory()
    tt = np.arange(0, tilt.duration, 1e-3)
    assert tilt(tt)[:, 3].max() == pytest.approx(10 * DEG) and tilt(tt)[:, 4].min() == pytest.approx(-10 * DEG)
    assert all(e.mover == "halbach" and e.stator == "magfloor" for n, e in EXPERIMENTS.items() if n.startswith("thesis"))


# ---- bad input, stopped before the run -------------------------------------------------------------

def test_bad_input_is_refused_before_the_run(tables, tmp_path):
    with pytest.raises(wrenchtab.InputError, match="unknown experiment 'paper-nope'; expected one of"):
        simulate("paper-nope", tables["four_disc"])
    with pytest.raises(wrenchtab.TableError, match="is for the mover 'single_disc'.*flies 'four_disc'"):
        simulate("paper-four-translation", tables["single_disc"])
    with pytest.raises(wrenchtab.OutOfTableError, match="leaves the table at t = .* pose x = "):
        simulate("paper-four-translation", tables["four_disc"], params={"stroke": 0.2})
    with pytest.raises(wrenchtab.OutOfTableError, match="leaves the table at t = 0 s: pose z = 0.016"):
        simulate("paper-four-yaw", tables["four_disc"])   # the small table starts at z = 20 mm
    with pytest.raises(wrenchtab.TableError, match="needs a lookup table of the 'halbach' mover"):
        simulate("thesis-step-x")
    with pytest.raises(wrenchtab.InputError, match="flies the 'four_disc' mover; got mover 'single_disc'"):
        simulate("paper-four-yaw", mover="single_disc", decoupling="exact")
    with pytest.raises(wrenchtab.InputError, match="allocation = 'best'"):
        simulate("paper-four-translation", tables["four_disc"], allocation="best")
    with pytest.raises(wrenchtab.InputError, match="has no parameter speed; its parameters: stroke \\(m, default 0.075\\)"):
        simulate("paper-four-translation", tables["four_disc"], params={"speed": 1.0})
    with pytest.raises(wrenchtab.InputError, match="noise = 'loud'"):
        simulate("paper-four-translation", tables["four_disc"], noise="loud")
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,x_in,y_mm,z_mm\n0,0,0,30\n1,1,0,30\n")
    with pytest.raises(wrenchtab.InputError, match="trajectory column 'x_in'"):
        simulate(trajectory=bad, mover="single_disc", table=tables["single_disc"])
    low = tmp_path / "low.csv"
    low.write_text("t_s,x_mm,y_mm,z_mm\n0,0,0,30\n0.5,0,0,40\n")
    with pytest.raises(wrenchtab.OutOfTableError, match="leaves the table at t = 0.318 s: pose z = 0.0363"):
        simulate(trajectory=low, mover="single_disc", table=tables["single_disc"])
    with pytest.raises(wrenchtab.InputError, match="needs the mover"):
        simulate(trajectory=low, table=tables["single_disc"])


def test_csv_trajectory_flies(tables, tmp_path):
    f = tmp_path / "traj.csv"
    f.write_text("t_s,x_mm,y_mm,z_mm,roll_deg\n0,10,0,30,0\n0.05,12,0,30,1\n")
    r = simulate(trajectory=f, mover="single_disc", table=tables["single_disc"], allocation="optimal",
                 noise="proto64-cameras", seed=3)
    assert not r.lost and r.summary["experiment"] == "trajectory" and len(r.t) == 50
    assert r.summary["allocation"] == "optimal" and set(r.status) <= {"ok", "saturated"}
    np.testing.assert_allclose(r.reference[25, [0, 3]], [0.011, 0.5 * DEG])
    assert "yaw" in r.summary["free_axes"] and "yaw" not in r.summary["tracking_error"]
    noise = r.measured[:, :5] - r.actual[:, :5]   # no delay: the measurement is the true pose plus noise
    sigma = np.array(wrenchtab.sim.NOISE_PRESETS["proto64-cameras"][:5])
    np.testing.assert_allclose(noise.std(axis=0) / sigma, 1.0, atol=0.35)


# ---- command line --------------------------------------------------------------------------------

def test_cli_simulate_json_log_and_errors(tables, tmp_path):
    path = tables["four_disc"].path
    log = tmp_path / "run.csv"
    r = CliRunner().invoke(main, ["simulate", "--mover", "four_disc", "--table", path, "--experiment",
                                  "paper-four-rollpitch", "--duration", "0.03", "--json", "--log", str(log)])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["experiment"] == "paper-four-rollpitch" and d["lost"] is False and d["simulated_s"] == pytest.approx(0.03)
    assert len(log.read_text().splitlines()) == 31
    gfile = tmp_path / "gains.toml"
    gfile.write_text("kp = [1200, 1200, 1200, 1.5, 1.5, 2.0]\nki = [6000, 6000, 6000, 8, 8, 8]\n"
                     "kd = [60, 60, 60, 0.07, 0.07, 0.07]\n")
    r = CliRunner().invoke(main, ["simulate", "--mover", "four_disc", "--table", path, "--experiment",
                                  "paper-four-translation", "--param", "stroke=0.05", "--duration", "0.02",
                                  "--allocation", "recalc", "--damping", "1,1,1,0,0,0", "--delay-ms", "2",
                                  "--amplifier-voltage", "0", "--gains", str(gfile)])
    assert r.exit_code == 0, r.output
    assert "paper-four-translation: four_disc on proto64" in r.output and "not lost" in r.output
    r = CliRunner().invoke(main, ["simulate", "--mover", "four_disc", "--table", path, "--experiment",
                                  "paper-four-translation", "--param", "stroke=0.05", "--duration", "0.005", "--json",
                                  "--amplifier-voltage", "0", "--gains", str(gfile), "-q"])
    d = json.loads(r.stdout)
    assert d["plant"]["amplifier"]["voltage_V"] is None and d["controller"]["gains"]["kp"][0] == 1200
    assert d["controller"]["gains"]["source"] == "file gains.toml"
    r = CliRunner().invoke(main, ["simulate", "--mover", "four_disc", "--table", path, "--experiment", "nope"])
    assert r.exit_code == 2 and "unknown experiment 'nope'" in r.output and "Traceback" not in r.output
    r = CliRunner().invoke(main, ["simulate", "--mover", "single_disc", "--table", path, "--experiment",
                                  "paper-four-yaw"])
    assert r.exit_code == 2 and "flies the 'four_disc' mover" in r.output


def test_a_pose_the_plants_model_cannot_serve_loses_the_mover_with_the_reason(monkeypatch):
    """The plant's model refusing a pose (it left the model's range) ends the run as a loss with the
    model's own message, not with a traceback."""
    real = wrenchtab.WrenchModel.compute
    calls = [0]

    def compute(self, poses, coil_xyz, serial=False, strict=True):
        calls[0] += 1
        if calls[0] > 40:
            raise wrenchtab.PoseError("the coil top reaches 9 mm above the magnets' bottom plane (a test)")
        return real(self, poses, coil_xyz, serial, strict)

    monkeypatch.setattr(wrenchtab.WrenchModel, "compute", compute)
    r = simulate("paper-four-translation", decoupling="exact", duration=0.05)
    assert r.lost and "the plant's field model cannot serve the mover's pose" in r.lost["reason"]
    assert "9 mm above the magnets' bottom plane (a test)" in r.lost["reason"] and 0 < r.lost["time_s"] < 0.05


def test_sensor_sample_rate_holds_the_newest_sample_and_bad_rates_are_refused():
    """At 500 Hz the controller sees, at each 1 ms tick, the true pose of the newest even
    millisecond at or before t - delay; the integration rate must be a multiple of the rate."""
    tr = TrajectoryBuilder([0.0, 0.0, 0.03, 0, 0, 0]).hold(0.01).step(0.05, x=0.001).build()
    r = simulate(trajectory=tr, mover="single_disc", decoupling="exact", delay=0.003, sample_rate=500.0,
                 progress=False)
    assert r.summary["plant"]["sample_rate_Hz"] == pytest.approx(500.0)
    k = np.arange(len(r.t) - 1)
    src = np.maximum(k - 3, 0) // 2 * 2            # ms index of the sample the controller holds
    np.testing.assert_array_equal(r.measured[k, 0], r.actual[src, 0])
    assert np.any(r.measured[1:, 0] == r.measured[:-1, 0]) and not np.all(r.measured[1:, 0] == r.measured[:-1, 0])
    with pytest.raises(InputError, match="sensor sample rate = 300 Hz; expected a divisor"):
        simulate(trajectory=tr, mover="single_disc", decoupling="exact", sample_rate=300.0, progress=False)


def test_an_offset_centre_of_mass_moves_the_body_as_the_newton_euler_equations_say(rng):
    """The body-frame kernel with a centre of mass off the origin against the 6 x 6 Newton-Euler
    system of the origin's and the angular acceleration, written and solved here in the system
    frame; and a free body conserves the momentum of its centre of mass."""
    m, inertia, c = 0.99, np.array([0.0012, 0.0014, 0.0024]), np.array([0.004, -0.003, 0.002])
    body = RigidBody(m, inertia, gravity=G, damping=(1.0, 2.0, 3.0, 0.01, 0.02, 0.03), center_of_mass=c)
    for _ in range(5):
        y = body.state([0.01, 0.0, 0.02, *rng.uniform(-0.3, 0.3, 2), rng.uniform(-3, 3)],
                       velocity=rng.normal(0, 0.2, 3), angular_velocity=rng.normal(0, 3, 3))
        wrench = rng.normal(0, [3, 3, 10, 0.05, 0.05, 0.05])
        d = body.derivative(y, wrench)
        R = body.rotation(y)
        r, w = R @ c, R @ y[10:13]
        Io = R @ np.diag(inertia) @ R.T
        X = lambda v: np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
        F = wrench[:3] - body.damping[:3] * y[3:6] - m * G * np.array([0, 0, 1.0])
        T = wrench[3:] - body.damping[3:] * w + np.cross(r, -m * G * np.array([0, 0, 1.0]))
        A = np.block([[m * np.eye(3), -m * X(r)], [m * X(r), Io]])
        b = np.concatenate([F - m * np.cross(w, np.cross(w, r)), T - np.cross(w, Io @ w)])
        acc = np.linalg.solve(A, b)
        np.testing.assert_allclose(d[3:6], acc[:3], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(d[10:13], R.T @ acc[3:], rtol=1e-10, atol=1e-12)
    free = RigidBody(m, inertia, gravity=0.0, center_of_mass=c)
    y = free.state([0, 0, 0, 0.1, 0.2, 0.3], velocity=(0.1, 0, 0), angular_velocity=(1.0, -2.0, 4.0))
    vc0 = y[3:6] + np.cross(free.rotation(y) @ y[10:13], free.rotation(y) @ c)
    for _ in range(500):
        y = free.rk4_step(y, 1e-3, lambda stage, pose: np.zeros(6))
    vc = y[3:6] + np.cross(free.rotation(y) @ y[10:13], free.rotation(y) @ c)
    np.testing.assert_allclose(vc, vc0, atol=1e-9)
    with pytest.raises(InputError, match="leaves no positive inertia"):
        RigidBody(m, inertia, center_of_mass=(0.1, 0.0, 0.0))


def test_a_controller_decoupling_at_the_predicted_pose_uses_it_and_it_is_where_the_mover_is(monkeypatch):
    """decouple_at="predicted": the controller's K is taken at the measured pose advanced by the lead
    (the delay, half a period, the amplifiers' lag: ``predicted_poses`` of the run's own measurements);
    cruising at 0.1 m/s 5 ms late, that pose lies within micrometres of where the mover is that lead
    after the measurement, while the measured one is 0.5 mm behind."""
    from wrenchtab.sim.controller import predicted_poses, prediction_lead
    from wrenchtab.sim.plant import Amplifier, Plant
    seen = []
    real = Plant.K

    def K(self, pose, coils):
        seen.append(np.array(pose, dtype=float))
        return real(self, pose, coils)

    monkeypatch.setattr(Plant, "K", K)
    tr = TrajectoryBuilder([0.0, 0.0, 0.03, 0, 0, 0]).hold(0.01).move(0.1, 5.0, x=0.015).hold(0.01).build()
    delay = 0.005
    amp = Amplifier(9.0)
    lead = prediction_lead(delay, 1e-3, amp.tau)
    assert lead == pytest.approx(delay + 0.5e-3 + 1 / (2 * math.pi * 756.0))
    r = simulate(trajectory=tr, mover="single_disc", decoupling="exact", delay=delay, noise="none", amplifier=amp,
                 decouple_at="predicted", progress=False)
    assert not r.lost and r.summary["plant"]["decoupled_at"] == "predicted"
    n = len(r.t)
    assert len(seen) >= n
    controller_poses = np.array(seen[-n:])
    expected = np.array([predicted_poses(r.measured, k, lead, 1e-3) for k in range(n)])
    np.testing.assert_allclose(controller_poses, expected, rtol=0, atol=1e-15)
    cruise = np.flatnonzero((r.t > 0.1) & (r.t < 0.165))   # the mover's speed settled
    assert cruise.size >= 20
    there = np.interp(r.t[cruise] + (lead - delay), r.t, r.actual[:, 0])      # x where the lead points
    lag_measured = np.abs(r.measured[cruise, 0] - r.actual[cruise, 0]).min()
    lag_predicted = np.abs(expected[cruise, 0] - there).max()
    assert lag_measured > 4e-4 and lag_predicted < lag_measured / 20, (lag_measured, lag_predicted)
    with pytest.raises(InputError, match="decouple_at = 'now'"):
        simulate(trajectory=tr, mover="single_disc", decoupling="exact", decouple_at="now", progress=False)
    with pytest.raises(InputError, match="needs a sample every control period"):
        simulate(trajectory=tr, mover="single_disc", decoupling="exact", decouple_at="predicted", sample_rate=500.0,
                 progress=False)
