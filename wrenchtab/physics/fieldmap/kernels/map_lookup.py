"""Allocation-free lookups in field-map sets: bicubic Lagrange in-plane, quadratic over 3 depth levels.

A map set is the tuple ``(data, ilev, flev, par)``:

* ``data`` float32 (n,): every level's grids, node-major with ``nq`` values per node: 4 for the
  field maps (A0, A1, A2, P4), 4 for the first-order moment maps (Q1 x, y, z and Q2_z), 6 for the
  higher-order moment maps (Q2 and Q3, x, y, z each);
* ``ilev`` int64 (levels, 2, 2): per level and zone (0: near, fine; 1: everywhere, coarse) the
  number of nodes per side and the offset of the grid in ``data``;
* ``flev`` float64 (levels, 2, 2): per level and zone the first node's coordinate (m, the same in x
  and y) and the inverse spacing (1/m);
* ``par`` float64 (9,): u0, levels per unit of u, sc (m), near-zone limit (m), symmetry, levels,
  upper levels n_up, their spacing h (m), the ladder's first depth s_0 (m).

Depth levels sit at u = ln s + s / sc = u0 + (k - n_up) / (levels per unit u), s the depth below the
magnets' bottom plane (the ladder, k >= n_up), and above it at s = s_0 - (n_up - k) h (k < n_up; s < 0:
above the bottom plane). Symmetry +-1: the set holds the quadrant x, y >= 0 and V(Rz90 x) = sym Rz90 V(x)
gives the rest (vectors rotate, z components and scalars only take the sign); 0: the full plane.
Lookups trust their inputs (the layer above checks every point is covered).
"""
import math

import numpy as np

from wrenchtab.base.jit import realtime_kernel


_F32 = np.float32


@realtime_kernel
def depth_stencil(s, par):
    """(k0, w0, w1, w2): the 3 levels k0 .. k0 + 2 around depth ``s`` (m) and their quadratic weights.

    On the ladder (s >= s_0) quadratic in u; above it (the ``n_up`` upper levels, h apart, up to
    s_0 itself) quadratic in s. Both give level s_0's value at s_0, so the stencil is continuous."""
    n_up = int(par[6])
    if s >= par[8] or n_up == 0:
        u = (math.log(max(s, 1e-300)) + s / par[2] - par[0]) * par[1]
        k0 = int(math.floor(u + 0.5)) - 1
        nlev = int(par[5]) - n_up
        if k0 < 0:
            k0 = 0
        if k0 > nlev - 3:
            k0 = nlev - 3
        t = u - k0 - 1.0
        k0 += n_up
    else:
        v = n_up - (par[8] - s) / par[7]
        k0 = int(math.floor(v + 0.5)) - 1
        if k0 < 0:
            k0 = 0
        if k0 > n_up - 2:
            k0 = n_up - 2
        t = v - k0 - 1.0
    return k0, 0.5 * t * (t - 1.0), (1.0 - t) * (1.0 + t), 0.5 * t * (t + 1.0)


@realtime_kernel
def fold(x, y, sym):
    """(xq, yq, q) with (x, y) = Rz90^q (xq, yq) and xq, yq >= 0 (q = 0 without symmetry)."""
    if sym == 0.0:
        return x, y, 0
    if x >= 0.0:
        if y >= 0.0:
            return x, y, 0
        return -y, x, 3
    if y >= 0.0:
        return y, -x, 1
    return -x, -y, 2


@realtime_kernel
def rotate_back(vx, vy, q):
    """Rz90^-q (vx, vy): a direction taken into the folded frame."""
    if q == 0:
        return vx, vy
    if q == 1:
        return vy, -vx
    if q == 2:
        return -vx, -vy
    return -vy, vx


@realtime_kernel
def unfold(v0, v1, v2, v3, q, sym):
    """sym^q (Rz90^q (v0, v1), v2, v3): a vector (v0, v1, v2) and a scalar v3 back from the folded frame."""
    if q == 0:
        return v0, v1, v2, v3
    sg = sym if q != 2 else 1.0
    if q == 1:
        return -v1 * sg, v0 * sg, v2 * sg, v3 * sg
    if q == 2:
        return -v0, -v1, v2, v3
    return v1 * sg, -v0 * sg, v2 * sg, v3 * sg


