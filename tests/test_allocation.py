"""Current allocation under limits: pinv, the thesis' recalculation (eqs. 4.8-4.10) and the exact
optimum, against numpy / scipy oracles (pinv, SLSQP, lsq_linear, linprog) and exact examples."""
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from scipy.optimize import linprog, lsq_linear, minimize

from wrenchtab.errors import InputError, PoseError
from wrenchtab.runtime.allocation import (CURRENT_LIMIT, METHODS, Allocation, allocate_currents, allocate_many,
                                          met_fraction)


N = 16
ROWS = {6: (0, 1, 2, 3, 4, 5), 5: (0, 1, 2, 3, 4)}


def random_K(rng, n=N):
    """A 6 x n wrench matrix scaled like the real ones: forces ~1 N/A, torques ~0.03 N m/A,
    well conditioned on every row set used here."""
    while True:
        K = np.vstack([rng.normal(0.0, 1.0, (3, n)), rng.normal(0.0, 0.03, (3, n))])
        Ke = K / np.linalg.norm(K, axis=1, keepdims=True)
        if np.linalg.cond(Ke) < 30.0:
            return K


def random_wrench(rng, scale=1.0):
    """Hover (Fz = 9.7 N) plus disturbances (+-5 N, +-0.3 N m), all times ``scale``."""
    return scale * np.r_[rng.uniform(-5, 5, 2), 9.7 + rng.uniform(-5, 5), rng.uniform(-0.3, 0.3, 3)]


def peak_ratio(A, w, lim):
    """min over A i = w of max_k |i_k| / lim_k (linprog): the wrench is feasible iff <= 1."""
    n = A.shape[1]
    c = np.r_[np.zeros(n), 1.0]
    A_ub = np.block([[np.eye(n), -lim[:, None]], [-np.eye(n), -lim[:, None]]])
    res = linprog(c, A_ub=A_ub, b_ub=np.zeros(2 * n), A_eq=np.c_[A, np.zeros(len(A))], b_eq=w,
                  bounds=[(None, None)] * n + [(0, None)], method="highs")
    assert res.status == 0
    return res.fun


def slsqp_min_norm(A, w, lim, D):
    """min |i|^2 s.t. D A i = D w, |i| <= lim (the oracle for "optimal" when feasible)."""
    res = minimize(lambda x: x @ x, np.clip(np.linalg.pinv(A) @ w, -lim, lim), jac=lambda x: 2 * x,
                   method="SLSQP", bounds=list(zip(-lim, lim)),
                   constraints=[{"type": "eq", "fun": lambda x: D * (A @ x - w), "jac": lambda x: D[:, None] * A}],
                   options=dict(ftol=1e-12, maxiter=1000))
    # SLSQP may stop on "positive directional derivative" at the optimum: check it is there
    assert res.success or res.status == 8, res.message
    assert np.linalg.norm(D * (A @ res.x - w)) <= 1e-8 * np.linalg.norm(D * w)
    assert np.all(np.abs(res.x) <= lim * (1 + 1e-12))
    return res.x


def recalc_reference(A, w, lim, max_sat=8):
    """Eqs. 4.8-4.10 written plainly with numpy.linalg.pinv."""
    i = np.linalg.pinv(A) @ w
    sat = np.zeros(len(i), dtype=bool)
    while True:
        new = ~sat & (np.abs(i) > lim)        # eq. 4.8
        if not new.any():
            break
        sat |= new
        i[new] = np.sign(i[new]) * lim[new]
        if sat.sum() >= max_sat:              # 8 or more saturated: stop
            break
        w_sat = A[:, sat] @ i[sat]            # eq. 4.9
        i[~sat] = np.linalg.pinv(A[:, ~sat]) @ (w - w_sat)  # eq. 4.10
    return np.clip(i, -lim, lim), int(sat.sum())


def cases(seed, count, scales=(1.0, 2.0, 3.0, 4.0)):
    rng = np.random.default_rng(seed)
    for j in range(count):
        r = 6 if j % 2 == 0 else 5
        K = random_K(rng)
        w = random_wrench(rng, scales[j % len(scales)])[list(ROWS[r])]
        lim = np.full(N, CURRENT_LIMIT) if j % 3 else rng.uniform(4.0, 9.0, N)
        yield K, ROWS[r], w, lim


def equilibration(A):
    return 1.0 / np.linalg.norm(A, axis=1)


# ---- pinv ---------------------------------------------------------------------------------------

