"""Coil-frame table against the array-table alternative for the thesis' system (Halbach mover on
the MagFloor, the rotating 406.4 mm activation square).

Three measurements, side by side in one run:

* **coverage**: for random mover positions and yaws, whether the coils inside the rotating
  square lie inside the nearest n x n array (the only coils an array table of n x n columns has);
* **memory**: the coil table's coefficients, and those of an array table with the same node
  spacing in position and angle (x, y over a half pitch, z, roll, pitch the same; yaw over the
  mover's 180 deg period at the step that moves the farthest active coil, 287 mm out, by the
  position step; n x n columns);
* **latency**: ``decouple_into`` on synthetic tables (random coefficients, the real mover and
  stator, float32) of the coil table's shape and of an 8 x 8 and a 6 x 6 array table with the
  coil table's corner count (the array tables' yaw axis is shortened to keep them in memory: the
  kernel reads the same number of corners whatever an axis' length), on the thesis-like motion
  of ``bench_decouple.thesis_trajectory``.

The coil table's grid is that of ``tables/halbach.toml``.
"""
import math

import numpy as np

from wrenchtab.runtime.kernels import lookup as _lookup
from wrenchtab.runtime.packed_table import pack
from wrenchtab.tables.spec import COIL_PERIOD, load_spec, spec_from_dict
from wrenchtab.tables.tablefile import TableData

from .bench_decouple import thesis_trajectory
from .tables import REPO


SQUARE_HALF = 0.2032
FAR_COIL = SQUARE_HALF * math.sqrt(2.0)  # the farthest coil centre of the square from the mover's axis


def coverage(stator, n_poses, rng, sizes=(6, 8)):
    """Fraction of random poses (position within a pitch of the floor's middle, any yaw) whose
    rotating-square coils all lie in the nearest n x n array, per n; and the active-coil counts."""
    pts = stator.ideal_coil_centers()[:, :2]
    col = np.tile(np.arange(stator.n_columns), stator.n_rows)
    row = np.repeat(np.arange(stator.n_rows), stator.n_columns)
    xs, ys = stator.column_x(), stator.row_y()
    inside = {n: 0 for n in sizes}
    counts = np.empty(n_poses, int)
    for k in range(n_poses):
        p = rng.uniform(-stator.pitch, stator.pitch, 2)
        a = rng.uniform(0.0, 2 * math.pi)
        R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        c = (pts - p) @ R
        act = (np.abs(c) <= SQUARE_HALF).all(axis=1)
        counts[k] = act.sum()
        for n in sizes:
            c0 = int(np.sort(np.argsort(np.abs(xs - p[0]))[:n])[0])
            r0 = int(np.sort(np.argsort(np.abs(ys - p[1]))[:n])[0])
            ok = (col[act] >= c0).all() and (col[act] < c0 + n).all() and (row[act] >= r0).all() and \
                (row[act] < r0 + n).all()
            inside[n] += int(ok)
    return {n: v / n_poses for n, v in inside.items()}, counts


def _synthetic(spec, axes, interp, rng, dtype=np.float32):
    shape = tuple(len(v) for v in axes.values())
    K = rng.standard_normal(shape + (6, spec.n_coils)).astype(dtype)
    K[(slice(None),) * 5 + (-1,)] = K[(slice(None),) * 5 + (0,)]  # periodic yaw
    data = TableData("synthetic", {}, spec.mover, spec.stator, axes, K, np.ones(shape, bool),
                     spec.local_coil_centers(), spec.mover.controlled_rows,
                     COIL_PERIOD if spec.kind == "coil" else spec.mover.yaw_period, interp,
                     spec.kind, spec.activation, spec.quarter_sign)
    return pack(data, np.dtype(dtype))


def _array_spec(coil_spec, n):
    a = {ax.name: ax for ax in coil_spec.axes}
    half = 0.5 * coil_spec.stator.pitch if n % 2 == 0 else 0.5 * coil_spec.stator.pitch
    z = -a["z"].values[::-1]
    ax = lambda lo, hi, m, u=1.0: {"start": lo / u, "stop": hi / u, "step": (hi - lo) / (m - 1) / u}
    d = {"name": f"array{n}", "mover": "halbach", "stator": "magfloor", "array_size": n,
         "model": {"quadrature_order": [1, 1, 1]},
         "axes": {"x": {**ax(0.0, half, 2, 1e-3), "units": "mm"}, "y": {**ax(0.0, half, 2, 1e-3), "units": "mm"},
                  "z": {**ax(z[0], z[-1], 2, 1e-3), "units": "mm"},
                  "roll": {**ax(a["roll"].values[0], a["roll"].values[-1], 2), "units": "rad"},
                  "pitch": {**ax(a["pitch"].values[0], a["pitch"].values[-1], 2), "units": "rad"},
                  "yaw": {**ax(0.0, math.pi, 2), "units": "rad"}}}
    return spec_from_dict(d, f"array {n} x {n}")


