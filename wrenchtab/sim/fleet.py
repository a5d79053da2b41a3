"""Closed loop with several movers on one stator: every coil pushes on every mover within reach.

Each control period every mover is measured (delay, noise), its six PIDs give the wrench it needs,
and one of three allocations turns the N wrenches into the stator's currents:

``joint``       ``Fleet.decouple``: the minimum-norm currents of all movers' controlled rows at once
                wherever their active coils meet (each mover alone elsewhere), within the current
                limit by the allocation method on the stacked rows;
``separate``    each mover decouples on its own and a coil in two active sets carries the sum of
                the two requests (what a controller that knows of one mover does);
``exclusive``   each coil in two active sets is given to the nearer mover only; each mover decouples
                on the coils it keeps (the commercial systems' rule of one mover per coil).

The controller takes its model at the poses the movers are predicted to be at while its currents
act: the measured poses (7 ms old) advanced at their measured velocity over the delay, half a period
and the amplifiers' lag (``controller.prediction_lead``; ``decouple_at``); with an interaction table
the mover-mover wrench at those poses is fed forward in all three (``feedforward_at``).
The plant advances every mover under every coil whose centre lies within ``PLANT_REACH`` of it in
its own frame (the square turning with it: the field maps reach so far in the mover's frame; the
plant's own field model, as for one mover), plus the mover-mover wrench at the true poses half a
period on (the movers' velocities; there the held wrench is the period's average to second order):
the exact fields every ``exact_every`` periods, held in between (or an interaction table given to
the plant).
A mover is lost as one mover is (``run.LOSS_LIMITS``), and the run stops with the first loss.
"""
from dataclasses import dataclass
import json
import math
from pathlib import Path
import time

import numpy as np

from wrenchtab.base.progress import reporter
from wrenchtab.errors import InputError, PoseError, TableError
from wrenchtab.runtime.allocation import METHODS, allocate_currents
from wrenchtab.runtime.yaw_unwrap import YawUnwrapper

from .controller import (AXES, DECOUPLE_POSES, KICK_THRESHOLD, PIDController, derivative_time_constant_for,
                         predicted_poses, prediction_lead, resolve_gains)
from .experiments import DEG, END_HOLD, HALBACH_Z, START_HOLD, THESIS_DAMPING, THESIS_DELAY
from .plant import Amplifier, G, Plant, RigidBody
from .run import CONTROL_RATE, DEFAULT_SUBSTEPS, LOSS_LIMITS, CURRENT_CUTOFF, _noise_vector
from .trajectory import TrajectoryBuilder

ALLOCATIONS = ("joint", "separate", "exclusive")
FEEDFORWARD_POSES = ("predicted", "reference", "measured")
PLANT_REACH = 0.32        # m (max |dx|, |dy| of a coil centre from the mover's): the Halbach maps reach 0.37 m
PASS_SPEED, PASS_ACCEL = 0.3, 2.5       # m/s, m/s^2 (the issue: 300 mm/s)
TURN_SPEED, TURN_ACCEL = 60 * DEG, 240 * DEG
HALBACH_SIDE = 0.3302     # m: the Halbach mover's magnet footprint
# the movers' midline on a coil row (and column): with 50 mm between the footprints the 406.4 mm
# activation squares overlap by 26 mm, which holds a row of coils only when a row lies there
MID = 0.0381


@dataclass(frozen=True)
class FleetExperiment:
    """A named flight of several Halbach movers on the MagFloor (thesis plant)."""
    name: str
    n_movers: int
    build: object           # clearance (m) -> list of Trajectory
    description: str
    clearance: float        # m, edge to edge where the movers come closest (default)


def _pass(clearance):
    """Two movers on parallel lines y = MID +- (side + clearance) / 2 pass each other: A from -0.3 to
    +0.3 m in x, B the other way, at 300 mm/s."""
    dy = 0.5 * (HALBACH_SIDE + clearance)
    out = []
    for sign in (1.0, -1.0):
        b = TrajectoryBuilder([-0.3 * sign, MID + sign * dy, HALBACH_Z, 0, 0, 0]).hold(START_HOLD)
        b.move(PASS_SPEED, PASS_ACCEL, x=0.3 * sign).hold(END_HOLD)
        out.append(b.build(f"fleet-pass mover {'AB'[int(sign < 0)]}"))
    return out


