"""Converged one-coil wrench references of the Halbach mover at small gaps, for tests/test_fieldmap.py.

An independent computation: nothing here uses wrenchtab's field maps, column integrals, column
rules or coil quadrature. The coil is meshed here (composite Gauss-Legendre, graded in depth),
the field is the closed-form cuboid field at every mesh point -- ``--field closed-form`` (default,
``wrenchtab.physics.kernels.magnet_fields.mover_field``, which agrees with magpylib's ``Cuboid`` to ~1e-13,
tests/test_fields.py) or ``--field magpylib`` (magpylib's ``Cuboid`` itself, slower) -- and
F = -sum j x B, T = -sum (a - p) x (j x B) over the points, about the mover origin, system frame.

Mesh: the winding is cut along the coil axis into layers 0, g, 3 g, 7 g, ... (g = the case's gap,
t_k = g (2^k - 1)), each with ``n_t`` Gauss points in depth and its own in-plane rule of spacing
``kappa * (g + t_top)`` (at most ``d_max``): fine near the magnets, coarse below. In-plane, each
straight section and each corner (radial x angle, angular points per radial node in proportion
to its arc) is a composite Gauss rule of order 4 with panels of at most 4 x spacing. A case is
converged when the mesh (kappa, n_t, d_max) and the refined mesh (kappa / sqrt 2, n_t + 2,
d_max / sqrt 2) agree; the
file stores the refined value and both differences.

Cases: gaps 0.5, 1, 2, 4, 8 mm; coil under the array centre, an edge and a corner (and outside
the array), mover-frame coil centres as in ``POSITIONS``; zero tilt at four yaws and four tilts
(roll, pitch up to +-2 deg), ``ORIENTATIONS``. The gap of a case is the smallest distance, along the mover's z,
between the magnets' bottom plane and the coil's top face; the mover origin sits at
``MOVER_XY`` and at the height that gives that gap. And the ``BESIDE`` cases (orientation
"beside"): coils straddling or beyond an edge or a corner of the mover, tilted toward them, at 0.5,
1 and 2 mm between the mover's lowest magnet point and the coil tops, where part of the coil's
top face rises above the magnets' bottom plane extended (``--beside`` computes only those).

Usage (about an hour on one core for the whole set; ``--merge`` adds cases to an existing file):
    python tests/make_fieldmap_reference.py --out tests/data/halbach_fieldmap_reference.json
"""
import argparse
import datetime
import json
import math
from pathlib import Path
import platform
import sys
import time

import numpy as np


REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import wrenchtab  # noqa: E402
from wrenchtab.physics.kernels.magnet_fields import mover_field  # noqa: E402
from wrenchtab.physics.mover import pack_mover  # noqa: E402
from wrenchtab.physics.rotation import rotation_matrix  # noqa: E402


GAPS = (0.0005, 0.001, 0.002, 0.004, 0.008)
POSITIONS = {"centre": (0.004, 0.007), "edge": (0.160, 0.020), "corner": (0.155, 0.150),
             "outside": (0.215, 0.030)}
DEG = math.pi / 180
# (roll, pitch, yaw) rad: four yaws at zero tilt (0: the coil's sides along the magnet rows, the
# hardest for a column rule), four tilts
ORIENTATIONS = {"flat_a": (0.0, 0.0, 0.3), "flat_b": (0.0, 0.0, 2.0), "flat_c": (0.0, 0.0, 0.0),
                "flat_d": (0.0, 0.0, math.pi / 4),
                "tilt_a": (2 * DEG, 2 * DEG, 0.3), "tilt_b": (-2 * DEG, 1 * DEG, 1.1),
                "tilt_c": (1 * DEG, -2 * DEG, -2.4), "tilt_d": (2 * DEG, -1.5 * DEG, 0.0)}
