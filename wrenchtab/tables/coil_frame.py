"""A coil table's view of a pose: each active coil's pose in the mover frame (turned into the
first quadrant when the mover has the quarter-turn symmetry), how close its top face comes to
the magnets, and the wrench of one coil at a coil-frame node (continued along z where the field
model does not reach). Used offline (planner, verify, builder, error messages); the geometry is
``wrenchtab.physics.kernels.coil_frame``'s, which the runtime's kernel uses too.
"""
import numpy as np

from wrenchtab.physics.coil import COIL_PERIOD
from wrenchtab.physics.kernels import coil_frame as _fast
from wrenchtab.physics.rotation import euler_angles, rotation_matrices


def active_coils(centers, half, quarter_sign, pose):
    """The coils whose centres lie in the rotating activation square of half side ``half`` at mover
    ``pose``, in index order: (indices (m,), top centres in the mover frame R^T (c - p) (m, 3), and
    first-quadrant coil-frame poses (m, 6): S R^T (c - p) and the angles of S R^T, yaw modulo the
    coil's quarter turn), S the quarter turn that brings the coil into the first quadrant
    (none when ``quarter_sign`` is 0). The runtime's activation rule, in
    ``wrenchtab.physics.kernels.coil_frame``."""
    c = np.ascontiguousarray(centers, dtype=float)
    n = len(c)
    idx = np.empty(n, dtype=np.int64)
    cxyz = np.empty((n, 3))
    pts = np.empty((n, 6))
    m = _fast.active_coil_points(c, np.ascontiguousarray(pose, dtype=float), float(half), int(quarter_sign),
                                 COIL_PERIOD, idx, cxyz, pts)
    return idx[:m], cxyz[:m], pts[:m]


def coil_frame_points(centers, half, quarter_sign, pose):
    """(stator indices (m,), coil-frame poses (m, 6)) of the active coils at mover ``pose``
    (``active_coils``)."""
    idx, _, pts = active_coils(centers, half, quarter_sign, pose)
    return idx, pts


def coil_face_gaps(mover, coil, nodes):
    """Depth (m) below the magnets' bottom plane of the highest point of the top face of a coil at
    each coil-frame node (P, 6) (``wrenchtab.physics.kernels.coil_frame.coil_face_rise``);
    negative where the face reaches above the plane."""
    nodes = np.ascontiguousarray(np.atleast_2d(nodes), dtype=float)
    zb = float(mover.lowest_points(np.zeros((1, 6)))[0])
    out = np.empty(len(nodes))
    _fast.coil_face_gaps(nodes, coil.straight_half_length, coil.outer_corner_radius, zb, out)
    return out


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
    R = np.ascontiguousarray(np.transpose(Q, (0, 2, 1)))
    poses = np.column_stack([np.zeros((len(nodes), 3)), euler_angles(R)])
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
