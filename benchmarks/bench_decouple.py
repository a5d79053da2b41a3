"""Decouple latency: ``Table.decouple(pose)`` per call from Python, on a smooth 1 kHz trajectory
and on random poses, for both movers.

Baseline, side by side in the same run: the same four steps written plainly with
scipy.interpolate.RegularGridInterpolator and numpy.linalg.pinv (exact quadrant transform
included), checked to give the same K and K+.
"""
import math
import os
import subprocess
import sys
import time

import numpy as np
from scipy.interpolate import RegularGridInterpolator

from wrenchtab.errors import PoseError
from wrenchtab.physics.mover import ROW_NAMES
from wrenchtab.runtime.table import load

from .tables import REPO, get_table


def _stream_kernel():
    import numba

    @numba.njit(cache=True)
    def stream(K, acc, w, n_rep, m):
        """Weighted sum of the consecutive m-value blocks of K, eight blocks per pass (the
        pattern of the lookup kernel's Step 3), n_rep times."""
        nb = K.size // m
        for r in range(n_rep):
            for j in range(m):
                acc[j] = 0.0
            c = 0
            while c + 8 <= nb:
                s0 = K[c * m:(c + 1) * m]
                s1 = K[(c + 1) * m:(c + 2) * m]
                s2 = K[(c + 2) * m:(c + 3) * m]
                s3 = K[(c + 3) * m:(c + 4) * m]
                s4 = K[(c + 4) * m:(c + 5) * m]
                s5 = K[(c + 5) * m:(c + 6) * m]
                s6 = K[(c + 6) * m:(c + 7) * m]
                s7 = K[(c + 7) * m:(c + 8) * m]
                for j in range(m):
                    acc[j] += (((w[0] * s0[j] + w[1] * s1[j]) + (w[2] * s2[j] + w[3] * s3[j]))
                               + ((w[4] * s4[j] + w[5] * s5[j]) + (w[6] * s6[j] + w[7] * s7[j])))
                c += 8
        return acc[0]
    return stream


def interpolation_floor_us(n_corners, n_values, n_rep=20000):
    """Median time (us) to weight-sum n_corners blocks of n_values float64 that sit in cache:
    the data one multilinear interpolation reads (2^ndim corners of 6 x n_coils values), with
    nothing else around it. No lookup can do Step 3 faster on this machine in float64."""
    stream = _stream_kernel()
    K = np.random.default_rng(0).random(n_corners * n_values)
    acc = np.zeros(n_values)
    w = np.full(8, 1.0 / 64)
    stream(K, acc, w, 10, n_values)
    ts = []
    for _ in range(7):
        t = time.perf_counter()
        stream(K, acc, w, n_rep, n_values)
        ts.append((time.perf_counter() - t) / n_rep * 1e6)
    return float(np.median(ts))