MOVER_XY = (0.0123, -0.0071)
# coils beside a tilted mover, whose top faces rise above the magnets' bottom plane extended: the
# coil's centre (mover frame, m) beyond an edge or a corner of the magnet footprint (+-165.1 mm), and
# the mover's (roll, pitch) (rad) lowering that side (at yaw BESIDE_YAW = 0 the mover's axes are the
# system's before the tilt); the case's gap is the height of the mover's
# lowest magnet point above the coil tops (z = 0)
BESIDE = {"edge_beyond": ((0.190, 0.020), (0.0, 1.5 * DEG)), "edge_far": ((0.203, -0.060), (0.0, 2.0 * DEG)),
          "corner_beyond": ((0.190, 0.190), (-1.0 * DEG, 1.5 * DEG)),
          "corner_diag": ((0.200, 0.150), (-2.0 * DEG, 1.0 * DEG))}
BESIDE_GAPS = (0.0005, 0.001, 0.002)
BESIDE_YAW = 0.0


def _gauss_panels(a, b, n_points, order=4):
    """About ``n_points`` Gauss points on [a, b]: ceil(n / order) equal panels of ``order`` points."""
    x, w = np.polynomial.legendre.leggauss(order)
    m = max(1, int(math.ceil(n_points / order)))
    e = np.linspace(a, b, m + 1)
    pts = np.concatenate([0.5 * (e0 + e1) + 0.5 * (e1 - e0) * x for e0, e1 in zip(e[:-1], e[1:])])
    wts = np.concatenate([0.5 * (e1 - e0) * w for e0, e1 in zip(e[:-1], e[1:])])
    return pts, wts


def planform(coil, d):
    """In-plane points (N, 2) and area weights x unit current direction (N, 2) of the winding, spacing d."""
    a = coil["inner_width_m"] / 2 - coil["inner_corner_radius_m"]
    rc = (coil["outer_width_m"] - coil["inner_width_m"]) / 2
    r_in = coil["inner_corner_radius_m"]
    along, w_al = _gauss_panels(-a, a, 2 * a / d)
    rad, w_rad = _gauss_panels(0.0, rc, rc / d)
    P, C = [], []
    x_s = coil["inner_width_m"] / 2 + rad
    X, Y = np.meshgrid(x_s, along, indexing="ij")
    W = np.outer(w_rad, w_al)
    quarter_p = [np.column_stack([X.ravel(), Y.ravel()])]
    quarter_c = [np.column_stack([np.zeros(W.size), W.ravel()])]
    for r, wr in zip(r_in + rad, w_rad):
        phi, wphi = _gauss_panels(0.0, 0.5 * math.pi, r * 0.5 * math.pi / d)
        quarter_p.append(np.column_stack([a + r * np.cos(phi), a + r * np.sin(phi)]))
        quarter_c.append(np.column_stack([-np.sin(phi), np.cos(phi)]) * (wr * wphi * r)[:, None])
    qp, qc = np.concatenate(quarter_p), np.concatenate(quarter_c)
    for q in range(4):
        c, s = round(math.cos(q * math.pi / 2)), round(math.sin(q * math.pi / 2))
        rot = np.array([[c, -s], [s, c]], dtype=float)
        P.append(qp @ rot.T)
        C.append(qc @ rot.T)
    return np.concatenate(P), np.concatenate(C)


def coil_mesh(coil, gap, kappa, n_t, d_max=0.002):
    """Points (N, 3) in the coil frame (top centre at 0, winding z in [-H, 0]) and current elements
    (N, 3) per ampere, graded in depth for a coil whose nearest point is ``gap`` from the magnets."""
    H = coil["height_m"]
    jmag = coil["turns"] / ((coil["outer_width_m"] - coil["inner_width_m"]) / 2 * H)
    edges = [0.0]
    while edges[-1] < H:
        edges.append(min(H, gap * (2 ** len(edges) - 1)))
    xt, wt = np.polynomial.legendre.leggauss(n_t)
    pts, cur = [], []
    for t0, t1 in zip(edges[:-1], edges[1:]):
        p2, c2 = planform(coil, min(d_max, kappa * (gap + t0)))
        for x, w in zip(xt, wt):
            t = 0.5 * (t0 + t1) + 0.5 * (t1 - t0) * x
            pts.append(np.column_stack([p2, np.full(len(p2), -t)]))
            cur.append(np.column_stack([c2 * (0.5 * (t1 - t0) * w * jmag), np.zeros(len(p2))]))
    return np.concatenate(pts), np.concatenate(cur)


