"""Rigid-body equations of motion of a levitated mover (Newton-Euler about its origin; the centre
of mass at the origin, or offset from it: ``rigid_body_derivative_com``).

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
def kinematic_rates(y, out):
    """The kinematic part of dy/dt into ``out``: dp/dt = v, and dq/dt = q * (0, w) / 2."""
    out[0] = y[3]
    out[1] = y[4]
    out[2] = y[5]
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
    out[3] = (wrench[0] - damping[0] * vx) / mass
    out[4] = (wrench[1] - damping[1] * vy) / mass
    out[5] = (wrench[2] - damping[2] * vz) / mass - gravity
    kinematic_rates(y, out)
    wx = y[10]
    wy = y[11]
    wz = y[12]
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
def rigid_body_derivative_com(y, wrench, mass, inertia, com, ic_inv, gravity, damping, R, out):
    """``rigid_body_derivative`` for a centre of mass at ``com`` (3,: m, mover frame) off the origin.

    ``inertia`` (3,) is about the origin, ``ic_inv`` (3, 3) the inverse of the inertia about the
    centre of mass (body frame). In the body frame, with the origin's acceleration a and
    F, T the net force and torque about the origin (gravity acting at the centre of mass):
    m (a + dw/dt x c + w x (w x c)) = F and I_o dw/dt + w x I_o w + m c x a = T, solved as
    I_c dw/dt = T - w x I_o w - c x F', F' = F - m w x (w x c), a = F' / m - dw/dt x c.
    """
    quaternion_matrix(y[6:10], R)
    vx = y[3]
    vy = y[4]
    vz = y[5]
    kinematic_rates(y, out)
    wx = y[10]
    wy = y[11]
    wz = y[12]
    ox = R[0, 0] * wx + R[0, 1] * wy + R[0, 2] * wz
    oy = R[1, 0] * wx + R[1, 1] * wy + R[1, 2] * wz
    oz = R[2, 0] * wx + R[2, 1] * wy + R[2, 2] * wz
    # net force and torque about the origin, system frame (gravity -m g e_z at r = R c)
    fx = wrench[0] - damping[0] * vx
    fy = wrench[1] - damping[1] * vy
    fz = wrench[2] - damping[2] * vz - mass * gravity
    rx = R[0, 0] * com[0] + R[0, 1] * com[1] + R[0, 2] * com[2]
    ry = R[1, 0] * com[0] + R[1, 1] * com[1] + R[1, 2] * com[2]
    tx = wrench[3] - damping[3] * ox - ry * mass * gravity
    ty = wrench[4] - damping[4] * oy + rx * mass * gravity
    tz = wrench[5] - damping[5] * oz
    # to the body frame
    Fb0 = R[0, 0] * fx + R[1, 0] * fy + R[2, 0] * fz
    Fb1 = R[0, 1] * fx + R[1, 1] * fy + R[2, 1] * fz
    Fb2 = R[0, 2] * fx + R[1, 2] * fy + R[2, 2] * fz
    Tb0 = R[0, 0] * tx + R[1, 0] * ty + R[2, 0] * tz
    Tb1 = R[0, 1] * tx + R[1, 1] * ty + R[2, 1] * tz
    Tb2 = R[0, 2] * tx + R[1, 2] * ty + R[2, 2] * tz
    c0 = com[0]
    c1 = com[1]
    c2 = com[2]
    # w x c, then w x (w x c)
    u0 = wy * c2 - wz * c1
    u1 = wz * c0 - wx * c2
    u2 = wx * c1 - wy * c0
    F0 = Fb0 - mass * (wy * u2 - wz * u1)
    F1 = Fb1 - mass * (wz * u0 - wx * u2)
    F2 = Fb2 - mass * (wx * u1 - wy * u0)
    ix = inertia[0]
    iy = inertia[1]
    iz = inertia[2]
    h0 = Tb0 - (wy * iz * wz - wz * iy * wy) - (c1 * F2 - c2 * F1)
    h1 = Tb1 - (wz * ix * wx - wx * iz * wz) - (c2 * F0 - c0 * F2)
    h2 = Tb2 - (wx * iy * wy - wy * ix * wx) - (c0 * F1 - c1 * F0)
    a0 = ic_inv[0, 0] * h0 + ic_inv[0, 1] * h1 + ic_inv[0, 2] * h2
    a1 = ic_inv[1, 0] * h0 + ic_inv[1, 1] * h1 + ic_inv[1, 2] * h2
    a2 = ic_inv[2, 0] * h0 + ic_inv[2, 1] * h1 + ic_inv[2, 2] * h2
    out[10] = a0
    out[11] = a1
    out[12] = a2
    # the origin's acceleration: F' / m - (dw/dt) x c, back to the system frame
    b0 = F0 / mass - (a1 * c2 - a2 * c1)
    b1 = F1 / mass - (a2 * c0 - a0 * c2)
    b2 = F2 / mass - (a0 * c1 - a1 * c0)
    out[3] = R[0, 0] * b0 + R[0, 1] * b1 + R[0, 2] * b2
    out[4] = R[1, 0] * b0 + R[1, 1] * b1 + R[1, 2] * b2
    out[5] = R[2, 0] * b0 + R[2, 1] * b1 + R[2, 2] * b2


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
