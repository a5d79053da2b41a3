"""Whether field maps cover a coil at a pose: the coil's extreme depths, lateral reach and tilt.

The coil is the prism of its rounded-square planform (straight half length a, outer corner
radius r) along its axis; in the mover frame its top face's depths below the magnets' bottom
plane span zb - a_z -+ (a (|u_z| + |v_z|) + r sqrt(u_z^2 + v_z^2)) (u, v: the coil's x and y axes
in the mover frame), the bottom face the same plus H e_z, and its reach in x is
max(|a_x|, |a_x - H e_x|) + a (|u_x| + |v_x|) + r sqrt(u_x^2 + v_x^2) (the same in y).
The kernel only measures; the layer above turns a status into an error message.
"""
import math

from wrenchtab.base.jit import realtime_kernel
from wrenchtab.physics.kernels.coil_frame import coil_face_rise
from wrenchtab.physics.kernels.rotation import rotation_entries


COVERED = 0
TILT = 1
TOP_SHALLOW = 2
TOP_DEEP = 3
BOTTOM = 4
LATERAL = 5


@realtime_kernel
def coverage_status(poses, coil_xyz, geo, limits, info):
    """First (pose, coil) the maps do not cover: returns a status code (``COVERED`` when all are)
    and writes (pose index, coil index, value, second value) into ``info`` (4,).

    geo: (a, r_out, H, zb, ...) as ``map_wrench``; limits (6,): largest tilt (rad), top depth range
    (m), bottom depth range (m), lateral extent (m).
    """
    a = geo[0]
    ro = geo[1]
    H = geo[2]
    zb = geo[3]
    nc = coil_xyz.shape[1]
    for p in range(poses.shape[0]):
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_entries(poses[p, 3], poses[p, 4], poses[p, 5])
        tilt = math.acos(min(1.0, max(-1.0, r22)))
        if tilt > limits[0] + 1e-12:
            info[0] = p
            info[1] = 0
            info[2] = tilt
            return TILT
        sz = coil_face_rise(a, ro, r02, r12)
        ex = coil_face_rise(a, ro, r00, r10)
        ey = coil_face_rise(a, ro, r01, r11)
        cp = p if coil_xyz.shape[0] != 1 else 0
        for c in range(nc):
            dx = coil_xyz[cp, c, 0] - poses[p, 0]
            dy = coil_xyz[cp, c, 1] - poses[p, 1]
            dz = coil_xyz[cp, c, 2] - poses[p, 2]
            ax = r00 * dx + r10 * dy + r20 * dz
            ay = r01 * dx + r11 * dy + r21 * dz
            az = r02 * dx + r12 * dy + r22 * dz
            s_lo = zb - az - sz
            s_hi = zb - az + sz
            info[0] = p
            info[1] = c
            if s_lo < limits[1] - 1e-12:
                info[2] = s_lo
                return TOP_SHALLOW
            if s_hi > limits[2] + 1e-12:
                info[2] = s_hi
                return TOP_DEEP
            if s_lo + H * r22 < limits[3] - 1e-12 or s_hi + H * r22 > limits[4] + 1e-12:
                info[2] = s_lo + H * r22
                info[3] = s_hi + H * r22
                return BOTTOM
            reach = max(max(abs(ax), abs(ax - H * r20)) + ex, max(abs(ay), abs(ay - H * r21)) + ey)
            if reach > limits[5] + 1e-12:
                info[2] = reach
                return LATERAL
    return COVERED