def _time_into(packed, poses, repeat=2):
    buf = np.zeros(packed.layout.buf_size)
    ibuf = np.zeros(packed.layout.ibuf_size, dtype=np.int64)
    tf, ti, tk = packed.arrays
    out = np.empty(len(poses))
    bad = 0
    for _ in range(repeat):
        for j, p in enumerate(poses):
            buf[:6] = p
            t = _perf()
            s = _lookup.decouple_packed(tf, ti, tk, buf, ibuf)
            out[j] = _perf() - t
            bad += s != 0
    if bad:
        raise AssertionError(f"{bad} poses of the benchmark path were refused by the synthetic table")
    return out / 1e3


def _perf():
    import time
    return time.perf_counter_ns()


def run(quick=False):
    rng = np.random.default_rng(3)
    spec = load_spec(REPO / "tables" / "halbach.toml")
    axes = {a.name: a.values for a in spec.axes}
    steps = {k: float(v[1] - v[0]) for k, v in axes.items()}
    frac, counts = coverage(spec.stator, 2000 if quick else 20000, rng)
    rows = []
    notes = [f"coverage: active coils in the rotating square over random positions and yaws: min {counts.min()}, "
             f"median {int(np.median(counts))}, max {counts.max()}; the nearest 6 x 6 array holds them all at "
             f"{100 * frac[6]:.1f} % of the poses, the nearest 8 x 8 at {100 * frac[8]:.1f} %"]
    # memory at the same node spacing
    n_coil = int(np.prod([len(v) for v in axes.values()]))
    coil_bytes = n_coil * 6 * 4
    h = min(steps["x"], steps["y"])
    yaw_step = h / FAR_COIL
    n_arr_nodes = {}
    for n in (6, 8):
        half = 0.5 * spec.stator.pitch
        nx = int(math.ceil(half / steps["x"])) + 1
        ny = int(math.ceil(half / steps["y"])) + 1
        nyaw = int(math.ceil(math.pi / yaw_step)) + 1
        nodes = nx * ny * len(axes["z"]) * len(axes["roll"]) * len(axes["pitch"]) * nyaw
        n_arr_nodes[n] = (nx, ny, nyaw, nodes)
    # latency on synthetic tables of each shape
    P = thesis_trajectory_for(spec, 2000 if quick else 20000)
    coil_packed = _synthetic(spec, axes, spec.interpolation, rng)
    t_coil = _time_into(coil_packed, P)
    rows.append(["coil-frame table (tables/halbach.toml grid)", "36 slots, one coil's wrench",
                 " ".join(f"{k}[{len(v)}]" for k, v in axes.items()), f"{coil_bytes / 2 ** 20:.0f}",
                 f"{coil_packed.layout.n_corners} per slot", f"{np.median(t_coil):.2f} / {np.percentile(t_coil, 99):.2f}",
                 "100 % (the rule itself)"])
    for n in (8, 6):
        aspec = _array_spec(spec, n)
        nx, ny, nyaw, nodes = n_arr_nodes[n]
        short = {"x": np.linspace(0, aspec.axes[0].values[-1], nx), "y": np.linspace(0, aspec.axes[1].values[-1], ny),
                 "z": -axes["z"][::-1], "roll": axes["roll"], "pitch": axes["pitch"],
                 "yaw": np.linspace(0.0, math.pi, 13)}
        packed = _synthetic(aspec, short, spec.interpolation, rng)
        Pa = P[np.abs(P[:, 3:5]).max(axis=1) <= min(-axes["roll"][0], axes["roll"][-1])]
        t_arr = _time_into(packed, Pa)
        rows.append([f"array table, nearest {n} x {n}", f"{n * n} columns",
                     f"x[{nx}] y[{ny}] z[{len(axes['z'])}] roll[{len(axes['roll'])}] pitch[{len(axes['pitch'])}] "
                     f"yaw[{nyaw}]", f"{nodes * n * n * 6 * 4 / 2 ** 20:.0f}", f"{packed.layout.n_corners}",
                     f"{np.median(t_arr):.2f} / {np.percentile(t_arr, 99):.2f}", f"{100 * frac[n]:.1f} %"])
    notes.append(f"memory: float32 coefficients; the array tables at the coil table's steps (x {steps['x'] * 1e3:.2f} mm, "
                 f"y {steps['y'] * 1e3:.2f} mm, z {steps['z'] * 1e3:.2f} mm, roll/pitch {math.degrees(steps['roll']):.2f} deg) "
                 f"with yaw every {math.degrees(yaw_step):.3f} deg (a {h * 1e3:.2f} mm step of the coil "
                 f"{FAR_COIL * 1e3:.0f} mm out) over 180 deg")
    notes.append("latency: `decouple_into` kernel per call (us, median / p99) on synthetic float32 tables, the "
                 "thesis-like motion; the array tables' yaw axis has 13 nodes (same corner count, less memory)")
    return {"section": "coil-vs-array",
            "title": "the thesis' system: coil-frame table vs array tables (coverage, memory, latency)",
            "rows": rows,
            "header": ["table", "columns", "grid", "MiB", "corners", "kernel us (median / p99)",
                       "poses whose active coils it holds"],
            "notes": "\n".join(notes)}


def thesis_trajectory_for(spec, n):
    """``bench_decouple.thesis_trajectory`` for a spec (its axes stand in for a table's)."""
    class _T:
        axes = {a.name: a.values for a in spec.axes}
    return thesis_trajectory(_T, n)