def magnets_bottom(desc):
    """z (m) of the magnets' lowest plane in the mover frame."""
    low = np.inf
    for m in desc["magnets"]:
        rot = np.asarray(m["rotation"])
        half = np.abs(rot) @ (0.5 * np.asarray(m["size_m"]))
        low = min(low, m["center_m"][2] - half[2])
    return low


def case_geometry(desc, coil, gap, position, orientation):
    """Mover pose (6,) and coil top centre (3,) (system frame) of one case."""
    roll, pitch, yaw = orientation
    R = rotation_matrix(roll, pitch, yaw)
    c, s = math.cos(yaw), math.sin(yaw)
    cm = np.asarray(POSITIONS[position])
    C = np.array([MOVER_XY[0] + c * cm[0] - s * cm[1], MOVER_XY[1] + s * cm[0] + c * cm[1], 0.0])
    a = coil["inner_width_m"] / 2 - coil["inner_corner_radius_m"]
    r_out = coil["inner_corner_radius_m"] + (coil["outer_width_m"] - coil["inner_width_m"]) / 2
    g1, g2 = R[0, 2], R[1, 2]  # mover-frame z of the coil's x and y axes
    support = a * (abs(g1) + abs(g2)) + r_out * math.hypot(g1, g2)
    zb = magnets_bottom(desc["mover"])
    # depth of the coil top's nearest point: zb - (g1 (Cx - px) + g2 (Cy - py) - R22 pz + support) = gap
    pz = (gap - zb + g1 * (C[0] - MOVER_XY[0]) + g2 * (C[1] - MOVER_XY[1]) + support) / R[2, 2]
    return np.array([MOVER_XY[0], MOVER_XY[1], pz, roll, pitch, yaw]), C


def case_geometry_beside(mover, gap, name):
    """Mover pose (6,) and coil top centre (3,) (system frame) of a case of ``BESIDE``: the mover at
    MOVER_XY with its lowest magnet point ``gap`` above the coil tops."""
    (cx, cy), (roll, pitch) = BESIDE[name]
    pose = np.array([MOVER_XY[0], MOVER_XY[1], 0.0, roll, pitch, BESIDE_YAW])
    pose[2] = gap - float(mover.lowest_points(pose[None])[0])
    R = rotation_matrix(roll, pitch, BESIDE_YAW)
    C = pose[:3] + R @ np.array([cx, cy, 0.0])
    C[2] = 0.0
    return pose, C


def wrench(desc, pose, C, pts, cur, field="closed-form", arrays=None):
    """One-coil wrench (6,) per ampere, system frame, torque about the mover origin."""
    p = np.asarray(pose[:3])
    R = rotation_matrix(*pose[3:])
    a_sys = C[None] + pts
    if field == "magpylib":
        sys.path.insert(0, str(REPO / "tests"))
        from reference import mover_collection
        B = np.empty_like(a_sys)
        for k in range(0, len(a_sys), 200_000):
            B[k:k + 200_000] = mover_collection(desc["mover"], pose).getB(a_sys[k:k + 200_000])
    else:
        am = np.ascontiguousarray((a_sys - p) @ R)  # R^T (a - p), mover frame
        Bm = np.empty_like(am)
        mover_field(am, *arrays, Bm)
        B = Bm @ R.T
    f = np.cross(cur, B)
    return np.concatenate([-f.sum(0), -np.cross(a_sys - p, f).sum(0)])


