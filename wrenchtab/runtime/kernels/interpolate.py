"""Step 3 of the lookup: tensor-product interpolation of the table, one order per axis.

Every axis d contributes a few *taps* (coefficient index and weight) at the value v:

* linear (order 1): 2 taps, the nodes around v, weights (1 - u, u) with u the position in the
  cell; the table's coefficients are its node values, so a node returns its value exactly;
* cubic (order 3): 4 taps, the uniform cubic B-spline basis
  ((1 - u)^3, 3u^3 - 6u^2 + 4, -3u^3 + 3u^2 + 3u + 1, u^3) / 6 at the cell's coefficients
  i - 1 .. i + 2; the coefficients along that axis are the interpolating spline's (computed by
  ``wrenchtab.tables.splines`` when the table is loaded), wrapped modulo the period on a periodic axis;
* an axis with a single node: 1 tap of weight 1.

The corners of one interpolation are the tensor product of the axes' taps (``corners``), and
the result is the weighted sum of the 6 n coefficients stored at each corner (``accumulate``).
Axes are checked in table order against their node range (a tolerance ``F_TOL`` of a step at
either end, and values within it of a node snap to it). Nothing here allocates.
"""
import math

from wrenchtab.base.jit import realtime_kernel

from .layout import (ERR_X_RANGE, F_ORIGIN, F_STEP, F_TOL, I_KOFF, I_NANGLE, I_NCOEF, I_NCOIL, I_NDIM, I_ORDER,
                     I_PERIODIC, I_SIZE, I_STRIDE, M_ANG, M_HAVE, M_NANG, M_STATUS, MAX_AXES, MAX_TAPS, OK, ORDER_LINEAR, TAP_N,
                     TAP_O, TAP_W)
from .simd import LANES, POSITIONS, cell_sum8

CLAMPED = 16  # added to axis_taps' tap count when it moved the value into the range


@realtime_kernel
def axis_taps(floats, ints, d, v, clamp, tw, to, at):
    """The taps of axis d at value v: weights into tw[at:], coefficient offsets (index * stride,
    in poses, as floats) into to[at:]; returns their count, or -1 when v is out of range (and
    ``clamp`` is off; with ``clamp`` v is moved into the range, and the count has ``CLAMPED`` added)."""
    n = ints[I_SIZE + d]
    v0 = floats[F_ORIGIN + d]
    if n == 1:
        if abs(v - v0) <= 1e-12:
            tw[at] = 1.0
            to[at] = 0.0
            return 1
        if clamp:
            tw[at] = 1.0
            to[at] = 0.0
            return 1 + CLAMPED
        return -1
    t = (v - v0) / floats[F_STEP + d]
    tol = floats[F_TOL]
    moved = 0
    if t < 0.0:
        if t < -tol:
            if not clamp:
                return -1
            moved = CLAMPED
        t = 0.0
    top = n - 1.0
    if t > top:
        if t > top + tol:
            if not clamp:
                return -1
            moved = CLAMPED
        t = top
    r = math.floor(t + 0.5)
    if abs(t - r) <= tol:  # on a node up to the rounding of the Euler round trip: snap to it
        t = r
    i = int(math.floor(t))
    if i > n - 2:
        i = n - 2
    u = t - i
    stride = ints[I_STRIDE + d]
    if ints[I_ORDER + d] == ORDER_LINEAR:
        tw[at] = 1.0 - u
        tw[at + 1] = u
        to[at] = i * stride
        to[at + 1] = (i + 1) * stride
        return 2 + moved
    um = 1.0 - u
    u2 = u * u
    u3 = u2 * u
    tw[at] = um * um * um / 6.0
    tw[at + 1] = (3.0 * u3 - 6.0 * u2 + 4.0) / 6.0
    tw[at + 2] = (-3.0 * u3 + 3.0 * u2 + 3.0 * u + 1.0) / 6.0
    tw[at + 3] = u3 / 6.0
    if ints[I_PERIODIC + d]:  # coefficients c_0 .. c_(m-1), m = n - 1, wrapped
        m = ints[I_NCOEF + d]
        for j in range(4):
            to[at + j] = ((i - 1 + j + m) % m) * stride
    else:                   # coefficients c_-1 .. c_n stored from index 0
        for j in range(4):
            to[at + j] = (i + j) * stride
    return 4 + moved


@realtime_kernel
def taps_of(floats, ints, v, d0, d1, clamp, tw, to, nt):
    """Taps of axes d0 .. d1-1 at the values v[0 : d1 - d0] (axis d at tw/to[MAX_TAPS d:], count
    in nt[d]); returns the status naming the first axis out of range (table order), or OK."""
    for d in range(d0, d1):
        k = axis_taps(floats, ints, d, v[d - d0], clamp, tw, to, MAX_TAPS * d)
        if k < 0:
            return ERR_X_RANGE + d
        if k >= CLAMPED:
            k -= CLAMPED
            nt[MAX_AXES] = 1.0
        nt[d] = k
    return OK


