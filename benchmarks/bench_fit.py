"""Calibration (``wrenchtab calibrate``) on machines as built: how much closer to the machine the
fitted description is than the nominal one, and what the closed loop gains from it.

Truth: ``perturb(four_disc, proto64, "typical+thesis", seed)`` (magnets: remanence 1 %, centre
0.1 mm; coils: x, y 0.2 mm, height 0.5 mm plus the thesis' uniform +-2 mm, gain 1 %). The fits
start from the nominal description and fit every default group (remanence, magnet offset, coil
position, coil gain) of the coils the records drive.

Metric: per random pose of the operating range (x, y in +-0.12 m, z 18-28 mm, roll and pitch
+-0.08 rad, yaw any), ||K_description - K_machine||_F / ||K_machine||_F over the active coils,
K per ampere commanded (coil gains included); median over 200 poses, for the nominal and the
calibrated description, and their ratio.

1. Load cell: N records (random pose, one random active coil, a random current in +-6 A), noise
   0.01 N on each force and 0.5 mN m on each torque (Gaussian, seeded); N = 600 for seeds 0-2 and
   N = 150 / 300 / 1000 for seed 0. The rms error of the driven coils' heights is shown before and
   after. The Halbach mover on the MagFloor the same way, 1500 records over x, y in +-0.2 m at
   18.5-20 mm, fitting the coil groups only (coil position and gain) on a machine with coil
   tolerances only (x, y 0.2 mm, height 0.5 mm plus the thesis' +-2 mm, gain 1 %): a Halbach array
   with perturbed magnets needs field maps over its whole extent (an hour's build here), so its
   magnets stay nominal; K is compared at poses within +-0.1 m, whose active coils the records drove.
2. Flight log: ``calibration-four`` (60 s: hover at a 4 x 4 grid of stops, a yaw turn, a 5 mm
   rise and a +-4 deg roll at each, slow moves between) flown on the seed's machine with the
   nominal table, its log fitted (100 ms smoothing, a record every 50 ms). The flights are cached
   in out/calibration/ (each takes ~15 min here).
3. Closed loop: ``paper-four-translation`` on the seed's machine with the controller's table (a)
   nominal, (b) rebuilt from the flight-log calibration (its mover; its coil positions and gains
   applied), (c) perfect knowledge (a table of the machine's own mover, its coil positions and
   gains applied): max tracking error per axis and mean |current| per active coil in the start hold.

``calibrate-halbach``: the Halbach mover on a MagFloor with coil tolerances and the magnets'
remanence (1 %) and magnetisation direction (1 deg rms) scattered (machine seed 1): the flight log
of ``calibration-magfloor`` (34.1 s with the thesis' cameras, latency and cover-sheet damping;
cached in out/calibration/, ~1.5 h of simulation) fitted for coil position, coil gain and damping;
and the closed loop ``thesis-step-x`` on a machine with coil tolerances (seed 0) with the nominal,
load-cell-calibrated and true stator. ``calibrate-parameters``: the magnet-tilt and floor-height
groups on load-cell records (``run_parameters``).
"""
from dataclasses import replace
from pathlib import Path
import sys
import tempfile

import numpy as np

from wrenchtab.physics.presets import get_mover, get_stator
from wrenchtab.physics.tolerances import perturb
from wrenchtab.physics.wrench_model import WrenchModel

REPO = Path(__file__).resolve().parent.parent
FLIGHTS = REPO / "out" / "calibration"
PRESET = "typical+thesis"
NOISE = np.array([0.01] * 3 + [5e-4] * 3)
AXES = ("x", "y", "z", "roll", "pitch", "yaw")


def _log(msg):
    print(msg, file=sys.stderr, flush=True)


def _poses(rng, n, half=0.12):
    return np.column_stack([rng.uniform(-half, half, n), rng.uniform(-half, half, n), rng.uniform(0.018, 0.028, n),
                            rng.uniform(-0.08, 0.08, (n, 2)), rng.uniform(-np.pi, np.pi, n)])


def k_errors(truth, descriptions, poses):
    """Median relative Frobenius error of each (mover, stator) in ``descriptions`` against ``truth``."""
    wt = WrenchModel(truth.mover, truth.stator)
    models = [WrenchModel(m, s) for m, s in descriptions]
    err = np.zeros((len(poses), len(models)))
    for k, p in enumerate(poses):
        Kt, c = wt.wrench_matrix(p, return_coils=True)
        for j, wm in enumerate(models):
            err[k, j] = np.linalg.norm(wm.wrench_matrix(p, coils=c) - Kt) / np.linalg.norm(Kt)
    return np.median(err, axis=0)