@realtime_kernel
def _lagrange(t):
    return (-t * (t - 1.0) * (t - 2.0) * (1.0 / 6.0), (t + 1.0) * (t - 1.0) * (t - 2.0) * 0.5,
            -(t + 1.0) * t * (t - 2.0) * 0.5, (t + 1.0) * t * (t - 1.0) * (1.0 / 6.0))


@realtime_kernel
def _bicubic4(data, off, nx, x0, ih, xq, yq):
    """Bicubic Lagrange interpolation (float32 arithmetic) of a 4-value grid at (xq, yq)."""
    fx = (xq - x0) * ih
    fy = (yq - x0) * ih
    ix = int(fx)
    iy = int(fy)
    a0, a1, a2, a3 = _lagrange(fx - ix)
    b0, b1, b2, b3 = _lagrange(fy - iy)
    wx0 = _F32(a0)
    wx1 = _F32(a1)
    wx2 = _F32(a2)
    wx3 = _F32(a3)
    wy0 = _F32(b0)
    wy1 = _F32(b1)
    wy2 = _F32(b2)
    wy3 = _F32(b3)
    st = nx * 4
    p = off + ((ix - 1) * nx + (iy - 1)) * 4
    r00 = wy0 * data[p] + wy1 * data[p + 4] + wy2 * data[p + 8] + wy3 * data[p + 12]
    r01 = wy0 * data[p + 1] + wy1 * data[p + 5] + wy2 * data[p + 9] + wy3 * data[p + 13]
    r02 = wy0 * data[p + 2] + wy1 * data[p + 6] + wy2 * data[p + 10] + wy3 * data[p + 14]
    r03 = wy0 * data[p + 3] + wy1 * data[p + 7] + wy2 * data[p + 11] + wy3 * data[p + 15]
    p += st
    r10 = wy0 * data[p] + wy1 * data[p + 4] + wy2 * data[p + 8] + wy3 * data[p + 12]
    r11 = wy0 * data[p + 1] + wy1 * data[p + 5] + wy2 * data[p + 9] + wy3 * data[p + 13]
    r12 = wy0 * data[p + 2] + wy1 * data[p + 6] + wy2 * data[p + 10] + wy3 * data[p + 14]
    r13 = wy0 * data[p + 3] + wy1 * data[p + 7] + wy2 * data[p + 11] + wy3 * data[p + 15]
    p += st
    r20 = wy0 * data[p] + wy1 * data[p + 4] + wy2 * data[p + 8] + wy3 * data[p + 12]
    r21 = wy0 * data[p + 1] + wy1 * data[p + 5] + wy2 * data[p + 9] + wy3 * data[p + 13]
    r22 = wy0 * data[p + 2] + wy1 * data[p + 6] + wy2 * data[p + 10] + wy3 * data[p + 14]
    r23 = wy0 * data[p + 3] + wy1 * data[p + 7] + wy2 * data[p + 11] + wy3 * data[p + 15]
    p += st
    r30 = wy0 * data[p] + wy1 * data[p + 4] + wy2 * data[p + 8] + wy3 * data[p + 12]
    r31 = wy0 * data[p + 1] + wy1 * data[p + 5] + wy2 * data[p + 9] + wy3 * data[p + 13]
    r32 = wy0 * data[p + 2] + wy1 * data[p + 6] + wy2 * data[p + 10] + wy3 * data[p + 14]
    r33 = wy0 * data[p + 3] + wy1 * data[p + 7] + wy2 * data[p + 11] + wy3 * data[p + 15]
    return (wx0 * r00 + wx1 * r10 + wx2 * r20 + wx3 * r30, wx0 * r01 + wx1 * r11 + wx2 * r21 + wx3 * r31,
            wx0 * r02 + wx1 * r12 + wx2 * r22 + wx3 * r32, wx0 * r03 + wx1 * r13 + wx2 * r23 + wx3 * r33)