def test_pinv_is_numpy_pinv_then_clipped():
    seen = set()
    for K, rows, w, lim in cases(1, 40):
        A = K[list(rows)]
        ref = np.linalg.pinv(A) @ w
        a = allocate_currents(K, w, rows, 1e6, "pinv")
        assert a.status == "ok" and a.iterations == 1 and a.converged
        np.testing.assert_allclose(a.currents, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
        b = allocate_currents(K, w, rows, lim, "pinv")
        np.testing.assert_allclose(b.currents, np.clip(ref, -lim, lim), rtol=0, atol=1e-12 * np.abs(ref).max())
        assert b.status == ("clipped" if np.any(np.abs(ref) > lim) else "ok")
        np.testing.assert_allclose(b.wrench_error, A @ b.currents - w, rtol=0, atol=1e-12)
        seen.add(b.status)
    assert seen == {"ok", "clipped"}


# ---- recalc -------------------------------------------------------------------------------------

def test_recalc_reproduces_eqs_4_8_to_4_10():
    seen, stopped = set(), 0
    for K, rows, w, lim in cases(2, 160):
        A = K[list(rows)]
        ref, nsat = recalc_reference(A, w, lim)
        a = allocate_currents(K, w, rows, lim, "recalc")
        np.testing.assert_allclose(a.currents, ref, rtol=0, atol=1e-10)
        met = np.linalg.norm((A @ ref - w) * equilibration(A)) <= 1e-9 * np.linalg.norm(w * equilibration(A))
        assert a.met == met
        assert a.status == ("clipped" if not met else "saturated" if nsat else "ok")
        seen.add(a.status)
        stopped += nsat >= 8
    assert seen == {"ok", "saturated", "clipped"} and stopped > 0


def test_recalc_saturation_cap_is_a_parameter():
    # caps up to n - 6 keep >= 6 free coils in every solve: A_rest has full row rank (below
    # that the kernel's least squares is row-equilibrated, numpy's is not)
    for K, rows, w, lim in cases(3, 40, scales=(3.0, 4.0)):
        A = K[list(rows)]
        for cap in (1, 3, N - 6):
            ref, _ = recalc_reference(A, w, lim, cap)
            a = allocate_currents(K, w, rows, lim, "recalc", max_saturated=cap)
            np.testing.assert_allclose(a.currents, ref, rtol=0, atol=1e-10)


# ---- optimal ------------------------------------------------------------------------------------

def kkt_multipliers_ok(A, i, lim, tol=1e-7):
    """Optimality certificate of min |i| s.t. A i = w, |i| <= lim: i = clip(A^T lam, -lim, lim)."""
    free = np.abs(i) < lim * (1 - 1e-12)
    lam, *_ = np.linalg.lstsq(A[:, free].T, i[free], rcond=None)
    return np.abs(np.clip(A.T @ lam, -lim, lim) - i).max() <= tol * lim.max()


def test_optimal_when_feasible_is_the_exact_minimum_norm():
    seen, n = set(), 0
    for K, rows, w, lim in cases(4, 60):
        A = K[list(rows)]
        ratio = peak_ratio(A, w, lim)
        if ratio > 1 - 1e-6:
            continue
        n += 1
        a = allocate_currents(K, w, rows, lim, "optimal")
        D = equilibration(A)
        assert a.status in ("ok", "saturated") and a.converged
        assert np.all(np.abs(a.currents) <= lim)
        assert np.linalg.norm(D * (A @ a.currents - w)) <= 1e-12 * np.linalg.norm(D * w)
        x = slsqp_min_norm(A, w, lim, D)
        assert np.linalg.norm(a.currents) <= np.linalg.norm(x) * (1 + 1e-8)
        np.testing.assert_allclose(a.currents, x, rtol=0, atol=1e-5)
        assert kkt_multipliers_ok(A, a.currents, lim)
        for m in ("pinv", "recalc"):  # never more current than what the others achieve
            b = allocate_currents(K, w, rows, lim, m)
            if b.met:
                assert np.linalg.norm(a.currents) <= np.linalg.norm(b.currents) * (1 + 1e-12)
        seen.add(a.status)
    assert n >= 25 and seen == {"ok", "saturated"}


def test_optimal_when_infeasible_minimises_the_wrench_error():
    n = 0
    for K, rows, w, lim in cases(5, 80, scales=(3.0, 4.0, 6.0)):
        A = K[list(rows)]
        if peak_ratio(A, w, lim) < 1 + 1e-6:
            continue
        n += 1
        a = allocate_currents(K, w, rows, lim, "optimal")
        D = equilibration(A)
        assert a.status == "infeasible" and a.converged and not a.met
        assert np.all(np.abs(a.currents) <= lim)
        lsq = lsq_linear(D[:, None] * A, D * w, bounds=(-lim, lim), method="bvls", tol=1e-14)
        err, err_lsq = np.linalg.norm(D * a.wrench_error), np.linalg.norm(D * (A @ lsq.x - w))
        assert err <= err_lsq + 1e-10 * np.linalg.norm(D * w)
        # the same wrench as the least-error currents, and no more current than they need
        np.testing.assert_allclose(D * (A @ a.currents), D * (A @ lsq.x), rtol=0, atol=1e-8)
        assert np.linalg.norm(a.currents) <= np.linalg.norm(lsq.x) * (1 + 1e-9)
        np.testing.assert_allclose(a.wrench_error, A @ a.currents - w, rtol=0, atol=1e-12)
    assert n >= 10


def test_optimal_exact_small_examples():
    # coils 2 and 10 lift with 1 and 0.5 N/A: min |i| with i2 + i10 / 2 = 10 is (8, 4) > 7 A
    K = np.eye(6, N) + 0.5 * np.eye(6, N, 8)
    a = allocate_currents(K, [0, 0, 10, 0, 0, 0], limit=7.0)
    expect = np.zeros(N)
    expect[[2, 10]] = 7.0, 6.0
    np.testing.assert_allclose(a.currents, expect, rtol=0, atol=1e-13)
    assert a.status == "saturated" and a.method == "optimal" and a.rows == (0, 1, 2, 3, 4, 5)
    assert allocate_currents(K, [0, 0, 10, 0, 0, 0], limit=7.0, method="pinv").status == "clipped"
    assert allocate_currents(K, [0, 0, 10, 0, 0, 0], limit=9.0).status == "ok"
    # infeasible on Fz; the least-error set is a segment, the tie-break picks its least-norm
    # point: coils 0, 1, 4 at +2 A (Fz 6 N of 100), Fx = 1 N from coil 4 (2 N) and coils 2, 3
    # sharing -1 N; coil 5 does nothing and carries nothing
    K = np.zeros((6, 6))
    K[0, [2, 3, 4]] = 1.0
    K[2, [0, 1, 4]] = 1.0
    a = allocate_currents(K, [1.0, 100.0], rows=("Fx", "Fz"), limit=2.0)
    np.testing.assert_allclose(a.currents, [2, 2, -0.5, -0.5, 2, 0], rtol=0, atol=1e-12)
    assert a.status == "infeasible"
    np.testing.assert_allclose(a.wrench_error, [0.0, -94.0], rtol=0, atol=1e-12)
    # a wrench of zero needs no current
    z = allocate_currents(random_K(np.random.default_rng(0)), np.zeros(6))
    assert z.status == "ok" and not z.currents.any()


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([5, 6]), st.floats(0.5, 6.0), st.floats(1.0, 9.0))
def test_optimal_is_never_worse_than_pinv_or_recalc(seed, r, scale, limit):
    rng = np.random.default_rng(seed)
    K = random_K(rng)
    w = random_wrench(rng, scale)[:r]
    rows = ROWS[r]
    A = K[list(rows)]
    D = equilibration(A)
    res = {m: allocate_currents(K, w, rows, limit, m) for m in METHODS}
    o = res["optimal"]
    assert o.converged and np.all(np.abs(o.currents) <= limit)
    for m in ("pinv", "recalc"):
        b = res[m]
        assert np.all(np.abs(b.currents) <= limit)
        assert np.linalg.norm(D * o.wrench_error) <= np.linalg.norm(D * b.wrench_error) + 1e-12 * np.linalg.norm(D * w)
        if b.met:  # pinv meets => recalc meets => optimal meets, with the least current
            assert o.met and np.linalg.norm(o.currents) <= np.linalg.norm(b.currents) * (1 + 1e-12)
    assert res["recalc"].met or not res["pinv"].met
    if o.met:
        assert kkt_multipliers_ok(A, o.currents, np.full(N, limit))


