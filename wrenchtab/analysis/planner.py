"""Grid planner: the step and interpolation order of each table axis, for an error target at the
least memory (or the least error within a memory budget).

The planner measures instead of guessing. For a set of random valid first-quadrant poses it
computes the direct K, and, for every axis, candidate node count and order (linear or cubic),
the K that interpolating along that axis alone gives at those poses (the other coordinates
exact): nodes along the axis through the pose, the runtime's 1-D interpolant (the two bracketing
nodes for linear; the not-a-knot or periodic spline through the axis' nodes for cubic, on a
window of at most ``CUBIC_WINDOW`` nodes around the pose), its value at the pose. To leading
order the error of a tensor-product interpolant is the sum of these per-axis errors, so a
candidate grid's error at each pose is predicted as the norm of the sum of its axes' error
vectors (relative to the norm of K, as ``wrenchtab verify`` measures it), and its median, p95
and maximum over the poses are the prediction. x and y share one choice (the runtime's quadrant
rotations swap them), roll and pitch another (so a mirror-symmetric mover keeps its x <-> y
mirror in the build).

Memory is the coefficient count times 6 n values times the storage size; the lookup cost is
measured on synthetic tables of the candidate's shape (random coefficients, the real runtime);
the build time follows from the measured cost of the direct model per pose.
"""
from dataclasses import dataclass, field
import itertools
import math
import time

import numpy as np

from wrenchtab.base import toml_text as _toml
from wrenchtab.base.progress import reporter
from wrenchtab.errors import InputError, TableError
from wrenchtab.physics.wrench_model import WrenchModel
from wrenchtab.runtime.kernels import lookup as _lookup
from wrenchtab.runtime.packed_table import pack
from wrenchtab.tables.coil_frame import coil_frame_points, coil_frame_wrenches
from wrenchtab.tables.splines import coefficient_count, spline_matrix
from wrenchtab.tables.tablefile import TableData


CUBIC_WINDOW = 12           # nodes of the local spline that stands for a long cubic axis
GROUPS = (("x", "y"), ("z",), ("roll", "pitch"), ("yaw",))
FLOAT32_RTOL = 6e-8         # relative rounding of float32 storage (2^-24)
_DEFAULT_COUNTS = {          # candidate node counts per group (for the ranges of the paper's tables)
    ("x", "y"): (5, 6, 7, 8, 9, 11, 13, 14, 17, 21, 26, 33, 41),
    ("z",): (3, 4, 5, 6, 7, 8, 9, 11, 15, 22, 29),
    ("roll", "pitch"): (3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 15, 17, 21),
    ("yaw",): (4, 5, 6, 7, 8, 9, 10, 11, 13, 16, 19, 25),  # nodes over one period, the last one the first again
}
_COIL_COUNTS = {             # a coil table's: x, y over the activation square's half side, yaw over 90 deg
    ("x", "y"): (15, 18, 22, 26, 29, 36, 43, 52, 57, 71, 86, 103),
    ("z",): (4, 5, 6, 7, 8, 9, 11, 13, 16, 21, 26),
    ("roll", "pitch"): (3, 4, 5, 6, 7, 9),
    ("yaw",): (4, 5, 6, 7, 8, 9, 10, 11, 13, 16, 19, 25, 31, 37),
}


@dataclass
class Option:
    """One choice for an axis group: node count, order and the measured error vectors."""

    group: tuple
    nodes: int
    order: str
    errors: np.ndarray = field(repr=False)  # (poses, 6 n): the group's error vector at each pose

    def step(self, lo, hi):
        return (hi - lo) / (self.nodes - 1)

    def coefficients(self, periodic):
        return coefficient_count(self.nodes, periodic) if self.order == "cubic" else self.nodes


def random_q1_poses(spec, n, rng):
    """``n`` random valid poses inside the table's first-quadrant box (the mover physically possible)."""
    names = [a.name for a in spec.axes]
    lo = np.array([a.values[0] for a in spec.axes])
    hi = np.array([a.values[-1] for a in spec.axes])
    out = np.zeros((0, 6))
    for _ in range(200):
        cand = np.zeros((4 * n, 6))
        cand[:, :len(names)] = rng.uniform(lo, hi, (4 * n, len(names)))
        if "yaw" in names:  # the whole period (the last node is the first one again)
            cand[:, 5] = rng.uniform(0.0, spec.mover.yaw_period, 4 * n)
        cand = cand[spec.mover.lowest_points(cand) >= 0.0]
        out = np.vstack([out, cand])
        if len(out) >= n:
            return out[:n]
    raise TableError("could not find enough physically possible poses in the table's range")


