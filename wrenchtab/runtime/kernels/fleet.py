"""The joint decoupling of several movers from their own decouplings (``wrenchtab.Fleet``).

Inputs per mover k (N movers, W slots each): K[k] (6, W) and KpT[k] (6, W) -- its K and its K+
transposed, zero rows for the rows it does not control -- as its table's decoupling wrote them
(KpT read only for a mover alone), coils[k] (W,) its stator indices (-1: empty slot) and rows[k]
(6,) 1 for a controlled row. The first slots hold the mover's active set; slots beyond it may hold
its columns of other movers' coils within its table's reach (``coil_lookup.link_columns``).

1. Groups: movers are joined when their slots share a coil (union by the smallest index): a shared
   active coil, or a coil of one within the other's reach.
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
from .coil_lookup import link_columns, pinv_buf
from .layout import B_POSE, ERR_CLEARANCE, ERR_NONFINITE, ERR_OVERLAP, I_B_COILS, I_NCOIL
from .lookup import wrench_buf


PIVOT_RTOL = 1e-13   # Cholesky pivots below this fraction of the largest diagonal entry: singular


@realtime_kernel
def _root(parent, k):
    while parent[k] != k:
        k = parent[k]
    return k


@realtime_kernel
def _union(coils, owner, parent, out_group):
    """Movers that share a coil joined (union by the smallest index): out_group[k] = the smallest
    mover of k's group; owner[c] = the first mover of coil c (scratch left set)."""
    N = coils.shape[0]
    n = coils.shape[1]
    for k in range(N):
        parent[k] = k
    for k in range(N):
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


@realtime_kernel
def _release(coils, scratch):
    """scratch[c] = -1 for every coil of ``coils`` (N, n)."""
    for k in range(coils.shape[0]):
        for s in range(coils.shape[1]):
            c = coils[k, s]
            if c >= 0:
                scratch[c] = -1


@realtime_kernel
def _alone(out_group, k):
    for j in range(out_group.shape[0]):
        if j != k and out_group[j] == out_group[k]:
            return False
    return True


@realtime_kernel
def join_movers(K, KpT, coils, rows, owner, colof, parent, out_coils, out_K, out_Kp, out_group, work):
    N = K.shape[0]
    n = K.shape[2]
    _union(coils, owner, parent, out_group)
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
        # rows and columns as slices, counted up: their indices are provably >= 0 (no wraparound
        # checks, so the inner loops vectorise)
        rr = 0
        for k in range(g, N):
            if out_group[k] != g:
                continue
            for r in range(6):
                if rows[k, r] == 0:
                    continue
                src = out_K[6 * k + r, c0:c0 + m]
                ar = A[rr * m:rr * m + m]
                acc = 0.0
                for j in range(m):
                    v = src[j]
                    ar[j] = v
                    acc += v * v
                d = 1.0 / math.sqrt(acc) if acc > 0.0 else 1.0
                D[rr] = d
                for j in range(m):
                    ar[j] *= d
                rr += 1
        gmax = 0.0
        q = m // 4
        for a in range(R):          # G = (D A)(D A)^T: four partial sums per entry (the C code's order)
            ra = A[a * m:a * m + m]
            for b in range(a + 1):
                rb = A[b * m:b * m + m]
                s0 = 0.0
                s1 = 0.0
                s2 = 0.0
                s3 = 0.0
                for jj in range(q):
                    j = 4 * jj
                    s0 += ra[j] * rb[j]
                    s1 += ra[j + 1] * rb[j + 1]
                    s2 += ra[j + 2] * rb[j + 2]
                    s3 += ra[j + 3] * rb[j + 3]
                for j in range(4 * q, m):
                    s0 += ra[j] * rb[j]
                L[a * R + b] = (s0 + s1) + (s2 + s3)
            gmax = max(gmax, L[a * R + a])
        if not cholesky(L, L, R, R, PIVOT_RTOL * gmax):   # in place (lower triangle)
            status = -1
            break
        for a in range(R):          # Y = G^-1 (D A) in place of D A: L Z = D A, row by row ...
            ya = A[a * m:a * m + m]
            for t in range(a):
                f = L[a * R + t]
                yt = A[t * m:t * m + m]
                for j in range(m):
                    ya[j] -= f * yt[j]
            f = 1.0 / L[a * R + a]
            for j in range(m):
                ya[j] *= f
        for aa in range(R):         # ... then L^T Y = Z, a from R - 1 down
            a = R - 1 - aa
            ya = A[a * m:a * m + m]
            for t in range(a + 1, R):
                f = L[t * R + a]
                yt = A[t * m:t * m + m]
                for j in range(m):
                    ya[j] -= f * yt[j]
            f = 1.0 / L[a * R + a]
            for j in range(m):
                ya[j] *= f
        rr = 0
        for k in range(g, N):
            if out_group[k] != g:
                continue
            for r in range(6):
                if rows[k, r] == 0:
                    continue
                ya = A[rr * m:rr * m + m]
                kp = out_Kp[c0:c0 + m, 6 * k + r]
                dd = D[rr]
                for j in range(m):
                    kp[j] = ya[j] * dd
                rr += 1
    _release(coils, owner)
    _release(coils, colof)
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
def decouple_fleet(floats, ints, coeffs, poses, clamp, bounds, radius, clearance, scratch, found, bufs, k_off,
                   kp_off, K, KpT, coils, rows, owner, colof, parent, out_coils, out_K, out_Kp, out_group, work, status,
                   col):
    """``check_separation``, then every mover's K by one table (``wrench_buf`` on its own row of
    ``bufs``; K at k_off), with K and coils (N, 6, W), (N, W) wider than the table's n slots: each
    mover's columns of the other movers' coils within its table's reach beyond its own square
    (``coil_lookup.link_columns``, ``col`` its scratch) in slots n .. W - 1; its own K+ (transposed,
    at kp_off) only for a mover alone in its group (a joint group's K+ is the join's), then
    ``join_movers``. Returns the columns m; -1 for a singular joint group; -2 - k when mover k's
    pose is refused (its code in status[k]); -1000 - code when the separation check fails (``found``
    as there)."""
    code = check_separation(poses, bounds, radius, clearance, scratch, found)
    if code != 0:
        return -1000 - code
    N = poses.shape[0]
    n = ints[I_NCOIL]
    cb = ints[I_B_COILS]
    for k in range(N):
        buf = bufs[k]
        for j in range(6):
            buf[B_POSE + j] = poses[k, j]
        st = wrench_buf(floats, ints, coeffs, buf, clamp != 0)
        status[k] = st
        if st != 0:
            return -2 - k
        for r in range(6):
            for s in range(n):
                K[k, r, s] = buf[k_off + r * n + s]
        for s in range(n):
            coils[k, s] = int(buf[cb + s])
    if K.shape[2] > n:
        for k in range(N):
            links = link_columns(floats, ints, coeffs, bufs[k], clamp != 0, coils, k, n, colof, K, col)
            if links < 0:
                status[k] = -links
                return -2 - k
    _union(coils, owner, parent, out_group)
    _release(coils, owner)
    for k in range(N):
        if not _alone(out_group, k):
            continue
        buf = bufs[k]
        st = pinv_buf(ints, buf)
        status[k] = st
        if st != 0:
            return -2 - k
        for r in range(6):
            for s in range(n):
                KpT[k, r, s] = buf[kp_off + r * n + s]
    return join_movers(K, KpT, coils, rows, owner, colof, parent, out_coils, out_K, out_Kp, out_group, work)
