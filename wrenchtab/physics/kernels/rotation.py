"""The orientation convention R = Rx(roll) Ry(pitch) Rz(yaw) (paper eq. 4) and the quarter turns
S = Rz(-k 90 deg), written once.

Every kernel that needs R, or one of its rows, takes its entries from ``rotation_entries``; every
extraction of x-y-z Euler angles from a rotation goes through ``euler_xyz``; every quarter turn of
a point or of a wrench's rows through ``quadrant`` / ``rotate_xy`` / ``back_rotation``.
``wrenchtab.physics.rotation`` builds the NumPy matrices and angles from them, and the exported C
decoupler has the same expressions in one function each.
"""
import math

from wrenchtab.base.jit import kernel, realtime_kernel


@realtime_kernel
def rotation_entries(roll, pitch, yaw):
    """The nine entries of R = Rx(roll) Ry(pitch) Rz(yaw), row-major (angles in rad)."""
    cr = math.cos(roll)
    sr = math.sin(roll)
    cp = math.cos(pitch)
    sp = math.sin(pitch)
    cy = math.cos(yaw)
    sy = math.sin(yaw)
    return (cp * cy, -cp * sy, sp,
            sr * sp * cy + cr * sy, -sr * sp * sy + cr * cy, -sr * cp,
            -cr * sp * cy + sr * sy, cr * sp * sy + sr * cy, cr * cp)


@realtime_kernel
def euler_xyz(r00, r01, r02, r12, r22):
    """(roll, pitch, yaw) (rad) of R = Rx(roll) Ry(pitch) Rz(yaw) from its entries R[0, 0], R[0, 1],
    R[0, 2], R[1, 2], R[2, 2]: pitch = asin R02 in [-pi/2, pi/2], roll = atan2(-R12, R22),
    yaw = atan2(-R01, R00)."""
    return (math.atan2(-r12, r22), math.asin(min(1.0, max(-1.0, r02))), math.atan2(-r01, r00))


@kernel
def rotation_matrices(angles, out):
    """``out[p]`` (3, 3) = R of ``angles[p]`` = (roll, pitch, yaw) for every row p of ``angles`` (P, 3)."""
    for p in range(angles.shape[0]):
        e = rotation_entries(angles[p, 0], angles[p, 1], angles[p, 2])
        for k in range(9):
            out[p, k // 3, k % 3] = e[k]


@kernel
def euler_angles(R, out):
    """``out[p]`` = (roll, pitch, yaw) of the rotation ``R[p]`` (P, 3, 3), as ``euler_xyz``."""
    for p in range(R.shape[0]):
        a = euler_xyz(R[p, 0, 0], R[p, 0, 1], R[p, 0, 2], R[p, 1, 2], R[p, 2, 2])
        out[p, 0] = a[0]
        out[p, 1] = a[1]
        out[p, 2] = a[2]


@realtime_kernel
def quadrant(dx, dy):
    """k such that S = Rz(-k 90 deg) maps (dx, dy) into x >= 0, y >= 0."""
    if dx >= 0.0 and dy >= 0.0:
        return 0
    if dx < 0.0 and dy >= 0.0:
        return 1
    if dx < 0.0:
        return 2
    return 3


@realtime_kernel
def rotate_xy(dx, dy, k):
    """S (dx, dy) for S = Rz(-k 90 deg)."""
    if k == 0:
        return dx, dy
    if k == 1:
        return dy, -dx
    if k == 2:
        return -dx, -dy
    return -dy, dx


@realtime_kernel
def back_rotation(k):
    """(c, s) of S^T = [[c, s], [-s, c]] for S = Rz(-k 90 deg): a wrench's rows are rotated back by it."""
    if k == 0:
        return 1.0, 0.0
    if k == 1:
        return 0.0, -1.0
    if k == 2:
        return -1.0, 0.0
    return 0.0, 1.0
