"""How good a table is, and where: the table's K against the direct model over the workspace.

``verify_table`` samples valid poses over the whole workspace of a table (every active array and
quadrant of the stator, the table's full z, roll, pitch and yaw ranges, off-grid), computes the
direct ``wrench_matrix`` and the table's K and K+, and reports per wrench row and overall: the
relative error of K, the decoupling error ||K_direct K+_table - I||_2 (SI, so force and torque
rows mix: N and N m), the condition number of K on the controlled rows, the minimum-norm hover
currents (the wrench that holds the mover's weight with zero torque) against the amplifiers'
current limit, and the wrench error those currents really produce (K_direct i - w_hover), in N
and N m: the decoupling error in units an engineer can judge.
"""
import math
import os
import textwrap

import numpy as np

from wrenchtab.base.progress import reporter
from wrenchtab.errors import InputError, PoseError, TableError
from wrenchtab.physics.mover import ROW_NAMES, STANDARD_GRAVITY as G
from wrenchtab.physics.wrench_model import FieldModel, WrenchModel
from wrenchtab.tables.coil_frame import coil_face_gaps, coil_frame_points


CURRENT_LIMIT = 9.0    # A, the seeds' current amplifiers (paper Section 2.1)
REGION_AXES = ("x", "y", "z", "roll", "pitch", "yaw")


def workspace(table):
    """The sampling box of a table: {axis: (lo, hi)} in SI."""
    if table.kind == "coil":  # the mover anywhere over the stator; its height and tilt from the coils' axes
        x, y = table.stator.column_x(), table.stator.row_y()
        z = table.axes["z"]
        return {"x": (float(x[0]), float(x[-1])), "y": (float(y[-1]), float(y[0])),
                "z": (-float(z[-1]), -float(z[0])),
                "roll": (float(table.axes["roll"][0]), float(table.axes["roll"][-1])),
                "pitch": (float(table.axes["pitch"][0]), float(table.axes["pitch"][-1])),
                "yaw": (-math.pi, math.pi)}
    xg, yg = table.stator.array_centers()
    reach = float(table.axes["x"][-1])
    box = {"x": (xg.min() - reach, xg.max() + reach), "y": (yg.min() - reach, yg.max() + reach),
           "z": (float(table.axes["z"][0]), float(table.axes["z"][-1])),
           "roll": (float(table.axes["roll"][0]), float(table.axes["roll"][-1])),
           "pitch": (float(table.axes["pitch"][0]), float(table.axes["pitch"][-1])),
           "yaw": (-math.pi, math.pi)}
    return box


def parse_region(text, table):
    """``"x=-0.1:0.1,z=0.02:0.025"`` -> the workspace box narrowed on those axes (SI).

    ``gap=LO:HI`` samples the mover's height by its clearance instead: the distance (m) from the
    coils' top plane up to the mover's lowest magnet point (the physical gap of a tilted mover),
    drawn uniformly in [LO, HI] at each sampled tilt; a z range given as well still bounds z."""
    box = workspace(table)
    if not text:
        return box
    for part in text.split(","):
        try:
            name, rng = part.split("=")
            lo, hi = (float(v) for v in rng.split(":"))
        except ValueError:
            raise InputError(f"region {part!r}; expected AXIS=LO:HI with AXIS in {list(REGION_AXES)} "
                            "(SI units: m, rad), e.g. x=-0.1:0.1,z=0.02:0.025") from None
        name = name.strip()
        if name == "gap":
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
                raise InputError(f"region gap = {lo}:{hi}; expected 0 <= LO < HI (m, coils' top to the mover's "
                                 "lowest magnet point)")
            box["gap"] = (lo, hi)
            continue
        if name not in REGION_AXES:
            raise InputError(f"region axis {name!r}; expected one of {list(REGION_AXES) + ['gap']}")
        a, b = box[name]
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise InputError(f"region {name} = {lo}:{hi}; expected LO < HI")
        if lo < a - 1e-12 or hi > b + 1e-12:
            raise InputError(f"region {name} = {lo}:{hi} is outside the table's workspace "
                            f"[{a:.6g}, {b:.6g}]")
        box[name] = (lo, hi)
    return box


def reference_model(table, allow_other_map=False):
    """The model the table was built from (its description), the reference of ``verify``. A table
    built from field maps records their digest: maps that differ (other settings, other code) are
    refused unless ``allow_other_map``."""
    desc = table.info["description"]["model"]
    wm = WrenchModel(table.mover, table.stator, FieldModel.from_description(desc))
    check_field_map(table, wm, allow_other_map)
    return wm