# ---- call paths ---------------------------------------------------------------------------------

def test_batch_equals_single_calls_and_met_fraction():
    data = list(cases(6, 60))
    for r in (5, 6):
        sel = [c for c in data if len(c[1]) == r]
        Ks = np.array([c[0] for c in sel])
        W = np.array([c[2] for c in sel])
        frac = {}
        for m in METHODS:
            got = allocate_many(Ks, W, ROWS[r], CURRENT_LIMIT, m)
            for j, K in enumerate(Ks):
                a = allocate_currents(K, W[j], ROWS[r], CURRENT_LIMIT, m)
                np.testing.assert_array_equal(got["currents"][j], a.currents)
                np.testing.assert_array_equal(got["wrench_error"][j], a.wrench_error)
                assert got["status"][j] == a.status and got["met"][j] == a.met
                assert got["iterations"][j] == a.iterations and got["converged"][j] == a.converged
            frac[m] = got["met"].mean()
        assert met_fraction(Ks, W, ROWS[r]) == pytest.approx(frac)
        assert frac["pinv"] <= frac["recalc"] <= frac["optimal"] and frac["pinv"] < frac["optimal"]


def test_equal_results_along_every_call_path():
    rng = np.random.default_rng(7)
    K = random_K(rng)
    w6 = random_wrench(rng, 3.0)
    K_ro, w_ro, lim_ro = K.copy(), w6.copy(), np.full(N, 9.0)
    for a in (K_ro, w_ro, lim_ro):
        a.setflags(write=False)
    for m in METHODS:
        ref = allocate_currents(K, w6[:5], (0, 1, 2, 3, 4), 9.0, m)
        paths = (dict(K=np.asfortranarray(K), wrench=w6[:5]), dict(K=K_ro, wrench=w6),  # 6 values
                 dict(K=K.tolist(), wrench=list(w6[:5])), dict(K=K, wrench=w6[:5], rows=["Fx", "Fy", "Fz", "Tx", "Ty"]),
                 dict(K=K, wrench=w6[:5], limit=np.full(N, 9.0)), dict(K=K, wrench=w6[:5], limit=9),
                 dict(K=K_ro, wrench=w_ro[:5], limit=lim_ro), dict(K=K, wrench=w6[:5], rows=(0, 1, 2, 3, 4)[::1]),
                 dict(K=K, wrench=w6[:5], rows=np.arange(5)), dict(K=K, wrench=w6[:5], limit=np.float32(9.0)))
        for kw in paths:
            args = dict(rows=(0, 1, 2, 3, 4), limit=9.0, method=m) | kw
            a = allocate_currents(**args)
            np.testing.assert_array_equal(a.currents, ref.currents)
            assert a.status == ref.status
    # row order is the caller's: permuting rows and wrench together changes nothing
    a = allocate_currents(K, w6[[2, 0, 1, 5, 4, 3]], (2, 0, 1, 5, 4, 3), 9.0)
    b = allocate_currents(K, w6, None, 9.0)
    np.testing.assert_allclose(a.currents, b.currents, rtol=0, atol=1e-12)
    assert isinstance(a, Allocation) and a.rows == (2, 0, 1, 5, 4, 3)


