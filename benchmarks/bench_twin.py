"""The simulator as a twin of the thesis' hardware: its step responses and latencies against the
figures the thesis measured on three rigs (Sections 6.2, 6.3).

Rigs (the Halbach mover flown with the thesis' gains, Table 4.1):

- ``magfloor-cameras``: the MagFloor with ``tables/halbach.h5`` as the controller's table, 7 ms
  delay, MagFloor camera noise (Table 5.3), the 1.3 mm sheet's damping (``MAGFLOOR_SHEET``), the
  4 ms derivative filter; 6.5 mm levitation height.
- ``proto64-cameras``: the 64-coil prototype with the thesis' rotating 16 in. activation square,
  its gains, 7 ms delay, its camera noise, the 1.8 mm sheet (``PROTO64_SHEET``), the 2 ms filter;
  7.0 mm height (the MagFloor's steps were taken 0.5 mm lower, Section 6.3).
- ``proto64-lasers``: the same plant read by the laser sensors: 6 ms delay, 500 Hz samples held
  for two control periods (Section 6.3), laser noise, the mover with its sensor plates, 7.0 kg
  (Section 3.1; ASSUMED: the plates scale the inertia with the mass).

No Halbach table of the 64-coil prototype is built, so its rigs decouple with the direct model
(the plant's own K, which a table matches to ~2e-3). Figures are taken from the true pose of one
run (noise seed 0), the steps from t = 0.2 s: rise 10-90 %, 2 % settling, overshoot. Latency by
the thesis' own method (eq. 6.2): the time the measured x crosses 0.1 mm after an x step, minus
sqrt(2 d / (kp s / m)), the time the P-term's force alone would need; steps of 1, 4 and 8 mm.
The figures are given for the true pose and for the measured pose (delay and noise included:
what the thesis' sensors saw; the deviation is computed from it). Nothing here is fitted: every input is a seed number or the one estimate named in
``wrenchtab.sim.experiments``.
"""
from dataclasses import replace
import math
from pathlib import Path
import sys

import numpy as np

from wrenchtab.physics.presets import get_mover, get_stator
from wrenchtab.sim import Amplifier, TrajectoryBuilder, simulate
from wrenchtab.sim.controller import THESIS_GAINS
from wrenchtab.sim.experiments import HALBACH_Z, MAGFLOOR_SHEET, PROTO64_SHEET, THESIS_DELAY
from wrenchtab.sim.linear import step_figures


REPO = Path(__file__).resolve().parent.parent
HOLD, AFTER = 0.2, 0.8
# Section 6.3: rise (s), 2 % settling (s), overshoot (%); None where the thesis gives none.
THESIS_STEPS = {
    "magfloor-cameras": {"x": (0.045, 0.578, 14.0), "z": (0.051, None, 18.4), "yaw": (0.032, 0.691, 14.9)},
    "proto64-cameras": {"x": (0.045, 0.088, 0.275), "z": (0.048, 0.769, 13.2), "yaw": (0.037, 0.120, 4.06)},
    "proto64-lasers": {"x": (0.049, 0.092, 1.41), "z": (0.048, 0.572, 14.5), "yaw": (0.042, 0.128, 3.33)},
}
# Section 6.2: latency (ms) of 1, 4 and 8 mm x steps on the 64 coils.
THESIS_LATENCY = {"proto64-cameras": (7.1, 7.4, 8.2), "proto64-lasers": (6.1, 6.5, 6.8)}
STEPS = {"x": ("x", 0.008), "z": ("z", 0.001), "yaw": ("yaw", math.radians(1.0))}
# Steps per figure, up and down alternately, averaged as the thesis averaged its steps: four on the
# MagFloor, whose camera noise (1.2 % of the 1 mm z step) biases the figures of one step; one on
# the 64 coils, whose sensors are ten times quieter.
STEPS_PER_RIG = {"magfloor-cameras": 4, "proto64-cameras": 1, "proto64-lasers": 1}
LATENCY_STEPS = (0.001, 0.004, 0.008)
CROSS = 1e-4     # m: the thesis' 0.1 mm


def _log(msg):
    print(msg, file=sys.stderr, flush=True)


def rigs(table=None):
    """name -> (simulate keyword arguments, start pose of the x and z steps, of the yaw step)."""
    hb = get_mover("halbach")
    plates = replace(hb, mass=7.0, inertia=hb.inertia * (7.0 / hb.mass))
    p64 = get_stator("proto64").with_activation("square", side=16 * 0.0254, slots=36)
    z64 = 0.0127 + PROTO64_SHEET.height
    common = dict(gains="thesis", amplifier=Amplifier(10.0), current_limit=9.0, progress=False)
    out = {
        "magfloor-cameras": (dict(mover="halbach", table=table, stator=None, delay=THESIS_DELAY,
                                  noise="magfloor-cameras", damping=MAGFLOOR_SHEET.damping, **common),
                             [0.0, 0.0, HALBACH_Z, 0, 0, 0], [0.0, 0.0, HALBACH_Z, 0, 0, 0]),
        "proto64-cameras": (dict(mover=hb, stator=p64, decoupling="exact", delay=0.007, noise="proto64-cameras",
                                 damping=PROTO64_SHEET.damping, **common),
                            [0.0, 0.0, z64, 0, 0, 0], [0.0381, 0.0, z64, 0, 0, 0]),
        "proto64-lasers": (dict(mover=plates, stator=p64, decoupling="exact", delay=0.006, sample_rate=500.0,
                                noise="proto64-lasers", damping=PROTO64_SHEET.damping, **common),
                           [0.0, 0.0, z64, 0, 0, 0], [-0.0381, 0.0, z64, 0, 0, 0]),
    }
    return out


