"""Closed-loop tracking: each paper experiment flown with (a) the paper's table, (b) the accurate
table (when ``tables/<mover>_accurate.h5`` exists) and (c) exact decoupling (the direct model in
the controller), against the same exact plant.

Also measured: the integration step's convergence (the same run at 1, 2 and 4 RK4 steps per
control period) and the wall time of a 2 s run. ``--quick`` flies short pieces of two
experiments on small tables.
"""
import math
import sys
import time

import numpy as np

from wrenchtab.sim import PAPER_EXPERIMENTS, get_experiment, simulate

from .tables import REPO, get_table


AXES = ("x", "y", "z", "roll", "pitch", "yaw")


THESIS_RUNS = ("thesis-step-x", "thesis-ramp-x")


def _fmt(summary, axis):
    e = summary["tracking_error"].get(axis)
    if e is None:
        return "free"
    k = 1e3 if e["units"] == "m" else 180 / math.pi
    return f"{e['rms'] * k:.3g} / {e['max'] * k:.3g}"


def _row(exp, label, s):
    lost = s["lost"]
    return ([exp, label, f"lost at {lost['time_s']:.3f} s" if lost else "no"] + [_fmt(s, a) for a in AXES]
            + [f"{s['currents']['peak_A']:.2f}", str(s["saturation"]["cycles"]), str(s["table_edge"]["clamped_cycles"]),
               f"{s['simulated_s']:.2f}", f"{s['wall_time_s']:.1f}"])


def _log(msg):
    print(msg, file=sys.stderr, flush=True)


def run(quick=False):
    rows, notes, yaw_notes = [], [], []
    if quick:
        plan = [("paper-four-yaw", 0.06), ("paper-single-rollpitch", 0.06)]
    else:
        plan = [(name, None) for name in PAPER_EXPERIMENTS]
    tables = {}
    for name, duration in plan:
        mover = get_experiment(name).mover
        if mover not in tables:
            tables[mover] = get_table(mover, quick)
        tbl, what = tables[mover]
        accurate = REPO / "tables" / f"{mover}_accurate.h5"
        cases = [(f"(a) {'paper table' if not quick else 'small table'}", dict(table=tbl))]
        if not quick:
            cases.append(("(b) accurate table", dict(table=str(accurate)) if accurate.exists() else None))
        cases.append(("(c) exact decoupling", dict(table=tbl, decoupling="exact")))
        if name == "paper-four-yaw" and not quick:  # the same turn with the thesis' measured latency
            cases += [("(a) paper table, 6.5 ms delay", dict(table=tbl, delay=0.0065)),
                      ("(c) exact, 6.5 ms delay", dict(table=tbl, decoupling="exact", delay=0.0065))]
        for label, kw in cases:
            if kw is None:
                rows.append([name, label, "not built"] + ["-"] * 11)
                continue
            _log(f"closed-loop: {name}, {label} ...")
            s = simulate(name, duration=duration, **kw).summary
            rows.append(_row(name, label, s))
            if name == "paper-four-yaw":
                e = s["tracking_error"]["yaw"]
                yaw_notes.append(f"{label}: {math.degrees(e['rms']):.3f} deg RMS, {math.degrees(e['max']):.3f} deg max")
    notes.append("Yaw error over the 360 deg turn (paper-four-yaw): " + "; ".join(yaw_notes) + ".")
    halbach = REPO / "tables" / "halbach.h5"
    thesis_run = not quick and halbach.exists()
    if thesis_run:  # the Halbach mover on the MagFloor, with the experiments' own plant (thesis Section 6)
        for name in THESIS_RUNS:
            for label, kw in (("(a) halbach coil table", dict(table=str(halbach))),
                              ("(c) exact decoupling", dict(table=str(halbach), decoupling="exact"))):
                _log(f"closed-loop: {name}, {label} ...")
                rows.append(_row(name, label, simulate(name, **kw).summary))
    # the integration step: one run at 1, 2 and 4 RK4 steps per control period
    conv_name, conv_dur = ("paper-four-yaw", 0.06) if quick else ("paper-four-yaw", None)
    tbl = tables["four_disc"][0]
    maxes, walls = {}, {}
    for n in (1, 2, 4):
        _log(f"closed-loop: convergence, {n} RK4 steps per period ...")
        t0 = time.perf_counter()
        s = simulate(conv_name, table=tbl, duration=conv_dur, substeps=n).summary
        walls[n] = time.perf_counter() - t0
        maxes[n] = np.array([s["tracking_error"][a]["max"] for a in AXES])
    # axes whose error is at rounding level (below 1 um or 1e-5 rad) say nothing about the step
    floor = np.array([1e-6] * 3 + [1e-5] * 3)
    real = maxes[4] > floor
    change = {n: np.where(real, np.abs(maxes[n] - maxes[2 * n]) / np.maximum(maxes[2 * n], floor), 0.0) for n in (1, 2)}
    notes.append(
        f"Integration step ({conv_name}, {'small table' if quick else 'paper table'}, max tracking error per axis): "
        f"h = 1 ms vs 0.5 ms changes it by at most {100 * change[1].max():.3f} %, h = 0.5 ms (the default) vs "
        f"0.25 ms by at most {100 * change[2].max():.3f} % (per axis: "
        + ", ".join(f"{a} {100 * c:.3f} %" if r else f"{a} -" for a, c, r in zip(AXES, change[2], real))
        + "; '-': error below 1 um / 1e-5 rad, rounding level). Wall time of this "
        f"{s['simulated_s']:.2f} s run: {walls[1]:.1f} s (h = 1 ms), {walls[2]:.1f} s (0.5 ms), {walls[4]:.1f} s (0.25 ms).")
    if not quick:
        _log("closed-loop: a 2 s run ...")
        t0 = time.perf_counter()
        simulate("paper-four-yaw", table=tbl, duration=2.0)
        notes.append(f"A 2 s run (paper-four-yaw, paper table, default h = 0.5 ms): {time.perf_counter() - t0:.1f} s "
                     "wall time, table load excluded.")
    notes.append(
        "Tracking error = true pose - reference over the whole run, RMS / max |.|, in mm and deg; 'free': the "
        "single disc's yaw is not controlled. Plant: the direct model K_true(true pose) i, amplifiers 756 Hz lag "
        "under 73 V into 2.6 Ohm / 17 mH, 9 A; controller: 1 kHz PIDs designed at 6 Hz, zeta 0.8, derivative "
        "filter 2 ms, gravity feed-forward, K+ w clipped at 9 A; no delay, noise or damping (the paper reports "
        "none). 'sat' = control cycles with a coil at the limit; 'clamped' = cycles whose measured pose was "
        "outside the table (the experiments sit on the table's z and tilt edges) and was clamped into it. "
        + ("The thesis' experiments fly the Halbach mover over the MagFloor with tables/halbach.h5 (36 slots) and "
           "their own plant (10 A amplifiers, 9 A controller limit, the field maps as K_true; the experiment's "
           "defaults, `wrenchtab/sim/experiments.py`); thesis-yaw (6 s) is left out of the suite for its run time."
           if thesis_run else "The thesis' Halbach experiments need tables/halbach.h5: not run."))
    return {
        "section": "closed-loop",
        "title": "closed-loop tracking of the paper's and the thesis' experiments (table vs exact decoupling, exact plant)",
        "rows": rows,
        "header": ["experiment", "decoupling", "lost", "x mm rms / max", "y mm", "z mm", "roll deg", "pitch deg",
                   "yaw deg", "peak A", "sat", "clamped", "sim s", "wall s"],
        "notes": "\n\n".join(notes),
    }