def check_field_map(table, wm, allow_other_map=False):
    """Refuse the model ``wm`` as the reference of ``table`` when its field maps are not those the
    table was built from."""
    rec = table.info.get("field_map")
    if wm.field_map is None or rec is None or allow_other_map:
        return
    have = wm.field_map.meta.get("sha256")
    if have != rec.get("sha256"):
        raise TableError(f"{table.path!r} was built from field maps with digest {str(rec.get('sha256'))[:16]}..., "
                         f"and this wrenchtab's maps for it have digest {str(have)[:16]}... (other code or "
                         "settings): rebuild the table, or allow other maps (--allow-other-map, "
                         "allow_other_map=True) to compare against these")


def _coil_points(table, pose):
    return coil_frame_points(table.stator.coil_centers(), table.activation[0],
                             table.info.get("quarter_turn_sign", 0), pose)


def sample_poses(table, n, seed=0, box=None, max_tries=200):
    """``n`` random poses (seeded) in ``box`` that the table accepts (physically possible, in range)."""
    box = box or workspace(table)
    rng = np.random.default_rng(seed)
    lo = np.array([box[a][0] for a in REGION_AXES])
    hi = np.array([box[a][1] for a in REGION_AXES])
    out = []
    for _ in range(max_tries):
        cand = rng.uniform(lo, hi, (max(4 * n, 64), 6))
        if "gap" in box:  # the height from the clearance of the lowest magnet point
            cand[:, 2] = 0.0
            cand[:, 2] = rng.uniform(*box["gap"], len(cand)) - table.mover.lowest_points(cand)
            cand = cand[(cand[:, 2] >= lo[2]) & (cand[:, 2] <= hi[2])]
        st = table.decouple_many(cand)["status"]
        out.extend(cand[st == 0])
        if len(out) >= n:
            return np.array(out[:n])
    raise TableError(f"could not find {n} valid poses in the region {box}; widen it")


def hover_wrench(mover, rows):
    """The wrench (controlled rows) that holds the mover's weight: Fz = m g, all else 0."""
    return np.array([mover.mass * G if r == "Fz" else 0.0 for r in rows])


def near_invalid(table, poses):
    """True where a pose's interpolation cell (for a coil table: any active coil's) touches a grid
    node marked invalid."""
    if table.valid.all():
        return np.zeros(len(poses), dtype=bool)
    names = list(table.axes)

    def touches(q):
        sl = []
        for d, a in enumerate(names):
            v = table.axes[a]
            i = int(np.clip(np.searchsorted(v, q[d], side="right") - 1, 0, max(0, len(v) - 2)))
            sl.append(slice(i, i + 2))
        return not table.valid[tuple(sl)].all()

    out = np.zeros(len(poses), dtype=bool)
    for k, p in enumerate(poses):
        qs = _coil_points(table, p)[1] if table.kind == "coil" else [table.q1_pose(p)[0]]
        out[k] = any(touches(q) for q in qs)
    return out


def _stats(v):
    v = np.asarray(v, dtype=float)
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95)), "max": float(v.max())}


def pose_metrics(table, poses, progress=None, allow_other_map=False):
    """Per-pose metrics: dict of arrays (errors per row and overall, decoupling error,
    condition number, hover currents). ``progress``: see ``wrenchtab.base.progress.reporter``."""
    wm = reference_model(table, allow_other_map)
    rows = [ROW_NAMES.index(r) for r in table.controlled_rows]
    w_hover = hover_wrench(table.mover, table.controlled_rows)
    many = table.decouple_many(poses)
    n = len(poses)
    m = {"row_error": np.zeros((n, 6)), "error": np.zeros(n), "decoupling": np.zeros(n),
         "decoupling_blocks": np.zeros((n, 4)),
         "cond": np.zeros(n), "hover_max_A": np.zeros(n), "hover_sum_I2": np.zeros(n),
         "hover_force_error_N": np.zeros(n), "hover_torque_error_Nm": np.zeros(n)}
    force_rows = [i for i, r in enumerate(table.controlled_rows) if r.startswith("F")]
    torque_rows = [i for i, r in enumerate(table.controlled_rows) if r.startswith("T")]
    m["served"] = np.ones(n, dtype=bool)
    bar = reporter(progress, f"verify {os.path.basename(str(table.path))}", "pose", total=n)
    for k in range(n):
        coils = many["coils"][k]
        Kt, Pt = many["K"][k], many["K_pinv"][k]
        used = coils >= 0  # a coil table's empty slots (-1) are zero columns
        Kd = np.zeros_like(Kt)
        try:
            Kd[:, used] = wm.wrench_matrix(poses[k], coils[used])
        except PoseError:  # a coil closer to the magnets than the reference serves (field maps: 0.45 mm)
            m["served"][k] = False
            for key in m:
                if key != "served":
                    m[key][k] = np.nan
            bar.update(1)
            continue
        m["row_error"][k] = np.linalg.norm(Kt - Kd, axis=1) / np.linalg.norm(Kd, axis=1)
        m["error"][k] = np.linalg.norm(Kt - Kd) / np.linalg.norm(Kd)
        E = Kd[rows] @ Pt - np.eye(len(rows))
        m["decoupling"][k] = np.linalg.norm(E, 2)
        m["decoupling_blocks"][k] = decoupling_blocks(E, force_rows, torque_rows)
        m["cond"][k] = np.linalg.cond(Kd[rows])
        i = Pt @ w_hover
        m["hover_max_A"][k] = np.abs(i).max()
        m["hover_sum_I2"][k] = float(i @ i)
        # what the mover really feels when the table's currents ask for the hover wrench
        e = Kd[rows] @ i - w_hover
        m["hover_force_error_N"][k] = np.linalg.norm(e[force_rows])
        m["hover_torque_error_Nm"][k] = np.linalg.norm(e[torque_rows])
        bar.update(1)
    bar.close()
    return m