# ---- errors -------------------------------------------------------------------------------------

def test_bad_inputs_raise_input_errors():
    K = random_K(np.random.default_rng(8))
    w = np.r_[0, 0, 9.7, 0, 0, 0]
    bad = [
        (dict(K=K[:5]), r"K has shape \(5, 16\); expected \(6, n\)"),
        (dict(K=np.where(np.eye(6, N) > 0, np.nan, K)),
         r"K contains non-finite values \(or entries so large that their squares overflow\); expected finite"),
        (dict(K="x"), r"K is not numeric \(str\); expected an array of shape \(6, n\)"),
        (dict(wrench=w[:4]), r"wrench has shape \(4,\); expected \(6,\) \(Fx, Fy, Fz, Tx, Ty, Tz\)"),
        (dict(wrench=w[:4], rows=(0, 1, 2, 3, 4)), r"wrench has shape \(4,\); expected \(5,\) .* or \(6,\)"),
        (dict(wrench=np.r_[np.inf, w[1:]]), r"wrench = \[inf, 0.0, 9.7.*\] is not finite; expected finite"),
        (dict(limit=0.0), r"limit = 0.0 A; expected finite current limits > 0 A"),
        (dict(limit=-9.0), r"limit = -9.0 A; expected finite current limits > 0 A"),
        (dict(limit=np.nan), r"limit = nan A; expected finite"),
        (dict(limit=np.ones(5)), r"limit has shape \(5,\); expected a scalar or \(16,\) per-coil limits in A"),
        (dict(limit="9 A"), r"limit = '9 A'; expected a current limit in A > 0"),
        (dict(method="lsq"), r"method = 'lsq'; expected one of \['pinv', 'recalc', 'optimal'\]"),
        (dict(rows=(0, 7)), r"rows = \(0, 7\); expected distinct row indices 0..5 or names"),
        (dict(rows=("Fz", "Mz")), r"rows = \('Fz', 'Mz'\); expected distinct row indices"),
        (dict(rows=(1, 1)), r"rows = \(1, 1\); expected 1 to 6 distinct row indices"),
        (dict(rows=()), r"rows = \(\); expected 1 to 6 distinct"),
        (dict(rows=([0], 1)), r"rows = \(\[0\], 1\); expected distinct row indices"),
        (dict(rows=(True, 2)), r"rows = \(True, 2\); expected distinct row indices"),
        (dict(max_saturated=0), r"max_saturated = 0; expected an integer >= 1 \(thesis: 8\)"),
        (dict(max_iter=2.5), r"max_iter = 2.5; expected an integer >= 1 or None"),
    ]
    for kw, match in bad:
        args = dict(K=K, wrench=w, rows=None, limit=9.0, method="optimal") | kw
        with pytest.raises(InputError, match=match):
            allocate_currents(**args)
    with pytest.raises(ValueError):  # InputError is a ValueError
        allocate_currents(K, w, method="nope")
    with pytest.raises(InputError, match=r"K has shape \(6, 16\); expected \(P, 6, n\)"):
        allocate_many(K, w[None])
    with pytest.raises(InputError, match=r"wrench has shape \(2, 6\); expected \(1, 6\)"):
        allocate_many(K[None], np.vstack([w, w]))


