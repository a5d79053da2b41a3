"""The joint decoupling of several movers from their own decouplings (``wrenchtab.Fleet``).

Inputs per mover k (N movers, n slots each at most): K[k] (6, n) and KpT[k] (6, n) -- its K and its
K+ transposed, zero rows for the rows it does not control -- as its table's decoupling wrote them,
coils[k] (n,) its stator indices (-1: empty slot) and rows[k] (6,) 1 for a controlled row.

1. Groups: movers are joined when their coil sets share a coil (union by the smallest index).
2. Output columns group by group, groups in the order of their smallest mover: a mover alone keeps
   its own slot order and its K and K+ are copied bit for bit; a joint group takes the union of
   its coils in stator order.
3. A joint group's K+ is the minimum-norm inverse of its stacked controlled rows A (R x m):
   rows scaled to unit norm (D A), G = (D A)(D A)^T, Cholesky G = L L^T, Y = G^-1 D A by two
   triangular solves in place, K+ = (D Y)^T.

``owner`` and ``colof`` (stator-wide int scratch) must hold -1 on entry and hold it again on
return. Nothing is allocated. Returns the number of columns m, or -1 when a joint group's rows are
linearly dependent (a Cholesky pivot <= 0).
"""
import math

from wrenchtab.base.jit import realtime_kernel

from wrenchtab.physics.kernels.footprint import corners, gap, separated

from .allocation import cholesky
from .layout import B_POSE, ERR_CLEARANCE, ERR_NONFINITE, ERR_OVERLAP, IB_CLAMP, IB_COILS
from .lookup import decouple_packed


PIVOT_RTOL = 1e-13   # Cholesky pivots below this fraction of the largest diagonal entry: singular


@realtime_kernel
def _root(parent, k):
    while parent[k] != k:
        k = parent[k]
    return k


@realtime_kernel
def join_movers(K, KpT, coils, rows, owner, colof, parent, out_coils, out_K, out_Kp, out_group, work):
    N = K.shape[0]
    n = K.shape[2]
    for k in range(N):
        parent[k] = k
    for k in range(N):            # union movers that share a coil
        for s in range(n):
            c = coils[k, s]
            if c < 0:
                continue
            o = owner[c]
            if o < 0:
                owner[c] = k
            else:
                a = _root(parent, o)
                b = _root(parent, k)
                if a != b:
                    if a < b:
                        parent[b] = a
                    else:
                        parent[a] = b
    for k in range(N):
        out_group[k] = _root(parent, k)
    M = out_K.shape[1]
    for i in range(out_K.shape[0]):
        for j in range(M):
            out_K[i, j] = 0.0
    for j in range(M):
        for i in range(out_Kp.shape[1]):
            out_Kp[j, i] = 0.0
    col = 0
    status = 0
    for g in range(N):
        if out_group[g] != g:
            continue
        members = 0
        for k in range(g, N):
            if out_group[k] == g:
                members += 1
        if members == 1:           # a mover alone: its own decoupling, copied
            for s in range(n):
                c = coils[g, s]
                if c < 0:
                    continue
                out_coils[col] = c
                for r in range(6):
                    out_K[6 * g + r, col] = K[g, r, s]
                    out_Kp[col, 6 * g + r] = KpT[g, r, s]
                col += 1
            continue
        # the union's columns in stator order
        lo = owner.shape[0]
        hi = -1
        for k in range(g, N):
            if out_group[k] != g:
                continue
            for s in range(n):
                c = coils[k, s]
                if c >= 0:
                    lo = min(lo, c)
                    hi = max(hi, c)
        c0 = col
        for c in range(lo, hi + 1):
            o = owner[c]
            if o >= 0 and out_group[o] == g:
                colof[c] = col
                out_coils[col] = c
                col += 1
        m = col - c0
        R = 0
        for k in range(g, N):
            if out_group[k] != g:
                continue
            for s in range(n):
                c = coils[k, s]
                if c >= 0:
                    j = colof[c]
                    for r in range(6):
                        out_K[6 * k + r, j] = K[k, r, s]
            for r in range(6):
                R += rows[k, r]
        # A = D K_c, row-major (R, m), in work[0:R m]; D in work[R m: R m + R]; L after it
        A = work[0:R * m]
        D = work[R * m:R * m + R]
        L = work[R * m + R:R * m + R + R * R]
        rr = 0
        for k in range(g, N):
            if out_group[k] != g:
                continue
            for r in range(6):
                if rows[k, r] == 0:
                    continue
                acc = 0.0
                for j in range(m):
                    v = out_K[6 * k + r, c0 + j]
                    A[rr * m + j] = v
                    acc += v * v
                d = 1.0 / math.sqrt(acc) if acc > 0.0 else 1.0
                D[rr] = d
                for j in range(m):
                    A[rr * m + j] *= d
                rr += 1
        gmax = 0.0
        for a in range(R):          # G = (D A)(D A)^T: four partial sums per entry (the C code's order)
            for b in range(a + 1):
                s0 = 0.0
                s1 = 0.0
                s2 = 0.0
                s3 = 0.0
                j = 0
                while j + 4 <= m:
                    s0 += A[a * m + j] * A[b * m + j]
                    s1 += A[a * m + j + 1] * A[b * m + j + 1]
                    s2 += A[a * m + j + 2] * A[b * m + j + 2]
                    s3 += A[a * m + j + 3] * A[b * m + j + 3]
                    j += 4
                while j < m:
                    s0 += A[a * m + j] * A[b * m + j]
                    j += 1
                L[a * R + b] = (s0 + s1) + (s2 + s3)
            gmax = max(gmax, L[a * R + a])
        if not cholesky(L, L, R, R, PIVOT_RTOL * gmax):   # in place (lower triangle)
            status = -1
            break
        for a in range(R):          # Y = G^-1 (D A) in place of D A: L Z = D A, row by row ...
            for t in range(a):
                f = L[a * R + t]
                for j in range(m):
                    A[a * m + j] -= f * A[t * m + j]
            f = L[a * R + a]
            for j in range(m):
                A[a * m + j] /= f
        for a in range(R - 1, -1, -1):   # ... then L^T Y = Z
            for t in range(a + 1, R):
                f = L[t * R + a]
                for j in range(m):
                    A[a * m + j] -= f * A[t * m + j]
            f = L[a * R + a]
            for j in range(m):
                A[a * m + j] /= f
        rr = 0
        for k in range(g, N):
            if out_group[k] != g:
                continue
            for r in range(6):
                if rows[k, r] == 0:
                    continue
                for j in range(m):
                    out_Kp[c0 + j, 6 * k + r] = A[rr * m + j] * D[rr]
                rr += 1
    for k in range(N):              # restore the scratch
        for s in range(n):
            c = coils[k, s]
            if c >= 0:
                owner[c] = -1
                colof[c] = -1
    return col if status == 0 else -1


