"""Current allocation under the 9 A limit: per-call latency of ``allocate_currents`` for each
method ("pinv", "recalc", "optimal") and how often each meets a hover-plus-disturbance wrench.

K comes from the built tables (``tables/<mover>.h5``, ``Table.decouple_many`` at seeded random
valid poses over the whole workspace); without them, random matrices scaled like real ones
(forces ~1 N/A, torques ~0.03 N m/A). Wrenches: hover Fz = m g (the mover's mass, g = 9.80665
m/s^2) plus uniform disturbances, forces +-5 N on Fx, Fy, Fz, torques +-0.3 N m on Tx, Ty, Tz
("+-0.3 N m"); four_disc also with Tz +-0.05 N m ("Tz +-0.05 N m"): its yaw authority is small
and +-0.3 N m of Tz alone makes a third of the wrenches infeasible.

Baselines, side by side in the same run: numpy.linalg.pinv(A) @ w clipped (pinv), the thesis'
eqs. 4.8-4.10 written plainly with numpy.linalg.pinv (recalc), scipy.optimize.minimize SLSQP on
the box QP (optimal, on a subsample).
"""
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import numpy as np
from scipy.optimize import minimize

from wrenchtab.runtime.allocation import CURRENT_LIMIT, METHODS, allocate_currents, allocate_many
from wrenchtab.runtime.kernels import allocation as _fast


REPO = Path(__file__).resolve().parent.parent
G = 9.80665


def _numpy_pinv(A, w, lim):
    return np.clip(np.linalg.pinv(A) @ w, -lim, lim)


def _numpy_recalc(A, w, lim, max_sat=8):
    i = np.linalg.pinv(A) @ w
    sat = np.zeros(len(i), dtype=bool)
    while True:
        new = ~sat & (np.abs(i) > lim)
        if not new.any():
            break
        sat |= new
        i[new] = np.sign(i[new]) * lim[new]
        if sat.sum() >= max_sat:
            break
        i[~sat] = np.linalg.pinv(A[:, ~sat]) @ (w - A[:, sat] @ i[sat])
    return np.clip(i, -lim, lim)


def _scipy_optimal(A, w, lim):
    D = 1.0 / np.linalg.norm(A, axis=1)
    return minimize(lambda x: x @ x, np.clip(np.linalg.pinv(A) @ w, -lim, lim), jac=lambda x: 2 * x,
                    method="SLSQP", bounds=list(zip(-lim, lim)),
                    constraints=[{"type": "eq", "fun": lambda x: D * (A @ x - w), "jac": lambda x: D[:, None] * A}],
                    options=dict(ftol=1e-12, maxiter=500)).x


BASELINES = {"pinv": ("numpy pinv, clipped", _numpy_pinv), "recalc": ("numpy eqs. 4.8-4.10", _numpy_recalc),
             "optimal": ("scipy SLSQP", _scipy_optimal)}


def _matrices(mover, n, seed):
    """(K (n, 6, 16), controlled row indices, mass kg, description)."""
    path = REPO / "tables" / f"{mover}.h5"
    if path.exists():
        from wrenchtab.analysis.verify import sample_poses
        from wrenchtab.physics.mover import ROW_NAMES
        from wrenchtab.runtime.table import load
        tbl = load(path)
        K = tbl.decouple_many(sample_poses(tbl, n, seed=seed))["K"]
        rows = tuple(ROW_NAMES.index(r) for r in tbl.controlled_rows)
        return K, rows, tbl.mover.mass, f"K from {path.name} at {n} random valid poses"
    rng = np.random.default_rng(seed)
    K = np.concatenate([rng.normal(0, 1.0, (n, 3, 16)), rng.normal(0, 0.03, (n, 3, 16))], axis=1)
    rows = (0, 1, 2, 3, 4, 5) if mover == "four_disc" else (0, 1, 2, 3, 4)
    return K, rows, 0.99 if mover == "four_disc" else 0.9, f"{path.name} missing: {n} random K"


def _wrenches(rng, n, mass, tz):
    lo = np.array([-5.0, -5.0, mass * G - 5.0, -0.3, -0.3, -tz])
    return rng.uniform(lo, lo + 2 * np.array([5.0, 5.0, 5.0, 0.3, 0.3, tz]), (n, 6))


def _per_call_us(fn, items, repeat=1):
    for it in items[:50]:  # warm up
        fn(*it)
    clock = time.perf_counter_ns
    ns = np.empty(len(items) * repeat)
    k = 0
    for _ in range(repeat):
        for it in items:
            t = clock()
            fn(*it)
            ns[k] = clock() - t
            k += 1
    return ns / 1e3


def _cold_compile_seconds():
    """First call (s) in a fresh process with an empty Numba cache: the compile time."""
    code = ("import time, numpy as np; from wrenchtab.runtime.allocation import allocate_currents; "
            "K = np.eye(6, 16) + 0.5 * np.eye(6, 16, 8); t = time.perf_counter(); "
            "allocate_currents(K, [0, 0, 10, 0, 0, 0], limit=7.0); print(time.perf_counter() - t)")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=REPO)
    return float(r.stdout.split()[-1])


