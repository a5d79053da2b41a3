"""Accuracy against grid resolution: is the paper's 2 mm / 10 deg / 15 deg grid a good trade?

Each variant changes one step of the paper's grid and builds a table over a slice of the
workspace (x, y over the whole first quadrant, z fixed at a grid value, roll and pitch in
[0, 10] deg, yaw over its period), measures the K error at random off-grid poses inside that
slice against the direct model, and reports the memory the *full-range* table at that
resolution would take. Baseline, side by side: the paper's grid.
"""
import math
from pathlib import Path
import tempfile

import numpy as np

from wrenchtab import WrenchModel, load
from wrenchtab.tables.builder import build
from wrenchtab.tables.spec import find_shipped_spec, load_spec, spec_from_dict


VARIANTS = [  # name, xy step (mm), angle step (deg), yaw step (deg)
    ("paper grid", 2.0, 10.0, 15.0),
    ("xy 4 mm", 4.0, 10.0, 15.0),
    ("xy 1 mm", 1.0, 10.0, 15.0),
    ("roll/pitch 5 deg", 2.0, 5.0, 15.0),
    ("yaw 30 deg", 2.0, 10.0, 30.0),
    ("yaw 7.5 deg", 2.0, 10.0, 7.5),
]
QUICK = [("paper grid", 4.0, 10.0, 30.0), ("xy 8 mm", 8.0, 10.0, 30.0)]


def _slice_spec(mover, z_mm, xy, ang, yaw):
    ax = lambda a, b, s, u: dict(start=a, stop=b, step=s, units=u)
    axes = {"x": ax(0.0, 40.0, xy, "mm"), "y": ax(0.0, 40.0, xy, "mm"), "z": ax(z_mm, z_mm, 1.0, "mm"),
            "roll": ax(0.0, 10.0, ang, "deg"), "pitch": ax(0.0, 10.0, ang, "deg")}
    if mover == "four_disc":
        axes["yaw"] = ax(0.0, 90.0, yaw, "deg")
    return spec_from_dict({"name": f"res_{mover}", "mover": mover, "stator": "proto64", "axes": axes})


def _full_bytes(mover, xy, ang, yaw):
    full = load_spec(find_shipped_spec(mover))
    n = 1
    for a in full.axes:
        lo, hi = a.values[0], a.values[-1]
        step = {"x": xy * 1e-3, "y": xy * 1e-3, "roll": math.radians(ang), "pitch": math.radians(ang),
                "yaw": math.radians(yaw)}.get(a.name)
        n *= a.size if step is None else int(round((hi - lo) / step)) + 1
    return n * 6 * full.n_coils * 8, n


def run(quick=False):
    rng = np.random.default_rng(5)
    rows = []
    variants = QUICK if quick else VARIANTS
    with tempfile.TemporaryDirectory() as tmp:
        for mover, z_mm in (("four_disc", 24.0), ("single_disc", 30.35)):
            wm = WrenchModel(mover, "proto64")
            n_s = 40 if quick else 300
            poses = np.column_stack([rng.uniform(0, 0.038, (n_s, 2)), np.full(n_s, z_mm * 1e-3),
                                     rng.uniform(0, math.radians(10), (n_s, 2)),
                                     rng.uniform(0, math.pi / 2, n_s) if mover == "four_disc" else np.zeros(n_s)])
            poses = poses[wm.mover.lowest_points(poses) >= 0]  # physically possible poses only
            central = wm.stator.active_coils(0.0, 0.0)
            direct = wm.wrench_matrix(poses, central)
            base = None
            for name, xy, ang, yaw in variants:
                out = Path(tmp) / f"{mover}_{xy}_{ang}_{yaw}.h5"
                build(_slice_spec(mover, z_mm, xy, ang, yaw), out)
                tbl = load(out, verify=False)
                K = tbl.decouple_many(poses)["K"]
                err = np.linalg.norm(K - direct, axis=(1, 2)) / np.linalg.norm(direct, axis=(1, 2))
                nbytes, npos = _full_bytes(mover, xy, ang, yaw if mover == "four_disc" else 15.0)
                base = base or np.median(err)
                rows.append([mover, name, f"{npos:,}", f"{nbytes / 2**20:,.0f} MiB", f"{np.median(err):.2e}",
                             f"{np.percentile(err, 95):.2e}", f"{err.max():.2e}", f"{np.median(err) / base:.2f}"])
    return {
        "section": "resolution",
        "title": "K error against grid resolution (one step changed at a time; memory of the full-range table)",
        "rows": rows,
        "header": ["mover", "grid", "full-table poses", "full-table memory (float64)", "K rel. err. median",
                   "p95", "max", "median vs paper grid"],
        "notes": "Errors at random off-grid poses inside a slice (x, y in the first quadrant, z on a grid "
                 "value, roll and pitch 0..10 deg, yaw over its period), so z contributes no error here.",
    }