def load_cell_records(truth, n, seed):
    from wrenchtab.calibrate import Observations
    rng = np.random.default_rng(1000 + seed)
    wm = WrenchModel(truth.mover, truth.stator)
    poses = _poses(rng, n)
    coils, W, cur = np.empty(n, dtype=np.int64), np.empty((n, 6)), rng.uniform(-6, 6, n)
    for k in range(n):
        K, c = wm.wrench_matrix(poses[k], return_coils=True)
        j = rng.integers(len(c))
        coils[k], W[k] = c[j], K[:, j] * cur[k]
    W += rng.standard_normal(W.shape) * NOISE
    return Observations(poses, coils[:, None], cur[:, None], W, np.full(n, "load-cell", dtype=object),
                        np.full(n, "synthetic", dtype=object))


HALBACH_TOLERANCES = dict(coil_xy=2e-4, coil_z=5e-4, coil_z_uniform=2e-3, coil_gain=0.01)
# with the magnets' remanence (1 %) and magnetisation direction (1 deg rms) scattered as well: their
# field maps keep the vertex lattice (a few minutes' build); magnet offsets would break it (an hour)
HALBACH_MAGNET_TOLERANCES = dict(HALBACH_TOLERANCES, remanence=0.01, magnet_tilt=float(np.radians(1.0) / np.sqrt(2.0)))


def halbach_case(n, seed, n_poses, half=0.2, with_fit=False):
    """Load-cell fit of the coil groups for the Halbach mover on the MagFloor (the field maps serve
    the fit; the magnets stay nominal: a perturbed Halbach array would need maps over its whole
    extent). Returns a result row (and, ``with_fit``, the Calibration and the machine)."""
    from wrenchtab.calibrate import Observations, calibrate
    from wrenchtab.physics.tolerances import Tolerances
    mv, st = get_mover("halbach"), get_stator("magfloor")
    truth = perturb(mv, st, Tolerances(**HALBACH_TOLERANCES), seed)
    rng = np.random.default_rng(2000 + seed)
    wt = WrenchModel(truth.mover, truth.stator)

    def poses(k, h):
        return np.column_stack([rng.uniform(-h, h, k), rng.uniform(-h, h, k), rng.uniform(0.0185, 0.0200, k),
                                rng.uniform(-0.002, 0.002, (k, 2)), rng.uniform(-np.pi, np.pi, k)])
    P = poses(n, half)
    Ks, sets = wt.wrench_matrix(P, return_coils=True)
    pick = np.array([rng.choice(np.flatnonzero(c >= 0)) for c in sets])
    coils = sets[np.arange(n), pick]
    cur = rng.uniform(-6, 6, n)
    W = Ks[np.arange(n), :, pick] * cur[:, None] + rng.standard_normal((n, 6)) * NOISE
    obs = Observations(P, coils[:, None], cur[:, None], W, np.full(n, "load-cell", dtype=object),
                       np.full(n, "synthetic", dtype=object))
    cal = calibrate(mv, st, obs, ("coil-position", "coil-gain"))
    test = poses(n_poses, half - 0.1)            # poses whose active coils the records drove
    wn, wc = WrenchModel(mv, st), WrenchModel(cal.mover, cal.stator)
    Kt, c = wt.wrench_matrix(test, return_coils=True)
    e = []
    for k in range(n_poses):
        use = c[k] >= 0
        kt = Kt[k][:, use]
        e.append([np.linalg.norm(wm.wrench_matrix(test[k], coils=c[k][use]) - kt) / np.linalg.norm(kt)
                  for wm in (wn, wc)])
    e_nom, e_cal = np.median(np.array(e), axis=0)
    used = obs.used_coils
    row = [f"Halbach on MagFloor, load cell, {n} records", seed, cal.report["n_free"], f"{e_nom:.3g}", f"{e_cal:.3g}",
           f"{e_nom / e_cal:.1f}", f"{_height_rms(st, truth, used) * 1e3:.3f} -> "
           f"{_height_rms(cal.stator, truth, used) * 1e3:.3f}", f"{cal.report['elapsed_s']:.0f}"]
    return (row, cal, truth) if with_fit else row


