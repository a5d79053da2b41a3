"""Two checks of a built ``tables/halbach.h5`` against the physics, outside the table's own model:

* hover: the largest coil current of the minimum-norm hover solution (the 6.6 kg mover's weight,
  no torque) at x = y = -38.1 mm (a MagFloor coil centre) and two other places, yaw 0 and 45 deg,
  gaps 4.5, 6.5 and 7.5 mm, from the direct field-map model and from the table (the thesis reports
  that at this place and 45 deg the mover cannot be held with its 10 A coils);
* direct: K of the table against the direct model (exact cuboid fields, (6, 4, 6) quadrature, which
  converges at gaps of several mm) and against the field maps, at random poses with 6.5 - 7.5 mm
  gaps anywhere over the floor, any yaw, tilt up to 1.15 deg;
* near contact: poses of the table's range (centre gap 0.5-7.5 mm, tilt up to 1.5 deg) where a coil
  comes within the field maps' smallest served gap (0.45 mm) of a magnet, which the maps refuse as
  a reference: the table's columns of those coils against the direct model at (24, 24, 24)
  quadrature (converged there to ~1.5e-4, measured against (32, 32, 32)).

    python -m benchmarks.check_halbach_table [--poses 12] [--near 10]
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


def near_contact(t, wm, n, seed=0):
    from wrenchtab.analysis.verify import parse_region, sample_poses
    from wrenchtab.physics.contact import coil_cuts_magnets, coil_frame_nodes
    ex = WrenchModel("halbach", "magfloor", FieldModel("exact", quadrature_order=(24, 24, 24)))
    box = parse_region("z=0.0132:0.0202,roll=-0.02618:0.02618,pitch=-0.02618:0.02618", t)
    centers = t.stator.coil_centers()
    lo = wm.field_map.settings.min_gap
    e_tab, e_map, gaps = [], [], []
    t0 = time.perf_counter()
    for pose in sample_poses(t, 400, seed, box):
        d = t.decouple(pose)
        cols = np.flatnonzero(d.active)
        nodes = coil_frame_nodes(pose[None], centers[d.coils[cols]][None])[0]
        near = cols[coil_cuts_magnets(t.mover, t.stator.coil, nodes, below=lo)]
        if not len(near):
            continue
        Ke = ex.wrench_matrix(pose, d.coils[near])
        Km = wm.compute(pose[None], centers[d.coils[near]][None], strict=False)[0]
        e_tab.append(np.linalg.norm(d.K[:, near] - Ke) / np.linalg.norm(Ke))
        e_map.append(np.linalg.norm(Km - Ke) / np.linalg.norm(Ke))
        gaps.append(float(t.mover.lowest_points(pose[None])[0]))
        if len(e_tab) >= n:
            break
    print(f"near contact, {len(e_tab)} poses ({time.perf_counter() - t0:.0f} s), lowest magnet point "
          f"{1e3 * min(gaps):.2f}-{1e3 * max(gaps):.2f} mm above the coils; relative error of the near coils' "
          f"columns median / max: table {np.median(e_tab):.2e} / {np.max(e_tab):.2e}, maps continued "
          f"{np.median(e_map):.2e} / {np.max(e_map):.2e}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--table", default=str(TABLE))
    ap.add_argument("--poses", type=int, default=12)
    ap.add_argument("--near", type=int, default=10, help="near-contact poses (0: skip)")
    args = ap.parse_args(argv)
    t = wrenchtab.load(args.table)
    wm = WrenchModel("halbach", "magfloor")
    hover(t, wm)
    direct(t, wm, args.poses)
    if args.near:
        near_contact(t, wm, args.near)


if __name__ == "__main__":
    main()
