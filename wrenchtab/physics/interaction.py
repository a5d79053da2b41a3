"""The magnetic wrench of one mover's magnets on another's (mover-mover interaction).

Each magnet of the target mover is uniformly magnetised, M = B_r / mu_0, so its magnetic charges
sit on its surface with density sigma = M . n (A/m): for each magnetisation part
(``Magnet.magnetization_parts``) on the two faces normal to the part's axis, or, for a disc
magnetised across its axis, on its side (sigma = M cos phi).
The force on it in the source mover's field is F = integral of sigma B_src dA over those faces,
and the torque about a point o is integral of (r - o) x sigma B_src dA (the magnet's own
dipole torque is part of it). B_src is the exact field of the source's magnets
(``mover.field_at``); the faces are integrated by tensor Gauss-Legendre rules (cuboid faces),
Gauss-Legendre in radius x uniform in angle (disc faces) or uniform in angle x Gauss-Legendre in
height (a disc's side). Valid while the movers do not touch:
the faces of the target lie outside the source's magnets.
"""
import math

import numpy as np

from wrenchtab.base.checks import count, vector

from .mover import field_at
from .rotation import rotation_matrix


DEFAULT_ORDER = 6     # Gauss-Legendre points per face direction


def _face_charges(mover, order):
    """Charge points of ``mover``'s magnets in its own frame: (points (q, 3) m, charge (q,) A m
    = sigma dA)."""
    g, wg = np.polynomial.legendre.leggauss(order)
    pts, q = [], []
    for m in mover.magnets:
        for what, rot, half, br in m.magnetization_parts():
            M = br / (4e-7 * math.pi)
            if what == "transverse":          # side charges M cos(phi), phi from the part's +x
                n_ang = 8 * order
                ang = 2 * math.pi * (np.arange(n_ang) + 0.5) / n_ang
                A, Z = np.meshgrid(ang, g * half[2], indexing="ij")
                W = np.cos(A) * (2 * math.pi / n_ang) * half[0] * (wg[None, :] * half[2])
                local = np.column_stack([(half[0] * np.cos(A)).ravel(), (half[0] * np.sin(A)).ravel(), Z.ravel()])
                pts.append(local @ rot.T + m.center)
                q.append(M * W.ravel())
                continue
            if m.shape == "disc":
                rr = 0.5 * (g + 1.0) * half[0]
                wr = 0.5 * wg * half[0]
                n_ang = 4 * order
                ang = 2 * math.pi * (np.arange(n_ang) + 0.5) / n_ang
                R, A = np.meshgrid(rr, ang, indexing="ij")
                W = (wr[:, None] * rr[:, None] * (2 * math.pi / n_ang)) * np.ones_like(A)
                u, v = R * np.cos(A), R * np.sin(A)
            else:
                U, V = np.meshgrid(g * half[0], g * half[1], indexing="ij")
                W = np.outer(wg, wg) * half[0] * half[1]
                u, v = U, V
            for sign in (1.0, -1.0):
                local = np.column_stack([u.ravel(), v.ravel(), np.full(u.size, sign * half[2])])
                pts.append(local @ rot.T + m.center)
                q.append(sign * M * W.ravel())
    return np.vstack(pts), np.concatenate(q)


def interaction_wrench(source, source_pose, target, target_pose, order=DEFAULT_ORDER):
    """Force and torque (6,) of ``source``'s magnets on ``target``'s.

    Parameters
    ----------
    source, target : Mover
    source_pose, target_pose : array-like, shape (6,)
        Poses (x, y, z in m; roll, pitch, yaw in rad; R = Rx Ry Rz), system frame.
    order : int
        Gauss-Legendre points per face direction.

    Returns
    -------
    ndarray, shape (6,)
        (Fx, Fy, Fz) N and (Tx, Ty, Tz) N m on the target, torque about the target's origin,
        system frame.
    """
    sp = vector(source_pose, 6, "source pose", "m, rad")
    tp = vector(target_pose, 6, "target pose", "m, rad")
    order = count(order, "face quadrature order", 1, 64)
    local, q = _face_charges(target, order)
    R = rotation_matrix(*tp[3:6])
    arm = local @ R.T                       # r - o in the system frame
    B = field_at(source, sp, arm + tp[:3])
    dF = q[:, None] * B
    return np.concatenate([dF.sum(axis=0), np.cross(arm, dF).sum(axis=0)])