def halbach_flight_log(seed, table, magnets=False):
    """The calibration-magfloor log of the seed's machine (coil tolerances, and with ``magnets`` the
    magnets' too; flown once, then cached)."""
    from wrenchtab.physics.tolerances import Tolerances
    from wrenchtab.sim import simulate
    FLIGHTS.mkdir(parents=True, exist_ok=True)
    path = FLIGHTS / f"calibration-magfloor_halbach-{'magnets-' if magnets else ''}coils_seed{seed}.csv"
    if not path.exists():
        _log(f"calibrate-halbach: flying calibration-magfloor on machine seed {seed} (~1 h) ...")
        tol = HALBACH_MAGNET_TOLERANCES if magnets else HALBACH_TOLERANCES
        r = simulate("calibration-magfloor", table=str(table), plant_tolerances=Tolerances(**tol),
                     tolerance_seed=seed, progress=False)
        if r.lost:
            raise SystemExit(f"the calibration flight of seed {seed} lost the mover: {r.lost}")
        r.write_csv(str(path) + ".partial")
        Path(str(path) + ".partial").rename(path)
    return path


def halbach_flight_case(seed, table, magnets=False, n_poses=60):
    """Flight-log fit (coil position, gain and the cover sheet's damping) of the Halbach mover on the
    MagFloor (a record every 100 ms); K compared at poses over the flown stops, on the active coils the
    flight drove. With
    ``magnets`` the machine's magnets are scattered too (not fitted: the fit serves the mover from
    its field maps as one part)."""
    from wrenchtab.calibrate import calibrate, read_flight_log
    from wrenchtab.physics.tolerances import Tolerances
    mv, st = get_mover("halbach"), get_stator("magfloor")
    truth = perturb(mv, st, Tolerances(**(HALBACH_MAGNET_TOLERANCES if magnets else HALBACH_TOLERANCES)), seed)
    obs = read_flight_log(halbach_flight_log(seed, table, magnets), mv, st, stride=0.1)   # 36 coils a record
    _log(f"calibrate-halbach: flight log, seed {seed}, {len(obs)} records ...")
    cal = calibrate(mv, st, obs, ("coil-position", "coil-gain", "damping"), progress=_log)
    (e_nom, e_cal), share = flight_k_errors(truth, [(mv, st), (cal.mover, cal.stator)], set(obs.used_coils.tolist()),
                                            _flight_test_poses(seed, n_poses))
    used = obs.used_coils
    d = cal.report["damping"]
    what = "coils and magnets" if magnets else "coils"
    row = [f"Halbach on MagFloor ({what} as built), flight log, 34.1 s ({len(obs)} records)", seed,
           cal.report["n_free"],
           f"{e_nom:.3g}", f"{e_cal:.3g}", f"{e_nom / e_cal:.1f}",
           f"{_height_rms(st, truth, used) * 1e3:.3f} -> {_height_rms(cal.stator, truth, used) * 1e3:.3f}",
           f"{cal.report['elapsed_s']:.0f}"]
    note = (f"seed {seed}: {len(used)} coils driven, {share * 100:.0f} % of the test poses' active coils; "
            f"damping fitted x, y, z = {d['x_N_s_per_m']:.1f}, {d['y_N_s_per_m']:.1f}, {d['z_N_s_per_m']:.1f} N s/m "
            f"(plant: 70, 70, 140.3); not fitted: {len(cal.report['not_fitted'])}")
    return row, note, cal, truth


def _flight_test_poses(seed, n_poses):
    """Poses over the calibration-magfloor stops (+-76 mm, the thesis' heights, +-0.5 deg tilts, any yaw)."""
    rng = np.random.default_rng(3000 + seed)
    return np.column_stack([rng.uniform(-0.076, 0.076, (n_poses, 2)), rng.uniform(0.0185, 0.0200, n_poses),
                            rng.uniform(-0.009, 0.009, (n_poses, 2)), rng.uniform(-np.pi, np.pi, n_poses)])


def flight_k_errors(truth, descriptions, driven, test):
    """Median relative Frobenius error of K against the machine ``truth`` for each (mover, stator) of
    ``descriptions`` at the poses ``test``, on the active coils among ``driven``."""
    wt = WrenchModel(truth.mover, truth.stator)
    models = [WrenchModel(m, s) for m, s in descriptions]
    Kt, c = wt.wrench_matrix(test, return_coils=True)
    e, share = [], []
    for k in range(len(test)):
        use = np.array([j >= 0 and int(j) in driven for j in c[k]])
        share.append(use.sum() / max(1, (c[k] >= 0).sum()))
        kt = Kt[k][:, use]
        e.append([np.linalg.norm(wm.wrench_matrix(test[k], coils=c[k][use]) - kt) / np.linalg.norm(kt)
                  for wm in models])
    return np.median(np.array(e), axis=0), float(np.mean(share))