def _axis_nodes(lo, hi, n):
    return lo + (hi - lo) * np.arange(n) / (n - 1)


def _interp_along(values, nodes, v, order, periodic):
    """The runtime's 1-D interpolant through ``values`` (len(nodes), m) at v."""
    t = (v - nodes[0]) / (nodes[1] - nodes[0])
    i = int(min(max(math.floor(t), 0), len(nodes) - 2))
    u = t - i
    if order == "linear":
        return (1.0 - u) * values[i] + u * values[i + 1]
    c = spline_matrix(len(nodes), periodic) @ values
    b = np.array([(1 - u) ** 3, 3 * u ** 3 - 6 * u ** 2 + 4, -3 * u ** 3 + 3 * u ** 2 + 3 * u + 1, u ** 3]) / 6.0
    if periodic:
        m = len(c)
        return sum(b[j] * c[(i - 1 + j) % m] for j in range(4))
    return sum(b[j] * c[i + j] for j in range(4))


class Measurements:
    """Direct K at random poses and every candidate option's error vectors (``measure``)."""

    def __init__(self, spec, poses, K, options, seconds_per_pose):
        self.spec = spec
        self.poses = poses
        self.K = K                    # (P, 6 n)
        self.norms = np.linalg.norm(K, axis=1)
        self.options = options        # group -> list of Option
        self.seconds_per_pose = seconds_per_pose


def measure(spec, samples=120, seed=0, counts=None, progress=True, region=None):
    """Measure the per-axis interpolation errors of ``spec``'s mover over its axis ranges.

    Returns Measurements with, for every axis group, node count and order, the error vectors at
    ``samples`` random valid poses. ``counts`` overrides the candidate node counts per group.
    ``region`` (a coil table's) narrows where the mover poses are drawn: {"z" | "roll" | "pitch":
    (lo, hi)} in m and rad (the mover's height and tilt; default: what the table's axes allow).
    For a coil table a pose's error vector holds one block of 6 per active coil (each at its own
    coil-frame pose), so its norm is that of K's error, as ``verify`` measures it. ``progress``
    counts the (axis group, node count, order) options measured (``base.progress.reporter``).
    """
    rng = np.random.default_rng(seed)
    names = [a.name for a in spec.axes]
    ranges = {a.name: (float(a.values[0]), float(a.values[-1])) for a in spec.axes}
    wm = WrenchModel(spec.mover, spec.stator, spec.model)
    t0 = time.perf_counter()
    n_eval = [0]
    if spec.kind == "coil":
        poses, points, owner, slot = coil_samples(spec, samples, rng, region)

        def direct(P):  # the model's wrench at any node, as a table's nodes are
            n_eval[0] += len(P)
            return coil_frame_wrenches(wm, P).reshape(len(P), 6)

        def gather(E):  # (coil samples, 6) -> (poses, slots * 6)
            out = np.zeros((len(poses), spec.activation[1] * 6))
            for r in range(6):
                out[owner, slot * 6 + r] = E[:, r]
            return out
    else:
        if "yaw" in ranges:
            ranges["yaw"] = (0.0, float(spec.mover.yaw_period))
        coils = spec.local_coil_centers()[None]
        poses = points = random_q1_poses(spec, samples, rng)

        def direct(P):
            n_eval[0] += len(P)
            return wm.compute(P, coils).reshape(len(P), -1)

        def gather(E):
            return E
    counts = counts or {g: (_COIL_COUNTS if spec.kind == "coil" else _DEFAULT_COUNTS)[g] for g in GROUPS}
    n_opts = sum(len(counts[g]) * 2 for g in GROUPS if g[0] in names)
    bar = reporter(progress, f"plan {spec.name}", "option", total=n_opts + 1)
    Kp = direct(points)
    K = gather(Kp)
    bar.update(1)
    options = {}
    for group in GROUPS:
        if group[0] not in names:
            continue
        lo, hi = ranges[group[0]]
        opts = []
        for n_nodes in counts[group]:
            for order in ("linear", "cubic"):
                if order == "cubic" and n_nodes < (4 if group == ("yaw",) else 3):
                    continue
                if hi == lo:
                    continue
                err = np.zeros_like(Kp)
                for a in group:
                    d = names.index(a)
                    err += _axis_errors(direct, points, Kp, d, _axis_nodes(lo, hi, n_nodes), order, a == "yaw")
                opts.append(Option(group, n_nodes, order, gather(err)))
                bar.update(1)
        options[group] = opts
    bar.close()
    secs = (time.perf_counter() - t0) / max(1, n_eval[0])
    return Measurements(spec, poses, K, options, secs)


