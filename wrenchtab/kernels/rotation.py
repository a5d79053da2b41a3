"""The orientation convention R = Rx(roll) Ry(pitch) Rz(yaw) (paper eq. 4), written once.

Every kernel that needs R, or one of its rows, takes its entries from ``rotation_entries``;
``wrenchtab.rotation`` builds the NumPy matrices from it, and the exported C decoupler has the
same nine expressions in one function.
"""
import math

from .jit import kernel, realtime_kernel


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


@kernel
def rotation_matrices(angles, out):
    """``out[p]`` (3, 3) = R of ``angles[p]`` = (roll, pitch, yaw) for every row p of ``angles`` (P, 3)."""
    for p in range(angles.shape[0]):
        e = rotation_entries(angles[p, 0], angles[p, 1], angles[p, 2])
        for k in range(9):
            out[p, k // 3, k % 3] = e[k]