def _swap(clearance):
    """Two movers on the lines of fleet-pass trade their x (-0.45 <-> +0.45 m): each turns 90 deg
    while they are still 0.5 m apart in x (a turning square sweeps out its half-diagonal, 233 mm:
    next to each other they would touch), then they pass ``clearance`` apart."""
    dy = 0.5 * (HALBACH_SIDE + clearance)
    out = []
    for sign in (1.0, -1.0):
        b = TrajectoryBuilder([-0.45 * sign, MID + sign * dy, HALBACH_Z, 0, 0, 0]).hold(START_HOLD)
        b.move(PASS_SPEED, PASS_ACCEL, x=-0.25 * sign).move(TURN_SPEED, TURN_ACCEL, yaw=90 * DEG)
        b.move(PASS_SPEED, PASS_ACCEL, x=0.45 * sign).hold(END_HOLD)
        out.append(b.build(f"fleet-swap mover {'AB'[int(sign < 0)]}"))
    return out


def _four(clearance):
    """Four movers circulate counter-clockwise on a square loop, a quarter of it apart: each goes
    from its corner to the next. Half-way along the edges two neighbours come closest, corner to
    corner ``clearance`` apart (the loop's half side is side + clearance / sqrt 2)."""
    D = HALBACH_SIDE + clearance / math.sqrt(2.0)
    corners = [(MID - D, MID - D), (MID + D, MID - D), (MID + D, MID + D), (MID - D, MID + D)]
    out = []
    for k in range(4):
        x0, y0 = corners[k]
        x1, y1 = corners[(k + 1) % 4]
        b = TrajectoryBuilder([x0, y0, HALBACH_Z, 0, 0, 0]).hold(START_HOLD)
        b.move(PASS_SPEED, PASS_ACCEL, x=x1, y=y1).hold(END_HOLD)
        out.append(b.build(f"fleet-four mover {k}"))
    return out


FLEET_EXPERIMENTS = {e.name: e for e in (
    FleetExperiment("fleet-pass", 2, _pass, "two Halbach movers pass on parallel lines at 300 mm/s", 0.05),
    FleetExperiment("fleet-swap", 2, _swap, "two Halbach movers trade places, each turning 90 deg as they pass",
                    0.05),
    FleetExperiment("fleet-four", 4, _four, "four Halbach movers circulate on a square loop, a quarter apart",
                    0.05),
)}


def coils_within(centers, pose, half):
    """(n,) bool: the coil centres (n, 3) inside the square of half side ``half`` (m) centred on the
    mover at ``pose`` and turning with its yaw (its tilts, a few degrees at most, left out)."""
    c, s = math.cos(pose[5]), math.sin(pose[5])
    dx = centers[:, 0] - pose[0]
    dy = centers[:, 1] - pose[1]
    return np.maximum(np.abs(c * dx + s * dy), np.abs(-s * dx + c * dy)) <= half


@dataclass
class FleetResult:
    """A closed-loop run of several movers: summary (JSON-ready, SI) and per-mover records."""
    summary: dict
    t: np.ndarray
    reference: np.ndarray       # (N, n_movers, 6)
    actual: np.ndarray
    measured: np.ndarray
    coils: np.ndarray           # stator indices that carried current
    currents: np.ndarray        # (N, m) A

    @property
    def lost(self):
        return self.summary["lost"]

    def to_json(self, indent=2):
        return json.dumps(self.summary, indent=indent)

    def write_plots(self, outdir):
        """PNG per mover: tracking error per axis against time; returns the paths."""
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        out = Path(outdir)
        out.mkdir(parents=True, exist_ok=True)
        paths = []
        err = self.actual - self.reference
        for k in range(err.shape[1]):
            fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
            for a in range(3):
                ax[0].plot(self.t, err[:, k, a] * 1e3, label=AXES[a])
            for a in range(3, 6):
                ax[1].plot(self.t, np.degrees(err[:, k, a]), label=AXES[a])
            ax[0].set_ylabel("error (mm)")
            ax[1].set_ylabel("error (deg)")
            ax[1].set_xlabel("t (s)")
            for x in ax:
                x.legend(loc="upper right", fontsize=8)
                x.grid(alpha=0.3)
            ax[0].set_title(f"{self.summary['experiment']} ({self.summary['allocation']}): mover {k}")
            p = out / f"{self.summary['experiment']}_{self.summary['allocation']}_mover{k}.png"
            fig.tight_layout()
            fig.savefig(p, dpi=110)
            plt.close(fig)
            paths.append(p)
        return paths