@realtime_kernel
def field_values(mapset, x, y, k0, w0, w1, w2):
    """(A0, A1, A2, P4) at mover-frame (x, y) from the field-map set ``mapset`` at the depth of the
    stencil (k0, w0, w1, w2) (``depth_stencil``)."""
    data, ilev, flev, par = mapset
    xq, yq, q = fold(x, y, par[4])
    z = 0 if (abs(xq) <= par[3] and abs(yq) <= par[3]) else 1
    b0, b1, b2, b3 = _bicubic4(data, ilev[k0, z, 1], ilev[k0, z, 0], flev[k0, z, 0], flev[k0, z, 1], xq, yq)
    c0 = _F32(w0)
    a0 = c0 * b0
    a1 = c0 * b1
    a2 = c0 * b2
    a3 = c0 * b3
    k = k0 + 1
    b0, b1, b2, b3 = _bicubic4(data, ilev[k, z, 1], ilev[k, z, 0], flev[k, z, 0], flev[k, z, 1], xq, yq)
    c1 = _F32(w1)
    a0 += c1 * b0
    a1 += c1 * b1
    a2 += c1 * b2
    a3 += c1 * b3
    k = k0 + 2
    b0, b1, b2, b3 = _bicubic4(data, ilev[k, z, 1], ilev[k, z, 0], flev[k, z, 0], flev[k, z, 1], xq, yq)
    c2 = _F32(w2)
    a0 += c2 * b0
    a1 += c2 * b1
    a2 += c2 * b2
    a3 += c2 * b3
    return unfold(np.float64(a0), np.float64(a1), np.float64(a2), np.float64(a3), q, par[4])


@realtime_kernel
def _lagrange_derivatives(t, ih):
    """Cubic Lagrange weights (nodes -1, 0, 1, 2) at t and their 1st, 2nd, 3rd derivatives per metre."""
    h1 = ih
    h2 = ih * ih
    h3 = h2 * ih
    l0 = (-t * (t - 1.0) * (t - 2.0) * (1.0 / 6.0), (t + 1.0) * (t - 1.0) * (t - 2.0) * 0.5,
          -(t + 1.0) * t * (t - 2.0) * 0.5, (t + 1.0) * t * (t - 1.0) * (1.0 / 6.0))
    l1 = (-(3.0 * t * t - 6.0 * t + 2.0) * (h1 / 6.0), (3.0 * t * t - 4.0 * t - 1.0) * (0.5 * h1),
          -(3.0 * t * t - 2.0 * t - 2.0) * (0.5 * h1), (3.0 * t * t - 1.0) * (h1 / 6.0))
    l2 = (-(t - 1.0) * h2, (3.0 * t - 2.0) * h2, (1.0 - 3.0 * t) * h2, t * h2)
    l3 = (-h3, 3.0 * h3, -3.0 * h3, h3)
    return l0, l1, l2, l3


@realtime_kernel
def _lagrange_first(t, ih):
    """Cubic Lagrange weights (nodes -1, 0, 1, 2) at t and their first derivatives per metre."""
    l0 = (-t * (t - 1.0) * (t - 2.0) * (1.0 / 6.0), (t + 1.0) * (t - 1.0) * (t - 2.0) * 0.5,
          -(t + 1.0) * t * (t - 2.0) * 0.5, (t + 1.0) * t * (t - 1.0) * (1.0 / 6.0))
    l1 = (-(3.0 * t * t - 6.0 * t + 2.0) * (ih / 6.0), (3.0 * t * t - 4.0 * t - 1.0) * (0.5 * ih),
          -(3.0 * t * t - 2.0 * t - 2.0) * (0.5 * ih), (3.0 * t * t - 1.0) * (ih / 6.0))
    return l0, l1


@realtime_kernel
def _dot4(data, p, nq, q, w0, w1, w2, w3):
    """w . (value q of the 4 consecutive nodes from p) of an nq-value grid row."""
    return (w0 * np.float64(data[p + q]) + w1 * np.float64(data[p + nq + q])
            + w2 * np.float64(data[p + 2 * nq + q]) + w3 * np.float64(data[p + 3 * nq + q]))


