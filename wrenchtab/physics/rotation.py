"""Orientation conventions: R = Rx(roll) Ry(pitch) Rz(yaw) (paper eq. 4), angles in rad.

NumPy faces of the kernels in ``wrenchtab.physics.kernels.rotation`` (one formula each)."""
import numpy as np

from wrenchtab.physics.kernels.rotation import (euler_angles as _euler_angles, euler_xyz as _euler_xyz,
                                                rotation_entries, rotation_matrices as _rotation_matrices)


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
    """(roll, pitch, yaw) with R = Rx Ry Rz of one rotation matrix (3, 3); pitch in [-pi/2, pi/2]."""
    r = np.asarray(rot, dtype=float)
    return _euler_xyz(float(r[0, 0]), float(r[0, 1]), float(r[0, 2]), float(r[1, 2]), float(r[2, 2]))


def euler_angles(R):
    """(roll, pitch, yaw) of each rotation of ``R`` (P, 3, 3): shape (P, 3)."""
    R = np.ascontiguousarray(np.asarray(R, dtype=float).reshape(-1, 3, 3))
    out = np.empty((len(R), 3))
    _euler_angles(R, out)
    return out
