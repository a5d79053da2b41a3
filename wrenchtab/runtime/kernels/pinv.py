"""Step 4's linear algebra: the right pseudoinverse K+ = A^T (A A^T)^-1 of the controlled rows A
of K, by Cholesky of the small Gram matrix on row-equilibrated rows (no SVD, nothing allocated).
"""
import math

from wrenchtab.base.jit import realtime_kernel

from .layout import ERR_SINGULAR, I_COIL_SCALE, I_NROWS, I_ROWS, OK


PIVOT_RTOL = 1e-12
"""A Cholesky pivot of the unit-diagonal Gram matrix at or below this is a singular K: the row is
then within about 1e-6 (the square root) of the span of the rows before it, and K+ would amplify
the wrench by ~1e6 relative to a well-conditioned pose."""


@realtime_kernel
def gram6(K, nc, ints, G):
    """G (6 x 6, lower triangle in G[a * 6 + b]) = A A^T of the controlled rows, in one pass over
    the coils with 21 scalar accumulators; rows beyond the r controlled ones are zero."""
    r = ints[I_NROWS]
    o0 = ints[I_ROWS] * nc
    o1 = ints[I_ROWS + 1] * nc if r > 1 else -1
    o2 = ints[I_ROWS + 2] * nc if r > 2 else -1
    o3 = ints[I_ROWS + 3] * nc if r > 3 else -1
    o4 = ints[I_ROWS + 4] * nc if r > 4 else -1
    o5 = ints[I_ROWS + 5] * nc if r > 5 else -1
    g00 = g10 = g11 = g20 = g21 = g22 = g30 = g31 = g32 = g33 = 0.0
    g40 = g41 = g42 = g43 = g44 = g50 = g51 = g52 = g53 = g54 = g55 = 0.0
    for c in range(nc):
        a0 = K[o0 + c]
        a1 = K[o1 + c] if o1 >= 0 else 0.0
        a2 = K[o2 + c] if o2 >= 0 else 0.0
        a3 = K[o3 + c] if o3 >= 0 else 0.0
        a4 = K[o4 + c] if o4 >= 0 else 0.0
        a5 = K[o5 + c] if o5 >= 0 else 0.0
        g00 += a0 * a0
        g10 += a1 * a0
        g11 += a1 * a1
        g20 += a2 * a0
        g21 += a2 * a1
        g22 += a2 * a2
        g30 += a3 * a0
        g31 += a3 * a1
        g32 += a3 * a2
        g33 += a3 * a3
        g40 += a4 * a0
        g41 += a4 * a1
        g42 += a4 * a2
        g43 += a4 * a3
        g44 += a4 * a4
        g50 += a5 * a0
        g51 += a5 * a1
        g52 += a5 * a2
        g53 += a5 * a3
        g54 += a5 * a4
        g55 += a5 * a5
    G[0] = g00
    G[6] = g10
    G[7] = g11
    G[12] = g20
    G[13] = g21
    G[14] = g22
    G[18] = g30
    G[19] = g31
    G[20] = g32
    G[21] = g33
    G[24] = g40
    G[25] = g41
    G[26] = g42
    G[27] = g43
    G[28] = g44
    G[30] = g50
    G[31] = g51
    G[32] = g52
    G[33] = g53
    G[34] = g54
    G[35] = g55


@realtime_kernel
def scale_columns(floats, ints, coils, K, nc):
    """Multiply each column of K (6, n row-major) by its coil's factor at floats[ints[I_COIL_SCALE]:]
    (``coils``: stator indices as floats, -1 for an empty slot; no factors when the offset is 0).
    A factor 0 disables the coil (its column zero: K+ spreads the wrench over the others and gives
    it no current); any other is the coil's gain, so that K is per ampere commanded."""
    o = ints[I_COIL_SCALE]
    if o == 0:
        return
    for m in range(nc):
        c = int(coils[m])
        if c >= 0:
            s = floats[o + c]
            if s == 0.0:
                for r in range(6):
                    K[r * nc + m] = 0.0
            elif s != 1.0:
                for r in range(6):
                    K[r * nc + m] *= s