@realtime_kernel
def _moments_level_order1(data, off, nx, x0, ih, xq, yq, wx, wy):
    """At one level of a first-order moment map (Q1 x, y, z, Q2_z per node): (w.grad) Q1 (3),
    w . Q1_perp, (w.grad) Q2_z. Separable: each stencil row is contracted in y (weights and first
    derivatives) first, then combined in x."""
    fx = (xq - x0) * ih
    fy = (yq - x0) * ih
    ix = int(fx)
    iy = int(fy)
    lx0, lx1 = _lagrange_first(fx - ix, ih)
    b0, b1 = _lagrange_first(fy - iy, ih)
    d0 = 0.0
    d1 = 0.0
    d2 = 0.0
    s0 = 0.0
    dz2 = 0.0
    for a in range(4):
        p = off + ((ix - 1 + a) * nx + (iy - 1)) * 4
        x0a = lx0[a]
        x1a = lx1[a]
        y0 = _dot4(data, p, 4, 0, b0[0], b0[1], b0[2], b0[3])
        y1 = _dot4(data, p, 4, 1, b0[0], b0[1], b0[2], b0[3])
        y2 = _dot4(data, p, 4, 2, b0[0], b0[1], b0[2], b0[3])
        y3 = _dot4(data, p, 4, 3, b0[0], b0[1], b0[2], b0[3])
        z0 = _dot4(data, p, 4, 0, b1[0], b1[1], b1[2], b1[3])
        z1 = _dot4(data, p, 4, 1, b1[0], b1[1], b1[2], b1[3])
        z2 = _dot4(data, p, 4, 2, b1[0], b1[1], b1[2], b1[3])
        z3 = _dot4(data, p, 4, 3, b1[0], b1[1], b1[2], b1[3])
        u = wx * x1a
        v = wy * x0a
        d0 += u * y0 + v * z0
        d1 += u * y1 + v * z1
        d2 += u * y2 + v * z2
        dz2 += u * y3 + v * z3
        s0 += x0a * (wx * y0 + wy * y1)
    return d0, d1, d2, s0, dz2


@realtime_kernel
def _moments_level_order23(data, off, nx, x0, ih, xq, yq, wx, wy):
    """At one level of a higher-order moment map (Q2 and Q3 per node): (w.grad)^2 Q2 (3),
    w . (w.grad) Q2_perp, (w.grad)^2 Q3_z, (w.grad)^3 Q3 (3), separable as ``_moments_level_order1``."""
    fx = (xq - x0) * ih
    fy = (yq - x0) * ih
    ix = int(fx)
    iy = int(fy)
    lx0, lx1, lx2, lx3 = _lagrange_derivatives(fx - ix, ih)
    b0, b1, b2, b3 = _lagrange_derivatives(fy - iy, ih)
    wxx = wx * wx
    wyy = wy * wy
    wxy2 = 2.0 * wx * wy
    wxxx = wxx * wx
    wxxy3 = 3.0 * wxx * wy
    wxyy3 = 3.0 * wx * wyy
    wyyy = wyy * wy
    e0 = 0.0
    e1 = 0.0
    e2 = 0.0
    g = 0.0
    f = 0.0
    t0 = 0.0
    t1 = 0.0
    t2 = 0.0
    for a in range(4):
        p = off + ((ix - 1 + a) * nx + (iy - 1)) * 6
        x0a = lx0[a]
        x1a = lx1[a]
        x2a = lx2[a]
        x3a = lx3[a]
        # Q2 (values 0..2): y-weights of order 0, 1, 2
        c2 = wxx * x2a
        c1 = wxy2 * x1a
        c0 = wyy * x0a
        for q in range(3):
            y0 = _dot4(data, p, 6, q, b0[0], b0[1], b0[2], b0[3])
            y1 = _dot4(data, p, 6, q, b1[0], b1[1], b1[2], b1[3])
            y2 = _dot4(data, p, 6, q, b2[0], b2[1], b2[2], b2[3])
            v = c2 * y0 + c1 * y1 + c0 * y2
            if q == 0:
                e0 += v
                g += wx * (wx * x1a * y0 + wy * x0a * y1)
            elif q == 1:
                e1 += v
                g += wy * (wx * x1a * y0 + wy * x0a * y1)
            else:
                e2 += v
        # Q3 (values 3..5): y-weights of order 0 .. 3
        k3 = wxxx * x3a
        k2 = wxxy3 * x2a
        k1 = wxyy3 * x1a
        k0 = wyyy * x0a
        for q in range(3, 6):
            y0 = _dot4(data, p, 6, q, b0[0], b0[1], b0[2], b0[3])
            y1 = _dot4(data, p, 6, q, b1[0], b1[1], b1[2], b1[3])
            y2 = _dot4(data, p, 6, q, b2[0], b2[1], b2[2], b2[3])
            y3 = _dot4(data, p, 6, q, b3[0], b3[1], b3[2], b3[3])
            v = k3 * y0 + k2 * y1 + k1 * y2 + k0 * y3
            if q == 3:
                t0 += v
            elif q == 4:
                t1 += v
            else:
                t2 += v
                f += c2 * y0 + c1 * y1 + c0 * y2
    return e0, e1, e2, g, f, t0, t1, t2