def halbach_flight_ceiling(seed=1, n_poses=60):
    """What a fit of the coils alone can reach on the magnet-scattered machine ``seed``: K's error
    (the flight case's poses and coils) with parts of the stator as built and the magnets nominal."""
    from wrenchtab.physics.tolerances import Tolerances
    mv, st = get_mover("halbach"), get_stator("magfloor")
    truth = perturb(mv, st, Tolerances(**HALBACH_MAGNET_TOLERANCES), seed)
    driven = set(_flight_driven(seed).tolist())
    c0, ct = st.coil_centers(), truth.stator.coil_centers()
    cz = c0.copy()
    cz[:, 2] = ct[:, 2]
    heights = st.with_coil_positions(cz)
    parts = [("nominal", st), ("coil heights as built", heights),
             ("coil heights and gains as built", heights.with_coil_gains(truth.stator.gains())),
             ("coil positions as built", st.with_coil_positions(ct)), ("coils as built", truth.stator)]
    err, _ = flight_k_errors(truth, [(mv, s) for _, s in parts], driven, _flight_test_poses(seed, n_poses))
    return [[name, f"{100 * e:.2f} %", f"{err[0] / e:.1f}"] for (name, _), e in zip(parts, err)]


def _flight_driven(seed):
    from wrenchtab.calibrate import read_flight_log
    obs = read_flight_log(halbach_flight_log(seed, REPO / "tables" / "halbach.h5", True), get_mover("halbach"),
                          get_stator("magfloor"), stride=0.1)
    return obs.used_coils


def halbach_step_row(what, known, hb, tolerances=None, seed=0):
    """thesis-step-x on the machine ``seed`` of ``tolerances`` (default the coil tolerances) with the
    controller's table ``hb`` and the stator it is told (``known``: (mover, stator), None for the
    nominal one): a result row."""
    from wrenchtab.physics.tolerances import Tolerances
    from wrenchtab.sim import simulate
    _log(f"calibrate-halbach: thesis-step-x, {what} ...")
    r = simulate("thesis-step-x", table=str(hb), plant_tolerances=Tolerances(**(tolerances or HALBACH_TOLERANCES)),
                 tolerance_seed=seed, calibration=known, noise="none", progress=False)
    s = r.summary
    hold = r.currents[100:200]
    hover = float(np.abs(hold).sum(axis=1).mean() / max(1, np.count_nonzero(hold[0])))
    tail = r.error[600:]       # the step's last 0.4 s, settled
    return ([what, "lost at %.3f s" % s["lost"]["time_s"] if s["lost"] else "no"]
            + [f"{s['tracking_error'][a]['max'] * (1e3 if a in ('x', 'y', 'z') else 180 / np.pi):.3g}" for a in AXES]
            + [f"{np.abs(tail[:, 2]).max() * 1e3:.3g}", f"{hover:.4f}"])


def run_halbach_flight(quick=False):
    """The Halbach flight-log calibration (calibration-magfloor on machine seed 1, coil and magnet
    tolerances) and thesis-step-x on that machine with the controller told (a) the nominal stator,
    (b) the flight-log calibration's, (c) the machine's coils as built (its magnets' scatter stays
    unknown to every row: the shipped table is of the nominal mover)."""
    hb = REPO / "tables" / "halbach.h5"
    title = "calibrate-halbach-flight: the Halbach mover calibrated from its own flight log"
    if quick or not hb.exists():
        return {"title": title, "header": ["note"],
                "rows": [["skipped: needs tables/halbach.h5 (wrenchtab build --mover halbach) and a full run"]]}
    from .common import table as md
    frow, fnote, cal, truth = halbach_flight_case(1, hb, magnets=True)
    mv = get_mover("halbach")
    rows = [halbach_step_row(what, known, hb, HALBACH_MAGNET_TOLERANCES, 1)
            for what, known in (("nominal stator", None), ("calibrated (flight log)", (mv, cal.stator)),
                                ("coils as built", (mv, truth.stator)))]
    fit = md([frow], ["records", "machine seed", "parameters", "nominal K error (median)", "calibrated K error (median)",
                      "ratio", "coil height rms error (mm)", "fit s"])
    fit += ("\n\nWhat a fit of the coils alone can reach on this machine (the magnets stay nominal; the same poses "
            "and coils):\n\n" + md(halbach_flight_ceiling(1), ["stator told", "K error (median)", "nominal / this"]))
    return {"title": title + " (thesis-step-x on machine seed 1: coils x, y 0.2 mm, height 0.5 mm + thesis +-2 mm, "
                     "gain 1 %; magnets' remanence 1 %, direction 1 deg rms; no camera noise)",
            "header": ["controller's stator", "lost"] + [f"{a} max" for a in AXES] + ["z max after 0.6 s (mm)",
                                                                                     "hover A/coil"],
            "rows": rows, "notes": "The fit (calibration-magfloor, 34.1 s with the thesis' cameras, latency and "
                                   "cover-sheet damping; fitted: coil position, coil gain, damping; K at 60 poses over "
                                   "the flown stops, on the active coils the flight drove):\n\n" + fit + "\n\n" + fnote + "."}


