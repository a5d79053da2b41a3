"""An independent fine-mesh wrench reference for the tests, built on magpylib's analytic fields.

Nothing here uses wrenchtab's kernels or quadrature rule: the coil mesh is a composite
Gauss-Legendre mesh (sub-divided sections, height in graded layers), the field comes from
magpylib, the mover orientation from scipy.
"""
import math

import magpylib as magpy
import numpy as np
from scipy.spatial.transform import Rotation


def coil_mesh(outer, inner, r_in, height, turns, n_sub=(2, 4, 2), n_gauss=4,
              layers=(0.0, 0.002, 0.005, 0.01, 0.02, 0.04)):
    """Points (m) and current elements (A m per A) of one coil centred at the origin, top at z=0."""
    x, w = np.polynomial.legendre.leggauss(n_gauss)

    def composite(a, b, n):
        edges = np.linspace(a, b, n + 1)
        pts = np.concatenate([0.5 * (e0 + e1) + 0.5 * (e1 - e0) * x for e0, e1 in zip(edges[:-1], edges[1:])])
        wts = np.concatenate([0.5 * (e1 - e0) * w for e0, e1 in zip(edges[:-1], edges[1:])])
        return pts, wts

    rc = 0.5 * (outer - inner)
    a = 0.5 * inner - r_in
    jmag = turns / (rc * height)
    depths = [d for d in layers if d < height] + [height]  # layer edges below the top (m)
    zw = [composite(-d1, -d0, 1) for d0, d1 in zip(depths[:-1], depths[1:])]
    zs = np.concatenate([p_ for p_, _ in zw])
    wz = np.concatenate([w_ for _, w_ in zw])
    s_along, ws_along = composite(-a, a, n_sub[0])
    rad, wrad = composite(0.0, rc, n_sub[2])
    phi, wphi = composite(0.0, 0.5 * math.pi, n_sub[1])
    pts, cur = [], []
    for q in range(4):
        c, s = round(math.cos(q * math.pi / 2)), round(math.sin(q * math.pi / 2))
        rot = np.array([[c, -s], [s, c]])
        # straight section along +y at x in [inner/2, outer/2]
        X, Y, Z = np.meshgrid(0.5 * inner + rad, s_along, zs, indexing="ij")
        W = np.einsum("i,j,k->ijk", wrad, ws_along, wz)
        xy = np.stack([X.ravel(), Y.ravel()], axis=1) @ rot.T
        d = np.array([0.0, 1.0]) @ rot.T
        pts.append(np.column_stack([xy, Z.ravel()]))
        cur.append(np.outer(W.ravel() * jmag, [d[0], d[1], 0.0]))
        # corner centred at (a, a), angle 0 .. pi/2
        RHO, PHI, Z = np.meshgrid(r_in + rad, phi, zs, indexing="ij")
        W = np.einsum("i,j,k->ijk", wrad, wphi, wz) * RHO
        xy = np.stack([a + RHO.ravel() * np.cos(PHI.ravel()), a + RHO.ravel() * np.sin(PHI.ravel())], axis=1) @ rot.T
        t = np.stack([-np.sin(PHI.ravel()), np.cos(PHI.ravel())], axis=1) @ rot.T
        pts.append(np.column_stack([xy, Z.ravel()]))
        cur.append(np.column_stack([t * (W.ravel() * jmag)[:, None], np.zeros(W.size)]))
    return np.concatenate(pts), np.concatenate(cur)


def mover_collection(desc, pose):
    """magpylib Collection of a mover described as by ``wrenchtab describe --json``, at ``pose``."""
    rot = Rotation.from_euler("XYZ", pose[3:6])  # intrinsic x-y-z: R = Rx Ry Rz
    coll = magpy.Collection()
    for m in desc["magnets"]:
        orient = rot * Rotation.from_matrix(np.array(m["rotation"]))
        pos = rot.apply(m["center_m"]) + np.asarray(pose[:3])
        pol = m["remanence_T"] * np.asarray(m["magnetization_axis"], float)
        if m["shape"] == "disc":
            src = magpy.magnet.Cylinder(polarization=pol, dimension=(m["diameter_m"], m["height_m"]),
                                        position=pos, orientation=orient)
        else:
            src = magpy.magnet.Cuboid(polarization=pol, dimension=m["size_m"], position=pos,
                                      orientation=orient)
        coll.add(src)
    return coll


def reference_wrench(desc, pose, coils, **mesh):
    """K (6, n) at ``pose`` for the coil indices ``coils`` of ``desc`` (describe --json content)."""
    c = desc["stator"]["coil"]
    pts, cur = coil_mesh(c["outer_width_m"], c["inner_width_m"], c["inner_corner_radius_m"],
                         c["height_m"], c["turns"], **mesh)
    centers = np.asarray(desc["stator"]["coil_centers_m"])[coils]
    allp = (centers[:, None, :] + pts[None]).reshape(-1, 3)
    b = mover_collection(desc["mover"], pose).getB(allp).reshape(len(coils), -1, 3)
    f = np.cross(cur[None], b)  # force on each coil element per ampere
    arm = (centers[:, None, :] + pts[None]) - np.asarray(pose[:3])
    force = -f.sum(axis=1)
    torque = -np.cross(arm, f).sum(axis=1)
    return np.vstack([force.T, torque.T])