def work_size(n_movers, n_slots):
    """float64 scratch of ``join_movers`` for N movers of at most n slots."""
    R = 6 * n_movers
    m = n_movers * n_slots
    return R * m + R + R * R


@realtime_kernel
def check_separation(pose, bounds, radius, clearance, scratch, found):
    """0 when every pair of movers' footprints (x-y bounds (N, 4) turned by yaw) is at least
    ``clearance`` apart; else ERR_OVERLAP or ERR_CLEARANCE for the first such pair, with
    found = (a, b, distance), or ERR_NONFINITE for a pose with a NaN or an infinity (found[0] its
    mover). ``scratch`` (2, 4, 2)."""
    N = pose.shape[0]
    for a in range(N):
        for j in range(6):
            if not math.isfinite(pose[a, j]):
                found[0] = a
                return ERR_NONFINITE
    for a in range(N):
        for b in range(a + 1, N):
            dx = pose[a, 0] - pose[b, 0]
            dy = pose[a, 1] - pose[b, 1]
            if math.sqrt(dx * dx + dy * dy) > radius[a] + radius[b] + clearance:
                continue
            corners(bounds, pose, a, scratch[0])
            corners(bounds, pose, b, scratch[1])
            found[0] = a
            found[1] = b
            if not separated(scratch[0], scratch[1]):
                found[2] = 0.0
                return ERR_OVERLAP
            d = gap(scratch[0], scratch[1])
            if d < clearance:
                found[2] = d
                return ERR_CLEARANCE
    return 0


@realtime_kernel
def decouple_fleet(floats, ints, coeffs, poses, clamp, bounds, radius, clearance, scratch, found, bufs, ibufs, k_off,
                   kp_off, K, KpT, coils, rows, owner, colof, parent, out_coils, out_K, out_Kp, out_group, work, status):
    """``check_separation``, then every mover decoupled by one table (``decouple_packed`` on its own
    row of ``bufs``, ``ibufs``; K at k_off, K+ transposed at kp_off), then ``join_movers``. Returns the
    columns m; -1 for a singular joint group; -2 - k when mover k's pose is refused (its code in
    status[k]); -1000 - code when the separation check fails (``found`` as there)."""
    code = check_separation(poses, bounds, radius, clearance, scratch, found)
    if code != 0:
        return -1000 - code
    N = poses.shape[0]
    n = K.shape[2]
    for k in range(N):
        buf = bufs[k]
        ibuf = ibufs[k]
        for j in range(6):
            buf[B_POSE + j] = poses[k, j]
        ibuf[IB_CLAMP] = clamp
        st = decouple_packed(floats, ints, coeffs, buf, ibuf)
        status[k] = st
        if st != 0:
            return -2 - k
        for r in range(6):
            for s in range(n):
                K[k, r, s] = buf[k_off + r * n + s]
                KpT[k, r, s] = buf[kp_off + r * n + s]
        for s in range(n):
            coils[k, s] = ibuf[IB_COILS + s]
    return join_movers(K, KpT, coils, rows, owner, colof, parent, out_coils, out_K, out_Kp, out_group, work)



