"""Coil-current allocation under current limits (thesis Section 4.3.1, eqs. 4.6 and 4.8-4.10).

For the r controlled rows A (r, n) of a wrench matrix, a wanted wrench w (r,) and per-coil
limits u (n,) > 0, three ways to choose coil currents i (n,):

``PINV``     i = A+ w (eq. 4.6), then clipped to [-u, u] (what the amplifiers would do).
``RECALC``   the thesis' recalculation (eqs. 4.8-4.10): coils over their limit are fixed at it,
             their wrench is subtracted and the other coils are re-solved with the pseudoinverse
             of their columns, until no new coil saturates or ``max_sat`` coils are saturated.
``OPTIMAL``  the exact minimiser of |i| subject to A i = w and |i_k| <= u_k; when no currents
             within the limits give w, the currents within the limits that minimise
             |D (A i - w)|, and among those the one of least |i| (D: row equilibration below).

Every solve works on the row-equilibrated system D A i = D w, D = diag(1 / |row a of A|): the
force rows (N/A) and torque rows (N m/A) differ by ~30x, which the Gram matrix would square.
D does not change the exact solution when A i = w can be met; it is the weighting of the wrench
error when it cannot. A pseudoinverse on a set F of free coils is A_F^T D G^+ D b with
G = D A_F A_F^T D, by Cholesky, or by a Jacobi eigen-decomposition with a relative cut-off when
G is (nearly) singular, plus one step of iterative refinement.

OPTIMAL is a primal active-set method on the bounds for the lexicographic objective
(|D (A i - w)|^2, then |i|^2), i.e. the limit delta -> 0+ of the strictly convex box QP
|D (A i - w)|^2 + delta |i|^2: each iteration fixes one coil at a bound (blocking step) or frees
one (the most violated multiplier, residual level first, norm level second). It starts from
RECALC's currents (without the 8-coil stop), is finite up to cycling on degenerate ties, and is
capped at ``max_iter`` iterations.

Inputs are trusted (see the package docstring), except that a non-finite A or w is reported
(status NONFINITE, as the lookup reports a non-finite pose). ``allocate`` takes P problems at
once (P = 1 in a control cycle) in few arguments (each one costs time in a call from Python):
A C-contiguous (P, r, n) float64, W (P, r), limits u (n,) > 0, out (P, n + r),
info (P, 2) int64, scratch ``work`` float64 of ``work_size(r, n)`` and ``iwork`` int64 of
``iwork_size(n)`` whose first three entries are inputs: method, max_sat, max_iter. Nothing is
allocated, so the kernels are ``realtime_kernel``s (compiled without reference counting).
"""
import math

from wrenchtab.base.jit import realtime_kernel


# methods
PINV = 0
RECALC = 1
OPTIMAL = 2

# status codes
OK = 0          # wrench met, no coil at its limit
SATURATED = 1   # wrench met, at least one coil at its limit
CLIPPED = 2     # wrench not met by these currents (PINV, RECALC, or OPTIMAL at its iteration cap)
INFEASIBLE = 3  # OPTIMAL only: no currents within the limits meet the wrench
NONFINITE = 4   # A or w holds a NaN or an infinity (out undefined)

MET_RTOL = 1e-9          # |D (A i - w)| <= MET_RTOL * (|D w| + sum_k |D a_k| |i_k|) counts as met
CHOL_PIVOT_RTOL = 1e-10  # Cholesky pivots below this fraction of max diag(G): use the eigen path
EIG_RTOL = 1e-12         # eigenvalues of G below this fraction of the largest count as zero
GRAD_RTOL = 1e-12        # residual-level multipliers below this (relative) count as zero
NORM_RTOL = 1e-11        # norm-level multipliers below this fraction of the limit count as zero

# Small arrays in work after M (r n), column norms (n), xs (n): eight vectors c, D, b, lam, s, t1,
# t2, ev of S = max(6, r) entries, then three S x S matrices G, L, V (row stride S). One mover's
# r <= 6 rows always use S = 6; the stacked rows of several movers (``wrenchtab.Fleet``) more.
def stride(r):
    """Row stride S of the small matrices for r rows."""
    return max(6, r)


def work_size(r, n):
    """Length of the float64 ``work`` buffer for r controlled rows and n coils."""
    S = stride(r)
    return r * n + 2 * n + 8 * S + 3 * S * S


def iwork_size(n):
    """Length of the int64 ``iwork`` buffer for n coils: method, max_sat, max_iter (in), then the
    coil states of the last problem (out: -1 / +1 fixed at the lower / upper limit, 0 free)."""
    return n + 3


