"""Steps 1-2 of the lookup (paper Section 4.4): the active array and the exact equivalent pose in
the first quadrant, plus the clearance check.

A pose relative to the nearest active-array centre is rotated by S = Rz(-k 90 deg), k in 0..3,
into x >= 0, y >= 0: position *and* orientation (the x-y-z Euler angles of S R re-extracted),
yaw reduced modulo the mover's symmetry period. The rotation maps the square active array onto
itself for any array size n (an even n centres the array on a coil corner, an odd n on a coil
centre), which is what makes the first quadrant of one array enough.
"""
import math

import numpy as np

from wrenchtab.base.jit import realtime_kernel
from wrenchtab.physics.kernels.rotation import euler_xyz, quadrant, rotate_xy, rotation_entries

from .layout import (ERR_NONFINITE, ERR_X_RANGE, ERR_Y_RANGE, F_ORIGIN, F_STEP, F_TOL, F_YAW_PERIOD, I_GRIDS, I_MAGS,
                     I_NMAG, I_NXG, I_NYG, I_SIZE, MAG_AXES, MAG_CENTER, MAG_HALF, MAG_IS_DISC, MAG_STRIDE, OK)


@realtime_kernel
def nearest_index(values, start, n, v):
    """Index i < n minimising |values[start + i] - v| (the first one on a tie)."""
    best = 0
    dist = abs(values[start] - v)
    for i in range(1, n):
        d = abs(values[start + i] - v)
        if d < dist:
            dist = d
            best = i
    return best


@realtime_kernel
def active_array(pose, floats, ints):
    """(first column, first row) of the active array nearest to the pose (paper eqs. 19-22)."""
    g = ints[I_GRIDS]
    return (nearest_index(floats, g, ints[I_NXG], pose[0]),
            nearest_index(floats, g + ints[I_NXG], ints[I_NYG], pose[1]))


@realtime_kernel
def array_center(floats, ints, ix, iy):
    """(x, y) of the centre of the active array (ix, iy)."""
    g = ints[I_GRIDS]
    return floats[g + ix], floats[g + ints[I_NXG] + iy]


@realtime_kernel
def xy_reach(floats, ints):
    """How far (m) from an array centre the table reaches in x and y (the axes are identical)."""
    return floats[F_ORIGIN] + (ints[I_SIZE] - 1) * floats[F_STEP] * (1.0 + floats[F_TOL])


@realtime_kernel
def mover_clearance(pose, floats, ints):
    """Height (m) of the mover's lowest magnet point above the coil top at ``pose``."""
    r = rotation_entries(pose[3], pose[4], pose[5])
    r20 = r[6]
    r21 = r[7]
    r22 = r[8]
    low = np.inf
    for m in range(ints[I_NMAG]):
        o = ints[I_MAGS] + m * MAG_STRIDE
        c = o + MAG_CENTER
        a = o + MAG_AXES
        h = o + MAG_HALF
        cz = r20 * floats[c] + r21 * floats[c + 1] + r22 * floats[c + 2]
        a0 = r20 * floats[a] + r21 * floats[a + 3] + r22 * floats[a + 6]      # z of the magnet's x axis
        a1 = r20 * floats[a + 1] + r21 * floats[a + 4] + r22 * floats[a + 7]  # ... y axis
        a2 = r20 * floats[a + 2] + r21 * floats[a + 5] + r22 * floats[a + 8]  # ... z axis
        if floats[o + MAG_IS_DISC] > 0.5:  # radius floats[h], half height floats[h + 2]
            depth = floats[h + 2] * abs(a2) + floats[h] * math.sqrt(max(0.0, 1.0 - a2 * a2))
        else:
            depth = floats[h] * abs(a0) + floats[h + 1] * abs(a1) + floats[h + 2] * abs(a2)
        low = min(low, pose[2] + cz - depth)
    return low


