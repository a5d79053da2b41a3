"""Failed coils on the thesis' system: how many coils the Halbach mover can lose at hover, and a
coil failing mid-flight.

Hover: the wrench (0, 0, m g, 0, 0, 0) on the six rows, K from ``tables/halbach.h5`` (the coil
table: the rotating 406.4 mm square, up to 36 coils) at poses of the thesis' range -- the mover
over one coil pitch in x and y (the floor is periodic in the interior), yaw over its period
(180 deg), level, at the lowest, nominal and highest gap of the thesis' range (0.5, 6.5, 7.5 mm).
For each pose and each set of failed coils among the active ones, the smallest peak current that
produces the wrench exactly: min t subject to K_r i = w, |i_k| <= t, with the failed coils'
columns removed (a linear program, scipy.optimize.linprog HiGHS -- independent of wrenchtab's
allocator). The worst single coil and the worst pair are searched exhaustively. The wrench
"cannot be met within 10 A" when that peak exceeds 10 A. wrenchtab's own path is checked at the
same poses: ``Table.set_disabled_coils`` + ``Decoupling.allocate(..., 10 A, "optimal")`` must
say "ok"/"saturated" exactly where the LP's peak is <= 10 A.

Mid-flight: ``thesis-step-x`` (8 mm step in x, the experiment's own plant: field maps, 10 A
amplifiers, 7 ms delay, camera noise), with the coil carrying the largest current 20 ms after the
step failing then: the controller told at once (``fault_aware``), and not told.
"""
import itertools
import math
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import linprog

from wrenchtab.runtime.table import load
from wrenchtab.sim import simulate
from wrenchtab.sim.experiments import HALBACH_Z, START_HOLD

from .tables import tiny_coil_table


REPO = Path(__file__).resolve().parent.parent
G = 9.80665
LIMIT = 10.0
BOTTOM = HALBACH_Z - 0.0065  # the mover origin's height above its magnets' bottom face


def _log(msg):
    print(msg, file=sys.stderr, flush=True)


def min_peak(K, w):
    """The smallest max |i_k| with K i = w (inf when no currents give w)."""
    n = K.shape[1]
    if n == 0:
        return math.inf
    c = np.zeros(n + 1)
    c[-1] = 1.0
    eye = np.eye(n)
    A = np.block([[eye, -np.ones((n, 1))], [-eye, -np.ones((n, 1))]])
    r = linprog(c, A_ub=A, b_ub=np.zeros(2 * n), A_eq=np.hstack([K, np.zeros((K.shape[0], 1))]), b_eq=w,
                bounds=[(None, None)] * n + [(0, None)], method="highs")
    return float(r.fun) if r.status == 0 else math.inf


def _poses(table, quick):
    p = table.stator.pitch
    n_xy, n_yaw = (2, 2) if quick else (3, 4)
    gaps = (0.0065,) if quick else (0.0005, 0.0065, 0.0075)
    xs = (np.arange(n_xy) + 0.5) / n_xy * p
    yaws = np.arange(n_yaw) / n_yaw * math.pi
    return [np.array([x, y, BOTTOM + g, 0.0, 0.0, yaw]) for g in gaps for x in xs for y in xs for yaw in yaws]


def _hover(table, poses, quick):
    w = np.zeros(6)
    w[2] = table.mover.mass * G
    rows = [("Fx", "Fy", "Fz", "Tx", "Ty", "Tz").index(r) for r in table.controlled_rows]
    w = w[rows]
    per_gap = {}
    checks = mismatches = 0
    for k, pose in enumerate(poses):
        d = table.decouple(pose)
        coils = d.coils[d.active]
        K = d.K[np.ix_(rows, np.flatnonzero(d.active))]
        n = len(coils)
        none = min_peak(K, w)
        singles = [min_peak(np.delete(K, j, axis=1), w) for j in range(n)]
        j1 = int(np.argmax(singles))
        pairs = {} if quick else {(a, b): min_peak(np.delete(K, [a, b], axis=1), w)
                                  for a, b in itertools.combinations(range(n), 2)}
        pair = max(pairs, key=pairs.get) if pairs else (j1, (j1 + 1) % n)
        pair_peak = pairs[pair] if pairs else min_peak(np.delete(K, list(pair), axis=1), w)
        # wrenchtab's own path agrees with the LP on feasibility at the worst single and pair
        for fail, peak in (([], none), ([j1], singles[j1]), (list(pair), pair_peak)):
            if abs(peak - LIMIT) < 1e-3 * LIMIT:
                continue  # too close to the limit to call either way
            try:
                table.set_disabled_coils(coils[fail].tolist())
                try:
                    met = table.decouple(pose).allocate(w, LIMIT, "optimal").status in ("ok", "saturated")
                except Exception:  # singular: the remaining coils cannot give every row
                    met = False
            finally:
                table.set_disabled_coils(())
            checks += 1
            mismatches += met != (peak <= LIMIT)
        g = round((pose[2] - BOTTOM) * 1e3, 2)
        s = per_gap.setdefault(g, {"n": 0, "coils": [], "none": [], "single": [], "pair": [], "single_bad": 0,
                                   "pair_bad": 0, "pairs": 0})
        s["n"] += 1
        s["coils"].append(n)
        s["none"].append(none)
        s["single"].append(singles[j1])
        s["pair"].append(pair_peak)
        s["single_bad"] += sum(v > LIMIT for v in singles)
        s["pair_bad"] += sum(v > LIMIT for v in pairs.values())
        s["pairs"] += len(pairs)
        if (k + 1) % 8 == 0:
            _log(f"faults: hover {k + 1}/{len(poses)} poses")
    return per_gap, checks, mismatches