@realtime_kernel
def position_taps(floats, ints, x, y, z, clamp, taps):
    """Taps of the position axes 0, 1, 2 at (x, y, z) into ``taps``; returns the status naming
    the first axis out of range, or OK."""
    tw, to, nt = tap_arrays(taps)
    n = axis_taps(floats, ints, 0, x, clamp, tw, to, 0)
    if n < 0:
        return ERR_X_RANGE
    if n >= CLAMPED:
        n -= CLAMPED
        nt[MAX_AXES] = 1.0
    nt[0] = n
    n = axis_taps(floats, ints, 1, y, clamp, tw, to, MAX_TAPS)
    if n < 0:
        return ERR_X_RANGE + 1
    if n >= CLAMPED:
        n -= CLAMPED
        nt[MAX_AXES] = 1.0
    nt[1] = n
    n = axis_taps(floats, ints, 2, z, clamp, tw, to, 2 * MAX_TAPS)
    if n < 0:
        return ERR_X_RANGE + 2
    if n >= CLAMPED:
        n -= CLAMPED
        nt[MAX_AXES] = 1.0
    nt[2] = n
    return OK


@realtime_kernel
def corners(tw, to, nt, d0, d1, cw, co):
    """The tensor product of the taps of axes d0 .. d1-1: weights ``cw`` and offsets ``co`` of
    the corners, the first axis running fastest; returns their number."""
    cw[0] = 1.0
    co[0] = 0.0
    m = 1
    for d in range(d0, d1):
        k = int(nt[d])
        b = MAX_TAPS * d
        if k == 2:  # the linear axis, unrolled (the same products as the general loop)
            w0 = tw[b]
            w1 = tw[b + 1]
            o0 = to[b]
            o1 = to[b + 1]
            for c in range(m):
                w = cw[c]
                o = co[c]
                cw[c] = w * w0
                co[c] = o + o0
                cw[m + c] = w * w1
                co[m + c] = o + o1
        else:
            for c in range(m):
                w = cw[c]
                o = co[c]
                for j in range(k):
                    cw[j * m + c] = w * tw[b + j]
                    co[j * m + c] = o + to[b + j]
        m *= k
    return m


@realtime_kernel
def accumulate(coeffs, koff, m96, cw, co, n, acc):
    """acc[0:m96] = sum over the n corners of cw[c] * coeffs[koff + co[c] m96 : ... + m96] (``coeffs`` the
    coefficients, float64 or float32: a float32 value is widened to float64 before its product).

    Corners of zero weight are dropped first (so a linear axis on a node reads one node), then
    eight corners are summed per pass (eight loads per accumulator update instead of one; the C
    decoupler sums in the same order).
    """
    m = 0
    for c in range(n):
        if cw[c] != 0.0:
            cw[m] = cw[c]
            co[m] = koff + co[c] * m96
            m += 1
    for j in range(m96):
        acc[j] = 0.0
    c = 0
    while c + 8 <= m:
        w0 = cw[c]
        w1 = cw[c + 1]
        w2 = cw[c + 2]
        w3 = cw[c + 3]
        w4 = cw[c + 4]
        w5 = cw[c + 5]
        w6 = cw[c + 6]
        w7 = cw[c + 7]
        s0 = coeffs[int(co[c]):int(co[c]) + m96]
        s1 = coeffs[int(co[c + 1]):int(co[c + 1]) + m96]
        s2 = coeffs[int(co[c + 2]):int(co[c + 2]) + m96]
        s3 = coeffs[int(co[c + 3]):int(co[c + 3]) + m96]
        s4 = coeffs[int(co[c + 4]):int(co[c + 4]) + m96]
        s5 = coeffs[int(co[c + 5]):int(co[c + 5]) + m96]
        s6 = coeffs[int(co[c + 6]):int(co[c + 6]) + m96]
        s7 = coeffs[int(co[c + 7]):int(co[c + 7]) + m96]
        for j in range(m96):
            acc[j] += (((w0 * s0[j] + w1 * s1[j]) + (w2 * s2[j] + w3 * s3[j]))
                       + ((w4 * s4[j] + w5 * s5[j]) + (w6 * s6[j] + w7 * s7[j])))
        c += 8
    while c < m:
        w0 = cw[c]
        s0 = coeffs[int(co[c]):int(co[c]) + m96]
        for j in range(m96):
            acc[j] += w0 * s0[j]
        c += 1


@realtime_kernel
def tap_arrays(taps):
    """The weights, offsets and counts in a taps scratch block (TAPS_SIZE values); the counts' view
    ends with the clamp flag (``nt[MAX_AXES]``, slot TAP_CLAMPED)."""
    return taps[TAP_W:TAP_W + 6 * MAX_TAPS], taps[TAP_O:TAP_O + 6 * MAX_TAPS], taps[TAP_N:TAP_N + 7]


