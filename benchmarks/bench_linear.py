"""The linear model (``wrenchtab.sim.linear``) against the simulator and the thesis' MagFloor steps.

At the thesis' hover pose (0, 0, 19.2 mm: a 6.5 mm gap) with ``tables/halbach.h5`` as the
controller's table, ``linearize`` gives the plant (stiffness from the direct model, K from the
field maps, the 756 Hz amplifier lag, the MagFloor cover sheet's damping (``MAGFLOOR_SHEET``), the 7 ms delay);
``closed_loop_step`` closes it under the thesis' gains (Table 4.1, MagFloor) with the 4 ms
derivative filter at 1 kHz. The simulator flies the same steps (no noise: the figures of one run)
with the same settings; its response is the step run minus a run without the step. Thesis figures:
Section 6.3 (MagFloor, cameras): x 8 mm, z 1 mm, yaw 1 deg. A second table changes one plant or
controller quantity at a time in the linear model (seconds per row): which one moves which figure.
"""
import math
from pathlib import Path
import sys

import numpy as np

from wrenchtab.runtime.table import load
from wrenchtab.sim import Amplifier, TrajectoryBuilder, simulate
from wrenchtab.sim.controller import derivative_time_constant_for, resolve_gains
from wrenchtab.sim.experiments import HALBACH_Z, THESIS_DAMPING, THESIS_DELAY
from wrenchtab.sim.linear import AXES, closed_loop_step, linearize, step_figures

from .tables import get_table


REPO = Path(__file__).resolve().parent.parent
THESIS = {"x": (0.045, 0.578, 14.0), "z": (0.051, None, 18.4), "yaw": (0.032, 0.691, 14.9)}
HOLD, AFTER = 0.2, 1.0


def _log(msg):
    print(msg, file=sys.stderr, flush=True)


def _fmt(f):
    return " / ".join("-" if v is None or (isinstance(v, float) and math.isnan(v)) else
                      (f"{v:.3f}" if i < 2 else f"{v:.1f}") for i, v in enumerate(f))


def _table_md(rows, header):
    from .common import table
    return table(rows, header)


def _sensitivity(lin, g, T_d, steps, after):
    """Rows: a change of one plant or controller quantity, then the step figures of each axis."""
    D = np.asarray(lin.damping, dtype=float)
    cases = [("as above", lin, T_d),
             (f"delay {lin.delay * 1e3:g} -> {lin.delay * 1e3 + 1:g} ms", lin.replace(delay=lin.delay + 1e-3), T_d),
             (f"amplifier lag {1 / (2 * math.pi * lin.tau):.0f} -> 432 Hz (thesis, 3 A)",
              lin.replace(tau=1 / (2 * math.pi * 432.0)), T_d),
             ("damping x, y, z halved", lin.replace(damping=D * np.array([0.5] * 3 + [1.0] * 3)), T_d),
             ("rotational damping halved", lin.replace(damping=D * np.array([1.0] * 3 + [0.5] * 3)), T_d),
             ("mass and inertia +5 %", lin.replace(mass_matrix=lin.mass_matrix * 1.05), T_d),
             (f"derivative filter {T_d * 1e3:g} -> {T_d * 1e3 + 2:g} ms", lin, T_d + 2e-3),
             ("no re-decoupling (K+ of the start pose held)", lin.replace(decoupling_gain=0 * lin.decoupling_gain), T_d),
             ("magnetic stiffness x 1.1", lin.replace(stiffness=1.1 * lin.stiffness), T_d)]
    rows = []
    for label, L, td in cases:
        row = [label]
        for name, (axis, size) in steps.items():
            a = AXES.index(axis)
            ref = np.zeros(6)
            ref[a] = size
            t, y = closed_loop_step(L, g, ref, duration=after, derivative_time_constant=td)
            row.append(_fmt(step_figures(t, y[:, a], size)))
        rows.append(row)
    return rows


