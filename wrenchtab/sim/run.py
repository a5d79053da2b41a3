"""Closed-loop simulation: fly an experiment with the decoupling under test against the exact plant.

Every control period (1 ms) the controller measures the mover's pose (optionally delayed and
noisy; yaw unwrapped, thesis Algorithm 4.2), runs the six PIDs, decouples the wanted wrench into
coil currents with the decoupling under test (a lookup table, or the direct model at the measured
pose: "exact") and an allocation method under a current limit, and commands the amplifiers. The
plant then advances one period: the amplifiers' currents (closed form, ``Amplifier``) drive the
rigid mover through the exact wrench K_true(true pose) i, integrated with classic RK4 in
``substeps`` steps per period. The run starts in hover: the mover at rest at the trajectory's
first pose, the coils already carrying the first command.
"""
from dataclasses import dataclass
import json
import math
from pathlib import Path
import time

import numpy as np

from wrenchtab.base.checks import number
from wrenchtab.base.progress import reporter
from wrenchtab.errors import InputError, OutOfTableError, PoseError, TableError
from wrenchtab.physics.presets import get_mover, get_stator
from wrenchtab.runtime.allocation import METHODS, allocate_currents
from wrenchtab.runtime.yaw_unwrap import YawUnwrapper

from .controller import (AXES, DECOUPLE_POSES, INTEGRAL_RATIO, KICK_THRESHOLD, NOISE_PRESETS, PIDController,
                         controlled_axes, derivative_time_constant_for, predicted_poses, prediction_lead,
                         resolve_gains)
from .experiments import get_experiment
from .plant import Amplifier, G, Plant, damping_vector
from .trajectory import Trajectory, read_trajectory_csv


CONTROL_RATE = 1000.0     # Hz (paper Section 5.1, thesis Section 4.1)
DEFAULT_SUBSTEPS = 2      # RK4 steps per control period: h = 0.5 ms (see README: converged)
CURRENT_CUTOFF = 1e-7     # A: a switched-off coil's decaying current below this is zero
# The thesis' automatic shut-offs (Section 3.4.2): x or y more than 25 mm, yaw more than 5 deg from
# the target. Ours (ASSUMED): z more than 10 mm, roll or pitch more than 5 deg from the target.
LOSS_LIMITS = {"xy": 0.025, "z": 0.010, "tilt": math.radians(5.0), "yaw": math.radians(5.0)}
TABLE_EDGE = ("clamp", "lose")


@dataclass
class SimulationResult:
    """A closed-loop run: the summary (``summary``, JSON-ready, SI) and the per-cycle records.

    Attributes
    ----------
    summary : dict
        Tracking errors, currents, saturation, loss, and every setting of the run.
    t : ndarray (N,)
        Control instants (s).
    reference, actual, measured : ndarray (N, 6)
        Reference, true and measured (controller's) pose (m, rad; yaw continuous).
    wrench : ndarray (N, 6)
        Wrench the controller asked for (N, N m), feed-forward included.
    coils : ndarray (m,)
        Stator indices of the coils that carried current.
    currents, commands : ndarray (N, m)
        Amplifier current at each instant and the command issued then (A).
    status : ndarray (N,) of str
        Allocation status of each cycle ("ok", "saturated", "clipped", "infeasible").
    clamped : ndarray (N,) bool
        Cycles whose measured pose was outside the table and was clamped into it.
    """

    summary: dict
    t: np.ndarray
    reference: np.ndarray
    actual: np.ndarray
    measured: np.ndarray
    wrench: np.ndarray
    coils: np.ndarray
    currents: np.ndarray
    commands: np.ndarray
    status: np.ndarray
    clamped: np.ndarray

    @property
    def lost(self):
        """False, or a dict with the time (s) and the reason the mover was lost."""
        return self.summary["lost"]

    @property
    def error(self):
        """Tracking error actual - reference (N, 6), m and rad."""
        return self.actual - self.reference

    def to_json(self, indent=2):
        return json.dumps(self.summary, indent=indent)

    def write_csv(self, path):
        """Write the per-cycle log (SI units in the column names); returns the path."""
        from .report import write_csv
        return write_csv(self, path)

    def write_plots(self, outdir):
        """PNG plots: reference vs actual per axis, errors, coil currents; returns the paths."""
        from .report import write_plots
        return write_plots(self, outdir)