@realtime_kernel
def pinv_rows(K, nc, ints, Kp, g):
    """Kp (6, n) = (A^T (A A^T)^-1)^T for A = the r controlled rows of K (6, n row-major).

    The rows are first scaled to unit norm (forces in N/A and torques in N m/A differ by ~30x,
    which would square into the Gram matrix's conditioning): with D = diag(1 / row norms) and
    A~ = D A, G~ = A~ A~^T = L L^T (Cholesky) and K+^T = D G~^-1 A~, computed as two triangular
    solves on whole rows. Rows of Kp for uncontrolled wrench rows are zero. ``g`` is scratch of
    48 + 6 n values. Returns OK, or ERR_SINGULAR when a pivot of G~ (unit diagonal) is at or
    below PIVOT_RTOL.
    """
    r = ints[I_NROWS]
    inv = g[0:6]           # 1 / row norms
    G = g[6:42]            # Gram matrix, then its Cholesky factor L (lower)
    d_inv = g[42:48]       # 1 / diag(L)
    Y = g[48:48 + 6 * nc]  # A~, then L^-1 A~, then G~^-1 A~ (rows of n)
    gram6(K, nc, ints, G)
    for a in range(r):
        if not G[a * 7] > 0.0:
            return ERR_SINGULAR
        inv[a] = 1.0 / math.sqrt(G[a * 7])
    for a in range(r):
        for b in range(a + 1):
            G[a * 6 + b] *= inv[a] * inv[b]
        ka = K[ints[I_ROWS + a] * nc:ints[I_ROWS + a] * nc + nc]
        ya = Y[a * nc:a * nc + nc]  # rows as slices: their indices are provably >= 0 (no wraparound)
        sa = inv[a]
        for c in range(nc):
            ya[c] = ka[c] * sa
    for a in range(r):  # Cholesky, in place
        s = G[a * 6 + a]
        for t in range(a):
            s -= G[a * 6 + t] * G[a * 6 + t]
        if not s > PIVOT_RTOL:
            return ERR_SINGULAR
        dd = math.sqrt(s)
        G[a * 6 + a] = dd
        d_inv[a] = 1.0 / dd
        for b in range(a + 1, r):
            s = G[b * 6 + a]
            for t in range(a):
                s -= G[b * 6 + t] * G[a * 6 + t]
            G[b * 6 + a] = s * d_inv[a]
    for a in range(r):  # forward: Y <- L^-1 Y, row by row
        ya = Y[a * nc:a * nc + nc]
        for t in range(a):
            l = G[a * 6 + t]
            yt = Y[t * nc:t * nc + nc]
            for c in range(nc):
                ya[c] -= l * yt[c]
        da = d_inv[a]
        for c in range(nc):
            ya[c] *= da
    for aa in range(r):  # backward: Y <- L^-T Y (a counted up: a reversed range costs 3x here)
        a = r - 1 - aa
        ya = Y[a * nc:a * nc + nc]
        for t in range(a + 1, r):
            l = G[t * 6 + a]
            yt = Y[t * nc:t * nc + nc]
            for c in range(nc):
                ya[c] -= l * yt[c]
        da = d_inv[a]
        for c in range(nc):
            ya[c] *= da
    for j in range(6 * nc):
        Kp[j] = 0.0
    for a in range(r):  # K+[:, row a] = D Y[a], stored as row ``row a`` of K+^T
        ko = Kp[ints[I_ROWS + a] * nc:ints[I_ROWS + a] * nc + nc]
        ya = Y[a * nc:a * nc + nc]
        sa = inv[a]
        for c in range(nc):
            ko[c] = ya[c] * sa
    return OK