def rel(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(REPO / "tests" / "data" / "halbach_fieldmap_reference.json"))
    ap.add_argument("--kappa", type=float, default=1.0, help="in-plane spacing / (gap + depth) of the mesh")
    ap.add_argument("--n-t", type=int, default=6, help="Gauss points per depth layer")
    ap.add_argument("--d-max", type=float, default=0.002, help="largest in-plane spacing (m)")
    ap.add_argument("--field", default="closed-form", choices=["closed-form", "magpylib"])
    ap.add_argument("--gaps", default=None, help="comma-separated gaps (m), default all")
    ap.add_argument("--cases", default=None, help="comma-separated position:orientation filters")
    ap.add_argument("--orientations", default=None, help="comma-separated orientation names, default all")
    ap.add_argument("--merge", action="store_true", help="add the cases to those already in --out")
    ap.add_argument("--beside", action="store_true", help="only the cases of coils beside a tilted mover (BESIDE)")
    args = ap.parse_args(argv)
    desc = wrenchtab.describe("halbach", "magfloor", wrenchtab.FieldModel("exact"))
    coil = desc["stator"]["coil"]
    arrays = pack_mover(wrenchtab.get_mover("halbach"))
    gaps = GAPS if args.gaps is None else tuple(float(g) for g in args.gaps.split(","))
    want = None if args.cases is None else set(args.cases.split(","))
    out = []
    t_all = time.perf_counter()
    mover = wrenchtab.get_mover("halbach")
    families = [] if args.beside else [(gap, pos, oname, orient) for gap in gaps for pos in POSITIONS
                                       for oname, orient in ORIENTATIONS.items()]
    families += [(gap, name, "beside", None) for gap in BESIDE_GAPS for name in BESIDE] if (
        args.beside or args.gaps is None) else []
    for gap, pos, oname, orient in families:
        if True:
            if True:
                if pos == "outside" and not oname.startswith("flat"):
                    continue
                if want is not None and f"{pos}:{oname}" not in want:
                    continue
                if args.orientations is not None and oname not in args.orientations.split(","):
                    continue
                t = time.perf_counter()
                if oname == "beside":
                    pose, C = case_geometry_beside(mover, gap, pos)
                else:
                    pose, C = case_geometry(desc, coil, gap, pos, orient)
                res = []
                r2 = math.sqrt(2)
                for kappa, n_t, d_max in ((args.kappa, args.n_t, args.d_max),
                                          (args.kappa / r2, args.n_t + 2, args.d_max / r2)):
                    pts, cur = coil_mesh(coil, gap, kappa, n_t, d_max)
                    res.append((wrench(desc, pose, C, pts, cur, args.field, arrays), len(pts)))
                (k0, n0), (k1, n1) = res
                d = rel(k0, k1)
                out.append({"gap_m": gap, "position": pos, "orientation": oname, "pose": pose.tolist(),
                            "coil_xyz_m": C.tolist(), "K": k1.tolist(), "K_coarse": k0.tolist(),
                            "refinement_difference": d, "mesh_points": [n0, n1]})
                print(f"gap {gap * 1e3:.1f} mm {pos:<8} {oname}: |K| {np.linalg.norm(k1):.4g}, refinement "
                      f"difference {d:.1e} ({n0:,} / {n1:,} points, {time.perf_counter() - t:.0f} s)", flush=True)
    generator = "tests/make_fieldmap_reference.py " + " ".join(argv if argv is not None else sys.argv[1:])
    if args.merge and Path(args.out).exists():
        old = json.loads(Path(args.out).read_text())
        keys = {(c["gap_m"], c["position"], c["orientation"]) for c in out}
        out = [c for c in old["cases"] if (c["gap_m"], c["position"], c["orientation"]) not in keys] + out
        generator = old["generator"] + "; " + generator
    doc = {"what": "one-coil wrench per ampere (Fx, Fy, Fz N/A; Tx, Ty, Tz N m/A about the mover origin, "
                   "system frame) of the halbach preset over one magfloor coil; pose = mover (x, y, z m, "
                   "roll, pitch, yaw rad), coil_xyz_m = the coil's top centre",
           "generator": generator,
           "field": args.field, "mesh": {"kappa": args.kappa, "n_t": args.n_t, "d_max_m": args.d_max,
                                         "refined": {"kappa": args.kappa / math.sqrt(2), "n_t": args.n_t + 2,
                                                     "d_max_m": args.d_max / math.sqrt(2)}},
           "max_refinement_difference": max(c["refinement_difference"] for c in out),
           "created": datetime.datetime.now(datetime.timezone.utc).astimezone().isoformat(timespec="seconds"),
           "machine": platform.platform(), "seconds": round(time.perf_counter() - t_all, 1), "cases": out}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {args.out}: {len(out)} cases, max refinement difference {doc['max_refinement_difference']:.1e}")
    return doc


if __name__ == "__main__":
    main()