@realtime_kernel
def boundary_alternative(dx, dy, k, eps):
    """On a quadrant boundary (|dx| or |dy| <= eps) two rotations map the pose into Q1: the
    other one than k, or -1 when there is none."""
    if abs(dx) <= eps:
        pair0, pair1 = (0, 1) if dy >= 0.0 else (3, 2)
    elif abs(dy) <= eps:
        pair0, pair1 = (0, 3) if dx >= 0.0 else (1, 2)
    else:
        return -1
    if k == pair0:
        return pair1
    if k == pair1:
        return pair0
    return -1


@realtime_kernel
def boundary_eps(floats):
    """Distance (m) from a quadrant boundary within which both rotations are tried."""
    return floats[F_TOL] * max(floats[F_STEP], floats[F_STEP + 1])


@realtime_kernel
def q1_angles(pose, floats, k, out):
    """Roll, pitch, yaw (out[0:3]) of the orientation S R, S = Rz(-k 90 deg): x-y-z Euler
    angles re-extracted (exact), yaw reduced modulo the mover's period (0 without a yaw axis)."""
    r = rotation_entries(pose[3], pose[4], pose[5])
    r00 = r[0]
    r01 = r[1]
    r02 = r[2]
    r10 = r[3]
    r11 = r[4]
    r12 = r[5]
    r22 = r[8]
    if k == 0:
        s00, s01, s02, s12 = r00, r01, r02, r12
    elif k == 1:   # S = [[0, 1], [-1, 0]]: rows (r1, -r0)
        s00, s01, s02, s12 = r10, r11, r12, -r02
    elif k == 2:   # S = -I in xy
        s00, s01, s02, s12 = -r00, -r01, -r02, -r12
    else:          # S = [[0, -1], [1, 0]]: rows (-r1, r0)
        s00, s01, s02, s12 = -r10, -r11, -r12, r02
    roll, pitch, yaw = euler_xyz(s00, s01, s02, s12, r22)
    out[0] = roll
    out[1] = pitch
    period = floats[F_YAW_PERIOD]
    if period > 0.0:
        yaw = yaw % period
        if yaw >= period:  # rounding of the modulo
            yaw -= period
    else:
        yaw = 0.0
    out[2] = yaw


@realtime_kernel
def q1_pose_at(pose, floats, ints, ix, iy, k_want, clamp, q, info):
    """The equivalent Q1 pose relative to the active array (ix, iy): q[0:6] = Q1 pose (x, y
    relative to the array centre), info[0:4] = (ix, iy, k, the other valid k on a quadrant
    boundary or -1). ``k_want`` >= 0 forces k. Unless ``clamp``, a pose farther from the array
    centre than the table reaches gives ERR_X_RANGE / ERR_Y_RANGE. Returns a status."""
    cx, cy = array_center(floats, ints, ix, iy)
    dx = pose[0] - cx
    dy = pose[1] - cy
    if not clamp:
        reach = xy_reach(floats, ints)
        if abs(dx) > reach:
            return ERR_X_RANGE
        if abs(dy) > reach:
            return ERR_Y_RANGE
    k = quadrant(dx, dy)
    alt = boundary_alternative(dx, dy, k, boundary_eps(floats))
    if k_want >= 0:
        alt = k if k_want == alt else alt
        k = k_want
    q[0], q[1] = rotate_xy(dx, dy, k)
    q[2] = pose[2]
    q1_angles(pose, floats, k, q[3:6])
    info[0] = ix
    info[1] = iy
    info[2] = k
    info[3] = alt
    return OK


@realtime_kernel
def pose_is_finite(pose):
    for d in range(6):
        if not math.isfinite(pose[d]):
            return False
    return True


@realtime_kernel
def q1_pose(pose, floats, ints, clamp, q, info):
    """Steps 1-2 for the nearest active array (see ``q1_pose_at``); returns a status."""
    if not pose_is_finite(pose):
        return ERR_NONFINITE
    ix, iy = active_array(pose, floats, ints)
    return q1_pose_at(pose, floats, ints, ix, iy, -1, clamp, q, info)