def evaluate(table, samples=1000, seed=0, region=None, progress=True, allow_other_map=False):
    """Sample poses and compute their metrics: (poses, metrics, box)."""
    box = parse_region(region, table) if isinstance(region, (str, type(None))) else region
    poses = sample_poses(table, samples, seed, box)
    return poses, pose_metrics(table, poses, progress, allow_other_map), box


DECOUPLING_BLOCKS = (("force_from_force", "N/N"), ("force_from_torque", "N/(N m)"),
                     ("torque_from_force", "N m/N"), ("torque_from_torque", "N m/(N m)"))


def decoupling_blocks(E, force_rows, torque_rows):
    """2-norms of the blocks of E = K K+ - I: the force a wanted force (N/N) and a wanted torque
    (N per N m) produce wrongly, the torque a wanted force (N m per N) and a wanted torque produce
    wrongly. (E's own 2-norm mixes those units.)"""
    out = np.zeros(4)
    for k, (a, b) in enumerate(((force_rows, force_rows), (force_rows, torque_rows),
                                (torque_rows, force_rows), (torque_rows, torque_rows))):
        if a and b:
            out[k] = np.linalg.norm(E[np.ix_(a, b)], 2)
    return out


def faces_above_bottom_plane(table, poses):
    """True where an active coil's top face rises above the magnets' bottom plane extended (a coil
    beside a tilted mover; always False for an array table)."""
    if table.kind != "coil":
        return np.zeros(len(poses), dtype=bool)
    coil = table.stator.coil
    return np.array([len(pts) > 0 and bool((coil_face_gaps(table.mover, coil, pts) < 0).any())
                     for pts in (_coil_points(table, p)[1] for p in poses)], dtype=bool)


def summarize(table, poses, m, box, seed, limit=CURRENT_LIMIT):
    """The verification report (a JSON-able dict) from ``evaluate``'s output."""
    served = m.get("served", np.ones(len(poses), dtype=bool))
    near = near_invalid(table, poses) & served
    above = faces_above_bottom_plane(table, poses) & served
    poses, m = poses[served], {k: v[served] for k, v in m.items()}
    near, above = near[served], above[served]
    if not len(poses):
        raise TableError("no sampled pose is one the reference model serves (every one has a coil closer to the "
                         "magnets than it serves); sample a region with larger gaps")
    return {
        "table": table.path,
        "mover": table.mover.name,
        "samples": int(len(poses)),  # the poses in the statistics
        "seed": int(seed),
        "region": {a: list(box[a]) for a in REGION_AXES + (("gap",) if "gap" in box else ())},
        "controlled_rows": list(table.controlled_rows),
        "K_relative_error": {"overall": _stats(m["error"]),
                             "rows": {r: _stats(m["row_error"][:, i]) for i, r in enumerate(ROW_NAMES)}},
        "decoupling_error": _stats(m["decoupling"]),
        "decoupling_error_blocks": {name: {**_stats(m["decoupling_blocks"][:, k]), "units": u}
                                    for k, (name, u) in enumerate(DECOUPLING_BLOCKS)},
        "condition_number": _stats(m["cond"]),
        "hover": {"wrench": hover_wrench(table.mover, table.controlled_rows).tolist(),
                  "current_limit_A": limit,
                  "max_abs_current_A": _stats(m["hover_max_A"]),
                  "total_I2_A2": _stats(m["hover_sum_I2"]),
                  "fraction_over_limit": float(np.mean(m["hover_max_A"] > limit)),
                  "wrench_error": {"force_N": _stats(m["hover_force_error_N"]),
                                   "torque_Nm": _stats(m["hover_torque_error_Nm"])}},
        "near_invalid_nodes": {"samples": int(near.sum()),
                               "K_relative_error": _stats(m["error"][near]) if near.any() else None},
        "faces_above_bottom_plane": {"samples": int(above.sum()),
                                     "K_relative_error": _stats(m["error"][above]) if above.any() else None},
        "outside_the_reference": {"samples": int((~served).sum()),
                                  "why": "a coil closer to the magnets than the reference model serves (field maps: "
                                         "their smallest depth); not in the statistics above"},
        "other_poses": {"samples": int((~near & ~above).sum()),
                        "K_relative_error": _stats(m["error"][~near & ~above]) if (~near & ~above).any() else None},
    }