def test_kernel_called_directly_gives_the_same_and_allocates_nothing():
    """The control-loop path: wrenchtab.runtime.kernels.allocation.allocate with caller-owned buffers."""
    from wrenchtab.runtime.kernels import allocation as fast
    rng = np.random.default_rng(9)
    K = random_K(rng)
    rows = (0, 1, 2, 3, 4)
    A = np.ascontiguousarray(K[list(rows)])[None]
    out, info = np.empty((1, N + 5)), np.empty((1, 2), dtype=np.int64)
    work, iwork = np.empty(fast.work_size(5, N)), np.empty(fast.iwork_size(N), dtype=np.int64)
    lim = np.full(N, 9.0)
    for m, code in (("pinv", fast.PINV), ("recalc", fast.RECALC), ("optimal", fast.OPTIMAL)):
        for _ in range(5):
            w = random_wrench(rng, 3.0)[:5]
            iwork[:3] = code, 8, 180
            st = fast.allocate(A, w[None], lim, out, info, work, iwork)
            a = allocate_currents(K, w, rows, 9.0, m)
            np.testing.assert_array_equal(out[0, :N], a.currents)
            np.testing.assert_array_equal(out[0, N:], a.wrench_error)
            assert st == info[0, 0] and a.status == ("ok", "saturated", "clipped", "infeasible")[st]
            np.testing.assert_array_equal(np.sign(iwork[3:]) != 0, np.abs(a.currents) >= lim)
    A[0, 2, 3] = np.nan
    iwork[:3] = fast.OPTIMAL, 8, 180
    assert fast.allocate(A, w[None], lim, out, info, work, iwork) == fast.NONFINITE


def test_iteration_cap_and_inputs_left_alone():
    rng = np.random.default_rng(10)
    for _ in range(50):  # a case that needs several active-set iterations
        K = random_K(rng)
        w = random_wrench(rng, 3.0)
        full = allocate_currents(K, w)
        if full.iterations > 2:
            break
    assert full.converged and full.iterations > 2
    K0, w0 = K.copy(), w.copy()
    capped = allocate_currents(K, w, max_iter=1)
    assert capped.iterations == 1 and not capped.converged
    assert capped.status in ("ok", "saturated", "clipped")   # never claims "infeasible" unproven
    assert np.all(np.abs(capped.currents) <= CURRENT_LIMIT)
    np.testing.assert_array_equal(K, K0)
    np.testing.assert_array_equal(w, w0)
    many = allocate_many(K[None], w[None], max_iter=1)
    assert not many["converged"][0] and many["iterations"][0] == 1
    with pytest.raises(InputError, match=r"K contains non-finite values"):
        allocate_many(np.stack([K, np.full_like(K, np.inf)]), np.stack([w, w]))
    with pytest.raises(InputError, match=r"wrench = \.\.\. is not finite"):
        allocate_many(np.stack([K, K]), np.stack([w, np.full(6, np.nan)]))