def run_halbach(quick=False):
    """The Halbach mover on a MagFloor as built: the closed loop thesis-step-x on machine seed 0
    (coil tolerances) with the controller's table
    (tables/halbach.h5) (a) as built for the nominal stator, (b) with the load-cell calibration's
    coil positions and gains applied, (c) with the machine's own (a table of a mover with scattered
    magnets would be a 30-minute build). The flight-log calibration: ``run_halbach_flight``."""
    hb = REPO / "tables" / "halbach.h5"
    if quick or not hb.exists():
        return {"title": "calibrate-halbach: the closed loop with a calibrated MagFloor", "header": ["note"],
                "rows": [["skipped: needs tables/halbach.h5 (wrenchtab build --mover halbach) and a full run"]]}
    row, cal, truth = halbach_case(1500, 0, 40, with_fit=True)
    mv = get_mover("halbach")
    rows = [halbach_step_row(what, known, hb)
            for what, known in (("nominal stator", None), ("calibrated (load cell)", (mv, cal.stator)),
                                ("perfect knowledge", (mv, truth.stator)))]
    return {"title": "calibrate-halbach: the closed loop with a calibrated MagFloor (thesis-step-x, coil tolerances "
                     "x, y 0.2 mm, height 0.5 mm + thesis +-2 mm, gain 1 %, seed 0; no camera noise)",
            "header": ["controller's stator", "lost"] + [f"{a} max" for a in AXES] + ["z max after 0.6 s (mm)",
                                                                                     "hover A/coil"],
            "rows": rows, "notes": "The load-cell calibration: " + ", ".join(map(str, row)) + " (the row's columns as "
                                   "in the calibrate section). The flight-log calibration: `python -m benchmarks "
                                   "calibrate-halbach-flight`."}


def _height_rms(stator, truth, coils):
    return float(np.sqrt(np.mean((stator.coil_centers()[coils, 2] - truth.stator.coil_centers()[coils, 2]) ** 2)))


def flight_log(seed, table):
    """The calibration-four log of the seed's machine (flown once, then cached)."""
    from wrenchtab.sim import simulate
    FLIGHTS.mkdir(parents=True, exist_ok=True)
    path = FLIGHTS / f"calibration-four_{PRESET}_seed{seed}.csv"
    if not path.exists():
        _log(f"calibrate: flying calibration-four on machine seed {seed} (~15 min) ...")
        r = simulate("calibration-four", table=table, plant_tolerances=PRESET, tolerance_seed=seed, progress=False)
        if r.lost:
            raise SystemExit(f"the calibration flight of seed {seed} lost the mover: {r.lost}")
        r.write_csv(str(path) + ".partial")
        Path(str(path) + ".partial").rename(path)
    return path


def _fly(table, seed, calibration=None):
    from wrenchtab.sim import simulate
    r = simulate("paper-four-translation", table=table, plant_tolerances=PRESET, tolerance_seed=seed,
                 calibration=calibration, progress=False)
    s = r.summary
    hold = r.currents[75:150]
    hover = float(np.abs(hold).sum(axis=1).mean() / max(1, np.count_nonzero(hold[0])))
    err = [f"{s['tracking_error'][a]['max'] * (1e3 if a in ('x', 'y', 'z') else 180 / np.pi):.3g}" for a in AXES]
    return ["lost at %.3f s" % s["lost"]["time_s"] if s["lost"] else "no"] + err + [f"{hover:.4f}"]


def _table_of(mover, workdir, name, jobs=2):
    """A four_disc table (the shipped spec's grid) built for ``mover`` in ``workdir``."""
    from wrenchtab.base.toml_text import dumps
    from wrenchtab.calibrate.rebuild import rebuild_table
    d = Path(workdir) / name
    d.mkdir(parents=True, exist_ok=True)
    (d / "mover.toml").write_text(dumps(mover.describe()))
    return rebuild_table("four_disc", d / "mover.toml", d, jobs=jobs, progress=False)["table"]


