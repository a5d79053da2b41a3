"""A coil table's view of a pose: each active coil's pose in the mover frame (turned into the
first quadrant when the mover has the quarter-turn symmetry), how close its top face comes to
the magnets, whether it cuts them, and the wrench of one coil at a coil-frame node. Used offline (planner, verify, builder, error messages); the geometry is
``wrenchtab.physics.kernels.coil_frame``'s, which the runtime's kernel uses too.
"""
import math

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


def coil_reach_error(wm, nodes):
    """None when the model ``wm`` reaches every coil-frame node (P, 6), else a sentence naming the
    worst node: the map model serves coil faces down to a height above the magnets' bottom plane
    (``WrenchModel.min_coil_depth``, negative), the direct model every node."""
    lim = wm.min_coil_depth
    if lim is None or not len(nodes):
        return None
    gap = coil_face_gaps(wm.mover, wm.stator.coil, nodes)
    k = int(np.argmin(gap))
    if gap[k] >= lim:
        return None
    return (f"at the coil-frame node (x, y, z) = ({nodes[k, 0] * 1e3:.4g}, {nodes[k, 1] * 1e3:.4g}, "
            f"{nodes[k, 2] * 1e3:.4g}) mm, (roll, pitch, yaw) = ({math.degrees(nodes[k, 3]):.4g}, "
            f"{math.degrees(nodes[k, 4]):.4g}, {math.degrees(nodes[k, 5]):.4g}) deg the coil's top face "
            + _height_text(gap[k], "reaches") + ", beyond the field model's reach: it serves faces up to "
            + _height_text(lim, "") .strip())


def _height_text(gap, verb):
    if gap < 0:
        return f"{verb} {-gap * 1e3:.4g} mm above the magnets' bottom plane"
    return f"{'is only' if verb else ''} {gap * 1e3:.4g} mm below the magnets' bottom plane"


def coil_frame_wrenches(wm, nodes, serial=False):
    """W (P, 6, 1): the wrench per ampere, in the mover frame with the torque about the mover
    origin, of one coil whose top centre sits at ``nodes[:, 0:3]`` in the mover frame with the
    orientation Q = Rx Ry Rz(``nodes[:, 3:6]``) there. Computed as the mover at the origin with
    R = Q^T and the coil (axes along the system's) at R c. A node where the coil cuts the magnets
    gets the model's value there too (the field continued through the magnets: no pose reaches it,
    but a table's cells next to contact interpolate toward it)."""
    nodes = np.ascontiguousarray(nodes, dtype=float)
    Q = rotation_matrices(nodes[:, 3:6])
    R = np.ascontiguousarray(np.transpose(Q, (0, 2, 1)))
    poses = np.column_stack([np.zeros((len(nodes), 3)), euler_angles(R)])
    coil = np.einsum("pij,pj->pi", R, nodes[:, 0:3])[:, None, :]
    K = wm.compute(poses, coil, serial=serial, strict=False)  # system frame
    W = np.empty_like(K)
    W[:, 0:3] = np.einsum("pji,pjc->pic", R, K[:, 0:3])
    W[:, 3:6] = np.einsum("pji,pjc->pic", R, K[:, 3:6])
    return W