def verify_table(table, samples=1000, seed=0, region=None, progress=True, allow_other_map=False):
    """The verification report of ``table``: ``summarize(evaluate(...))``."""
    poses, m, box = evaluate(table, samples, seed, region, progress, allow_other_map)
    return summarize(table, poses, m, box, seed)


def _mid_cell(v, near):
    """The middle of the grid cell of nodes ``v`` that holds ``near`` (the upper one when ``near``
    is a node)."""
    v = np.asarray(v, dtype=float)
    if len(v) < 2:
        return float(v[0])
    i = int(np.clip(np.searchsorted(v, near, side="right") - 1, 0, len(v) - 2))
    return float(0.5 * (v[i] + v[i + 1]))


def _map_centre(table):
    """(x, y) of the middle of the x-y maps: the stator's middle (a coil table) or its middle
    active array's centre."""
    if table.kind == "coil":
        return 0.0, 0.0
    xg, yg = table.stator.array_centers()
    return float(xg[len(xg) // 2]), float(yg[len(yg) // 2])


def _mid_cells(v):
    v = np.asarray(v, dtype=float)
    return [float(v[0])] if len(v) < 2 else list(0.5 * (v[:-1] + v[1:]))


def default_cut(table):
    """The x-y maps' default cut {z, roll, pitch, yaw}: in the middle of a grid cell on every axis
    (level-ish, yaw near 0, z at the cell middle nearest the workspace's middle height that the
    table serves at that tilt), so that the maps show the interpolation error between nodes, not
    the zero error on them."""
    ax = table.axes
    sign = -1.0 if table.kind == "coil" else 1.0  # a coil table's axes are a coil's pose in the mover frame
    ang = {k: sign * _mid_cell(ax[k], 0.0) if k in ax else 0.0 for k in ("roll", "pitch", "yaw")}
    ws = workspace(table)
    mid = 0.5 * (ws["z"][0] + ws["z"][1])
    zs = sorted((sign * c for c in _mid_cells(ax["z"])), key=lambda z: abs(z - mid))
    cx, cy = _map_centre(table)
    level = dict(ang, roll=0.0, pitch=0.0)
    for a in (ang, level):  # a tilted coil table reaches fewer heights: the nearest cell it serves,
        for z in zs:        # level only when no height serves the tilt
            try:
                table.decouple([cx, cy, z, a["roll"], a["pitch"], a["yaw"]])
                return {"z": float(z), **a}
            except PoseError:
                continue
    return {"z": float(zs[0]), **ang}


def cut_text(table, at):
    """Where a cut lies, for a plot title: the values, then which of them sit on the table's
    nodes (there the map shows no interpolation error along that axis)."""
    ax = table.axes
    sign = -1.0 if table.kind == "coil" else 1.0
    parts, on_nodes, gridded = [], [], []
    for name in ("z", "roll", "pitch", "yaw"):
        v = at[name]
        parts.append(f"{name} {v * 1e3:.2f} mm" if name == "z" else f"{name} {math.degrees(v):.2f} deg")
        if name in ax and len(ax[name]) > 1:
            gridded.append(name)
            nodes = np.asarray(ax[name])
            q = sign * v
            if name == "yaw" and table.yaw_period:
                q = q % table.yaw_period
            if np.any(np.abs(nodes - q) <= 1e-9 + 1e-6 * np.abs(nodes).max()):
                on_nodes.append(name)
    where = ("all between nodes" if not on_nodes else
             f"on a node: {', '.join(on_nodes)}" + (f"; between nodes: {', '.join(n for n in gridded if n not in on_nodes)}"
                                                    if len(on_nodes) < len(gridded) else ""))
    return f"{', '.join(parts)} ({where})"


def xy_maps(table, at, n=41, progress=None):
    """Maps over x-y of one active array's neighbourhood (for a coil table: of the middle of the
    stator) at fixed z, roll, pitch, yaw.

    Returns (x (n,), y (n,), dict of (n, n) maps: error, cond, hover_max_A); NaN where the table
    refuses the pose.
    """
    cx, cy = _map_centre(table)  # a coil table: the middle of the stator, two coil pitches each way
    reach = table.stator.pitch if table.kind == "coil" else float(table.axes["x"][-1])
    x = np.linspace(cx - 2 * reach, cx + 2 * reach, n)
    y = np.linspace(cy - 2 * reach, cy + 2 * reach, n)
    X, Y = np.meshgrid(x, y)
    poses = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, at["z"]), np.full(X.size, at["roll"]),
                             np.full(X.size, at["pitch"]), np.full(X.size, at["yaw"])])
    ok = table.decouple_many(poses)["status"] == 0
    if not ok.any():
        raise TableError(f"the table answers no pose of the x-y map at z = {at['z']:.6g} m, roll = {at['roll']:.6g}, "
                         f"pitch = {at['pitch']:.6g}, yaw = {at['yaw']:.6g} rad; choose another cut (--at)")
    maps = {k: np.full(X.size, np.nan) for k in ("error", "cond", "hover_max_A")}
    if ok.any():
        m = pose_metrics(table, poses[ok], progress)
        for k in maps:
            maps[k][ok] = m[k]
    return x, y, {k: v.reshape(X.shape) for k, v in maps.items()}