@realtime_kernel
def moment_terms_order1(mapset, x, y, k0, w0, w1, w2, wx, wy):
    """First-order tilt terms of a ray starting at mover-frame (x, y) at the stencil's depth, for
    the lateral slope (wx, wy) = (e_x, e_y) / e_z of the ray: returns the vector -(w.grad) Q1 (to add
    to the ray's int B) and the scalar w . Q1_perp - (w.grad) Q2_z (to add to its int t e.B),
    both still to be divided by e_z."""
    data, ilev, flev, par = mapset
    xq, yq, q = fold(x, y, par[4])
    vx, vy = rotate_back(wx, wy, q)
    z = 0 if (abs(xq) <= par[3] and abs(yq) <= par[3]) else 1
    r0 = 0.0
    r1 = 0.0
    r2 = 0.0
    r3 = 0.0
    for l in range(3):
        k = k0 + l
        wl = w0 if l == 0 else (w1 if l == 1 else w2)
        d0, d1, d2, s0, dz2 = _moments_level_order1(data, ilev[k, z, 1], ilev[k, z, 0], flev[k, z, 0],
                                                    flev[k, z, 1], xq, yq, vx, vy)
        r0 -= wl * d0
        r1 -= wl * d1
        r2 -= wl * d2
        r3 += wl * (s0 - dz2)
    return unfold(r0, r1, r2, r3, q, par[4])


@realtime_kernel
def moment_terms_order23(mapset, x, y, k0, w0, w1, w2, wx, wy):
    """Second- and third-order tilt terms (see ``moment_terms_order1``): the vector
    (w.grad)^2 Q2 / 2 - (w.grad)^3 Q3 / 6 and the scalar -w . (w.grad) Q2_perp + (w.grad)^2 Q3_z / 2."""
    data, ilev, flev, par = mapset
    xq, yq, q = fold(x, y, par[4])
    vx, vy = rotate_back(wx, wy, q)
    z = 0 if (abs(xq) <= par[3] and abs(yq) <= par[3]) else 1
    r0 = 0.0
    r1 = 0.0
    r2 = 0.0
    r3 = 0.0
    for l in range(3):
        k = k0 + l
        wl = w0 if l == 0 else (w1 if l == 1 else w2)
        e0, e1, e2, g, f, t0, t1, t2 = _moments_level_order23(data, ilev[k, z, 1], ilev[k, z, 0], flev[k, z, 0],
                                                              flev[k, z, 1], xq, yq, vx, vy)
        r0 += wl * (0.5 * e0 - t0 / 6.0)
        r1 += wl * (0.5 * e1 - t1 / 6.0)
        r2 += wl * (0.5 * e2 - t2 / 6.0)
        r3 += wl * (0.5 * f - g)
    return unfold(r0, r1, r2, r3, q, par[4])
