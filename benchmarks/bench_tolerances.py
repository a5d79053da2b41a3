"""A machine as built against its nominal model: how far K moves, and what the closed loop shows.

1. The model's distance from a machine drawn from tolerances (``wrenchtab.physics.tolerances``):
   per random pose of the operating range, max |K_built - K_nominal| / max |K_nominal| over the
   active coils (K_built includes each coil's gain), median and 90th percentile over the poses;
   next to it the same measure of the table against the nominal model (its interpolation error).
2. Closed loop: the same experiment flown against the nominal machine and against built ones
   (seeds 0, 1, 2), the controller always with the nominal table: max tracking error per axis and
   the mean |current| per active coil while hovering at the start.
"""
from pathlib import Path
import sys

import numpy as np

from wrenchtab.physics.presets import get_mover, get_stator
from wrenchtab.physics.tolerances import perturb
from wrenchtab.physics.wrench_model import wrench_matrix

REPO = Path(__file__).resolve().parent.parent
AXES = ("x", "y", "z", "roll", "pitch", "yaw")


def _log(msg):
    print(msg, file=sys.stderr, flush=True)


def _poses(rng, n, mover):
    if mover == "halbach":
        return np.column_stack([rng.uniform(-0.9, 0.9, n), rng.uniform(-0.6, 0.6, n), rng.uniform(0.0185, 0.0200, n),
                                rng.uniform(-0.002, 0.002, n), rng.uniform(-0.002, 0.002, n),
                                rng.uniform(0, 2 * np.pi, n)])
    return np.column_stack([rng.uniform(-0.15, 0.15, n), rng.uniform(-0.15, 0.15, n), rng.uniform(0.018, 0.028, n),
                            rng.uniform(-0.1, 0.1, n), rng.uniform(-0.1, 0.1, n), rng.uniform(0, 2 * np.pi, n)])


def k_distance(mover, stator, preset, seed, poses, table=None):
    """(model-to-machine errors, table-to-model errors or None) per pose."""
    mv, st = get_mover(mover), get_stator(stator)
    m = perturb(mv, st, preset, seed)
    e, et = [], []
    for p in poses:
        if table is not None:
            d = table.decouple(p)
            coils = d.coils[d.coils >= 0]
        else:
            coils = st.active_coils_at(p)
        K0 = wrench_matrix(mv, st, p, coils=coils)
        K1 = wrench_matrix(m.mover, m.stator, p, coils=coils)  # the built stator's coil gains included
        s = np.abs(K0).max()
        e.append(np.abs(K1 - K0).max() / s)
        if table is not None:
            et.append(np.abs(d.K[:, d.coils >= 0] - K0).max() / s)
    return np.array(e), (np.array(et) if et else None)


def _fly(exp, table, **kw):
    from wrenchtab.sim import simulate
    r = simulate(exp, table=table, progress=False, **kw)
    s = r.summary
    k = int(round(0.15 * 1000))
    hover = float(np.abs(r.currents[k // 2:k]).sum(axis=1).mean() / max(1, np.count_nonzero(r.currents[k // 2])))
    err = []
    for a in AXES:
        e = s["tracking_error"].get(a)
        err.append("free" if e is None else (f"{e['max'] * 1e3:.3g}" if e["units"] == "m" else
                                             f"{np.degrees(e['max']):.3g}"))
    return ["lost at %.3f s" % s["lost"]["time_s"] if s["lost"] else "no"] + err + [f"{hover:.3f}"]


def run(quick=False):
    from .tables import get_table
    rng = np.random.default_rng(0)
    rows = []
    fd, what = get_table("four_disc", quick)
    n = 20 if quick else 200
    cases = [("four_disc", "proto64", "typical", fd)]
    hb = REPO / "tables" / "halbach.h5"
    if not quick and hb.exists():
        from wrenchtab.runtime.table import load
        hbt = load(hb)
        # (magnet tolerances on the Halbach mover break its symmetry: its field maps then cover the
        # whole extent, an hour's build here; the coil heights alone use the nominal maps)
        cases += [("halbach", "magfloor", "thesis-coil-heights", hbt)]
    for mover, stator, preset, tbl in cases:
        _log(f"tolerances: K of {mover} on {stator}, {preset} ...")
        e, et = k_distance(mover, stator, preset, 0, _poses(rng, n if mover != "halbach" else n // 4, mover), tbl)
        rows.append([f"{mover} on {stator}", preset, f"{np.median(e):.3g} / {np.percentile(e, 90):.3g}",
                     f"{np.median(et):.3g} / {np.percentile(et, 90):.3g}", f"{np.median(e) / np.median(et):.2g}"])
    notes = ""
    if not quick:
        fly_rows = []
        runs = [("paper-four-translation", fd, "typical", (0, 1, 2))]
        if hb.exists():
            runs.append(("thesis-step-x", hbt, "thesis-coil-heights", (0,)))
        for exp, tbl, preset, seeds in runs:
            _log(f"tolerances: {exp} nominal ...")
            fly_rows.append([exp, "nominal"] + _fly(exp, tbl))
            for s in seeds:
                _log(f"tolerances: {exp} {preset} seed {s} ...")
                fly_rows.append([exp, f"{preset}, seed {s}"] + _fly(exp, tbl, plant_tolerances=preset, tolerance_seed=s))
        from .common import table as md
        notes = ("Closed loop (the nominal table in the controller; max |tracking error| in mm and deg; hover: mean "
                 "|current| per active coil over 75-150 ms, A):\n\n"
                 + md(fly_rows, ["experiment", "plant", "lost"] + [f"{a} max" for a in AXES] + ["hover A/coil"]))
    return {"title": "tolerances: the nominal model against machines as built",
            "header": ["system", "tolerances (seed 0)", "model vs machine: median / p90",
                       "table vs model: median / p90", "ratio of medians"],
            "rows": rows, "notes": notes}