def run(quick=False):
    n_pose = 300 if quick else 3000      # (K, wrench) pairs for the fractions met and the latency
    n_slsqp = 20 if quick else 200       # SLSQP is slow: a subsample
    rows_out, notes, ratios = [], [], {}
    t0 = time.perf_counter()
    allocate_currents(np.eye(6, 16) + 0.5 * np.eye(6, 16, 8), [0, 0, 10, 0, 0, 0], limit=7.0)
    warm = time.perf_counter() - t0
    codes = {"pinv": _fast.PINV, "recalc": _fast.RECALC, "optimal": _fast.OPTIMAL}
    for mover in ("four_disc", "single_disc"):
        K, rows, mass, what = _matrices(mover, n_pose, seed=11)
        r, n = len(rows), K.shape[2]
        lim = np.full(n, CURRENT_LIMIT)
        sets = [("+-0.3 N m", 0.3)] + ([("Tz +-0.05 N m", 0.05)] if 5 in rows else [])
        rng = np.random.default_rng(12)
        Ws = {label: np.ascontiguousarray(_wrenches(rng, len(K), mass, tz)[:, list(rows)]) for label, tz in sets}
        met = {label: {m: allocate_many(K, W, rows, CURRENT_LIMIT, m) for m in METHODS} for label, W in Ws.items()}
        # latency: one call per (K, wrench) pair of the first set, through the API and the kernel
        W = Ws[sets[0][0]]
        A = np.ascontiguousarray(K[:, list(rows), :])
        work, iwork = np.empty(_fast.work_size(r, n)), np.empty(_fast.iwork_size(n), dtype=np.int64)
        out, info = np.empty((1, n + r)), np.empty((1, 2), dtype=np.int64)
        api_items = list(zip(K, W))
        kern_items = [(A[j:j + 1], W[j:j + 1]) for j in range(len(K))]
        for m in METHODS:
            api = _per_call_us(lambda Kj, wj: allocate_currents(Kj, wj, rows, CURRENT_LIMIT, m), api_items)
            iwork[:3] = codes[m], 8, 10 * n + 20
            kern = _per_call_us(lambda Aj, wj: _fast.allocate(Aj, wj, lim, out, info, work, iwork), kern_items)
            name, fn = BASELINES[m]
            step = max(1, len(K) // n_slsqp) if m == "optimal" else 1
            base = _per_call_us(lambda Aj, wj: fn(Aj, wj, lim), [(A[j], W[j]) for j in range(0, len(K), step)])
            fracs = [f"{100 * met[label][m]['met'].mean():.1f} %" for label, _ in sets]
            rows_out.append([mover, m, f"{np.median(api):.1f}", f"{np.percentile(api, 99):.1f}",
                             f"{np.median(kern):.2f}", f"{np.percentile(kern, 99):.2f}", name,
                             f"{np.median(base):.0f}", f"{np.median(base) / np.median(api):.1f}",
                             *fracs, *(["-"] * (2 - len(fracs)))])
            ratios[(mover, m)] = np.median(base) / np.median(api)
        first = met[sets[0][0]]
        o = first["optimal"]
        extra = []
        for m in ("pinv", "recalc"):
            both = o["met"] & first[m]["met"]
            if both.any():
                q = np.linalg.norm(first[m]["currents"][both], axis=1) / np.linalg.norm(o["currents"][both], axis=1)
                extra.append(f"{m} |i| / optimal |i| where both meet: median {np.median(q):.4f}, max {q.max():.4f}")
        notes.append(f"{mover}: {what}, rows {rows}, hover Fz = {mass:g} kg x g; optimal active-set iterations "
                     f"median {np.median(o['iterations']):.0f}, max {o['iterations'].max()}, all converged: "
                     f"{bool(o['converged'].all())}; " + "; ".join(extra))
    cold = None if quick else _cold_compile_seconds()
    notes.append(f"latency: median / p99 over one call per pair of the +-0.3 N m set; 'kernel' = "
                 f"wrenchtab.runtime.kernels.allocation.allocate with caller-owned buffers (P = 1); first call "
                 f"{warm * 1e3:.0f} ms in this process (Numba cache)"
                 + (f", {cold:.1f} s with an empty cache (compile)" if cold is not None else ""))
    return {
        "section": "allocation",
        "title": f"current allocation under a {CURRENT_LIMIT:g} A limit, `allocate_currents(K, wrench, rows, "
                 "limit, method)` per call (us), and hover + disturbance wrenches met",
        "rows": rows_out,
        "header": ["mover", "method", "median", "p99", "kernel median", "kernel p99", "baseline", "baseline median",
                   "faster by", "met, +-0.3 N m", "met, Tz +-0.05 N m"],
        "notes": "\n".join(notes),
        "ratio": ratios,
    }


if __name__ == "__main__":
    from .common import table
    res = run(quick="--quick" in sys.argv)
    print("### " + res["title"] + "\n\n" + table(res["rows"], res["header"]) + "\n\n" + res["notes"])
