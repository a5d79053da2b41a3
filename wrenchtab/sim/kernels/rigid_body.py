"""Rigid-body equations of motion of a levitated mover (Newton-Euler, centre of mass at the origin).

State vector ``y`` (13,): position p (3, m) and velocity v (3, m/s) of the mover origin in the
system frame; attitude quaternion q = (w, x, y, z) (4) with R(q) mapping mover-frame vectors to
the system frame; angular velocity omega (3, rad/s) in the mover (body) frame. The applied wrench
is a force and a torque about the mover origin, both in the system frame (the rows of K).
"""
import math

from wrenchtab.base.jit import kernel


STATE_SIZE = 13


@kernel
def quaternion_matrix(q, out):
    """R(q) (3, 3) of the unit quaternion q = (w, x, y, z) (normalised here) into ``out``."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    w = q[0] / n
    x = q[1] / n
    y = q[2] / n
    z = q[3] / n
    out[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    out[0, 1] = 2.0 * (x * y - w * z)
    out[0, 2] = 2.0 * (x * z + w * y)
    out[1, 0] = 2.0 * (x * y + w * z)
    out[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    out[1, 2] = 2.0 * (y * z - w * x)
    out[2, 0] = 2.0 * (x * z - w * y)
    out[2, 1] = 2.0 * (y * z + w * x)
    out[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@kernel
def euler_quaternion(roll, pitch, yaw, out):
    """q of R = Rx(roll) Ry(pitch) Rz(yaw) (paper eq. 4) into ``out`` (4,): qx * qy * qz."""
    cr = math.cos(0.5 * roll)
    sr = math.sin(0.5 * roll)
    cp = math.cos(0.5 * pitch)
    sp = math.sin(0.5 * pitch)
    cy = math.cos(0.5 * yaw)
    sy = math.sin(0.5 * yaw)
    # qx qy = (cr cp, sr cp, cr sp, sr sp); then times qz = (cy, 0, 0, sy)
    a0 = cr * cp
    a1 = sr * cp
    a2 = cr * sp
    a3 = sr * sp
    out[0] = a0 * cy - a3 * sy
    out[1] = a1 * cy + a2 * sy
    out[2] = a2 * cy - a1 * sy
    out[3] = a3 * cy + a0 * sy


@kernel
def state_pose(y, R, out):
    """Pose (x, y, z m; roll, pitch, yaw rad, yaw in (-pi, pi]) of state ``y`` into ``out`` (6,);
    ``R`` (3, 3) receives the rotation."""
    quaternion_matrix(y[6:10], R)
    out[0] = y[0]
    out[1] = y[1]
    out[2] = y[2]
    s = R[0, 2]
    if s > 1.0:
        s = 1.0
    elif s < -1.0:
        s = -1.0
    out[4] = math.asin(s)
    out[3] = math.atan2(-R[1, 2], R[2, 2])
    out[5] = math.atan2(-R[0, 1], R[0, 0])


@kernel
def rigid_body_derivative(y, wrench, mass, inertia, gravity, damping, R, out):
    """dy/dt (13,) into ``out`` for state ``y`` under ``wrench`` (6,: N, N m about the origin,
    system frame), gravity ``gravity`` (m/s^2, along -z), and linear damping ``damping`` (6,:
    N s/m on v, N m s/rad on the system-frame angular velocity). ``R`` (3, 3) is scratch.

    Newton: m dv/dt = F - c_v v - m g e_z. Euler, in the body frame with principal moments I:
    I dw/dt = R^T T - w x (I w). Attitude: dq/dt = q * (0, w) / 2.
    """
    quaternion_matrix(y[6:10], R)
    vx = y[3]
    vy = y[4]
    vz = y[5]
    out[0] = vx
    out[1] = vy
    out[2] = vz
    out[3] = (wrench[0] - damping[0] * vx) / mass
    out[4] = (wrench[1] - damping[1] * vy) / mass
    out[5] = (wrench[2] - damping[2] * vz) / mass - gravity
    qw = y[6]
    qx = y[7]
    qy = y[8]
    qz = y[9]
    wx = y[10]
    wy = y[11]
    wz = y[12]
    out[6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    out[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    out[8] = 0.5 * (qw * wy + qz * wx - qx * wz)
    out[9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    # angular velocity in the system frame, for the damping torque
    ox = R[0, 0] * wx + R[0, 1] * wy + R[0, 2] * wz
    oy = R[1, 0] * wx + R[1, 1] * wy + R[1, 2] * wz
    oz = R[2, 0] * wx + R[2, 1] * wy + R[2, 2] * wz
    tx = wrench[3] - damping[3] * ox
    ty = wrench[4] - damping[4] * oy
    tz = wrench[5] - damping[5] * oz
    bx = R[0, 0] * tx + R[1, 0] * ty + R[2, 0] * tz
    by = R[0, 1] * tx + R[1, 1] * ty + R[2, 1] * tz
    bz = R[0, 2] * tx + R[1, 2] * ty + R[2, 2] * tz
    ix = inertia[0]
    iy = inertia[1]
    iz = inertia[2]
    out[10] = (bx - (wy * iz * wz - wz * iy * wy)) / ix
    out[11] = (by - (wz * ix * wx - wx * iz * wz)) / iy
    out[12] = (bz - (wx * iy * wy - wy * ix * wx)) / iz


@kernel
def rk4_combine(y, k1, k2, k3, k4, h, out):
    """out = y + h (k1 + 2 k2 + 2 k3 + k4) / 6, the quaternion renormalised."""
    for i in range(y.shape[0]):
        out[i] = y[i] + h * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) / 6.0
    n = math.sqrt(out[6] * out[6] + out[7] * out[7] + out[8] * out[8] + out[9] * out[9])
    for i in range(6, 10):
        out[i] /= n


@kernel
def rk4_stage(y, k, a, out):
    """out = y + a k (an RK4 stage state)."""
    for i in range(y.shape[0]):
        out[i] = y[i] + a * k[i]