def _noise_vector(noise):
    if noise is None or (isinstance(noise, str) and noise == "none"):
        return np.zeros(6), "none"
    if isinstance(noise, str):
        if noise not in NOISE_PRESETS:
            raise InputError(f"noise = {noise!r}; expected 'none', one of {sorted(NOISE_PRESETS)} (thesis Table 5.3) "
                             "or 6 standard deviations (m, rad)")
        return np.array(NOISE_PRESETS[noise]), noise
    try:
        v = np.array(noise, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        v = None
    if v is None or v.shape != (6,) or not np.all(np.isfinite(v)) or np.any(v < 0):
        raise InputError(f"noise = {noise!r}; expected 6 standard deviations >= 0 (x, y, z in m; roll, pitch, "
                         "yaw in rad) or a preset name")
    return v, "user"


def _calibration(calibration, mover):
    """(mover, stator) the controller believes (``simulate(calibration=...)``), or (None, None)."""
    if calibration is None:
        return None, None
    if isinstance(calibration, (tuple, list)) and len(calibration) == 2:
        mv, st = get_mover(calibration[0]), get_stator(calibration[1])
    elif isinstance(calibration, (str, Path)) and Path(calibration).is_dir():
        d = Path(calibration)
        missing = [f for f in ("mover.toml", "stator.toml") if not (d / f).is_file()]
        if missing:
            raise InputError(f"calibration folder {str(d)!r} lacks {', '.join(missing)}; expected the output of "
                             "wrenchtab calibrate --out DIR")
        mv, st = get_mover(d / "mover.toml"), get_stator(d / "stator.toml")
    else:
        raise InputError(f"calibration = {calibration!r}; expected a folder written by wrenchtab calibrate or a "
                         "(mover, stator) pair")
    if mv.name != mover.name:
        raise InputError(f"the calibration is of the mover {mv.name!r}; the run flies {mover.name!r}")
    return mv, st


def _load_table(table):
    if table is None:
        return None
    from wrenchtab.runtime.table import Table, load
    if isinstance(table, Table):
        return table
    if isinstance(table, (str, Path)):
        return load(table)
    raise InputError(f"table = {table!r}; expected a table file path or a wrenchtab.Table")


def _check_reference(name, ref, t, mover, stator, tbl):
    """Stop before the run when the reference leaves the table (or the stator, or hits the coils)."""
    low = mover.lowest_points(ref)
    bad = np.flatnonzero(low <= 0.0)
    if bad.size:
        k = bad[0]
        raise PoseError(f"{name}: at t = {t[k]:.4g} s the reference puts the mover's lowest magnet point at "
                        f"z = {low[k]:.4g} m, at or below the coil top (z = 0); expected a trajectory above the coils")
    if tbl is not None:
        status = tbl.decouple_many(ref)["status"]
        bad = np.flatnonzero(status != 0)
        if bad.size:
            k = bad[0]
            try:
                tbl.decouple(ref[k])
            except PoseError as exc:
                raise type(exc)(f"{name}: the reference leaves the table at t = {t[k]:.4g} s: {exc}") from None
            raise OutOfTableError(f"{name}: the table cannot decouple the reference at t = {t[k]:.4g} s "
                                  f"(status {int(status[k])})")
        return
    xg, yg = stator.array_centers()
    for d, g in ((0, xg), (1, yg)):
        off = np.abs(ref[:, d][:, None] - g[None, :]).min(axis=1)
        bad = np.flatnonzero(off > 0.5 * stator.pitch)
        if bad.size:
            k = bad[0]
            raise OutOfTableError(f"{name}: at t = {t[k]:.4g} s the reference {AXES[d]} = {ref[k, d]:.4g} m is beyond "
                                  f"the outermost active array of stator {stator.name!r} (more than half a pitch, "
                                  f"{0.5 * stator.pitch:.4g} m, from every array centre)")


def _faults(faults, stator, duration):
    """[(coil, time)] from ``faults``: stator coil indices and times (s) within the run."""
    if faults is None:
        return []
    if isinstance(faults, dict):
        faults = list(faults.items())
    out = []
    for f in faults:
        try:
            coil, tf = f
        except (TypeError, ValueError):
            raise InputError(f"fault {f!r}; expected (coil, time): a stator coil index and the time (s) it fails") from None
        if isinstance(coil, bool) or not isinstance(coil, (int, np.integer)) or not 0 <= coil < stator.n_coils:
            raise InputError(f"fault coil = {coil!r}; expected a coil index of the {stator.name} stator "
                             f"(0 ... {stator.n_coils - 1})")
        tf = number(tf, f"fault time of coil {coil}", "s", minimum=0.0)
        if tf > duration:
            raise InputError(f"coil {coil} fails at t = {tf:g} s, after the run ends ({duration:g} s)")
        out.append((int(coil), tf))
    return out


def simulate(experiment=None, table=None, *, trajectory=None, mover=None, stator=None, decoupling="table",
             allocation="pinv", current_limit=None, amplifier=None, duration=None, params=None,
             gains=None, natural_frequency=6.0, damping_ratio=0.8, integral_ratio=INTEGRAL_RATIO,
             derivative_time_constant=None, kick_threshold=KICK_THRESHOLD, gravity_feedforward=1.0,
             delay=None, sample_rate=None, noise=None, seed=0, damping=None, substeps=DEFAULT_SUBSTEPS,
             table_edge="clamp", limits=None, model=None, faults=None, fault_aware=True, plant_tolerances=None,
             tolerance_seed=0, calibration=None, decouple_at="measured", progress=True):
    """Fly an experiment (or a user trajectory) in closed loop against the exact physics.

    Parameters
    ----------
    experiment : str, optional
        A name from ``wrenchtab.sim.EXPERIMENTS`` (``paper-four-yaw``, ...; see
        ``wrenchtab.sim.experiments``). Give this or ``trajectory``.
    table : str, path or Table, optional
        The lookup table under test. Required with ``decoupling="table"``; with "exact" it only
        bounds the trajectory (checked against its range) and fixes the stator.
    trajectory : str, path or Trajectory, optional
        A user trajectory (CSV file, see ``read_trajectory_csv``); needs ``mover``.
    mover : str or Mover, optional
        Defaults to the experiment's mover; must agree with it and with the table.
    stator : str or Stator, optional
        The plant's stator. Defaults to the table's, else the experiment's (``proto64`` for a
        trajectory). With a table it must be the table's stator, and may carry measured coil
        positions (``Stator.with_coil_positions``): the plant then has the coils where they are,
        the controller what the table believes.
    decoupling : {"table", "exact"}
        The controller's K: the table at the measured pose, or the direct model there (the
        plant's own physics, the best any table can do).
    allocation : {"pinv", "recalc", "optimal"}
        Current allocation under ``current_limit`` (``wrenchtab.allocate_currents``); default
        "pinv" (K+ w clipped, as the paper).
    current_limit : float, optional
        The controller's limit (A); default the experiment's (9 A), else the amplifier's.
    amplifier : Amplifier, optional
        Default ``Amplifier(experiment's limit: 9 A paper, 10 A thesis)``: 756 Hz lag, 73 V.
    duration : float, optional
        Simulated time (s); default the trajectory's length.
    params : dict, optional
        Experiment parameters (SI), e.g. {"z": 0.03635} for paper-single-translation.
    gains : None, "paper", "thesis", dict or Gains
        Default: designed from the mover's mass and inertia at ``natural_frequency`` (Hz, 6),
        ``damping_ratio`` (0.8) and ``integral_ratio`` (1/7) (``design_gains``).
    derivative_time_constant : float, optional
        T (s) of the derivative filter; default 2 ms (4 ms on the MagFloor), thesis 4.2.2.
    kick_threshold : array-like (6,)
        Derivative-kick threshold (m/s, rad/s), thesis Algorithm 4.1; default 0.1 m/s, 1 rad/s.
    gravity_feedforward : float
        Fraction of m g fed forward on Fz (default 1).
    delay : float, optional
        Measurement delay (s), rounded to the integration step; default the experiment's
        (0 for the paper, 7 ms for the thesis).
    sample_rate : float, optional
        Sensor sample rate (Hz; a divisor of the integration rate): the controller holds the
        newest sample taken at or before t - delay. Default: every control period (the thesis'
        cameras, 1000 Hz); its laser sensors report at 500 Hz (Section 6.3).
    decouple_at : {"measured", "predicted"}
        The pose the mover is decoupled at: the measured one (default, the thesis' controller) or the
        measured one advanced at its measured velocity over ``controller.prediction_lead`` (the delay,
        half a control period and the amplifiers' lag; needs a sample every control period).
    noise : None, str or array-like (6,)
        Measurement noise: standard deviations (m, rad) or a preset of thesis Table 5.3
        ("proto64-lasers", "proto64-cameras", "magfloor-cameras"); default the experiment's
        (none for the paper, MagFloor cameras for the thesis). ``seed`` seeds it (default 0).
    damping : array-like (6,), optional
        Linear damping (N s/m x3, N m s/rad x3) for the cover sheet's eddy currents; default the
        experiment's (none for the paper; for the thesis the MagFloor cover sheet,
        ``experiments.MAGFLOOR_SHEET``: 70 N s/m on x and y, 140 on z, ~1.1 N m s/rad on each angle).
    substeps : int
        RK4 steps per 1 ms control period (default 2: h = 0.5 ms).
    table_edge : {"clamp", "lose"}
        When the measured pose leaves the table: clamp it into the table and count the cycle
        (default), or declare the mover lost.
    limits : dict, optional
        Loss limits on the tracking error, merged into ``LOSS_LIMITS`` (xy, z in m; tilt, yaw
        in rad).
    model : FieldModel, optional
        The plant's (and exact decoupling's) field model; default exact discs, (6, 4, 6).
    plant_tolerances : str, dict, path or Tolerances, optional
        Fly a machine as built instead of the nominal one: the plant's magnets, coil positions and
        coil gains drawn from these tolerances (``wrenchtab.physics.tolerances``: presets
        "typical", "thesis-coil-heights", "typical+thesis"; seeded by ``tolerance_seed``), while the
        controller keeps the nominal table (and, with ``decoupling="exact"``, the nominal model).
    calibration : path or (mover, stator), optional
        What the controller knows of the machine when it is not the nominal description: a folder
        holding the ``mover.toml`` and ``stator.toml`` that ``wrenchtab calibrate`` wrote, or the
        two descriptions. The table must then be built from that mover (``calibrate
        --table-spec``), and gets that stator's coil positions and gains (``Table.set_machine``,
        handed back as it came when the run ends); exact decoupling uses that model. The plant
        stays ``mover`` (perturbed by ``plant_tolerances``).
    faults : iterable of (coil, time), optional
        Coils that fail mid-flight: from ``time`` (s) on, stator coil ``coil`` carries no current
        (an open amplifier or winding). Default none.
    fault_aware : bool
        True (default): the controller learns of each fault at its time and drops the coil from
        the allocation (``Table.set_disabled_coils``; the exact decoupling drops its column);
        False: it keeps allocating current to the dead coil. A ``Table`` passed in gets its own
        disabled coils back when the run ends.
    progress : bool or callable
        True (default): progress on standard error (a bar on a terminal, a line per 10 % in a
        log); False: silent; a callable: ``progress(done, total)`` in control cycles.

    Returns
    -------
    SimulationResult

    Raises
    ------
    InputError, TableError, PoseError, OutOfTableError
        Before the run starts: unknown experiment, bad options, a table for another mover or
        stator, or a trajectory that leaves the table's range.
    """
    wall0 = time.perf_counter()
    # ---- what to fly ---------------------------------------------------------------------------
    if (experiment is None) == (trajectory is None):
        raise InputError("give an experiment name or a trajectory (one of them)")
    exp = get_experiment(experiment) if experiment is not None else None
    if exp is None and params:
        raise InputError("params are experiment parameters; a trajectory file takes none")
    if decoupling not in ("table", "exact"):
        raise InputError(f"decoupling = {decoupling!r}; expected 'table' or 'exact'")
    if allocation not in METHODS:
        raise InputError(f"allocation = {allocation!r}; expected one of {list(METHODS)}")
    if table_edge not in TABLE_EDGE:
        raise InputError(f"table_edge = {table_edge!r}; expected one of {list(TABLE_EDGE)}")
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise InputError(f"substeps = {substeps!r}; expected an integer >= 1 (RK4 steps per control period)")
    substeps = int(substeps)
    if mover is None and exp is None:
        raise InputError("a trajectory needs the mover it flies (mover=...)")
    mv = get_mover(mover if mover is not None else exp.mover)
    if exp is not None and mv.name != exp.mover:
        raise InputError(f"experiment {exp.name!r} flies the {exp.mover!r} mover; got mover {mv.name!r}")
    name = exp.name if exp is not None else "trajectory"
    if exp is not None:
        traj = exp.trajectory(**(params or {}))
    elif isinstance(trajectory, Trajectory):
        traj = trajectory
    else:
        traj = read_trajectory_csv(trajectory)

    # ---- the table and the stator ----------------------------------------------------------------
    if exp is not None and exp.needs_table and table is None:
        raise TableError(f"experiment {exp.name!r} needs a lookup table of the {exp.mover!r} mover on the "
                         f"{exp.stator!r} stator (none is given), and a fast {exp.mover} field model for the plant "
                         "(the direct model costs ~2 s per pose today); build one and pass --table")
    if decoupling == "table" and table is None:
        raise TableError("decoupling = 'table' needs a table (--table PATH); or use decoupling = 'exact'")
    tbl = _load_table(table)
    cal_mv, cal_st = _calibration(calibration, mv)
    if tbl is not None:
        known = cal_mv if cal_mv is not None else mv      # the mover the controller's table must describe
        if tbl.mover.describe() != known.describe():
            raise TableError(f"table {tbl.path!r} is for the mover {tbl.mover.name!r}"
                             + (" (with other parameters)" if tbl.mover.name == mv.name else "")
                             + f"; {name} flies {mv.name!r}: expected a table built for "
                             + (f"the calibrated {mv.name!r} (calibrate --table-spec)" if cal_mv is not None
                                else f"{mv.name!r}"))
        st = tbl.stator
        if exp is not None and st.name != exp.stator:
            raise TableError(f"table {tbl.path!r} is for the stator {st.name!r}; {name} runs on {exp.stator!r}")
        if stator is not None:  # the plant's stator, e.g. with measured coil positions
            given = get_stator(stator)
            if (given.name, given.n_columns, given.n_rows, given.pitch) != (st.name, st.n_columns, st.n_rows, st.pitch):
                raise TableError(f"table {tbl.path!r} is for the stator {st.name!r}; got stator {given.name!r}")
            st = given
    else:
        st = get_stator(stator if stator is not None else (exp.stator if exp is not None else "proto64"))

    # ---- plant, controller and their defaults ------------------------------------------------------
    if amplifier is None:
        amplifier = Amplifier(exp.amplifier_limit if exp is not None else 9.0)
    elif not isinstance(amplifier, Amplifier):
        raise InputError(f"amplifier = {amplifier!r}; expected a wrenchtab.sim.Amplifier")
    limit = number(current_limit if current_limit is not None else
                    (exp.controller_limit if exp is not None else amplifier.current_limit),
                    "current limit", "A", minimum=0.0, strict=True)
    delay = number(delay if delay is not None else (exp.delay if exp is not None else 0.0), "delay", "s", minimum=0.0)
    sigma, noise_name = _noise_vector(noise if noise is not None else (exp.noise if exp is not None else None))
    damp = damping_vector(damping if damping is not None else (exp.damping if exp is not None else (0.0,) * 6))
    ff_frac = number(gravity_feedforward, "gravity feed-forward", "(fraction of m g)", minimum=0.0)
    Ts = 1.0 / CONTROL_RATE
    duration = number(duration if duration is not None else traj.duration, "duration", "s", minimum=0.0, strict=True)
    n_ticks = int(round(duration / Ts))
    if n_ticks < 1:
        raise InputError(f"duration = {duration} s is shorter than one control period ({Ts} s)")
    h = Ts / substeps
    dsteps = int(round(delay / h))
    hold = 1
    if sample_rate is not None:
        rate = number(sample_rate, "sensor sample rate", "Hz", minimum=0.0, strict=True)
        hold = int(round(1.0 / (rate * h)))
        if hold < 1 or abs(hold * h * rate - 1.0) > 1e-9:
            raise InputError(f"sensor sample rate = {rate:g} Hz; expected a divisor of the integration rate "
                             f"{1.0 / h:g} Hz (e.g. {CONTROL_RATE:g} or {CONTROL_RATE / 2:g} Hz)")
    if decouple_at not in DECOUPLE_POSES:
        raise InputError(f"decouple_at = {decouple_at!r}; expected one of {list(DECOUPLE_POSES)}")
    lead = prediction_lead(dsteps * h, Ts, amplifier.tau)
    if decouple_at == "predicted" and hold > substeps:
        raise InputError(f"decouple_at = 'predicted' with a sensor sample rate of {1.0 / (hold * h):g} Hz; the "
                         f"prediction needs a sample every control period ({CONTROL_RATE:g} Hz)")
    T_d = derivative_time_constant if derivative_time_constant is not None else derivative_time_constant_for(st)
    T_d = number(T_d, "derivative time constant", "s", minimum=0.0)
    g = resolve_gains(gains, mv, st, natural_frequency=natural_frequency, damping_ratio=damping_ratio,
                      integral_ratio=integral_ratio)
    lim = dict(LOSS_LIMITS)
    if limits:
        bad = set(limits) - set(LOSS_LIMITS)
        if bad:
            raise InputError(f"limits has unknown keys {sorted(bad)}; expected some of {sorted(LOSS_LIMITS)}")
        lim.update({k: number(v, f"limit {k}", "m or rad", minimum=0.0, strict=True) for k, v in limits.items()})
    axes_on = controlled_axes(mv)
    rows = tuple(int(r) for r in mv.row_indices)
    fault_list = _faults(faults, st, duration)

    t = np.arange(n_ticks + 1) * Ts
    ref = traj(t)
    if not axes_on[5]:
        ref[:, 5] = 0.0   # a free yaw is not commanded
    _check_reference(name, ref, t, mv, st, tbl)

    built = None
    if plant_tolerances is not None:
        from wrenchtab.physics.tolerances import perturb
        built = perturb(mv, st, plant_tolerances, tolerance_seed)
        plant = Plant(built.mover, built.stator, amplifier, damp, model)
        nominal = None
    else:
        plant = nominal = Plant(mv, st, amplifier, damp, model)
    if decoupling == "exact" and (nominal is None or cal_mv is not None):
        # what an exact-decoupling controller knows: the nominal machine, or the calibrated one
        nominal = Plant(cal_mv if cal_mv is not None else mv, cal_st if cal_st is not None else st, amplifier, damp,
                        model)
    ff = np.zeros(6)
    ff[2] = ff_frac * mv.mass * G
    pid = PIDController(g, Ts, T_d, kick_threshold, ff)
    rng = np.random.default_rng(seed)
    body = plant.body

    # ---- the loop --------------------------------------------------------------------------------
    N = n_ticks
    n_coils = st.n_coils
    coil_table = tbl is not None and tbl.kind == "coil"
    rec_act = np.zeros((N, 6))
    rec_meas = np.zeros((N, 6))
    rec_w = np.zeros((N, 6))
    rec_i = np.zeros((N, n_coils))
    rec_c = np.zeros((N, n_coils))
    rec_status = np.empty(N, dtype=object)
    rec_clamped = np.zeros(N, dtype=bool)
    rec_array = np.zeros(N, dtype=np.int64)  # first (top-left) coil of the active array
    hist = np.zeros((N * substeps + 1, 6))
    y = body.state(ref[0])
    hist[0] = body.pose(y)
    i_now = np.zeros(n_coils)
    meas_unwrap = YawUnwrapper()
    true_unwrap = YawUnwrapper()
    lost = False
    clamp_first = None
    controller_k = 0
    n = N  # control cycles completed and recorded
    pose = np.empty(6)
    bar = reporter(progress, f"simulate {name}", "cycle", total=N)
    dead = np.zeros(n_coils, dtype=bool)  # coils failed so far
    fault_tick = {}
    for coil, tf in fault_list:  # a fault acts from the first control instant at or after its time
        fault_tick.setdefault(int(math.ceil(tf / Ts - 1e-9)), []).append(coil)
    disabled_before = tbl.disabled_coils if tbl is not None else ()
    stator_before = tbl.stator if tbl is not None else None
    if tbl is not None and cal_st is not None:
        tbl.set_machine(cal_st)
    try:
        for k in range(N):
            if k in fault_tick:  # coils fail: no current from now on; the controller is told (or not)
                dead[fault_tick[k]] = True
                i_now[dead] = 0.0
                if fault_aware and tbl is not None:
                    tbl.set_disabled_coils(sorted(set(disabled_before) | set(np.flatnonzero(dead).tolist())))
            body.pose(y, pose)
            act = pose.copy()
            act[5] = true_unwrap(pose[5])
            rec_act[k] = act
            if k > 0:  # loss by tracking error (checked at the control instants)
                e = act - ref[k]
                why = None
                if max(abs(e[0]), abs(e[1])) > lim["xy"]:
                    a = 0 if abs(e[0]) >= abs(e[1]) else 1
                    why = f"|{AXES[a]} - {AXES[a]}_ref| = {abs(e[a]) * 1e3:.4g} mm > {lim['xy'] * 1e3:g} mm"
                elif abs(e[2]) > lim["z"]:
                    why = f"|z - z_ref| = {abs(e[2]) * 1e3:.4g} mm > {lim['z'] * 1e3:g} mm"
                elif max(abs(e[3]), abs(e[4])) > lim["tilt"]:
                    a = 3 if abs(e[3]) >= abs(e[4]) else 4
                    why = (f"|{AXES[a]} - {AXES[a]}_ref| = {math.degrees(abs(e[a])):.4g} deg > "
                           f"{math.degrees(lim['tilt']):g} deg")
                elif axes_on[5] and abs(e[5]) > lim["yaw"]:
                    why = f"|yaw - yaw_ref| = {math.degrees(abs(e[5])):.4g} deg > {math.degrees(lim['yaw']):g} deg"
                if why:
                    lost = {"time_s": float(t[k]), "reason": f"tracking error beyond the shut-off limit: {why}"}
                    n = k
                    break
            # measurement
            m = hist[max(k * substeps - dsteps, 0) // hold * hold].copy()
            if noise_name != "none":
                m += sigma * rng.standard_normal(6)
            m[5] = meas_unwrap(m[5])
            rec_meas[k] = m
            # control and decoupling
            w = pid(ref[k], m)
            rec_w[k] = w
            mk = m if decouple_at == "measured" else predicted_poses(rec_meas, k, lead, Ts)
            try:
                if decoupling == "exact":
                    if coil_table:  # the table's rule (the rotating square), with the plant's own K
                        coils = tbl.decouple(mk, clamp=True).coils
                        coils = coils[coils >= 0]
                    else:
                        coils = st.active_coils_at(mk)
                    if fault_aware and dead.any():
                        coils = coils[~dead[coils]]
                    K = nominal.K(mk, coils)
                    controller_k += 1
                else:
                    try:
                        d = tbl.decouple(mk)
                    except OutOfTableError as exc:
                        if table_edge == "lose":
                            raise
                        d = tbl.decouple(mk, clamp=True)
                        rec_clamped[k] = True
                        if clamp_first is None:
                            clamp_first = {"time_s": float(t[k]), "reason": str(exc)}
                    coils, K = d.coils, d.K
                    if coil_table:  # a coil table's empty slots (coil -1, zero columns) carry no current
                        used = coils >= 0
                        coils, K = coils[used], K[:, used]
                alloc = allocate_currents(K, w, rows, limit, allocation)
            except PoseError as exc:
                lost = {"time_s": float(t[k]), "reason": f"the controller cannot decouple the measured pose: {exc}"}
                n = k
                break
            rec_array[k] = coils[0]
            cmd = np.zeros(n_coils)
            cmd[coils] = alloc.currents
            cmd[dead] = 0.0  # a failed coil's amplifier drives nothing, whatever it is told
            rec_c[k] = np.clip(cmd, -amplifier.current_limit, amplifier.current_limit)
            rec_status[k] = alloc.status
            if k == 0:
                i_now[:] = rec_c[0]
            rec_i[k] = i_now
            # plant
            S = np.union1d(coils, np.flatnonzero(i_now))
            try:
                states, i_end = plant.advance(y, i_now[S], cmd[S], S, Ts, substeps)
            except PoseError as exc:  # the plant's model cannot serve the mover's pose: it left the model's range
                lost = {"time_s": float(t[k]), "reason": f"the plant's field model cannot serve the mover's pose: {exc}"}
                n = k + 1
                break
            i_now[:] = 0.0
            i_now[S] = np.where(np.abs(i_end) < CURRENT_CUTOFF, 0.0, i_end)
            poses = np.array([body.pose(s) for s in states])
            hist[k * substeps + 1:(k + 1) * substeps + 1] = poses
            gaps = mv.lowest_points(poses)
            if np.any(gaps <= 0.0):
                j = int(np.argmax(gaps <= 0.0))
                g0 = float(mv.lowest_points(hist[k * substeps][None])[0]) if j == 0 else float(gaps[j - 1])
                frac = g0 / (g0 - gaps[j]) if g0 > gaps[j] else 1.0
                t_hit = t[k] + (j + frac) * h
                lost = {"time_s": float(t_hit), "reason": (
                    f"the mover touched the coils: its lowest magnet point reached the coil top (z = 0) at "
                    f"t = {t_hit:.4g} s (mover origin at z = {poses[j, 2] * 1e3:.4g} mm)")}
                n = k + 1
                break
            y = states[-1]
            if (k + 1) % 20 == 0:
                bar.update(20)
    finally:
        if tbl is not None and fault_list and fault_aware:
            tbl.set_disabled_coils(disabled_before)
        if tbl is not None and cal_st is not None:
            tbl.set_machine(stator_before)
    bar.update(n - bar.n if bar.n is not None else 0)
    bar.close()

    used = np.flatnonzero(np.any(rec_c[:n] != 0, axis=0) | np.any(rec_i[:n] != 0, axis=0))
    result = SimulationResult(
        summary={}, t=t[:n], reference=ref[:n], actual=rec_act[:n], measured=rec_meas[:n], wrench=rec_w[:n],
        coils=used, currents=rec_i[:n][:, used], commands=rec_c[:n][:, used],
        status=rec_status[:n].astype(str), clamped=rec_clamped[:n])
    from .report import summarize
    result.summary = summarize(result, {
        "experiment": name,
        "description": traj.description,
        "source": exp.source if exp is not None else "user trajectory",
        "trajectory": traj.describe(),
        "params": {**(exp.params if exp is not None else {}), **(params or {})},
        "mover": mv.name,
        "stator": st.name,
        "table": tbl.path if tbl is not None else None,
        "decoupling": decoupling,
        "allocation": allocation,
        "controller_current_limit_A": limit,
        "requested_duration_s": duration,
        "control_rate_Hz": CONTROL_RATE,
        "integrator": {"method": "classic Runge-Kutta 4 (quaternion attitude), currents in closed form",
                       "step_s": h, "substeps": substeps},
        "plant": {"amplifier": amplifier.describe(), "damping": damp.tolist(),
                  "tolerances": None if built is None else {**built.tolerances.describe(), "seed": built.seed},
                  "damping_units": "N s/m (x, y, z), N m s/rad (roll, pitch, yaw)",
                  "delay_s": dsteps * h, "requested_delay_s": delay, "decoupled_at": decouple_at,
                  "sample_rate_Hz": 1.0 / (hold * h), "noise": noise_name,
                  "noise_std": sigma.tolist(), "noise_seed": seed, "gravity_m_s2": G,
                  "field_model": plant.wm.model.describe()},
        "controller": {"calibration": None if cal_mv is None else {"mover": cal_mv.name, "source": str(calibration)
                                                                   if not isinstance(calibration, tuple) else "given"},
                       "gains": g.describe(), "derivative_time_constant_s": T_d,
                       "kick_threshold": list(map(float, kick_threshold)), "gravity_feedforward_N": float(ff[2]),
                       "table_edge": table_edge, "derivative_kicks_removed": pid.kicks},
        "loss_limits": lim,
        "lost": lost,
        "faults": [{"coil": c, "time_s": tf} for c, tf in fault_list],
        "fault_aware": bool(fault_aware),
        "table_edge_first": clamp_first,
        "active_array_changes": int(np.count_nonzero(np.diff(rec_array[:n]))) if n > 1 else 0,
        "K_true_evaluations": {"plant": plant.k_evaluations - controller_k, "controller": controller_k},
        "wall_time_s": time.perf_counter() - wall0,
    }, amplifier.current_limit, axes_on)
    return result