def run(quick=False):
    hb = REPO / "tables" / "halbach.h5"
    if quick or not hb.exists():
        tbl, what = get_table("four_disc", True)
        xg, yg = tbl.stator.array_centers()
        pose = [float(xg[len(xg) // 2]) + 0.005, float(yg[len(yg) // 2]) - 0.004, 0.022, 0.0, 0.0, 0.1]
        mover, gains, delay, damping, amp = "four_disc", None, 0.0, None, Amplifier(9.0)
        steps = {"x": ("x", 2e-4), "z": ("z", 2e-4), "yaw": ("yaw", math.radians(0.5))}
        after = 0.4
    else:
        tbl, what = load(hb), "tables/halbach.h5"
        pose = [0.0, 0.0, HALBACH_Z, 0.0, 0.0, 0.0]
        mover, gains, delay, damping, amp = "halbach", "thesis", THESIS_DELAY, THESIS_DAMPING, Amplifier(10.0)
        steps = {"x": ("x", 0.008), "z": ("z", 0.001), "yaw": ("yaw", math.radians(1.0))}
        after = AFTER
    _log("linear: linearize ...")
    lin = linearize(mover, pose, table=tbl, amplifier=amp, delay=delay, damping=damping)
    g = resolve_gains(gains, tbl.mover, tbl.stator)
    T_d = derivative_time_constant_for(tbl.stator)
    kw = dict(mover=mover, table=tbl, gains=gains, delay=delay, damping=damping, noise="none", amplifier=amp,
              progress=False)
    _log("linear: simulator hold run ...")
    base = simulate(trajectory=TrajectoryBuilder(pose).hold(HOLD + after).build("hold"), **kw)
    k0 = int(round(HOLD * 1000))
    rows = []
    for name, (axis, size) in steps.items():
        a = AXES.index(axis)
        ref = np.zeros(6)
        ref[a] = size
        t, y = closed_loop_step(lin, g, ref, duration=after, derivative_time_constant=T_d)
        _log(f"linear: simulator {name} step ...")
        r = simulate(trajectory=TrajectoryBuilder(pose).hold(HOLD).step(after, **{axis: size}).build(name), **kw)
        n = min(len(t), len(r.t) - k0, len(base.t) - k0)
        sim = r.actual[k0:k0 + n, a] - base.actual[k0:k0 + n, a]
        fl, fs = step_figures(t[:n], y[:n, a], size), step_figures(t[:n], sim, size)
        diff = float(np.abs(sim - y[:n, a]).max() / abs(size))
        unit = "mm" if a < 3 else "deg"
        shown = size * 1e3 if a < 3 else math.degrees(size)
        rows.append([f"{shown:g} {unit} in {axis}", _fmt(fl), _fmt(fs),
                     _fmt(THESIS[name]) if mover == "halbach" else "-", f"{100 * diff:.1f} %"])
    sens = _sensitivity(lin, g, T_d, steps, after)
    ev = np.linalg.eigvals(lin.continuous_without_delay()[0])
    S = lin.stiffness
    notes = (f"{what} at pose {np.round(pose, 4).tolist()} (m, rad); rise 10-90 % (s) / 2 % settling (s) / overshoot "
             f"(%); 'max |difference|': linear against simulated response, relative to the step. Stiffness diagonal "
             f"(N/m x3, N m/rad x3): {', '.join(f'{v:.4g}' for v in np.diag(S))}; open-loop unstable poles "
             f"{', '.join(f'{v:.3g}' for v in np.sort(ev.real[ev.real > 1e-9])[::-1]) or 'none'} 1/s; decoupling at "
             f"the measured pose cancels the stiffness to {np.abs(lin.K @ lin.decoupling_gain + S).max() / np.abs(S).max():.2e} "
             "(max |K G + S| / max |S|: the table's error).")
    notes += ("\n\nSensitivity (the linear model, same steps; each row changes one quantity from the first row's; "
              "rise s / settling s / overshoot %; settling '-': not within 2 % by the end):\n\n"
              + _table_md(sens, ["change"] + [f"{k} step" for k in steps]))
    return {"title": "linear model: closed-loop steps of linearize + the 1 kHz controller, against the simulator "
                     "and the thesis",
            "header": ["step", "linear model", "simulator (no noise)", "thesis (MagFloor, cameras)",
                       "max |difference|"],
            "rows": rows, "notes": notes}