def naive_allocation(allocation, own, centers, poses, wrenches, rows, limit, method, out):
    """The currents of the two allocations that treat each mover on its own, added into ``out``
    (n_stator,) A: ``separate`` (each mover's request on its own active set, a shared coil carrying
    the sum) or ``exclusive`` (each shared coil kept by the nearer mover only). ``own``: each
    mover's ``Decoupling``; ``centers`` (n_stator, 3) the coils' centres (m); ``poses`` (N, 6) and
    ``wrenches`` (N, 6) what each mover asks for; ``limit`` (A) and ``method`` as for one mover.
    Returns each mover's saturation flag (N,)."""
    owner = None
    if allocation == "exclusive":   # each coil to the nearest mover whose set holds it
        owner = {}
        for j, dj in enumerate(own):
            for c in dj.coils[dj.coils >= 0].tolist():
                dist = float(np.hypot(*(centers[c, :2] - poses[j, :2])))
                if c not in owner or dist < owner[c][1]:
                    owner[c] = (j, dist)
    sat = np.zeros(len(own), dtype=bool)
    for j, dj in enumerate(own):
        keep = dj.coils >= 0
        if owner is not None:
            keep &= np.array([c >= 0 and owner[int(c)][0] == j for c in dj.coils])
        a = allocate_currents(dj.K[:, keep], wrenches[j], rows, limit, method)
        out[dj.coils[keep]] += a.currents
        sat[j] = a.status != "ok"
    return sat


def _mid_period(poses, states, span):
    """(N, 6) the poses half ``span`` (s) on at the movers' velocities (system-frame velocity, body
    rates as the angle rates: a few degrees of tilt at most), where a wrench held over ``span`` is its
    average to second order."""
    out = poses.copy()
    for j, y in enumerate(states):
        out[j, :3] += 0.5 * span * y[3:6]
        out[j, 3:] += 0.5 * span * y[10:13]
    return out


def get_fleet_experiment(name):
    if isinstance(name, FleetExperiment):
        return name
    e = FLEET_EXPERIMENTS.get(name) if isinstance(name, str) else None
    if e is None:
        raise InputError(f"unknown fleet experiment {name!r}; expected one of {list(FLEET_EXPERIMENTS)}")
    return e


def _loss(e, lim):
    if max(abs(e[0]), abs(e[1])) > lim["xy"]:
        a = 0 if abs(e[0]) >= abs(e[1]) else 1
        return f"|{AXES[a]} - {AXES[a]}_ref| = {abs(e[a]) * 1e3:.4g} mm > {lim['xy'] * 1e3:g} mm"
    if abs(e[2]) > lim["z"]:
        return f"|z - z_ref| = {abs(e[2]) * 1e3:.4g} mm > {lim['z'] * 1e3:g} mm"
    if max(abs(e[3]), abs(e[4])) > lim["tilt"]:
        a = 3 if abs(e[3]) >= abs(e[4]) else 4
        return f"|{AXES[a]} - {AXES[a]}_ref| = {math.degrees(abs(e[a])):.4g} deg > {math.degrees(lim['tilt']):g} deg"
    if abs(e[5]) > lim["yaw"]:
        return f"|yaw - yaw_ref| = {math.degrees(abs(e[5])):.4g} deg > {math.degrees(lim['yaw']):g} deg"
    return None


