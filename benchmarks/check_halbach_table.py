"""Two checks of a built ``tables/halbach.h5`` against the physics, outside the table's own model:

* hover: the largest coil current of the minimum-norm hover solution (the 6.6 kg mover's weight,
  no torque) at x = y = -38.1 mm (a MagFloor coil centre) and two other places, yaw 0 and 45 deg,
  gaps 4.5, 6.5 and 7.5 mm, from the direct field-map model and from the table (the thesis reports
  that at this place and 45 deg the mover cannot be held with its 10 A coils);
* direct: K of the table against the direct model (exact cuboid fields, (6, 4, 6) quadrature, which
  converges at gaps of several mm) and against the field maps, at random poses with 6.5 - 7.5 mm
  gaps anywhere over the floor, any yaw, tilt up to 1.15 deg.

    python -m benchmarks.check_halbach_table [--poses 12]
"""
import argparse
import math
from pathlib import Path
import time

import numpy as np

import wrenchtab
from wrenchtab import FieldModel, WrenchModel


TABLE = Path(__file__).resolve().parent.parent / "tables" / "halbach.h5"
G = 9.80665


def hover(t, wm):
    w = np.array([0.0, 0.0, t.mover.mass * G, 0.0, 0.0, 0.0])
    print("hover, max |i| of the min-norm solution (A): direct maps / table")
    for gap in (4.5, 6.5, 7.5):
        for x, y, yaw in ((-0.0381, -0.0381, 45), (-0.0381, -0.0381, 0), (0.0, 0.0, 45), (0.0, 0.0381, 45)):
            pose = np.array([x, y, 0.0127 + gap * 1e-3, 0.0, 0.0, math.radians(yaw)])
            d = t.decouple(pose)
            act = d.coils >= 0
            K = wm.wrench_matrix(pose, d.coils[act])
            i_dir = np.linalg.pinv(K) @ w
            i_tab = d.K_pinv[act] @ w
            print(f"  gap {gap} mm, ({x * 1e3:.1f}, {y * 1e3:.1f}) mm, yaw {yaw:2d} deg, {act.sum()} coils: "
                  f"{np.abs(i_dir).max():.2f} / {np.abs(i_tab).max():.2f}")


def direct(t, wm, n, seed=7):
    ex = WrenchModel("halbach", "magfloor", FieldModel("exact"))
    rng = np.random.default_rng(seed)
    e_tab, e_map = [], []
    t0 = time.perf_counter()
    for _ in range(n):
        pose = np.array([rng.uniform(-0.8, 0.8), rng.uniform(-0.6, 0.6), 0.0127 + rng.uniform(0.0065, 0.0075),
                         rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02), rng.uniform(-math.pi, math.pi)])
        d = t.decouple(pose)
        act = d.coils >= 0
        Ke = ex.wrench_matrix(pose, d.coils[act])
        e_tab.append(np.linalg.norm(d.K[:, act] - Ke) / np.linalg.norm(Ke))
        e_map.append(np.linalg.norm(wm.wrench_matrix(pose, d.coils[act]) - Ke) / np.linalg.norm(Ke))
    print(f"direct model, {n} poses ({time.perf_counter() - t0:.0f} s): relative K error median / max: "
          f"table {np.median(e_tab):.2e} / {np.max(e_tab):.2e}, maps {np.median(e_map):.2e} / {np.max(e_map):.2e}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--table", default=str(TABLE))
    ap.add_argument("--poses", type=int, default=12)
    args = ap.parse_args(argv)
    t = wrenchtab.load(args.table)
    wm = WrenchModel("halbach", "magfloor")
    hover(t, wm)
    direct(t, wm, args.poses)


if __name__ == "__main__":
    main()
