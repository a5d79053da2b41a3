"""A coil table's view of a pose: each active coil's pose in the mover frame (turned into the
first quadrant when the mover has the quarter-turn symmetry), how close its top face comes to
the magnets, and the wrench of one coil at a coil-frame node (continued along z where the field
model does not reach). Used offline (planner, verify, builder); the runtime kernel finds the
coils' poses itself in ``kernels.coiltable``.
"""
import math

import numpy as np

from .rotation import rotation_matrices


def coil_frame_points(centers, half, quarter_sign, pose):
    """(stator indices (m,), coil-frame poses (m, 6)) of the coils whose centres lie in the
    rotating activation square of half side ``half`` at mover ``pose``: top centre S R^T (c - p)
    and orientation angles (roll, pitch of Q = S R^T, its yaw modulo the coil's quarter turn),
    S the quarter turn k * 90 deg that brings the coil into the first quadrant (k = 0 when
    ``quarter_sign`` is 0)."""
    p = np.asarray(pose, dtype=float)
    R = rotation_matrices(p[None, 3:6])[0]
    c = (np.asarray(centers) - p[:3]) @ R
    act = np.flatnonzero((np.abs(c[:, 0]) <= half) & (np.abs(c[:, 1]) <= half))
    pts = np.empty((len(act), 6))
    for i, j in enumerate(act):
        cx, cy = c[j, 0], c[j, 1]
        k = (0 if cx >= 0 and cy >= 0 else 1 if cx < 0 <= cy else 2 if cx < 0 else 3) if quarter_sign else 0
        a = k * math.pi / 2
        S = np.array([[math.cos(a), math.sin(a), 0.0], [-math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
        Q = S @ R.T
        pts[i, :3] = S @ c[j]
        pts[i, 3] = math.atan2(-Q[1, 2], Q[2, 2])
        pts[i, 4] = math.asin(max(-1.0, min(1.0, Q[0, 2])))
        pts[i, 5] = math.atan2(-Q[0, 1], Q[0, 0]) % (0.5 * math.pi)
    return act, pts


def coil_face_gaps(mover, coil, nodes):
    """Depth (m) below the magnets' bottom plane of the highest point of the top face of a coil at
    each coil-frame node (P, 6): the coil's rounded-square planform (straight half length a,
    outer corner radius r), tilted by Q = Rx Ry Rz(node angles), rises
    a (|u_z| + |v_z|) + r sqrt(u_z^2 + v_z^2) above its centre (u, v: the coil's x and y axes in
    the mover frame). Negative where the face reaches above the plane."""
    nodes = np.atleast_2d(nodes)
    zb = float(mover.lowest_points(np.zeros((1, 6)))[0])
    Q = rotation_matrices(nodes[:, 3:6])
    uz, vz = Q[:, 2, 0], Q[:, 2, 1]
    rise = coil.straight_half_length * (np.abs(uz) + np.abs(vz)) + coil.outer_corner_radius * np.hypot(uz, vz)
    return zb - nodes[:, 2] - rise


COVER_MARGIN = 1e-9  # m: nodes this close to a model's smallest depth count as not covered


def coil_covered(wm, nodes):
    """Which coil-frame nodes the model ``wm`` computes: all for the direct model; for a model
    with a smallest depth (field maps), those whose coil top face is at least that deep."""
    lim = wm.min_coil_depth
    if lim is None:
        return np.ones(len(nodes), bool)
    return coil_face_gaps(wm.mover, wm.stator.coil, nodes) >= lim + COVER_MARGIN


CONTINUATION_STEP = 1.5e-3  # m: spacing of the three depths a continued node is extrapolated from


def coil_frame_wrenches(wm, nodes, serial=False):
    """W (P, 6, 1): the wrench per ampere, in the mover frame with the torque about the mover
    origin, of one coil whose top centre sits at ``nodes[:, 0:3]`` in the mover frame with the
    orientation Q = Rx Ry Rz(``nodes[:, 3:6]``) there. Computed as the mover at the origin with
    R = Q^T and the coil (axes along the system's) at R c."""
    Q = rotation_matrices(nodes[:, 3:6])
    R = np.transpose(Q, (0, 2, 1))
    pitch = np.arcsin(np.clip(R[:, 0, 2], -1.0, 1.0))
    roll = np.arctan2(-R[:, 1, 2], R[:, 2, 2])
    yaw = np.arctan2(-R[:, 0, 1], R[:, 0, 0])
    poses = np.column_stack([np.zeros((len(nodes), 3)), roll, pitch, yaw])
    coil = np.einsum("pij,pj->pi", R, nodes[:, 0:3])[:, None, :]
    K = wm.compute(poses, coil, serial=serial)  # system frame
    W = np.empty_like(K)
    W[:, 0:3] = np.einsum("pji,pjc->pic", R, K[:, 0:3])
    W[:, 3:6] = np.einsum("pji,pjc->pic", R, K[:, 3:6])
    return W


def continued_coil_wrenches(wm, nodes, serial=False):
    """``coil_frame_wrenches`` where the model ``wm`` covers the node; elsewhere (a field model
    of limited reach, the coil's face shallower than it serves) the quadratic in z through the
    model's values at the same x, y and angles at the three depths z*, z* - h, z* - 2 h (h =
    ``CONTINUATION_STEP``), z* the shallowest covered one. Continuous at the boundary, and a
    function of the node alone (so a table stays the same bit for bit however it is chunked)."""
    nodes = np.ascontiguousarray(nodes, dtype=float)
    lim = wm.min_coil_depth
    if lim is None:
        return coil_frame_wrenches(wm, nodes, serial=serial)
    gap = coil_face_gaps(wm.mover, wm.stator.coil, nodes)
    ok = gap >= lim + COVER_MARGIN
    if ok.all():
        return coil_frame_wrenches(wm, nodes, serial=serial)
    W = np.empty((len(nodes), 6, 1))
    if ok.any():
        W[ok] = coil_frame_wrenches(wm, nodes[ok], serial=serial)
    u = nodes[~ok]
    z_top = u[:, 2] + (gap[~ok] - (lim + 2 * COVER_MARGIN))  # deeper: the face gap lim + 2 margins
    t = (u[:, 2] - z_top) / CONTINUATION_STEP
    pts = np.concatenate([u, u, u])
    n = len(u)
    for j in range(3):
        pts[j * n:(j + 1) * n, 2] = z_top - j * CONTINUATION_STEP
    # the depths depend on the node's x, y and angles only: the nodes of one column share them
    uniq, inv = np.unique(pts, axis=0, return_inverse=True)
    V = coil_frame_wrenches(wm, uniq, serial=serial)[inv.reshape(-1)]
    w0 = 0.5 * (t + 1) * (t + 2)
    w1 = -t * (t + 2)
    w2 = 0.5 * t * (t + 1)
    W[~ok] = w0[:, None, None] * V[:n] + w1[:, None, None] * V[n:2 * n] + w2[:, None, None] * V[2 * n:]
    return W