def write_plots(table, outdir, at, report_errors, n=41, progress=None, limit=CURRENT_LIMIT):
    """PNG maps (interpolation error, condition number, max hover current) and a histogram."""
    import matplotlib
    matplotlib.use("Agg")
    from pathlib import Path

    import matplotlib.pyplot as plt
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    x, y, maps = xy_maps(table, at, n, progress)
    where = textwrap.fill("cut: " + cut_text(table, at), 72)
    files = []
    specs = [("error", "K relative error (Frobenius) vs direct model", "relative error", "viridis", True),
             ("cond", "condition number of K (controlled rows, SI)", "condition number", "magma", True),
             ("hover_max_A", "max |coil current| to hover (min-norm)", "current (A)", "inferno", False)]
    for key, title, label, cmap, log in specs:
        fig, ax = plt.subplots(figsize=(6.4, 5.4), dpi=110)
        data = maps[key]
        if log:
            from matplotlib.colors import LogNorm
            finite = data[np.isfinite(data) & (data > 0)]
            norm = LogNorm(vmin=max(finite.min(), 1e-8), vmax=finite.max()) if finite.size else None
            im = ax.pcolormesh(x * 1e3, y * 1e3, data, cmap=cmap, norm=norm, shading="auto")
        else:
            im = ax.pcolormesh(x * 1e3, y * 1e3, data, cmap=cmap, shading="auto")
        if key == "hover_max_A":
            if np.nanmin(data) < limit < np.nanmax(data):
                cs = ax.contour(x * 1e3, y * 1e3, data, levels=[limit], colors="cyan", linewidths=1.2)
                ax.clabel(cs, fmt=f"{limit:g} A limit", fontsize=8)
        xs = table.stator.column_x()
        ys = table.stator.row_y()
        ax.plot(*np.meshgrid(xs * 1e3, ys * 1e3), "w+", ms=6, alpha=0.7)
        ax.set_xlim(x[0] * 1e3, x[-1] * 1e3)
        ax.set_ylim(y[0] * 1e3, y[-1] * 1e3)
        ax.set_aspect("equal")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_title(f"{table.mover.name}: {title}\n{where}", fontsize=9)
        fig.colorbar(im, ax=ax, label=label)
        fig.tight_layout()
        f = out / f"{table.mover.name}_{key}_map.png"
        fig.savefig(f)
        plt.close(fig)
        files.append(str(f))
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=110)
    errs = np.asarray(report_errors)
    ax.hist(np.log10(np.maximum(errs, 1e-12)), bins=40, color="steelblue")
    ax.set_xlabel("log10 K relative error (Frobenius)")
    ax.set_ylabel("samples")
    ax.set_title(f"{table.mover.name}: interpolation error over {len(errs)} random workspace poses", fontsize=9)
    fig.tight_layout()
    f = out / f"{table.mover.name}_error_histogram.png"
    fig.savefig(f)
    plt.close(fig)
    files.append(str(f))
    return files
