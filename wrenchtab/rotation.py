"""Orientation conventions: R = Rx(roll) Ry(pitch) Rz(yaw) (paper eq. 4), angles in rad."""
import math

import numpy as np

from .kernels.rotation import rotation_entries, rotation_matrices as _rotation_matrices


def rotation_matrix(roll, pitch, yaw):
    """R = Rx(roll) Ry(pitch) Rz(yaw), shape (3, 3)."""
    return np.array(rotation_entries(float(roll), float(pitch), float(yaw))).reshape(3, 3)


def rotation_matrices(angles):
    """R for each row (roll, pitch, yaw) of ``angles`` (P, 3): shape (P, 3, 3)."""
    a = np.ascontiguousarray(np.asarray(angles, dtype=float).reshape(-1, 3))
    out = np.empty((len(a), 3, 3))
    _rotation_matrices(a, out)
    return out


def euler_xyz(rot):
    """(roll, pitch, yaw) with R = Rx Ry Rz; pitch in [-pi/2, pi/2]."""
    pitch = math.asin(max(-1.0, min(1.0, rot[0, 2])))
    roll = math.atan2(-rot[1, 2], rot[2, 2])
    yaw = math.atan2(-rot[0, 1], rot[0, 0])
    return roll, pitch, yaw
