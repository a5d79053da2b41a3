"""Closed-form integrals of the cuboid-node field along lines parallel to a magnet axis.

The field of a prism magnetised along its local +z (``fields.prism_field_nodes``) is
B = -C sum_faces sigma sum_vertices s_k grad F(X, Y, Z), C = B_r / (4 pi), with the face kernel
F = X asinh(Y / r_XZ) + Y asinh(X / r_YZ) - Z atan(X Y / (Z r)) of the offset (X, Y, Z) from a
vertex. Along a line parallel to local axis d (0: x, 1: y, 2: z) the antiderivatives of the
three components of grad F, of F and of F's own antiderivative are closed forms
(``corner_column_antiderivatives``); summed over a magnet's 8 vertices and over all magnets
they give exact integrals of B along a vertical line of the mover frame whenever every magnet has
one axis along the mover's z (true of a Halbach array of cubes).

Map quantities (``column_map_values``) at a mover-frame point (x, y, z):
    A(z)  = int_{zfar}^{z} B dz'                  (3 components, mover frame)
    P4(z) = int_{zfar}^{z} z' B_z dz' - z A_z(z)  (so int_{z1}^{z2} z B_z dz = [z A_z + P4]_{z1}^{z2})
with the lower end ``zfar`` far below the magnets (the antiderivatives' constant at infinite depth
is not zero and is log-singular at lattice corners, so it is subtracted per vertex).
"""
import math

from wrenchtab.base.jit import kernel


_TINY = 1e-30


@kernel
def _nonzero(v):
    return v if v != 0.0 else _TINY


@kernel
def corner_column_antiderivatives(d, X, Y, Z):
    """Antiderivatives along local axis ``d`` of (dF/dX, dF/dY, dF/dZ), F itself, and of F's
    antiderivative, at the vertex offset (X, Y, Z) (m): returns (W0, W1, W2, F, I).

    An offset of exactly 0 is moved by 1e-30 m: on a vertex's own line the closed forms have
    removable 0/0 terms (atan(0/0)), whose limit this takes.
    """
    X = _nonzero(X)
    Y = _nonzero(Y)
    Z = _nonzero(Z)
    X2 = X * X
    Y2 = Y * Y
    Z2 = Z * Z
    r = math.sqrt(X2 + Y2 + Z2)
    as_y_xz = math.asinh(Y / math.sqrt(X2 + Z2))
    as_x_yz = math.asinh(X / math.sqrt(Y2 + Z2))
    at_z = math.atan(X * Y / (Z * r))
    F = X * as_y_xz + Y * as_x_yz - Z * at_z
    if d == 2:
        as_z_xy = math.asinh(Z / math.sqrt(X2 + Y2))
        at_x = math.atan(Y * Z / (X * r))
        at_y = math.atan(X * Z / (Y * r))
        W0 = Z * as_y_xz + Y * as_z_xy - X * at_x
        W1 = Z * as_x_yz + X * as_z_xy - Y * at_y
        W2 = F
        I = (X * Z * as_y_xz + Y * Z * as_x_yz + X * Y * as_z_xy
             - 0.5 * (X2 * at_x + Y2 * at_y + Z2 * at_z))
    elif d == 0:
        ath = math.atanh(Y / r)
        W0 = F
        W1 = X * as_x_yz - r
        W2 = -(X * at_z + Z * ath)
        I = Y * X * as_x_yz + 0.5 * X2 * as_y_xz - Z * X * at_z - 0.5 * Z2 * ath - 0.5 * Y * r
    else:
        ath = math.atanh(X / r)
        W0 = Y * as_y_xz - r
        W1 = F
        W2 = -(Y * at_z + Z * ath)
        I = X * Y * as_y_xz + 0.5 * Y2 * as_x_yz - Z * Y * at_z - 0.5 * Z2 * ath - 0.5 * X * r
    return W0, W1, W2, F, I


@kernel
def column_axis(r):
    """(d, sign) with the mover's z = sign * local axis d, for a kernel frame ``r`` (3, 3) whose
    columns are the local axes in the mover frame (one of them along the mover's z)."""
    d = 0
    sd = r[2, 0]
    if abs(r[2, 1]) > 0.5:
        d = 1
        sd = r[2, 1]
    elif abs(r[2, 2]) > 0.5:
        d = 2
        sd = r[2, 2]
    return d, (1.0 if sd > 0.0 else -1.0)


@kernel
def _magnet_column_values(m, x, y, z, center, rot, dims, remanence, verts, signs, nvert):
    """(A0, A1, A2, P4) of magnet ``m``'s closed forms at (x, y, z), without the zfar subtraction."""
    r = rot[m]
    d, sd = column_axis(r)
    dx = x - center[m, 0]
    dy = y - center[m, 1]
    dz = z - center[m, 2]
    lx = r[0, 0] * dx + r[1, 0] * dy + r[2, 0] * dz
    ly = r[0, 1] * dx + r[1, 1] * dy + r[2, 1] * dz
    lz = r[0, 2] * dx + r[1, 2] * dy + r[2, 2] * dz
    c = remanence[m] / (4.0 * math.pi)
    w0 = 0.0
    w1 = 0.0
    w2 = 0.0
    wi = 0.0
    for face in range(2):
        zf = dims[m, 1] if face == 0 else -dims[m, 1]
        sig = 1.0 if face == 0 else -1.0
        for k in range(nvert[m]):
            s = sig * signs[m, k]
            W0, W1, W2, F, I = corner_column_antiderivatives(d, lx - verts[m, k, 0], ly - verts[m, k, 1], lz - zf)
            w0 += s * W0
            w1 += s * W1
            w2 += s * W2
            wi += s * I
    b0 = -c * sd * w0
    b1 = -c * sd * w1
    b2 = -c * sd * w2
    return (r[0, 0] * b0 + r[0, 1] * b1 + r[0, 2] * b2,
            r[1, 0] * b0 + r[1, 1] * b1 + r[1, 2] * b2,
            r[2, 0] * b0 + r[2, 1] * b1 + r[2, 2] * b2,
            c * sd * wi)


@kernel
def column_map_values(x, y, z, zfar, center, rot, dims, remanence, verts, signs, nvert):
    """The map quantities (A0, A1, A2, P4) (T m, T m^2) at mover-frame (x, y, z) (m), summed over all
    magnets directly (the reference the map builder's lattice convolution must reproduce).

    Magnet arrays as ``wrenchtab.physics.mover.pack_mover`` makes them (cuboids only). See the module
    docstring for the definitions.
    """
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    p4 = 0.0
    for m in range(center.shape[0]):
        v0, v1, v2, v3 = _magnet_column_values(m, x, y, z, center, rot, dims, remanence, verts, signs, nvert)
        f0, f1, f2, f3 = _magnet_column_values(m, x, y, zfar, center, rot, dims, remanence, verts, signs, nvert)
        a0 += v0 - f0
        a1 += v1 - f1
        a2 += v2 - f2
        p4 += v3 - f3
    return a0, a1, a2, p4
