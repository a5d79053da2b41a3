"""A coil seen from the mover: the geometry the coil-table builder, its analysis and the runtime
share, written once.

All coils are the same part, axes along the system's, top centre c_j. At the mover pose (p, R)
the coil's top centre in the mover frame is c = R^T (c_j - p) and its orientation there R^T.
When the mover maps onto itself under a quarter turn, the coil is turned into the first quadrant
by S = Rz(-k 90 deg) (``rotation.quadrant``): the point S c and the orientation S R^T, whose x-y-z
angles have the yaw reduced modulo the coil's own symmetry period (a square coil: 90 deg).
A coil is *active* when its centre lies in the square |c_x|, |c_y| <= half side that is centred
on the mover and turns with it (thesis Section 4.3).
"""
import math

import numpy as np

from wrenchtab.base.jit import kernel, realtime_kernel
from wrenchtab.physics.kernels.rotation import euler_xyz, quadrant, rotate_xy, rotation_entries


@realtime_kernel
def mover_frame_point(r, dx, dy, dz):
    """R^T d for R's entries ``r`` (row-major) and d = (dx, dy, dz): a system-frame offset from the
    mover origin in the mover frame."""
    return (r[0] * dx + r[3] * dy + r[6] * dz,
            r[1] * dx + r[4] * dy + r[7] * dz,
            r[2] * dx + r[5] * dy + r[8] * dz)


@realtime_kernel
def coil_angles(r, k, period, out):
    """Roll, pitch, yaw (out[0:3]) of S R^T, S = Rz(-k 90 deg), R's entries ``r`` row-major: the
    orientation of a coil (axes along the system's) in the mover frame, turned into the first
    quadrant; yaw modulo the coil's ``period``."""
    if k == 0:
        q00, q01, q02, q12 = r[0], r[3], r[6], r[7]
    elif k == 1:   # rows (row 1, -row 0) of R^T
        q00, q01, q02, q12 = r[1], r[4], r[7], -r[6]
    elif k == 2:
        q00, q01, q02, q12 = -r[0], -r[3], -r[6], -r[7]
    else:          # rows (-row 1, row 0)
        q00, q01, q02, q12 = -r[1], -r[4], -r[7], r[6]
    roll, pitch, yaw = euler_xyz(q00, q01, q02, q12, r[8])
    out[0] = roll
    out[1] = pitch
    yaw = yaw % period
    if yaw >= period:  # rounding of the modulo
        yaw -= period
    out[2] = yaw


@realtime_kernel
def coil_face_rise(a, r_out, uz, vz):
    """How far (m) the highest point of a coil's top face rises above its centre, along the mover's
    z, when the coil's x and y axes have the z components ``uz``, ``vz`` in the mover frame: the
    rounded-square planform (straight half length ``a``, outer corner radius ``r_out``) rises
    a (|u_z| + |v_z|) + r sqrt(u_z^2 + v_z^2)."""
    return a * (abs(uz) + abs(vz)) + r_out * math.hypot(uz, vz)


@kernel
def coil_face_gaps(nodes, a, r_out, zb, out):
    """``out[p]``: depth (m) below the magnets' bottom plane (z = ``zb`` in the mover frame) of the
    highest point of the top face of a coil at coil-frame node ``nodes[p]`` = (top centre x, y, z
    in the mover frame, angles of its orientation Q = Rx Ry Rz there); negative above the plane."""
    for p in range(nodes.shape[0]):
        q = rotation_entries(nodes[p, 3], nodes[p, 4], nodes[p, 5])
        out[p] = zb - nodes[p, 2] - coil_face_rise(a, r_out, q[6], q[7])


@kernel
def active_coil_points(centers, pose, half, qsign, period, idx, cxyz, points):
    """The active coils of the mover at ``pose`` (6,) among the coils with top centres ``centers``
    (N, 3), in index order: their indices into ``idx``, their top centres in the mover frame into
    ``cxyz`` (rows), and their first-quadrant coil-frame poses (S c, angles of S R^T, ``qsign`` = 0:
    no turn, k = 0) into ``points`` (rows). Returns the number of active coils."""
    r = rotation_entries(pose[3], pose[4], pose[5])
    ang = np.empty(3)
    m = 0
    for j in range(centers.shape[0]):
        cx, cy, cz = mover_frame_point(r, centers[j, 0] - pose[0], centers[j, 1] - pose[1], centers[j, 2] - pose[2])
        if abs(cx) > half or abs(cy) > half:
            continue
        k = quadrant(cx, cy) if qsign != 0 else 0
        qx, qy = rotate_xy(cx, cy, k)
        coil_angles(r, k, period, ang)
        idx[m] = j
        cxyz[m, 0] = cx
        cxyz[m, 1] = cy
        cxyz[m, 2] = cz
        points[m, 0] = qx
        points[m, 1] = qy
        points[m, 2] = cz
        points[m, 3] = ang[0]
        points[m, 4] = ang[1]
        points[m, 5] = ang[2]
        m += 1
    return m