def coil_samples(spec, n, rng, region=None):
    """Random valid mover poses for a coil table over the middle of the stator, and each active
    coil's first-quadrant coil-frame pose: (poses (P, 6), points (S, 6), pose of each point (S,),
    its slot (S,)). A pose is kept when the mover is physically possible and every active coil's
    pose lies inside the table's box."""
    lo = np.array([a.values[0] for a in spec.axes])
    hi = np.array([a.values[-1] for a in spec.axes])
    half, slots = spec.activation
    st = spec.stator
    centers = st.ideal_coil_centers()
    poses, points, owner, slot = [], [], [], []
    box = {"z": (-hi[2], -lo[2]), "roll": (0.7 * lo[3], 0.7 * hi[3]), "pitch": (0.7 * lo[4], 0.7 * hi[4])}
    box.update(region or {})
    for _ in range(200):
        cand = np.column_stack([rng.uniform(-2 * st.pitch, 2 * st.pitch, (4 * n, 2)),
                                rng.uniform(*box["z"], 4 * n), rng.uniform(*box["roll"], 4 * n),
                                rng.uniform(*box["pitch"], 4 * n), rng.uniform(-math.pi, math.pi, 4 * n)])
        cand = cand[spec.mover.lowest_points(cand) >= 0.0]
        for p in cand:
            act, pts = coil_frame_points(centers, half, spec.quarter_sign, p)
            if len(act) == 0 or len(act) > slots:
                continue
            if ((pts < lo - 1e-12) | (pts > hi + 1e-12)).any():
                continue
            k = len(poses)
            poses.append(p)
            points.extend(pts)
            owner.extend([k] * len(pts))
            slot.extend(range(len(pts)))
            if len(poses) >= n:
                return np.array(poses), np.array(points), np.array(owner), np.array(slot)
    raise TableError("could not find enough valid poses whose coils all lie inside the table's box")


