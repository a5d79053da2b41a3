"""Orientation conventions: R = Rx(roll) Ry(pitch) Rz(yaw) (paper eq. 4), angles in rad."""
import math

import numpy as np


def rotation_matrix(roll, pitch, yaw):
    """R = Rx(roll) Ry(pitch) Rz(yaw), shape (3, 3)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rx @ ry @ rz


def euler_xyz(rot):
    """(roll, pitch, yaw) with R = Rx Ry Rz; pitch in [-pi/2, pi/2]."""
    pitch = math.asin(max(-1.0, min(1.0, rot[0, 2])))
    roll = math.atan2(-rot[1, 2], rot[2, 2])
    yaw = math.atan2(-rot[0, 1], rot[0, 0])
    return roll, pitch, yaw