@realtime_kernel
def table_taps(floats, ints, q, clamp, taps):
    """The taps of every table axis at the Q1 pose q into ``taps``; returns a status."""
    tw, to, nt = tap_arrays(taps)
    return taps_of(floats, ints, q, 0, ints[I_NDIM], clamp, tw, to, nt)


@realtime_kernel
def interpolate(coeffs, ints, taps, cw, co, acc):
    """acc[0:6 n] = the table ``coeffs`` at the taps in ``taps`` (from ``table_taps``); ``cw`` / ``co``
    are scratch of NCORNER values."""
    tw, to, nt = tap_arrays(taps)
    n = corners(tw, to, nt, 0, ints[I_NDIM], cw, co)
    accumulate(coeffs, ints[I_KOFF], 6 * ints[I_NCOIL], cw, co, n, acc)


KC_LANES = LANES  # values per (pose, column) of a table held column-major (measured coils, coil tables):
                  # the six rows, then two zeros, so that one column at one pose is one 64-byte line


@realtime_kernel
def interpolate_column(coeffs, at, scratch, aw_at, ao_at, nac, taps, scale, pos_at):
    """Step 3 for one table column: its interpolated (Fx .. Tz). ``coeffs`` holds K column-major,
    (poses, columns, KC_LANES): the six rows of one column at one pose in one 64-byte line (two
    zero lanes of padding); ``at`` is the flat index in ``coeffs`` of the column's first value at pose
    0. The corners are the position taps in ``taps`` (x fastest; offsets in poses, ``scale``
    values per pose) times the ``nac`` angle corners at scratch[aw_at] (weights) and scratch[ao_at]
    (offsets in values). The position corners go, eight at a time (``simd.cell_sum8``, through
    the 16 values of scratch at scratch[pos_at]), into one pass over the angle corners each; a chunk's
    weighted sum starts from zero and is added to the column's. Unused places of the last chunk
    get weight 0 (they add exact zeros)."""
    tw, to, nt = tap_arrays(taps)
    a0 = a1 = a2 = a3 = a4 = a5 = 0.0
    p = 0
    left = int(nt[0]) * int(nt[1]) * int(nt[2])
    for iz in range(int(nt[2])):
        wz = tw[2 * MAX_TAPS + iz]
        oz = to[2 * MAX_TAPS + iz]
        for iy in range(int(nt[1])):
            wy = tw[MAX_TAPS + iy]
            oyz = to[MAX_TAPS + iy] + oz
            for ix in range(int(nt[0])):
                scratch[pos_at + p] = (tw[ix] * wy) * wz
                scratch[pos_at + POSITIONS + p] = at + (to[ix] + oyz) * scale
                p += 1
                left -= 1
                if p == POSITIONS or left == 0:
                    for q in range(p, POSITIONS):  # a last, partial chunk
                        scratch[pos_at + q] = 0.0
                        scratch[pos_at + POSITIONS + q] = scratch[pos_at + POSITIONS]
                    s = cell_sum8(coeffs, scratch, pos_at, aw_at, ao_at, nac)
                    a0 += s[0]
                    a1 += s[1]
                    a2 += s[2]
                    a3 += s[3]
                    a4 += s[4]
                    a5 += s[5]
                    p = 0
    return a0, a1, a2, a3, a4, a5


@realtime_kernel
def angle_corners(floats, ints, k, clamp, taps, scratch, scale):
    """The angle part of a column's cell under quadrant rotation k, the same for every column: from
    the angles the caller wrote at the measured-coil scratch's M_ANG, their taps and the NANGLE angle
    corners (weights at scratch[A k], offsets times ``scale`` values per pose at scratch[4 A + A k],
    count at the tail's M_NANG + k, status at M_STATUS + k, done flag M_HAVE + k; A = ints[I_NANGLE],
    the tail at 8 A)."""
    nd = ints[I_NDIM]
    a = ints[I_NANGLE]
    tail = 8 * a
    ang = scratch[tail + M_ANG:tail + M_ANG + 3]
    tw, to, nt = tap_arrays(taps)
    st = taps_of(floats, ints, ang, 3, nd, clamp, tw, to, nt)
    if st == OK:
        aw = scratch[a * k:a * k + a]
        ao = scratch[4 * a + a * k:4 * a + a * k + a]
        nang = corners(tw, to, nt, 3, nd, aw, ao)
        for c in range(nang):  # pose offsets -> offsets in a column-major table
            ao[c] *= scale
        scratch[tail + M_NANG + k] = nang
    scratch[tail + M_STATUS + k] = st
    scratch[tail + M_HAVE + k] = 1.0