@realtime_kernel
def _left_for_free(M, r, n, state, x, c, b):
    """b = c - M_W x_W: the (scaled) wrench left for the free coils once the coils at a bound
    (state != 0) give theirs."""
    for a in range(r):
        acc = c[a]
        for k in range(n):
            if state[k] != 0:
                acc -= M[a * n + k] * x[k]
        b[a] = acc


@realtime_kernel
def cholesky(G, L, r, S, tol):
    """L L^T = G for the lower triangle of the r x r matrix G (row stride S) into L (which may be
    G itself); False as soon as a pivot is not above ``tol`` (L is then partly written)."""
    for a in range(r):
        acc = G[a * S + a]
        for t in range(a):
            acc -= L[a * S + t] * L[a * S + t]
        if not acc > tol:
            return False
        d = math.sqrt(acc)
        L[a * S + a] = d
        for c in range(a + 1, r):
            acc = G[c * S + a]
            for t in range(a):
                acc -= L[c * S + t] * L[a * S + t]
            L[c * S + a] = acc / d
    return True


@realtime_kernel
def _solve_free(M, r, S, n, state, b, xs, small):
    """Minimum-norm least-squares currents of the free coils (state 0): xs_F = M_F^T lam with
    lam = G^+ b, G = M_F M_F^T, refined once. Writes xs[k] for free k and lam.

    G^+ is applied by Cholesky (G = L L^T) or, when a pivot is below CHOL_PIVOT_RTOL of the
    largest diagonal entry, by the eigen-decomposition G = V diag(ev) V^T from cyclic Jacobi
    rotations with eigenvalues below EIG_RTOL of the largest set to zero.
    """
    lam = small[3 * S:4 * S]
    s = small[4 * S:5 * S]
    t1 = small[5 * S:6 * S]
    t2 = small[6 * S:7 * S]
    ev = small[7 * S:8 * S]
    G = small[8 * S:8 * S + S * S]
    L = small[8 * S + S * S:8 * S + 2 * S * S]
    V = small[8 * S + 2 * S * S:8 * S + 3 * S * S]
    gmax = 0.0
    for a in range(r):
        for c in range(a + 1):
            acc = 0.0
            for k in range(n):
                if state[k] == 0:
                    acc += M[a * n + k] * M[c * n + k]
            G[a * S + c] = acc
            G[c * S + a] = acc
        gmax = max(gmax, G[a * S + a])
    chol = gmax > 0.0 and cholesky(G, L, r, S, CHOL_PIVOT_RTOL * gmax)
    tol = 0.0
    if not chol:  # Jacobi eigen-decomposition, L is the working copy
        for p in range(r):
            for q in range(r):
                L[p * S + q] = G[p * S + q]
                V[p * S + q] = 1.0 if p == q else 0.0
        for sweep in range(40):
            off = 0.0
            diag = 0.0
            for p in range(r):
                diag += L[p * S + p] * L[p * S + p]
                for q in range(p + 1, r):
                    off += L[p * S + q] * L[p * S + q]
            if off <= 1e-34 * diag or off == 0.0:
                break
            for p in range(r - 1):
                for q in range(p + 1, r):
                    apq = L[p * S + q]
                    if apq == 0.0:
                        continue
                    app = L[p * S + p]
                    aqq = L[q * S + q]
                    theta = (aqq - app) / (2.0 * apq)
                    if abs(theta) > 1e150:
                        t = 0.5 / theta
                    else:
                        t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                        if theta < 0.0:
                            t = -t
                    cs = 1.0 / math.sqrt(t * t + 1.0)
                    sn = t * cs
                    for k in range(r):
                        if k != p and k != q:
                            akp = L[k * S + p]
                            akq = L[k * S + q]
                            L[k * S + p] = cs * akp - sn * akq
                            L[p * S + k] = L[k * S + p]
                            L[k * S + q] = sn * akp + cs * akq
                            L[q * S + k] = L[k * S + q]
                    L[p * S + p] = app - t * apq
                    L[q * S + q] = aqq + t * apq
                    L[p * S + q] = 0.0
                    L[q * S + p] = 0.0
                    for k in range(r):
                        vkp = V[k * S + p]
                        vkq = V[k * S + q]
                        V[k * S + p] = cs * vkp - sn * vkq
                        V[k * S + q] = sn * vkp + cs * vkq
        emax = 0.0
        for p in range(r):
            ev[p] = L[p * S + p]
            emax = max(emax, ev[p])
        tol = EIG_RTOL * emax
    # pass 0: lam = G^+ b, xs_F = M_F^T lam; pass 1 (refinement): the same on the residual
    for a in range(r):
        s[a] = b[a]
        lam[a] = 0.0
    for k in range(n):
        if state[k] == 0:
            xs[k] = 0.0
    for rep in range(2):
        if chol:
            for a in range(r):  # L y = s
                acc = s[a]
                for c in range(a):
                    acc -= L[a * S + c] * t1[c]
                t1[a] = acc / L[a * S + a]
            for a in range(r - 1, -1, -1):  # L^T z = y
                acc = t1[a]
                for c in range(a + 1, r):
                    acc -= L[c * S + a] * t1[c]
                t1[a] = acc / L[a * S + a]
        else:
            for i in range(r):
                acc = 0.0
                if ev[i] > tol:
                    for a in range(r):
                        acc += V[a * S + i] * s[a]
                    acc /= ev[i]
                t2[i] = acc
            for a in range(r):
                acc = 0.0
                for i in range(r):
                    acc += V[a * S + i] * t2[i]
                t1[a] = acc
        for a in range(r):
            lam[a] += t1[a]
        for k in range(n):
            if state[k] == 0:
                acc = 0.0
                for a in range(r):
                    acc += M[a * n + k] * t1[a]
                xs[k] += acc
        if rep == 0:
            for a in range(r):
                acc = b[a]
                for k in range(n):
                    if state[k] == 0:
                        acc -= M[a * n + k] * xs[k]
                s[a] = acc