def simulate_fleet(experiment, table, *, allocation="joint", method="pinv", interaction=None,
                   plant_interaction=None, clearance=None, trajectories=None, duration=None, noise="magfloor-cameras",
                   seed=0, substeps=DEFAULT_SUBSTEPS, current_limit=9.0, exact_every=1, exact_order=3,
                   decouple_at="predicted", feedforward_at="predicted", progress=True):
    """Fly a fleet experiment (``FLEET_EXPERIMENTS``) or ``trajectories`` (one per mover) in closed loop.

    Parameters
    ----------
    experiment : str or None
        "fleet-pass", "fleet-swap" or "fleet-four"; None with ``trajectories``.
    table : str, path or Table
        The controller's table (one kind of mover; it serves every mover).
    allocation : {"joint", "separate", "exclusive"}
        How the N wrenches become currents (module docstring).
    method : {"pinv", "recalc", "optimal"}
        The allocation method under ``current_limit`` (A), as for one mover.
    interaction : str, path or InteractionTable, optional
        The controller's mover-mover wrench (fed forward); default none.
    decouple_at : {"predicted", "measured"}
        The poses the movers are decoupled at (their K): the measured poses advanced at their measured
        velocity over ``controller.prediction_lead`` (the camera delay, half a period, the amplifiers'
        lag: 7.7 ms; default) or the measured poses themselves (7 ms old, 2.1 mm behind at
        300 mm/s). The coils that deliver the fed-forward mover-mover wrench (up to 16 N and 3 N m
        along fleet-pass) through a K 2.1 mm off miss it by up to 6 N and 0.13 N m.
    feedforward_at : {"predicted", "reference", "measured"}
        The poses the fed-forward wrench is taken at: the predicted poses (default), the
        trajectories' poses of the current period, or the measured ones. Along fleet-pass the turning
        torque changes by up to 0.18 N m per millimetre of relative travel: the measured poses are
        4.2 mm of relative travel late, the trajectories' a tracking lag (about 2 mm per mover) away.
    plant_interaction : str, path, InteractionTable or "exact", optional
        The plant's mover-mover wrench: "exact" (default: the face-charge integral with ``exact_order``
        points per face direction, 3: 5e-5 of the force between Halbach movers 50 mm apart, every
        ``exact_every`` periods, held in between; each pair once, the reaction by Newton's third law)
        or a table. Holding it longer is not a faithful plant: two movers passing at 600 mm/s
        relative travel 6 mm in 10 ms, over which their pull changes by up to 6.7 N (fleet-pass).
    clearance : float, optional
        The experiment's closest edge-to-edge clearance (m); default the experiment's (50 mm).
    """
    from wrenchtab.runtime.fleet import Fleet
    from wrenchtab.runtime.interaction import InteractionTable
    from wrenchtab.runtime.table import Table, load
    wall0 = time.perf_counter()
    if allocation not in ALLOCATIONS:
        raise InputError(f"allocation = {allocation!r}; expected one of {list(ALLOCATIONS)}")
    if method not in METHODS:
        raise InputError(f"method = {method!r}; expected one of {list(METHODS)}")
    if decouple_at not in DECOUPLE_POSES:
        raise InputError(f"decouple_at = {decouple_at!r}; expected one of {list(DECOUPLE_POSES)}")
    if feedforward_at not in FEEDFORWARD_POSES:
        raise InputError(f"feedforward_at = {feedforward_at!r}; expected one of {list(FEEDFORWARD_POSES)}")
    tbl = table if isinstance(table, Table) else load(table)
    if tbl.kind != "coil":
        raise TableError(f"table {tbl.path!r} is an array table; the fleet simulation needs a coil-frame table "
                         "(its reach follows each mover anywhere on the floor)")
    if (experiment is None) == (trajectories is None):
        raise InputError("give a fleet experiment name or trajectories (one per mover), one of them")
    exp = get_fleet_experiment(experiment) if experiment is not None else None
    if exp is not None:
        clearance = exp.clearance if clearance is None else float(clearance)
        trajs = exp.build(clearance)
        name = exp.name
    else:
        from .trajectory import Trajectory, read_trajectory_csv
        trajs = [t if isinstance(t, Trajectory) else read_trajectory_csv(t) for t in trajectories]
        name = "trajectories"
    N = len(trajs)
    if N < 2:
        raise InputError(f"{N} trajectory; expected at least two movers")
    it = None if interaction is None else (interaction if isinstance(interaction, InteractionTable)
                                           else InteractionTable.load(interaction))
    if plant_interaction is None:
        plant_interaction = "exact"
    pit = plant_interaction if (isinstance(plant_interaction, InteractionTable) or plant_interaction == "exact") \
        else InteractionTable.load(plant_interaction)
    fleet = Fleet([tbl] * N, clearance=it.c_min if it is not None else 0.0, interaction=it)
    pfleet = Fleet([tbl] * N, clearance=0.0 if pit == "exact" else pit.c_min, interaction=None if pit == "exact" else pit)
    mv, st = tbl.mover, tbl.stator
    amplifier = Amplifier(10.0)
    Ts = 1.0 / CONTROL_RATE
    duration = max(t.duration for t in trajs) if duration is None else float(duration)
    n_ticks = int(round(duration / Ts))
    h = Ts / substeps
    dsteps = int(round(THESIS_DELAY / h))
    sigma, noise = _noise_vector(noise)
    g = resolve_gains("thesis", mv, st)
    T_d = derivative_time_constant_for(st)
    ff = np.zeros(6)
    ff[2] = mv.mass * G
    pids = [PIDController(g, Ts, T_d, KICK_THRESHOLD, ff) for _ in range(N)]
    plant = Plant(mv, st, amplifier, THESIS_DAMPING)
    bodies = [RigidBody(mv.mass, mv.inertia, G, plant.damping, mv.center_of_mass) for _ in range(N)]
    rows = tuple(int(r) for r in mv.row_indices)
    centers = st.coil_centers()
    t = np.arange(n_ticks + 1) * Ts
    ref = np.stack([tr(t) for tr in trajs], axis=1)        # (T, N, 6)
    rng = np.random.default_rng(seed)
    ys = [b.state(ref[0, k]) for k, b in enumerate(bodies)]
    hist = np.zeros((n_ticks * substeps + 1, N, 6))
    for k in range(N):
        hist[0, k] = bodies[k].pose(ys[k])
    rec_act = np.zeros((n_ticks, N, 6))
    rec_meas = np.zeros((n_ticks, N, 6))
    rec_i = np.zeros((n_ticks, st.n_coils))
    sat = np.zeros((n_ticks, N), dtype=bool)
    peak = np.zeros((n_ticks, N))          # largest current among the coils under each mover
    i_now = np.zeros(st.n_coils)
    unwrap_m = [YawUnwrapper() for _ in range(N)]
    unwrap_t = [YawUnwrapper() for _ in range(N)]
    lost, n = False, n_ticks
    shared_cycles = 0
    ext = np.zeros((N, 6))
    bar = reporter(progress, f"simulate {name} ({allocation})", "cycle", total=n_ticks)
    pose = np.empty(6)
    lead = prediction_lead(dsteps * h, Ts, amplifier.tau)
    for k in range(n_ticks):
        act = np.empty((N, 6))
        for j in range(N):
            bodies[j].pose(ys[j], pose)
            act[j] = pose
            act[j, 5] = unwrap_t[j](pose[5])
        rec_act[k] = act
        if k > 0:
            for j in range(N):
                why = _loss(act[j] - ref[k, j], LOSS_LIMITS)
                if why:
                    lost = {"time_s": float(t[k]), "mover": j,
                            "reason": f"tracking error beyond the shut-off limit: {why}"}
                    break
            if lost:
                n = k
                break
        m = hist[max(k * substeps - dsteps, 0)].copy() + sigma * rng.standard_normal((N, 6))
        for j in range(N):
            m[j, 5] = unwrap_m[j](m[j, 5])
        rec_meas[k] = m
        w = np.array([pids[j](ref[k, j], m[j]) for j in range(N)])
        cmd = np.zeros(st.n_coils)
        try:
            at = {"measured": m, "reference": ref[k]}
            if "predicted" in (decouple_at, feedforward_at):
                at["predicted"] = predicted_poses(rec_meas, k, lead, Ts)
            model_at = at[decouple_at]
            d = fleet.decouple(model_at, clamp=True)
            ff_w = np.zeros((N, 6)) if it is None else (   # decouple has the wrench at its own poses
                d.interaction if feedforward_at == decouple_at else fleet.interaction(at[feedforward_at], model="table"))
            w_c = w - ff_w
            if any(len(gr) > 1 for gr in d.groups):
                shared_cycles += 1
            if allocation == "joint":
                i, allocs = d.allocate(w, current_limit, method, interaction=ff_w)
                cmd[d.coils] = i
                for gr, a in zip(d.groups, allocs):
                    sat[k, list(gr)] = a.status != "ok"
            else:
                own = [tbl.decouple(model_at[j], clamp=True) for j in range(N)]
                sat[k] = naive_allocation(allocation, own, centers, model_at, w_c, rows, current_limit, method, cmd)
        except PoseError as exc:
            lost = {"time_s": float(t[k]), "mover": None, "reason": f"the controller cannot decouple: {exc}"}
            n = k
            break
        cmd = np.clip(cmd, -amplifier.current_limit, amplifier.current_limit)
        if k == 0:
            i_now[:] = cmd
        rec_i[k] = i_now
        live = np.flatnonzero((cmd != 0) | (i_now != 0))
        for j in range(N):
            under = coils_within(centers[live], act[j], 0.2032)
            peak[k, j] = np.abs(i_now[live[under]]).max() if under.any() else 0.0
        # the plant: mover-mover wrench at the true poses half a period on, held over the period;
        # every mover under every coil within reach
        j = None
        try:
            if pit == "exact":
                if k % exact_every == 0:
                    ext = pfleet.interaction(_mid_period(act, ys, Ts * exact_every), model="exact",
                                             order=exact_order, reaction=True)
            else:
                ext = pfleet.interaction(_mid_period(act, ys, Ts), model="table")
            for j in range(N):
                near = live[coils_within(centers[live], act[j], PLANT_REACH)]
                states, _ = plant.advance(ys[j], i_now[near], cmd[near], near, Ts, substeps, body=bodies[j],
                                          external=ext[j])
                for s_ in range(substeps):
                    hist[k * substeps + 1 + s_, j] = bodies[j].pose(states[s_])
                ys[j] = states[-1]
        except PoseError as exc:
            lost = {"time_s": float(t[k]), "mover": j, "reason": f"the plant cannot serve the movers' poses: {exc}"}
            n = k + 1
            break
        i_end = amplifier.currents(i_now[live], cmd[live], np.array([Ts]))[0]   # every coil follows its amplifier
        i_now = np.zeros(st.n_coils)
        i_now[live] = np.where(np.abs(i_end) < CURRENT_CUTOFF, 0.0, i_end)
        if (k + 1) % 20 == 0:
            bar.update(20)
    bar.close()
    used = np.flatnonzero(np.any(rec_i[:n] != 0, axis=0))
    err = rec_act[:n] - ref[:n]
    movers = []
    for j in range(N):
        movers.append({
            "tracking_error": {a: {"max": float(np.abs(err[:, j, q]).max()) if n else None,
                                   "rms": float(np.sqrt(np.mean(err[:, j, q] ** 2))) if n else None,
                                   "units": "m" if q < 3 else "rad"} for q, a in enumerate(AXES)},
            "saturated_fraction": float(sat[:n, j].mean()) if n else 0.0,
            "peak_current_A": float(peak[:n, j].max()) if n else 0.0,
            "lost": bool(lost and lost.get("mover") == j),
        })
    summary = {
        "experiment": name, "allocation": allocation, "method": method, "n_movers": N, "mover": mv.name,
        "stator": st.name, "table": tbl.path, "clearance_m": clearance,
        "decoupled_at": decouple_at,
        "interaction": {"controller": None if it is None else (it.path or "given"), "fed_forward_at": feedforward_at,
                        "plant": "exact" if pit == "exact" else (pit.path or "given")},
        "controller_current_limit_A": current_limit, "amplifier_limit_A": amplifier.current_limit,
        "delay_s": dsteps * h, "noise": noise, "seed": seed, "substeps": substeps,
        "simulated_s": n * Ts, "requested_duration_s": duration,
        "peak_current_A": float(np.abs(rec_i[:n]).max()) if n else 0.0,
        "cycles_with_shared_coils": shared_cycles,
        "movers": movers, "lost": lost, "wall_time_s": time.perf_counter() - wall0,
    }
    return FleetResult(summary, t[:n], ref[:n], rec_act[:n], rec_meas[:n], used, rec_i[:n][:, used])