def run(quick=False):
    from wrenchtab.calibrate import CalibrationError, calibrate, read_flight_log
    from .tables import get_table
    mv, st = get_mover("four_disc"), get_stator("proto64")
    rng = np.random.default_rng(0)
    poses = _poses(rng, 20 if quick else 200)
    rows = []
    cases = [(0, 300)] if quick else [(0, 150), (0, 300), (0, 600), (0, 1000), (1, 600), (2, 600)]
    for seed, n in cases:
        truth = perturb(mv, st, PRESET, seed)
        _log(f"calibrate: load cell, seed {seed}, {n} records ...")
        obs = load_cell_records(truth, n, seed)
        try:
            cal = calibrate(mv, st, obs, progress=None)
        except CalibrationError as exc:
            rows.append([f"load cell, {n} records", seed, "refused", "", "", "", "", str(exc)[:120]])
            continue
        e_nom, e_cal = k_errors(truth, [(mv, st), (cal.mover, cal.stator)], poses)
        c = obs.used_coils
        rows.append([f"load cell, {n} records", seed, cal.report["n_free"], f"{e_nom:.3g}", f"{e_cal:.3g}",
                     f"{e_nom / e_cal:.1f}", f"{_height_rms(st, truth, c) * 1e3:.3f} -> "
                     f"{_height_rms(cal.stator, truth, c) * 1e3:.3f}", f"{cal.report['elapsed_s']:.0f}"])
    if not quick:
        for seed in (0, 1):
            _log(f"calibrate: Halbach on the MagFloor, load cell, seed {seed} ...")
            rows.append(halbach_case(1500, seed, 100))
    notes = ""
    if not quick:
        table, _ = get_table("four_disc", quick)
        fly_rows = []
        for seed in (1, 2):
            log = flight_log(seed, table)
            truth = perturb(mv, st, PRESET, seed)
            obs = read_flight_log(log, mv, st)
            _log(f"calibrate: flight log, seed {seed}, {len(obs)} records ...")
            cal = calibrate(mv, st, obs)
            e_nom, e_cal = k_errors(truth, [(mv, st), (cal.mover, cal.stator)], poses)
            c = obs.used_coils
            rows.append([f"flight log, 60 s ({len(obs)} records)", seed, cal.report["n_free"], f"{e_nom:.3g}",
                         f"{e_cal:.3g}", f"{e_nom / e_cal:.1f}", f"{_height_rms(st, truth, c) * 1e3:.3f} -> "
                         f"{_height_rms(cal.stator, truth, c) * 1e3:.3f}", f"{cal.report['elapsed_s']:.0f}"])
            if seed != 1:
                continue
            with tempfile.TemporaryDirectory(prefix="wrenchtab-fit-") as work:
                _log("calibrate: tables of the calibrated and of the true mover ...")
                t_cal = _table_of(cal.mover, work, "calibrated")
                t_true = _table_of(truth.mover, work, "truth")
                for what, tbl, known in (("nominal table", table, None),
                                         ("calibrated (flight log)", t_cal, (cal.mover, cal.stator)),
                                         ("perfect knowledge", t_true, (truth.mover, truth.stator))):
                    _log(f"calibrate: paper-four-translation, {what} ...")
                    fly_rows.append([what] + _fly(tbl, seed, known))
        from .common import table as md
        notes = ("Closed loop, paper-four-translation on machine seed 1 (max |tracking error| in mm and deg; hover: "
                 "mean |current| per active coil over 75-150 ms, A):\n\n"
                 + md(fly_rows, ["controller's table", "lost"] + [f"{a} max" for a in AXES] + ["hover A/coil"]))
    return {"title": "calibrate: fitted descriptions against machines as built (four_disc on proto64, typical+thesis)",
            "header": ["records", "machine seed", "parameters", "nominal K error (median)",
                       "calibrated K error (median)", "ratio", "coil height rms error (mm)", "fit s"],
            "rows": rows, "notes": notes}


def _tilt_rms_deg(a, b):
    """rms angle (deg) between the magnetisation directions of the movers ``a`` and ``b``."""
    ang = [np.arccos(np.clip(p.magnetization_axis @ q.magnetization_axis, -1.0, 1.0))
           for p, q in zip(a.magnets, b.magnets)]
    return float(np.degrees(np.sqrt(np.mean(np.square(ang)))))