def _axis_errors(direct, poses, K, d, nodes, order, periodic):
    """Error vectors (P, 6 n) of interpolating along axis d through ``nodes`` at each pose."""
    P = len(poses)
    windows = []
    batch = []
    for p in poses:
        t = (p[d] - nodes[0]) / (nodes[1] - nodes[0])
        i = int(min(max(math.floor(t), 0), len(nodes) - 2))
        if order == "linear":
            idx = [i, i + 1]
        elif periodic or len(nodes) <= CUBIC_WINDOW:
            idx = list(range(len(nodes)))
        else:
            a = min(max(i - CUBIC_WINDOW // 2 + 1, 0), len(nodes) - CUBIC_WINDOW)
            idx = list(range(a, a + CUBIC_WINDOW))
        q = np.repeat(p[None], len(idx), axis=0)
        q[:, d] = nodes[idx]
        windows.append(idx)
        batch.append(q)
    values = direct(np.vstack(batch))
    out = np.zeros_like(K)
    at = 0
    for k in range(P):
        idx = windows[k]
        v = values[at:at + len(idx)]
        at += len(idx)
        if order == "linear":
            out[k] = _interp_along(v, nodes[idx], poses[k, d], "linear", False) - K[k]
        else:
            out[k] = _interp_along(v, nodes[idx], poses[k, d], "cubic", periodic) - K[k]
    return out


@dataclass
class Candidate:
    choice: dict            # group -> Option
    median: float
    p95: float
    max: float
    memory_bytes: int
    corners: int
    dtype: str

    def describe(self):
        return {" / ".join(g): f"{o.nodes} nodes, {o.order}" for g, o in self.choice.items()}


def _stats(m, choice, dtype):
    E = sum(o.errors for o in choice.values())
    rel = np.linalg.norm(E, axis=1) / m.norms
    if dtype == "float32":
        rel = rel + FLOAT32_RTOL
    return float(np.median(rel)), float(np.percentile(rel, 95)), float(rel.max())


def _memory(m, choice, dtype):
    n = m.spec.n_coils
    count = 1
    for g, o in choice.items():
        per = o.coefficients(periodic=g == ("yaw",))
        count *= per ** len(g)
    return count * 6 * n * (4 if dtype == "float32" else 8)


def _corners(choice):
    c = 1
    for g, o in choice.items():
        c *= (4 if o.order == "cubic" else 2) ** len(g)
    return c


def search(m, median_error=None, max_error=None, memory_bytes=None, max_corners=None, dtypes=("float64", "float32"),
           orders=("linear", "cubic")):
    """Candidates meeting the constraints, best first: the least memory when an error target is
    given, else the least median error. ``orders`` limits the interpolation orders considered."""
    groups = list(m.options)
    found = []
    for combo in itertools.product(*([o for o in m.options[g] if o.order in orders] for g in groups)):
        choice = dict(zip(groups, combo))
        corners = _corners(choice)
        if max_corners is not None and corners > max_corners:
            continue
        for dtype in dtypes:
            mem = _memory(m, choice, dtype)
            if memory_bytes is not None and mem > memory_bytes:
                continue
            found.append((mem, choice, dtype, corners))
    if median_error is None and max_error is None:
        cands = [Candidate(c, *_stats(m, c, dt), mem, k, dt) for mem, c, dt, k in found]
        return sorted(cands, key=lambda c: (c.median, c.memory_bytes))
    found.sort(key=lambda f: f[0])
    out = []
    for mem, choice, dtype, corners in found:
        med, p95, mx = _stats(m, choice, dtype)
        if (median_error is None or med <= median_error) and (max_error is None or mx <= max_error):
            out.append(Candidate(choice, med, p95, mx, mem, corners, dtype))
            if len(out) >= 20:
                break
    return out


def lookup_cost_us(spec, candidate, poses=3000, seed=0):
    """Median and p99 (us) of the runtime's kernel on a synthetic table of the candidate's shape
    (random coefficients, the real mover and stator) over random first-quadrant poses."""
    axes = spec_axes(spec, candidate)
    names = list(axes)
    shape = tuple(len(v) for v in axes.values())
    n = spec.n_coils
    rng = np.random.default_rng(seed)
    K = rng.standard_normal(shape + (6, n))
    if "yaw" in names:
        K[(slice(None),) * 5 + (-1,)] = K[(slice(None),) * 5 + (0,)]
    interp = tuple(candidate.choice[g].order for a in names for g in candidate.choice if a in g)
    data = TableData("synthetic", {}, spec.mover, spec.stator, axes, K.astype(candidate.dtype), np.ones(shape, bool),
                     spec.local_coil_centers(), spec.mover.controlled_rows, spec.mover.yaw_period, interp,
                     spec.kind, spec.activation, spec.quarter_sign)
    packed = pack(data, np.dtype(candidate.dtype))
    P = control_path(spec, poses)
    buf = np.zeros(packed.layout.buf_size)
    ibuf = np.zeros(packed.layout.ibuf_size, dtype=np.int64)
    floats, ints, coeffs = packed.arrays
    times = np.empty(len(P))
    for _ in range(2):
        for j, p in enumerate(P):
            buf[:6] = p
            t = time.perf_counter_ns()
            _lookup.decouple_packed(floats, ints, coeffs, buf, ibuf)
            times[j] = time.perf_counter_ns() - t
    return float(np.median(times)) / 1e3, float(np.percentile(times, 99)) / 1e3


def control_path(spec, n, dt=1e-3):
    """A smooth 1 kHz path over the stator inside the table's ranges: x and y sweeping a few active
    arrays, z breathing, roll and pitch swaying, yaw turning (as a control loop sees poses)."""
    t = np.arange(n) * dt
    lo = {a.name: float(a.values[0]) for a in spec.axes}
    hi = {a.name: float(a.values[-1]) for a in spec.axes}
    if spec.kind == "coil":  # the mover's height and tilt from the coils' axes; the middle of the stator
        lo["z"], hi["z"] = -hi["z"], -lo["z"]
        for a in ("roll", "pitch"):
            lo[a], hi[a] = 0.6 * lo[a], 0.6 * hi[a]
        xg = yg = np.zeros(1)
    else:
        xg, yg = spec.stator.array_centers()
    span = 1.5 * spec.stator.pitch
    mid = lambda a: 0.5 * (lo[a] + hi[a])
    amp = lambda a: 0.4 * (hi[a] - lo[a])
    P = np.column_stack([xg[len(xg) // 2] + span * np.sin(2 * np.pi * 0.5 * t),
                         yg[len(yg) // 2] + span * np.sin(2 * np.pi * 0.35 * t + 0.3),
                         mid("z") + amp("z") * np.sin(2 * np.pi * 2.0 * t),
                         mid("roll") + amp("roll") * np.sin(2 * np.pi * 1.3 * t),
                         mid("pitch") + amp("pitch") * np.cos(2 * np.pi * 1.1 * t),
                         0.8 * t])
    ok = spec.mover.lowest_points(P) >= 0.0
    return P[ok]


def yaw_span(spec):
    """The yaw axis' span (rad): the coil's quarter turn for a coil table, else the mover's
    symmetry period."""
    from wrenchtab.tables.spec import COIL_PERIOD
    return COIL_PERIOD if spec.kind == "coil" else float(spec.mover.yaw_period)


def spec_axes(spec, candidate):
    """Axis name -> node values (SI) of the candidate grid."""
    out = {}
    for a in spec.axes:
        g = next(g for g in candidate.choice if a.name in g)
        lo, hi = float(a.values[0]), float(a.values[-1])
        if a.name == "yaw":
            lo, hi = 0.0, yaw_span(spec)
        out[a.name] = _axis_nodes(lo, hi, candidate.choice[g].nodes)
    return out


def spec_dict(spec, candidate, name):
    """The planned spec as a dict (what ``spec_from_dict`` takes), in the template's units."""
    src = spec.source
    axes = {}
    for a in spec.axes:
        g = next(g for g in candidate.choice if a.name in g)
        o = candidate.choice[g]
        s = dict(src["axes"][a.name])
        units = s["units"]
        scale = {"m": 1.0, "mm": 1e-3, "rad": 1.0, "deg": math.pi / 180}[units]
        lo, hi = float(a.values[0]) / scale, float(a.values[-1]) / scale
        if a.name == "yaw":
            lo, hi = 0.0, yaw_span(spec) / scale
        s.update(start=_nice(lo), stop=_nice(hi), step=_nice((hi - lo) / (o.nodes - 1)), units=units)
        if o.order != "linear":
            s["interpolation"] = o.order
        else:
            s.pop("interpolation", None)
        axes[a.name] = s
    d = {k: v for k, v in src.items() if k not in ("axes", "name", "dtype")}
    d.update(name=name, dtype=candidate.dtype, axes=axes)
    return d


def _nice(v):
    r = round(v, 9)
    return int(r) if r == int(r) else r


def to_toml(d, header_lines):
    """The spec dict as TOML text (the format of tables/*.toml), with comment lines on top."""
    lines = [f"# {h}" if h else "#" for h in header_lines]
    for k in ("name", "kind", "mover", "stator", "array_size", "dtype"):
        if k in d and not (k == "array_size" and d.get("kind") == "coil"):
            lines.append(f"{k} = {_toml.value(d[k])}")
    for section in ("activation", "model"):
        if section in d:
            lines += _toml.table_lines(section, d[section])
    for a, s in d["axes"].items():
        lines += ["", f"[axes.{a}]"]
        for k in ("start", "stop", "step", "units", "interpolation"):
            if k in s:
                lines.append(f"{k} = {_toml.value(s[k])}")
    return "\n".join(lines) + "\n"


def parse_bytes(text):
    """'160MiB', '1.5 GiB', '200MB', '1e8' -> bytes (a finite size > 0)."""
    t = str(text).strip().replace(" ", "")
    units = {"KIB": 2 ** 10, "MIB": 2 ** 20, "GIB": 2 ** 30, "KB": 1e3, "MB": 1e6, "GB": 1e9, "B": 1}
    value = None
    for u, f in units.items():
        if t.upper().endswith(u):
            try:
                value = float(t[:-len(u)]) * f
            except ValueError:
                pass
            break
    if value is None:
        try:
            value = float(t)
        except ValueError:
            value = None
    if value is None or not math.isfinite(value) or value < 1:
        raise InputError(f"memory = {text!r}; expected a size of at least 1 byte such as 160MiB, 1.5GiB or 200MB")
    return int(value)


def parse_microseconds(text):
    """'20us', '0.02ms', '2e-5s' -> us (a finite time > 0)."""
    t = str(text).strip().replace(" ", "").lower()
    value = None
    for u, f in (("us", 1.0), ("µs", 1.0), ("ms", 1e3), ("s", 1e6)):
        if t.endswith(u):
            try:
                value = float(t[:-len(u)]) * f
            except ValueError:
                pass
            break
    if value is None or not math.isfinite(value) or value <= 0:
        raise InputError(f"latency budget = {text!r}; expected a time > 0 such as 20us or 0.02ms")
    return value


def corner_limit(spec, budget_us, probe=(64, 128, 256, 512, 1024), seed=0):
    """The largest corner count whose measured kernel p99 (on a synthetic table of the spec's
    shape with that many corners) stays within ``budget_us``, and the measurements."""
    names = [a.name for a in spec.axes]
    base = {g: Option(g, 9 if g != ("yaw",) else 10, "linear", None) for g in GROUPS if g[0] in names}
    order = [g for g in (("yaw",), ("roll", "pitch"), ("z",), ("x", "y")) if g in base]
    measured = []
    best = 2 ** len(names)
    for target in probe:
        choice = dict(base)
        corners = 2 ** len(names)
        for g in order:
            if corners * 2 ** len(g) > target:
                continue
            choice[g] = Option(g, choice[g].nodes, "cubic", None)
            corners *= 2 ** len(g)
        if corners != target:
            continue
        cand = Candidate(choice, 0.0, 0.0, 0.0, 0, corners, "float64")
        med, p99 = lookup_cost_us(spec, cand, poses=1500, seed=seed)
        measured.append((corners, med, p99))
        if p99 <= budget_us:
            best = corners
    return best, measured


def plan(spec, median_error=None, max_error=None, memory_bytes=None, latency_us=None, samples=120, seed=0,
         progress=True):
    """Plan a grid for ``spec``'s mover and ranges: returns (Candidate, details dict) or raises
    InputError when no candidate meets the constraints (the message gives the best reachable)."""
    details = {}
    max_corners = None
    if latency_us is not None:
        max_corners, probes = corner_limit(spec, latency_us, seed=seed)
        details["latency_probes"] = [{"corners": c, "median_us": m, "p99_us": p} for c, m, p in probes]
        details["max_corners"] = max_corners
    m = measure(spec, samples=samples, seed=seed, progress=progress)
    details["direct_seconds_per_pose"] = m.seconds_per_pose
    cands = search(m, median_error=median_error, max_error=max_error, memory_bytes=memory_bytes,
                   max_corners=max_corners)
    if not cands:
        best = search(m, memory_bytes=memory_bytes, max_corners=max_corners)
        hint = (f"; within the memory and latency budgets the best is median {best[0].median:.2e}, max "
                f"{best[0].max:.2e} ({best[0].memory_bytes / 2 ** 20:.0f} MiB, {best[0].corners} corners)"
                if best else "")
        raise InputError(f"no grid meets median <= {median_error}, max <= {max_error} with memory <= "
                         f"{memory_bytes} bytes and <= {max_corners} interpolation corners{hint}")
    best = cands[0]
    details["lookup_us"] = lookup_cost_us(spec, best, seed=seed)
    details["measurements"] = m
    return best, details


def predicted_build_seconds(spec, seconds_per_pose):
    """Build time of ``spec`` from the direct model's measured cost per pose (the planner's own
    evaluations, on all cores)."""
    return spec.n_computed * seconds_per_pose