def _flight(table_path, quick):
    if quick:
        return [], "mid-flight run: left out of --quick (it needs the full table and the field maps)."
    nominal = simulate("thesis-step-x", table=str(table_path))
    k = int(round((START_HOLD + 0.02) * 1000))
    coil = int(nominal.coils[np.argmax(np.abs(nominal.currents[k]))])
    t_fail = float(nominal.t[k])
    rows = []
    for label, kw in (("no fault", {}), (f"coil {coil} fails at {t_fail:.3f} s, controller told", dict(faults=[(coil, t_fail)])),
                      (f"coil {coil} fails at {t_fail:.3f} s, controller not told",
                       dict(faults=[(coil, t_fail)], fault_aware=False))):
        _log(f"faults: thesis-step-x, {label} ...")
        r = nominal if not kw else simulate("thesis-step-x", table=str(table_path), **kw)
        s = r.summary
        after = r.t >= t_fail
        e = r.error[after]
        rows.append([label, "lost at %.3f s" % s["lost"]["time_s"] if s["lost"] else "no",
                     f"{np.abs(e[:, 0]).max() * 1e3:.3f}", f"{np.sqrt(np.mean(e[:, 0] ** 2)) * 1e3:.3f}",
                     f"{np.abs(e[:, 2]).max() * 1e3:.3f}",
                     f"{math.degrees(np.abs(e[:, 3:6]).max()):.3f}",
                     f"{np.abs(r.currents[after]).max():.2f}", str(s["saturation"]["cycles"])])
    return rows, (f"Mid-flight: thesis-step-x (8 mm x step at t = {START_HOLD:g} s), coil {coil} -- the one "
                  f"carrying the largest current {1e3 * (t_fail - START_HOLD):.0f} ms after the step -- fails at "
                  f"{t_fail:.3f} s. Errors from the fault on (mm, deg).")


def run(quick=False):
    path = REPO / "tables" / "halbach.h5"
    if quick:
        table, what = tiny_coil_table(), "tiny coil table (--quick)"
    else:
        if not path.exists():
            raise SystemExit(f"{path} is missing: build it first with `wrenchtab build --mover halbach`")
        table, what = load(path), "tables/halbach.h5"
    poses = _poses(table, quick)
    per_gap, checks, mismatches = _hover(table, poses, quick)
    rows = []
    for g, s in sorted(per_gap.items()):
        rows.append([f"{g:g}", str(s["n"]), f"{min(s['coils'])}-{max(s['coils'])}",
                     f"{np.median(s['none']):.2f} / {max(s['none']):.2f}",
                     f"{np.median(s['single']):.2f} / {max(s['single']):.2f}",
                     f"{np.median(s['pair']):.2f} / {max(s['pair']):.2f}" + ("" if s["pairs"] else " (one pair)"),
                     f"{s['single_bad']} of {sum(s['coils'])}",
                     f"{s['pair_bad']} of {s['pairs']}" if s["pairs"] else "-"])
    flight, flight_note = _flight(path, quick)
    notes = [
        f"Hover of the {table.mover.mass:g} kg Halbach mover ({what}); poses: x, y over one {table.stator.pitch * 1e3:.1f} mm "
        f"coil pitch in the floor's interior, yaw over 180 deg, level. Peak current (A, median / worst over the poses) "
        f"of the minimum-peak currents with no coil failed, with the worst single coil failed, and with the worst pair "
        f"(exhaustive over the active coils). 'over 10 A': failure cases whose hover needs more than {LIMIT:g} A. "
        f"wrenchtab's set_disabled_coils + optimal allocation agreed with the LP on feasibility in "
        f"{checks - mismatches} of {checks} checks.",
    ]
    if flight:
        notes.append(flight_note + "\n\n" + _table_md(flight, ["run", "lost", "x max err (mm)", "x RMS err (mm)",
                                                               "z max err (mm)", "tilt/yaw max err (deg)",
                                                               "peak current (A)", "saturated cycles"]))
    else:
        notes.append(flight_note)
    return {"title": "failed coils: hover of the thesis' Halbach mover with 0, 1, 2 coils lost, and a coil failing "
                     "mid-step",
            "header": ["gap (mm)", "poses", "active coils", "none failed (A)", "worst single (A)", "worst pair (A)",
                       "singles over 10 A", "pairs over 10 A"],
            "rows": rows, "notes": "\n\n".join(notes)}


def _table_md(rows, header):
    from .common import table
    return table(rows, header)