def run_parameters(quick=False):
    """The parameter groups beyond the defaults, on load-cell records (noise as in ``calibrate``):

    1. magnet tilt: four_disc on proto64 as built with typical+thesis tolerances plus each magnet's
       magnetisation tilted by 1 deg rms; 600 records (seed 0); fitted with the default groups, and
       with magnet-tilt added. K error as in ``calibrate`` (200 random poses), and the rms angle
       between fitted and true magnetisation directions.
    2. floor-height surface: proto64 with a warped floor (a 3 x 3 surface over the coil centres,
       values uniform in +-2 mm, interpolated bilinearly) plus 0.2 mm rms per-coil height scatter;
       300 records; fitted per coil (coil-height) and as a 3 x 3 surface on the surveyed grid
       (floor-height, 9 parameters).
    """
    from wrenchtab.calibrate import calibrate
    from wrenchtab.physics.stator import FloorHeights
    from wrenchtab.physics.tolerances import get_tolerances
    mv, st = get_mover("four_disc"), get_stator("proto64")
    rng = np.random.default_rng(0)
    poses = _poses(rng, 20 if quick else 200)
    n = 150 if quick else 600
    rows = []
    tol = {**get_tolerances(PRESET).describe(), "magnet_tilt": np.radians(1.0) / np.sqrt(2.0)}
    truth = perturb(mv, st, tol, 0)
    obs = load_cell_records(truth, n, 0)
    for groups in (None, ("remanence", "magnet-offset", "magnet-tilt", "coil-position", "coil-gain")):
        what = "default groups" if groups is None else "default + magnet-tilt"
        _log(f"calibrate-parameters: tilted magnets, {what} ...")
        cal = calibrate(mv, st, obs, groups)
        e_nom, e_cal = k_errors(truth, [(mv, st), (cal.mover, cal.stator)], poses)
        rows.append([f"magnets tilted 1 deg rms (+ typical+thesis), {n} records", what, cal.report["n_free"],
                     f"{e_nom:.3g}", f"{e_cal:.3g}", f"{e_nom / e_cal:.1f}",
                     f"tilt rms {_tilt_rms_deg(mv, truth.mover):.2f} -> "
                     f"{_tilt_rms_deg(cal.mover, truth.mover):.3f} deg",
                     f"{cal.report['elapsed_s']:.0f}"])
    xs = st.column_x()[[0, 3, 7]]
    ys = st.row_y()[[7, 4, 0]]
    frng = np.random.default_rng(7)
    floor = FloorHeights(xs, ys, frng.uniform(-0.002, 0.002, (3, 3)))
    warped = perturb(mv, st.with_floor_heights(floor), {"coil_z": 2e-4}, 0)
    n = 100 if quick else 300
    obs = load_cell_records(warped, n, 1)
    surveyed = st.with_floor_heights(replace(floor, dz=np.zeros((3, 3))))
    for what, start, groups in (("coil-height (one per coil)", st, ("coil-height",)),
                                ("floor-height (3 x 3 surface)", surveyed, ("floor-height",))):
        _log(f"calibrate-parameters: warped floor, {what} ...")
        cal = calibrate(mv, start, obs, groups)
        e_nom, e_cal = k_errors(warped, [(mv, st), (cal.mover, cal.stator)], poses)
        c = obs.used_coils
        rows.append([f"warped floor +-2 mm + 0.2 mm per coil, {n} records", what, cal.report["n_free"],
                     f"{e_nom:.3g}", f"{e_cal:.3g}", f"{e_nom / e_cal:.1f}",
                     f"coil height rms {_height_rms(st, warped, c) * 1e3:.3f} -> "
                     f"{_height_rms(cal.stator, warped, c) * 1e3:.3f} mm", f"{cal.report['elapsed_s']:.0f}"])
    return {"title": "calibrate-parameters: magnet tilt and a floor-height surface (four_disc on proto64, load cell)",
            "header": ["machine, records", "fitted", "parameters", "nominal K error (median)",
                       "calibrated K error (median)", "ratio", "parameter error", "fit s"],
            "rows": rows}


# the Halbach flight-log fit's noise per wrench row (N, N m; report.json's noise_estimate of the seed-1 fit)
FLIGHT_NOISE = np.array([0.247, 0.234, 0.450, 0.0254, 0.0301, 0.0404])


def plan_observations(traj, table, stride=0.1, start=0.5):
    """The records an ideal flight of ``traj`` would log (the reference poses every ``stride`` s, the
    table's min-norm currents for the weight, the inertia and the cover sheet's damping)."""
    from wrenchtab.calibrate import Observations
    from wrenchtab.sim.experiments import THESIS_DAMPING
    mv = table.mover
    t = np.arange(start, traj.duration, stride)
    h = 1e-3
    P, Pp, Pm = (np.asarray(traj(t + d)).reshape(len(t), 6) for d in (0.0, h, -h))
    v, a = (Pp - Pm) / (2 * h), (Pp - 2 * P + Pm) / h ** 2
    W = v * np.asarray(THESIS_DAMPING)
    W[:, :3] += mv.mass * (a[:, :3] + [0.0, 0.0, 9.80665])
    ds = [table.decouple(p) for p in P]
    n = len(t)
    return Observations(P, np.array([d.coils for d in ds]), np.array([d.currents(w) for d, w in zip(ds, W)]), W,
                        np.full(n, "flight-log", dtype=object), np.full(n, "plan", dtype=object), velocity=v)