def _fly(kw, start, duration, **step):
    tr = TrajectoryBuilder(start).hold(HOLD).step(duration, **step).build("twin")
    r = simulate(trajectory=tr, **{k: v for k, v in kw.items() if v is not None})
    if r.lost:
        raise RuntimeError(f"twin run lost the mover: {r.summary['lost']}")
    return r


def step_response(kw, start, axis, size, steps=1, duration=AFTER):
    """Figures (rise s, settling s, overshoot %) of ``steps`` alternating steps (up, down, ...),
    averaged, on the true pose and on the measured one (what the thesis' sensors saw)."""
    a = ("x", "y", "z", "roll", "pitch", "yaw").index(axis)
    b = TrajectoryBuilder(start).hold(HOLD)
    for j in range(steps):
        b.step(duration, **{axis: size if j % 2 == 0 else -size})
    tr = b.build("twin")
    r = simulate(trajectory=tr, **{k: v for k, v in kw.items() if v is not None})
    if r.lost:
        raise RuntimeError(f"twin run lost the mover: {r.summary['lost']}")
    n = int(round(duration * 1000))
    out = []
    for signal in (r.actual, r.measured):
        figs = []
        for j in range(steps):
            k0 = int(round(HOLD * 1000)) + j * n
            sign = 1.0 if j % 2 == 0 else -1.0
            y = sign * (signal[k0:k0 + n, a] - (start[a] if j % 2 == 0 else start[a] + size))
            figs.append(step_figures(r.t[k0:k0 + n] - r.t[k0], y, size))
        out.append(tuple(float(np.mean(v)) for v in zip(*figs)))
    return out


def latency(kw, start, size, mass, kp):
    """Thesis eq. 6.2 on the measured x of an x step (s)."""
    r = _fly(kw, start, 0.06, x=size)
    k0 = int(round(HOLD * 1000))
    x = r.measured[k0:, 0] - start[0]
    hit = np.flatnonzero(x >= CROSS)
    if hit.size == 0:
        return float("nan")
    t_cross = r.t[k0 + hit[0]] - HOLD
    return t_cross - math.sqrt(2 * CROSS / (kp * size / mass))


def _fmt(f):
    return " / ".join("-" if v is None or (isinstance(v, float) and math.isnan(v)) else
                      (f"{v:.3f}" if i < 2 else f"{v:.1f}") for i, v in enumerate(f))


def _dev(sim, ref):
    """Largest relative deviation over the figures the thesis gives (%)."""
    d = [abs(s / r - 1) for s, r in zip(sim, ref) if r is not None and s is not None and not math.isnan(s)]
    return 100 * max(d) if d else float("nan")


def run(quick=False):
    from .common import table as md_table
    hb = REPO / "tables" / "halbach.h5"
    if quick or not hb.exists():
        _log("twin: --quick (or no tables/halbach.h5): one short proto64-lasers x step and one latency")
        kw, start, _ = rigs()["proto64-lasers"]
        f = step_response(kw, start, "x", 0.002, duration=0.15)[0]
        lat = latency(kw, start, 0.004, 7.0, THESIS_GAINS["proto64"]["kp"][0])
        return {"title": "twin (quick): proto64-lasers, 2 mm x step over 0.15 s",
                "header": ["rig", "x step: rise / settling / overshoot", "latency 4 mm (ms)"],
                "rows": [["proto64-lasers", _fmt(f), f"{lat * 1e3:.2f}"]], "notes": ""}
    from wrenchtab.runtime.table import load
    table = load(hb)
    rows, worst = [], {}
    for rig, (kw, start, yaw_start) in rigs(table).items():
        steps = STEPS_PER_RIG[rig]
        for name, (axis, size) in STEPS.items():
            _log(f"twin: {rig} {name} x{steps} ...")
            true, meas = step_response(kw, yaw_start if axis == "yaw" else start, axis, size, steps)
            ref = THESIS_STEPS[rig][name]
            dev = _dev(meas, ref)
            worst[rig] = max(worst.get(rig, 0.0), dev)
            rows.append([rig, (f"{name} {size * 1e3:g} mm" if axis != "yaw" else "yaw 1 deg") + f", {steps}x",
                         _fmt(true), _fmt(meas), _fmt(ref), f"{dev:.0f} %"])
    lat_rows = []
    for rig, ref in THESIS_LATENCY.items():
        kw, start, _ = rigs(table)[rig]
        mass = kw["mover"].mass
        kp = THESIS_GAINS["proto64"]["kp"][0]
        got = []
        for s in LATENCY_STEPS:
            _log(f"twin: {rig} latency {s * 1e3:g} mm ...")
            got.append(latency(kw, start, s, mass, kp))
        lat_rows.append([rig, " / ".join(f"{v * 1e3:.1f}" for v in got), " / ".join(f"{v:.1f}" for v in ref)])
    notes = ("Figures: rise 10-90 % (s) / 2 % settling (s) / overshoot (%); '-': not given by the thesis (the "
             "MagFloor z settling: 'noise and steady oscillations greater than 2 %'); deviation: the largest "
             "|simulated / thesis - 1| over the figures given. Worst per rig: "
             + ", ".join(f"{k} {v:.0f} %" for k, v in worst.items()) + ".\n\n"
             "Latency (thesis eq. 6.2 on the measured x; ms) of 1 / 4 / 8 mm x steps:\n\n"
             + md_table(lat_rows, ["rig", "simulated", "thesis (Section 6.2)"]))
    return {"title": "twin: simulated step responses against the thesis' three rigs",
            "header": ["rig", "step", "simulated (true pose)", "simulated (measured)", "thesis (Section 6.3)",
                       "deviation (measured)"],
            "rows": rows, "notes": notes}