@realtime_kernel
def allocate(A, W, lim, out, info, work, iwork):
    """Currents for P problems (P = 1 for one control cycle).

    In: ``A`` (P, r, n) controlled rows (N/A, N m/A), ``W`` (P, r) wanted wrenches (N, N m),
    ``lim`` (n,) limits (A) shared by all, ``iwork[0:3]`` = method, max_sat, max_iter. Out:
    ``out[:, :n]`` currents (A), ``out[:, n:]`` = A i - w (N, N m), ``info[:, 0]`` status code,
    ``info[:, 1]`` iterations (negative when OPTIMAL stopped at max_iter), ``iwork[3:3+n]`` the
    coil states of the last problem. Returns the status of the last problem.

    One body for the three methods (a call chain would multiply the compile time): the pinv
    solve, then the recalculation loop (RECALC; OPTIMAL's start, without the stop at
    ``max_sat``), then the clip, then the active-set loop (OPTIMAL).
    """
    r = A.shape[1]
    n = A.shape[2]
    method = iwork[0]
    max_sat = iwork[1]
    max_iter = iwork[2]
    M = work[0:r * n]
    cn = work[r * n:r * n + n]
    xs = work[r * n + n:r * n + 2 * n]
    small = work[r * n + 2 * n:]
    S = max(6, r)
    c = small[0:S]
    D = small[S:2 * S]
    b = small[2 * S:3 * S]
    lam = small[3 * S:4 * S]
    s = small[4 * S:5 * S]
    state = iwork[3:3 + n]
    code = OK
    for pb in range(A.shape[0]):
        Ap = A[pb]
        w = W[pb]
        x = out[pb, 0:n]
        e = out[pb, n:n + r]
        finite = True
        for a in range(r):  # row equilibration: M = D A, c = D w
            acc = 0.0
            for k in range(n):
                acc += Ap[a, k] * Ap[a, k]
            if not (math.isfinite(acc) and math.isfinite(w[a])):
                finite = False
                break
            d = 1.0 / math.sqrt(acc) if acc > 0.0 else 1.0
            D[a] = d
            for k in range(n):
                M[a * n + k] = Ap[a, k] * d
            c[a] = w[a] * d
        if not finite:
            code = NONFINITE
            info[pb, 0] = code
            info[pb, 1] = 0
            continue
        for k in range(n):
            acc = 0.0
            for a in range(r):
                acc += M[a * n + k] * M[a * n + k]
            cn[k] = math.sqrt(acc)
            state[k] = 0
        # eq. 4.6: minimum-norm currents
        for a in range(r):
            b[a] = c[a]
        _solve_free(M, r, S, n, state, b, xs, small)
        for k in range(n):
            x[k] = xs[k]
        its = 1
        # eqs. 4.8-4.10: fix the coils over their limit, re-solve the others on what is left
        stop = max_sat if method == RECALC else (n + 1 if method == OPTIMAL else 0)
        nsat = 0
        for it in range(n if stop > 0 else 0):
            new = 0
            for k in range(n):
                if state[k] == 0 and abs(x[k]) > lim[k]:
                    state[k] = 1 if x[k] > 0.0 else -1
                    x[k] = state[k] * lim[k]
                    new += 1
            if new == 0:
                break
            nsat += new
            if nsat >= stop:
                break
            _left_for_free(M, r, n, state, x, c, b)
            _solve_free(M, r, S, n, state, b, xs, small)
            its += 1
            for k in range(n):
                if state[k] == 0:
                    x[k] = xs[k]
        for k in range(n):  # clip (pinv; recalc after its stop)
            if x[k] > lim[k]:
                x[k] = lim[k]
                state[k] = 1
            elif x[k] < -lim[k]:
                x[k] = -lim[k]
                state[k] = -1
        converged = True
        if method == OPTIMAL:
            # primal active set on the bounds for (|M x - c|^2, |x|^2) lexicographically
            converged = False
            scale = 0.0
            for a in range(r):
                scale += c[a] * c[a]
            scale = math.sqrt(scale)
            for k in range(n):
                scale += cn[k] * lim[k]
            its = 0
            while its < max_iter:
                its += 1
                _left_for_free(M, r, n, state, x, c, b)
                _solve_free(M, r, S, n, state, b, xs, small)
                alpha = 1.0
                blk = -1
                for k in range(n):
                    if state[k] != 0:
                        continue
                    p = xs[k] - x[k]
                    if p > 0.0 and xs[k] > lim[k]:
                        ak = (lim[k] - x[k]) / p
                    elif p < 0.0 and xs[k] < -lim[k]:
                        ak = (-lim[k] - x[k]) / p
                    else:
                        continue
                    if ak < alpha:
                        alpha = ak
                        blk = k
                if blk >= 0:  # blocking step: move to the first limit on the way, fix that coil
                    alpha = max(alpha, 0.0)
                    for k in range(n):
                        if state[k] == 0:
                            x[k] += alpha * (xs[k] - x[k])
                    state[blk] = 1 if xs[blk] > x[blk] else -1
                    x[blk] = state[blk] * lim[blk]
                    continue
                for k in range(n):
                    if state[k] == 0:
                        x[k] = xs[k]
                for a in range(r):  # scaled residual M x - c
                    acc = -c[a]
                    for k in range(n):
                        acc += M[a * n + k] * x[k]
                    s[a] = acc
                # multipliers of the fixed coils: d/dx_k of |M x - c|^2 / 2 + delta |x|^2 / 2 is
                # g0 + delta g1 + O(delta^2), g0 = m_k^T s, g1 = x_k - m_k^T lam; free the coil
                # whose multiplier has the wrong sign by most, residual level first
                best0 = 0.0
                k0 = -1
                best1 = 0.0
                k1 = -1
                for k in range(n):
                    st = state[k]
                    if st == 0:
                        continue
                    g = 0.0
                    for a in range(r):
                        g += M[a * n + k] * s[a]
                    if abs(g) > GRAD_RTOL * cn[k] * scale:
                        v = st * g / cn[k]
                        if v > best0:
                            best0 = v
                            k0 = k
                    else:
                        g = x[k]
                        for a in range(r):
                            g -= M[a * n + k] * lam[a]
                        v = st * g / lim[k]
                        if v > NORM_RTOL and v > best1:
                            best1 = v
                            k1 = k
                if k0 >= 0:
                    state[k0] = 0
                elif k1 >= 0:
                    state[k1] = 0
                else:
                    converged = True
                    break
        # err = A i - w; met when |D err| <= MET_RTOL (|D w| + sum_k |D a_k| |i_k|)
        res = 0.0
        wn = 0.0
        for a in range(r):
            acc = -w[a]
            for k in range(n):
                acc += Ap[a, k] * x[k]
            e[a] = acc
            res += (D[a] * acc) ** 2
            wn += (D[a] * w[a]) ** 2
        scale = math.sqrt(wn)
        sat = False
        for k in range(n):
            scale += cn[k] * abs(x[k])
            if abs(x[k]) >= lim[k]:
                sat = True
        if math.sqrt(res) <= MET_RTOL * scale:
            code = SATURATED if sat else OK
        elif method == OPTIMAL and converged:
            code = INFEASIBLE
        else:
            code = CLIPPED
        info[pb, 0] = code
        info[pb, 1] = its if converged else -its
    return code