def predicted_screen(obs, groups=("coil-position", "coil-gain", "damping"), noise=FLIGHT_NOISE):
    """What the records would determine: the fit's linearised screen (``calibrate.fit``) on the
    Jacobian at the nominal description with the rows weighted by ``noise``. Returns (parameters,
    held, {(group, axis): held})."""
    from collections import Counter
    from wrenchtab.calibrate.fit import LOOSE, Problem
    prob = Problem(get_mover("halbach"), get_stator("magfloor"), obs, groups)
    prob.sigma = np.asarray(noise, dtype=float)
    J = prob.jacobian(np.zeros(prob.n_free))
    keep = np.ones(prob.n, dtype=bool)
    held = []
    while keep.any():
        Jk = J[:, keep]
        sd = np.sqrt(np.maximum(np.diag(np.linalg.pinv(Jk.T @ Jk)), 0.0))
        w = int(np.argmax(sd))
        if not sd[w] > LOOSE:
            break
        k = int(np.flatnonzero(keep)[w])
        keep[k] = False
        held.append(prob.params[k])
    return prob.n, len(held), Counter((p.group, p.axis_name) for p in held)


def plan_rows():
    """Predicted screens of calibration-magfloor and of longer flights on the same pattern."""
    from functools import partial
    from wrenchtab.runtime.table import load
    from wrenchtab.sim.experiments import HALBACH_Z, _calibration_magfloor
    table = load(REPO / "tables" / "halbach.h5")
    plan = partial(_calibration_magfloor, HALBACH_Z)
    g4, g4w = tuple(np.linspace(-0.0762, 0.0762, 4)), tuple(np.linspace(-0.1143, 0.1143, 4))
    plans = [("calibration-magfloor (3 x 3 stops, +-76.2 mm)", plan()),
             ("3 x 3, descents 3 mm, rises 1.5 mm, +-1 deg pitch too", plan(descent=0.003, rise=0.0015, pitch=1.0)),
             ("4 x 4 stops over +-76.2 mm", plan(g4)),
             ("4 x 4 stops over +-114.3 mm", plan(g4w)),
             ("4 x 4 over +-114.3 mm, descents 3 mm", plan(g4w, descent=0.003))]
    rows = []
    for name, tr in plans:
        obs = plan_observations(tr, table)
        n, held, by = predicted_screen(obs)
        rows.append([name, f"{tr.duration:.1f}", str(len(obs)), str(obs.used_coils.size), str(n), str(held),
                     ", ".join(f"{g}{'' if a is None else ' ' + a} {c}" for (g, a), c in sorted(by.items(), key=str))])
    return rows


def ideal_records_fit(seed=1, groups=("coil-position",)):
    """The best a coil fit does from records at the flown poses: noise-free single-coil records of the
    machine ``seed`` (magnets scattered) at every (record pose, active coil) of its calibration-magfloor
    log, 1 A each, fitted for ``groups`` with the magnets nominal. Returns (records, nominal K error,
    fitted K error, parameters held, seconds)."""
    import time
    from wrenchtab.calibrate import Observations, calibrate, read_flight_log
    from wrenchtab.physics.tolerances import Tolerances
    t0 = time.perf_counter()
    mv, st = get_mover("halbach"), get_stator("magfloor")
    truth = perturb(mv, st, Tolerances(**HALBACH_MAGNET_TOLERANCES), seed)
    obs = read_flight_log(halbach_flight_log(seed, REPO / "tables" / "halbach.h5", True), mv, st, stride=0.1)
    pp, ss = np.nonzero(obs.coils >= 0)
    coils = obs.coils[pp, ss]
    K = (WrenchModel(truth.mover, truth.stator, progress=False).compute(
        obs.poses[pp], truth.stator.coil_centers()[coils][:, None, :], strict=False)[:, :, 0]
        * truth.stator.gains()[coils][:, None])
    n = len(pp)
    rec = Observations(obs.poses[pp], coils[:, None], np.ones((n, 1)), K, np.full(n, "load-cell", dtype=object),
                       np.full(n, "synthetic", dtype=object))
    cal = calibrate(mv, st, rec, groups, progress=_log)
    (e_nom, e_cal), _ = flight_k_errors(truth, [(mv, st), (mv, cal.stator)], set(obs.used_coils.tolist()),
                                        _flight_test_poses(seed, 60))
    return n, e_nom, e_cal, len(cal.report["not_fitted"]), time.perf_counter() - t0