class ScipyDecoupler:
    """The straightforward implementation: numpy for Steps 1, 2 and 4, scipy for Step 3."""

    def __init__(self, tbl):
        self.tbl = tbl
        names = list(tbl.axes)
        self.axes = [tbl.axes[a] for a in names]
        K = tbl.K.reshape(tbl.grid_shape + (6, tbl.n_coils))
        pts = [a if len(a) > 1 else np.array([a[0], a[0] + 1.0]) for a in self.axes]
        if any(len(a) == 1 for a in self.axes):
            K = np.concatenate([K, K], axis=[i for i, a in enumerate(self.axes) if len(a) == 1][0])
        self.rgi = RegularGridInterpolator(pts, K, method="linear", bounds_error=True)
        self.xg, self.yg = tbl.stator.array_centers()
        self.n = tbl.stator.array_size
        self.ncol = tbl.stator.n_columns
        self.rows = [ROW_NAMES.index(r) for r in tbl.controlled_rows]
        self.period = tbl.yaw_period if "yaw" in tbl.axes else None
        import h5py
        with h5py.File(tbl.path) as f:
            local = f["coil_centers"][...]
        self.perm = []
        for k in range(4):
            S = self._S(k)
            rot = local[:, :2] @ S[:2, :2].T
            self.perm.append([int(np.argmin(np.linalg.norm(local[:, :2] - r, axis=1))) for r in rot])

    @staticmethod
    def _S(k):
        a = -k * math.pi / 2
        return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])

    def decouple(self, pose):
        pose = np.asarray(pose, dtype=float)
        ix = int(np.argmin(np.abs(self.xg - pose[0])))
        iy = int(np.argmin(np.abs(self.yg - pose[1])))
        d = pose[:2] - [self.xg[ix], self.yg[iy]]
        k = 0 if d[0] >= 0 and d[1] >= 0 else 1 if d[0] < 0 <= d[1] else 2 if d[0] < 0 else 3
        S = self._S(k)
        cr, sr, cp, sp, cy, sy = (math.cos(pose[3]), math.sin(pose[3]), math.cos(pose[4]),
                                  math.sin(pose[4]), math.cos(pose[5]), math.sin(pose[5]))
        R = (np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]]) @ np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
             @ np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]]))
        Rq = S @ R
        q = [*(S[:2, :2] @ d), pose[2], math.atan2(-Rq[1, 2], Rq[2, 2]), math.asin(Rq[0, 2])]
        if self.period:
            q.append(math.atan2(-Rq[0, 1], Rq[0, 0]) % self.period)
        Kq = self.rgi(np.array(q))[0]
        T = np.zeros((6, 6))
        T[:3, :3] = S.T
        T[3:, 3:] = S.T
        K = T @ Kq[:, self.perm[k]]
        coils = [(iy + m // self.n) * self.ncol + ix + m % self.n for m in range(self.n * self.n)]
        return np.array(coils), K, np.linalg.pinv(K[self.rows])


def trajectory(tbl, n, dt=1e-3):
    """A smooth 1 kHz path across the workspace (Lissajous in x-y over the stator, breathing z,
    gentle roll/pitch, turning yaw)."""
    t = np.arange(n) * dt
    xg, yg = tbl.stator.array_centers()
    span = min(xg.max(), yg.max()) + 0.03
    z = tbl.axes["z"]
    zc, za = 0.5 * (z[0] + z[-1]), 0.35 * (z[-1] - z[0])
    return np.column_stack([span * np.sin(2 * math.pi * 0.05 * t), span * np.sin(2 * math.pi * 0.07 * t + 0.3),
                            zc + za * np.sin(2 * math.pi * 0.5 * t), 0.05 * np.sin(2 * math.pi * 0.3 * t),
                            0.05 * np.cos(2 * math.pi * 0.23 * t), 0.8 * t])


def _ramp(t, length, v_max, accel):
    """Position along a back-and-forth point-to-point move of ``length`` (m) with a trapezoidal
    velocity profile (peak ``v_max`` m/s, ``accel`` m/s^2), from 0 out and back, repeated."""
    t_acc = v_max / accel
    t_move = length / v_max + t_acc  # one move: accelerate, cruise, decelerate
    s = np.empty_like(t)
    ph = np.mod(t, 2 * t_move)
    for k, tau in enumerate(ph):
        back = tau >= t_move
        u = tau - t_move if back else tau
        if u < t_acc:
            d = 0.5 * accel * u * u
        elif u < t_move - t_acc:
            d = 0.5 * accel * t_acc ** 2 + v_max * (u - t_acc)
        else:
            r = t_move - u
            d = length - 0.5 * accel * r * r
        s[k] = length - d if back else d
    return s


def thesis_trajectory(tbl, n, dt=1e-3):
    """Thesis-like motion at 1 kHz for a coil table: 500 mm/s point-to-point ramps (5 m/s^2) in x
    and in y across the middle of the floor, a continuous 75 deg/s yaw turn, the height
    breathing over the middle of the table's gap range, gentle roll and pitch."""
    t = np.arange(n) * dt
    z = -tbl.axes["z"][::-1]  # the mover's height range over the coils
    zc, za = 0.5 * (z[0] + z[-1]), 0.2 * (z[-1] - z[0])
    tilt = 0.3 * min(-tbl.axes["roll"][0], tbl.axes["roll"][-1])
    x = _ramp(t, 0.6, 0.5, 5.0) - 0.3
    y = _ramp(t + 0.35, 0.4, 0.5, 5.0) - 0.2
    return np.column_stack([x, y, zc + za * np.sin(2 * math.pi * 0.5 * t), tilt * np.sin(2 * math.pi * 0.3 * t),
                            tilt * np.cos(2 * math.pi * 0.23 * t), np.radians(75.0) * t])


def random_poses(tbl, n, rng):
    if tbl.kind == "coil":  # anywhere over the floor that keeps the activation square on it
        sx = 0.5 * tbl.stator.n_columns * tbl.stator.pitch - tbl.activation[0]
        sy = 0.5 * tbl.stator.n_rows * tbl.stator.pitch - tbl.activation[0]
        z = -tbl.axes["z"][::-1]
        tilt = 0.5 * min(-tbl.axes["roll"][0], tbl.axes["roll"][-1])
    else:
        xg, yg = tbl.stator.array_centers()
        sx = sy = min(xg.max(), yg.max()) + 0.035
        z = tbl.axes["z"]
        tilt = 0.15
    out = []
    while len(out) < n:
        p = np.array([rng.uniform(-sx, sx), rng.uniform(-sy, sy), rng.uniform(z[0], z[-1]),
                      rng.uniform(-tilt, tilt), rng.uniform(-tilt, tilt), rng.uniform(-math.pi, math.pi)])
        try:
            tbl.decouple(p)
        except PoseError:
            continue
        out.append(p)
    return np.array(out)


ROUNDS = 3  # interleaved rounds of every path; the figures are the median over the rounds


def _per_call(fn, poses, repeat=1):
    ns = np.empty(len(poses) * repeat)
    clock = time.perf_counter_ns
    k = 0
    for _ in range(repeat):
        for p in poses:
            t = clock()
            fn(p)
            ns[k] = clock() - t
            k += 1
    return ns / 1e3  # us


def _cold_compile_seconds(path):
    """Load time of a table in a fresh process with an empty Numba cache (includes compiling)."""
    import tempfile
    code = ("import time, wrenchtab; t = time.perf_counter(); tb = wrenchtab.load(%r); "
            "print(time.perf_counter() - t, tb.compile_seconds)" % str(path))
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    total, comp = (float(v) for v in r.stdout.split())
    return total, comp


class CDecoupler:
    """The exported C decoupler (``wrenchtab export --target c``), timed per call inside C."""

    def __init__(self, tbl, workdir):
        from wrenchtab.export.c_export import TABLE_FILE, compile_check_tool, export_c
        export_c(tbl.path, workdir, table=tbl)
        self.exe = compile_check_tool(workdir, flags=("-std=c99", "-O3", "-Wall", "-Wextra", "-Werror"))
        self.binary = os.path.join(workdir, TABLE_FILE)

    def per_call(self, poses):
        """Nanosecond clock around each wt_decouple call (after a warm-up pass), in us."""
        d = os.path.dirname(self.exe)
        pin, pout = os.path.join(d, "bench_poses.f64"), os.path.join(d, "bench_ns.f64")
        np.ascontiguousarray(poses, dtype="<f8").tofile(pin)
        subprocess.run([str(self.exe), "bench", self.binary, pin, pout, "1"], check=True)
        return np.fromfile(pout, dtype="<f8") / 1e3


def _tables(quick):
    """(name, Table, description) of the tables to time: the paper tables, and the planned accurate
    ones when they are built (full runs)."""
    out = []
    for mover in ("four_disc", "single_disc"):
        tbl, what = get_table(mover, quick)
        out.append((mover, tbl, what))
        acc = REPO / "tables" / f"{mover}_accurate.h5"
        if not quick and acc.exists():
            out.append((f"{mover}_accurate", load(acc), f"{acc.name} (planned, {'/'.join(load(acc).interpolation)})"))
    hb = REPO / "tables" / "halbach.h5"
    if not quick and hb.exists():
        t = load(hb)
        out.append(("halbach", t, f"{hb.name} (coil table, {t.n_coils} slots, {'/'.join(t.interpolation)}, "
                                  f"{t.packed.coeffs.dtype})"))
    return out


def _per_call_out(tbl, poses):
    """``Table.decouple(pose, out=d)`` per call (us): the result object reused."""
    d = tbl.decouple(poses[0])
    ns = np.empty(len(poses))
    clock = time.perf_counter_ns
    dec = tbl.decouple
    for k, p in enumerate(poses):
        t = clock()
        dec(p, out=d)
        ns[k] = clock() - t
    return ns / 1e3


def _per_call_into(tbl, poses):
    """``Table.decouple_into`` per call (us): the allocation-free path of a control loop."""
    buf, ibuf = tbl.buffers()
    ns = np.empty(len(poses))
    clock = time.perf_counter_ns
    for k, p in enumerate(poses):
        buf[0:6] = p
        t = clock()
        tbl.decouple_into(buf, ibuf)
        ns[k] = clock() - t
    return ns / 1e3


def run(quick=False):
    import shutil
    import tempfile
    rng = np.random.default_rng(7)
    tmp = tempfile.TemporaryDirectory()
    have_cc = shutil.which("gcc") is not None
    rows = []
    notes = []
    ratios = {}
    for name_t, tbl, what in _tables(quick):
        linear = set(tbl.interpolation) == {"linear"}
        # the scipy baseline interpolates array tables; a coil table's assembly is checked against an
        # independent implementation in tests/test_coil_lookup.py
        base = ScipyDecoupler(tbl) if linear and tbl.kind != "coil" else None
        n_traj = 2000 if quick else 20000
        n_rand = 500 if quick else 5000
        traj = thesis_trajectory(tbl, n_traj) if tbl.kind == "coil" else trajectory(tbl, n_traj)
        rand = random_poses(tbl, n_rand, rng)
        cdec = CDecoupler(tbl, os.path.join(tmp.name, name_t)) if have_cc else None
        diff = None
        if base is not None:  # agreement of the baseline with the fast path
            diff = 0.0
            for p in rand[:50]:
                d = tbl.decouple(p)
                c, K, P = base.decouple(p)
                assert np.array_equal(c, d.coils)
                diff = max(diff, np.abs(K - d.K).max() / np.abs(K).max(), np.abs(P - d.K_pinv).max() / np.abs(P).max())
            if not diff <= 1e-10:
                raise AssertionError(f"{name_t}: the runtime and the scipy baseline differ by {diff:.2e} (K, K+ max rel.)")
        for name, poses in (("thesis motion" if tbl.kind == "coil" else "trajectory", traj), ("random", rand)):
            _per_call(tbl.decouple, poses[:200])
            runs = {"fast": [], "reuse": [], "into": [], "c": []}
            for _ in range(ROUNDS):  # interleaved: a drifting host load hits every path alike
                runs["fast"].append(_per_call(tbl.decouple, poses))
                runs["reuse"].append(_per_call_out(tbl, poses))
                runs["into"].append(_per_call_into(tbl, poses))
                runs["c"].append(cdec.per_call(poses) if cdec else np.full(1, np.nan))
            med = {k: float(np.median([np.median(a) for a in v])) for k, v in runs.items()}
            p99 = {k: float(np.median([np.percentile(a, 99) for a in v])) for k, v in runs.items()}
            med_f = med["fast"]
            if base is not None:
                med_s = np.median(_per_call(base.decouple, poses[:: (10 if not quick else 5)]))
                ratios[(name_t, name)] = med_s / med_f
            rows.append([name_t, name, f"{med_f:.2f}", f"{p99['fast']:.2f}", f"{max(a.max() for a in runs['fast']):.1f}",
                         f"{med['reuse']:.2f} / {p99['reuse']:.2f}",
                         f"{med['into']:.2f} / {p99['into']:.2f}",
                         f"{med_s:.0f}" if base is not None else "-",
                         f"{med_s / med_f:.0f}" if base is not None else "-",
                         f"{med['c']:.2f}", f"{p99['c']:.2f}"])
        if tbl.kind == "coil":
            notes.append(f"{name_t}: thesis motion = 500 mm/s point-to-point ramps (5 m/s^2) in x and y, a "
                         f"continuous 75 deg/s yaw turn, breathing height, gentle tilt; random = anywhere over "
                         f"the floor, any yaw; every call assembles all {tbl.n_coils} slots")
        n_corners = tbl.packed.layout.n_corners
        floor = interpolation_floor_us(n_corners, 6 * tbl.n_coils)
        notes.append(f"{name_t}: Step 3 reads {n_corners} corners x {6 * tbl.n_coils} {tbl.packed.coeffs.dtype} = "
                     f"{n_corners * 6 * tbl.n_coils * tbl.packed.coeffs.itemsize / 1024:.0f} KiB; summing that many "
                     f"in-cache float64 corners with nothing else takes {floor:.2f} us here")
        cold = "not measured with --quick" if quick else "%.1f s" % _cold_compile_seconds(tbl.path)[1]
        agree = f"scipy baseline agrees to {diff:.1e} (K, K+ max rel.)" if diff is not None else \
            "cubic axes: no scipy RGI baseline (tests/test_cubic.py checks it against scipy splines)"
        notes.append(f"{name_t}: {what}; load {tbl.load_seconds * 1e3:.0f} ms (read + checksum), hot-path "
                     f"warm-up {tbl.compile_seconds * 1e3:.0f} ms from the Numba cache, {cold} with an empty "
                     f"cache (compile); {agree}")
    return {
        "section": "decouple",
        "title": "decouple latency per call from Python, `Table.decouple(pose)` -> coils, K, K+ (us)",
        "rows": rows,
        "header": ["table", "poses", "median", "p99", "max", "decouple(out=) median / p99", "decouple_into median / p99",
                   "scipy RGI + pinv median", "faster by", "C median", "C p99"],
        "notes": "\n".join(notes + ["C: the exported decoupler (`wrenchtab export --target c`, gcc -std=c99 -O3, the Makefile's default, no -march), "
                                     "same poses, a nanosecond clock around each `wt_decouple` call; every figure is the median over "
                                     f"{ROUNDS} interleaved rounds (Python, out=, into, C, Python, ...) of each round's median or p99"
                                     + ("" if have_cc else " - not measured: no gcc on this machine")]),
        "ratio": ratios,
    }
