"""``wrenchtab`` command line. Commands parse, call the library, and print; no numerics here.

Machine-readable output (``--json``) is in SI units: m, rad, T, A, N, N m, kg.
"""
import json
import math
from pathlib import Path
import sys
import time

import click

from wrenchtab.errors import WrenchtabError

from . import units as U


def _floats(text, n, what):
    """Comma-separated numbers; ``n`` is the count expected (an int, or a tuple of allowed counts)."""
    counts = (n,) if isinstance(n, int) else tuple(n)
    want = " or ".join(str(c) for c in counts)
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise click.BadParameter(f"{what} = {text!r}; expected {want} comma-separated numbers") from None
    if len(vals) not in counts:
        raise click.BadParameter(f"{what} = {text!r} has {len(vals)} values; expected {want}")
    return vals


def _ints(text, what):
    try:
        return [int(v) for v in text.split(",")]
    except ValueError:
        raise click.BadParameter(f"{what} = {text!r}; expected comma-separated integers") from None


class _Group(click.Group):
    """Turns wrenchtab's input errors into one clean line and exit code 2, not a traceback."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except WrenchtabError as exc:
            click.echo(f"Error: {exc}", err=True)
            sys.exit(2)


@click.group(cls=_Group)
@click.version_option(package_name="wrenchtab")
def main():
    """Wrench lookup tables and real-time current decoupling for maglev planar motors.

    All machine-readable (--json) output is SI: m, rad, T, A, N, N m, kg.
    """


_mover_opt = click.option("--mover", required=True, metavar="NAME|FILE",
                          help="Mover preset (single_disc, four_disc, halbach) or a TOML/JSON file.")
_stator_opt = click.option("--stator", default="proto64", show_default=True, metavar="NAME|FILE",
                           help="Stator preset (proto64, magfloor) or a TOML/JSON file.")


_positions_opt = click.option(
    "--coil-positions", default=None, type=click.Path(dir_okay=False), metavar="FILE",
    help="Measured coil positions (CSV with a header coil,x_mm,y_mm,z_mm or coil,x_m,y_m,z_m, or TOML "
    "with units and a [coils] table); unlisted coils stay ideal.")


_units_opt = click.option("--units", "units", default=None, metavar="LENGTH,ANGLE", help=U.UNITS_HELP)

_activation_opt = click.option(
    "--activation", default="stator", show_default=True, type=click.Choice(["stator", "array", "square"]),
    help="Which coils act on the mover: the stator's own rule (proto64: the nearest 4 x 4 array; magfloor: the "
    "thesis' rotating 406.4 mm square), the nearest array, or the rotating square.")


def _with_activation(stator, activation):
    from wrenchtab.physics.presets import get_stator
    st = get_stator(stator)
    return st if activation == "stator" else st.with_activation(activation)


_field_opt = click.option(
    "--field", default="auto", show_default=True, type=click.Choice(["auto", "exact", "nodes", "map"]),
    help="Field model: auto = field maps for movers of cuboids (fast, converged at small gaps), the exact "
    "direct model otherwise; exact / nodes = the direct quadrature; map = field maps.")


def _model_text(mo, mover, stator):
    """One paragraph on the field model for ``describe``."""
    if mo["field"] != "map":
        return f"model: field {mo['field']}, quadrature {mo['quadrature_order']} (along, radial, height)"
    from wrenchtab.physics.fieldmap import MapSettings, cache_path
    from wrenchtab.physics.presets import get_mover, get_stator
    m = mo["map"]
    path = cache_path(get_mover(mover), MapSettings.from_dict(m), get_stator(stator).coil.height)
    cs = m["column_spacing_m"]
    return (f"model: field map -- int B dz and int z B dz in closed form per cuboid vertex, tabulated for depths "
            f"{m['min_gap_m'] * 1e3:g}-{m['max_gap_m'] * 1e3:g} mm below the magnets ({m['levels_per_octave']} "
            f"levels/octave), in-plane every {m['spacing_factor']:g} x depth <= {m['max_spacing_m'] * 1e3:g} mm "
            f"within {m['near_margin_m'] * 1e3:g} mm of the magnets and {m['far_spacing_m'] * 1e3:g} mm out to "
            f"|x|, |y| <= {m['extent_m'] * 1e3:g} mm; tilt series to {m['max_tilt_rad'] * 180 / 3.141592653589793:.3g}"
            f" deg; coil columns {cs[0][1] * 1e3:g}-{cs[-1][1] * 1e3:g} mm apart by gap\n"
            f"  map cache: {path} ({'built' if path.exists() else 'not built yet: built on first use, about a minute'})")


@main.command()
@_mover_opt
@_stator_opt
@_activation_opt
@_field_opt
@click.option("--json", "as_json", is_flag=True, help="Print JSON (SI units).")
def describe(mover, stator, activation, field, as_json):
    """Describe a mover, a stator (with its activation rule) and the field model (default: the one
    K is computed with)."""
    from wrenchtab import describe as _describe
    from wrenchtab.physics.wrench_model import FieldModel
    st = _with_activation(stator, activation)
    d = _describe(mover, st, FieldModel(field))
    if as_json:
        click.echo(json.dumps(d, indent=2))
        return
    m, s, mo = d["mover"], d["stator"], d["model"]
    click.echo(f"mover {m['name']}: {len(m['magnets'])} magnets, {m['mass_kg']} kg, "
               f"controlled rows {', '.join(m['controlled_rows'])}, yaw period "
               f"{'none' if m['yaw_period_rad'] is None else '%.4g rad' % m['yaw_period_rad']}")
    click.echo(f"stator {s['name']}: {s['n_columns']} x {s['n_rows']} coils at "
               f"{s['pitch_m'] * 1e3:g} mm pitch; {st.activation_text()}")
    c = s["coil"]
    click.echo(f"coil: {c['outer_width_m'] * 1e3:g} / {c['inner_width_m'] * 1e3:g} mm wide, corner radii "
               f"{c['inner_corner_radius_m'] * 1e3:g} / {c['outer_corner_radius_m'] * 1e3:g} mm, "
               f"{c['height_m'] * 1e3:g} mm high, {c['turns']} turns")
    click.echo(_model_text(mo, mover, stator))


@main.command()
@_mover_opt
@_stator_opt
@click.option("--pose", required=True, metavar="x,y,z,roll,pitch,yaw",
              help="Mover pose: x, y, z (m) and roll, pitch, yaw (rad), or with units: 0,0,20mm,1deg,0,0.")
@_units_opt
@click.option("--coils", default=None, metavar="i,j,...",
              help="Stator coil indices (default: the coils the activation rule picks at the pose).")
@_activation_opt
@_positions_opt
@_field_opt
@click.option("--json", "as_json", is_flag=True, help="Print JSON (SI units).")
def wrench(mover, stator, pose, units, coils, activation, coil_positions, field, as_json):
    """Wrench matrix K (6 x n) from the physics: force (N/A) and torque (N m/A) per coil."""
    import numpy as np

    from wrenchtab.physics.coil_positions import read_coil_positions
    from wrenchtab.physics.wrench_model import FieldModel, WrenchModel
    p = U.pose(pose, U.Units.parse(units))
    st = _with_activation(stator, activation)
    if coil_positions:
        st = st.with_coil_positions(read_coil_positions(coil_positions))
    wm = WrenchModel(mover, st, FieldModel(field))
    idx = np.array(_ints(coils, "--coils")) if coils else None
    K, idx = wm.wrench_matrix(p, idx, return_coils=True)
    if as_json:
        click.echo(json.dumps({"pose": p, "coils": idx.tolist(), "model": wm.model.describe(), "K": K.tolist()}))
        return
    rows = ("Fx N/A", "Fy N/A", "Fz N/A", "Tx Nm/A", "Ty Nm/A", "Tz Nm/A")
    click.echo(f"{'coil':>5} " + " ".join(f"{n:>9}" for n in rows))
    for m, c in enumerate(idx):
        click.echo(f"{c:>5} " + " ".join(f"{v:>9.4f}" for v in K[:, m]))


@main.command()
@click.option("--mover", default=None, metavar="NAME",
              help="Build the shipped spec tables/NAME.toml (single_disc, four_disc, their _paper and _accurate variants, halbach, halbach_fleet).")
@click.option("--spec", "spec_path", default=None, type=click.Path(dir_okay=False), metavar="FILE",
              help="Build any other TOML table spec.")
@click.option("--out", default=None, type=click.Path(dir_okay=False), metavar="PATH",
              help="Output HDF5 file.  [default: tables/<name>.h5]")
@click.option("--jobs", "-j", default=1, show_default=True, type=click.IntRange(min=1),
              help="Parallel workers across chunks (joblib).")
@click.option("--backend", default="processes", show_default=True,
              type=click.Choice(["processes", "threads", "dask"]),
              help="How workers run when --jobs > 1; dask runs them on a dask.distributed cluster.")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Dask scheduler address (tcp://host:port); default: a local cluster of --jobs workers.")
@click.option("--threads", default=None, type=click.IntRange(min=1),
              help="Numba threads per worker.  [default: cores / jobs]")
@click.option("--chunk-size", default=None, type=click.IntRange(min=1),
              help="Poses per chunk, the unit of parallel work and of resumption.  [default: 256]")
@click.option("--resume", is_flag=True, help="Continue an interrupted build, computing only what is missing.")
@click.option("--force", is_flag=True, help="Overwrite an existing table or interrupted build.")
@click.option("--dtype", default=None, type=click.Choice(["float64", "float32"]),
              help="Storage type of K.  [default: the spec's, float64]")
@click.option("--quiet", "-q", is_flag=True, help="No progress bar or summary (for scripts).")
def build(mover, spec_path, out, jobs, backend, scheduler, threads, chunk_size, resume, force, dtype, quiet):
    """Build a wrench lookup table (HDF5) over the first quadrant of the active coil array.

    Interrupt it at any time (Ctrl-C): finished chunks are kept, and the same command with
    --resume computes only what is missing. The output file appears only when complete.
    """
    from wrenchtab.tables.builder import build as _build, resolve_spec
    spec = resolve_spec(mover, spec_path, dtype)
    try:
        res = _build(spec, out, jobs=jobs, backend=backend, scheduler=scheduler, resume=resume,
                     force=force, chunk_size=chunk_size, threads=threads,
                     progress=not quiet, log=(lambda m: None) if quiet else
                     (lambda m: click.echo(m, err=True)))
    except KeyboardInterrupt:
        click.echo("\ninterrupted: finished chunks are kept; run the same command with --resume "
                   "to continue", err=True)
        sys.exit(130)
    if not quiet:
        rate = res["computed_poses"] / res["compute_seconds"] if res.get("compute_seconds") else 0.0
        invalid = ("physically impossible: the coil cuts a magnet" if spec.kind == "coil"
                   else "physically impossible")
        click.echo(f"wrote {res['path']}: {res['n_poses']:,} poses ({res.get('n_invalid', 0):,} "
                   f"{invalid}, marked in 'valid'), computed {res['computed_poses']:,} in "
                   f"{res['seconds']:.1f} s ({rate:,.0f} poses/s)", err=True)


@main.command("build-interaction")
@click.option("--mover", required=True, metavar="NAME|FILE",
              help="The source mover (preset or TOML/JSON file): whose magnets act.")
@click.option("--target", default=None, metavar="NAME|FILE", help="The mover acted on.  [default: --mover]")
@click.option("--out", required=True, type=click.Path(dir_okay=False), metavar="PATH", help="Output HDF5 file.")
@click.option("--clearance-mm", "clearance", default=(5.0, 200.0), show_default=True, nargs=2, type=float,
              metavar="MIN MAX", help="Edge-to-edge clearance range of the table (mm); beyond MAX the wrench counts as zero.")
@click.option("--nodes", default=(16, 96, 12), show_default=True, nargs=3, type=click.IntRange(min=4),
              metavar="NC NB NY", help="Nodes along clearance, bearing and relative yaw (bearing and yaw over one "
              "period: a quarter turn for quarter-turn symmetric movers).")
@click.option("--order", default=4, show_default=True, type=click.IntRange(1, 64),
              help="Gauss-Legendre points per magnet face direction of each node's wrench.")
@click.option("--jobs", "-j", default=1, show_default=True, type=click.IntRange(min=1), help="Parallel processes (joblib).")
@click.option("--quiet", "-q", is_flag=True, help="No progress bar or summary.")
def build_interaction(mover, target, out, clearance, nodes, order, jobs, quiet):
    """Build a mover-mover interaction table (HDF5) for wrenchtab.Fleet(..., interaction=PATH).

    Tabulates the magnetic force and torque of one mover's magnets on another's over their edge
    clearance, the bearing of the target seen from the source and their relative yaw (level flight at one
    height), from the exact magnet fields. Two Halbach movers with the defaults: 18,432 nodes, about
    0.3 s each on one core (51 min with -j 2 on two cores). Fewer bearings miss the pole pattern as
    one mover slides along the other (24: ten times the error along fleet-pass).
    """
    from wrenchtab.tables.interaction import build_interaction_table
    t0 = time.monotonic()
    try:
        build_interaction_table(mover, target, out, n_clearance=nodes[0], n_bearing=nodes[1], n_yaw=nodes[2],
                                c_min=clearance[0] * 1e-3, c_max=clearance[1] * 1e-3, order=order, n_jobs=jobs,
                                progress=not quiet)
    except KeyboardInterrupt:
        click.echo("\ninterrupted: no table written", err=True)
        sys.exit(130)
    if not quiet:
        click.echo(f"wrote {out}: {nodes[0] * nodes[1] * nodes[2]:,} nodes in {time.monotonic() - t0:.1f} s", err=True)


@main.command()
@click.option("--mover", default=None, metavar="NAME",
              help="Plan for the ranges, stator and model of the shipped spec tables/NAME.toml.")
@click.option("--spec", "spec_path", default=None, type=click.Path(dir_okay=False), metavar="FILE",
              help="Plan for the ranges, stator and model of this spec instead.")
@click.option("--max-error", default=None, type=float, metavar="E",
              help="Target for the maximum relative K error over random valid poses.")
@click.option("--median-error", default=None, type=float, metavar="E",
              help="Target for the median relative K error.  [default: max-error / 5]")
@click.option("--memory", default=None, metavar="SIZE",
              help="Memory budget of the coefficients, e.g. 160MiB. Without an error target: the least "
              "error within it.")
@click.option("--latency-budget", default=None, metavar="TIME",
              help="p99 budget of one lookup (the kernel behind Table.decouple_into), e.g. 20us; "
              "limits the interpolation corners by measurement.")
@click.option("--samples", default=120, show_default=True, type=click.IntRange(min=20),
              help="Random valid poses the errors are measured at (each axis costs a few direct evaluations per pose).")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0))
@click.option("--name", default=None, help="Name of the planned table.  [default: <mover>_planned]")
@click.option("--out", default=None, type=click.Path(dir_okay=False), metavar="FILE",
              help="Write the planned spec (TOML) here; build it with `wrenchtab build --spec FILE`.")
@click.option("--json", "as_json", is_flag=True, help="Print the plan as JSON (SI units).")
@click.option("--quiet", "-q", is_flag=True, help="No progress.")
def plan(mover, spec_path, max_error, median_error, memory, latency_budget, samples, seed, name, out, as_json, quiet):
    """Choose each axis' step and interpolation order (linear or cubic) by measurement.

    Measures, with direct evaluations at random valid poses, how each axis' interpolation error
    depends on its step and order, then picks the grid that meets the error targets with the least
    memory (or, given only --memory, the least error within it), within the latency budget.
    Prints the predicted error, memory, lookup cost and build time; `wrenchtab verify` on the built
    table checks the prediction.
    """
    from wrenchtab.analysis import planner as P
    from wrenchtab.tables.builder import resolve_spec
    from wrenchtab.tables.spec import spec_from_dict
    spec = resolve_spec(mover, spec_path)
    for label, v in (("--max-error", max_error), ("--median-error", median_error)):
        if v is not None and not v > 0:
            raise click.BadParameter(f"{label} = {v}; expected a number > 0")
    if median_error is None and max_error is not None:
        median_error = max_error / 5
    mem = P.parse_bytes(memory) if memory is not None else None
    lat = P.parse_microseconds(latency_budget) if latency_budget is not None else None
    if max_error is None and median_error is None and mem is None:
        raise click.UsageError("give an error target (--max-error / --median-error) or a --memory budget")
    if not quiet:
        click.echo(f"measuring the interpolation error of each axis of {spec.mover.name} ({samples} poses) ...", err=True)
    best, det = P.plan(spec, median_error, max_error, mem, lat, samples=samples, seed=seed, progress=not quiet)
    name = name or f"{spec.mover.name}_planned"
    d = P.spec_dict(spec, best, name)
    planned = spec_from_dict(json.loads(json.dumps(d)), "planned spec")
    build_s = P.predicted_build_seconds(planned, det["direct_seconds_per_pose"])
    report = {"spec": d, "axes": best.describe(), "dtype": best.dtype,
              "predicted_K_relative_error": {"median": best.median, "p95": best.p95, "max": best.max},
              "memory_bytes": best.memory_bytes, "interpolation_corners": best.corners,
              "lookup_kernel_us": {"median": det["lookup_us"][0], "p99": det["lookup_us"][1]},
              "predicted_build_seconds": build_s, "grid_poses": planned.n_poses,
              "computed_poses": planned.n_computed, "samples": samples, "seed": seed,
              "max_corners": det.get("max_corners"), "latency_probes": det.get("latency_probes")}
    if out:
        head = [f"{name}: planned by `wrenchtab plan` ({samples} random poses, seed {seed})",
                f"predicted relative K error: median {best.median:.2e}, p95 {best.p95:.2e}, max {best.max:.2e}",
                f"memory {best.memory_bytes / 2 ** 20:.1f} MiB ({best.dtype}), {best.corners} interpolation corners, "
                f"lookup kernel {det['lookup_us'][0]:.1f} us median / {det['lookup_us'][1]:.1f} us p99",
                f"build: {planned.n_computed:,} of {planned.n_poses:,} poses computed, about {build_s / 60:.0f} min",
                ""]
        from pathlib import Path
        Path(out).write_text(P.to_toml(d, head))
        report["out"] = out
    if as_json:
        click.echo(json.dumps(report, indent=2))
        return
    for g, v in best.describe().items():
        click.echo(f"  {g:<13} {v}")
    click.echo(f"  predicted K error median / p95 / max: {best.median:.2e} / {best.p95:.2e} / {best.max:.2e}")
    click.echo(f"  memory {best.memory_bytes / 2 ** 20:.1f} MiB as {best.dtype}, {best.corners} corners, lookup kernel "
               f"{det['lookup_us'][0]:.1f} us median / {det['lookup_us'][1]:.1f} us p99 (Table.decouple adds its "
               "Python call)")
    click.echo(f"  build: {planned.n_computed:,} of {planned.n_poses:,} poses computed, about {build_s / 60:.1f} min")
    if out:
        click.echo(f"wrote {out}; build it with `wrenchtab build --spec {out}`")


@main.command()
@click.argument("path", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
@click.option("--no-verify", is_flag=True, help="Skip the checksum (faster on big files).")
def info(path, as_json, no_verify):
    """What a table file holds: axes, size, completeness, checksum and how it was built."""
    from wrenchtab.tables.tablefile import describe_file
    d = describe_file(path, verify=not no_verify)
    if as_json:
        click.echo(json.dumps(d, indent=2))
        return
    click.echo(f"{d['path']}: {d['format']} v{d['format_version']}, table {d['name']!r}, "
               f"complete, checksum {d['checksum']}")
    click.echo(f"  built {d['created']} by wrenchtab {d['wrenchtab_version']}; mover "
               f"{d['description']['mover']['name']}, stator {d['description']['stator']['name']}, "
               f"field {d['description']['model']['field']}, quadrature "
               f"{d['description']['model']['quadrature_order']}")
    for name, a in d["axes"].items():
        click.echo(f"  {name:<5} {a['size']:>3} values {a['min']:.6g} .. {a['max']:.6g} {a['units']}")
    click.echo(f"  K {d['shape']} {d['dtype']}: {d['n_poses']:,} poses, {d['size_bytes'] / 2**20:.1f} MiB "
               f"(file {d['file_bytes'] / 2**20:.1f} MiB)")
    if d.get("kind") == "coil":
        click.echo(f"  {d['n_invalid']:,} nodes physically impossible (the coil's face reaches into a magnet), "
                   "marked 0 in 'valid'")
    else:
        click.echo(f"  {d['n_invalid']:,} poses physically impossible (a magnet below the coil top), marked "
                   "0 in 'valid'")
    if d.get("copied_poses"):
        c = d["copied_poses"]
        click.echo(f"  {d['computed_poses']:,} poses computed; copied by exact symmetry: {c['yaw_period']:,} "
                   f"(yaw = one period), {c['mirror_x_y']:,} (x <-> y mirror)")


@main.command()
@click.argument("path", type=click.Path(dir_okay=False))
@click.option("--pose", required=True, metavar="x,y,z,roll,pitch,yaw",
              help="Mover pose: x, y, z (m) and roll, pitch, yaw (rad), or with units: 0,0,20mm,1deg,0,0.")
@_units_opt
@click.option("--wrench", "wrench_", default=None, metavar="Fx,Fy,...",
              help="Desired wrench (N, N m) on the controlled rows (or all six): also print the currents.")
@click.option("--clamp", is_flag=True, help="Clamp x, y, z, roll, pitch into the table instead of failing.")
@_positions_opt
@click.option("--json", "as_json", is_flag=True, help="Print JSON (SI units).")
def decouple(path, pose, units, wrench_, clamp, coil_positions, as_json):
    """Active coils, K and K+ at a pose from a table file (and the currents for a wrench).

    One line per K column: its slot, its stator coil (-1: an empty slot of a coil table), the
    column of K (N/A, N m/A), the matching row of K+ (A/N, A/(N m)) and, with --wrench, its current.
    """
    from wrenchtab.runtime.table import load
    p = U.pose(pose, U.Units.parse(units))
    tbl = load(path)
    if coil_positions:
        tbl.set_coil_positions(coil_positions)
    d = tbl.decouple(p, clamp=clamp)
    out = {"pose": p, "coils": d.coils.tolist(), "rows": list(d.rows), "K": d.K.tolist(),
           "K_pinv": d.K_pinv.tolist(), "clamped": bool(d.clamped)}
    if wrench_ is not None:
        w = _floats(wrench_, sorted({len(d.rows), 6}), "--wrench")
        out["wrench"] = w
        out["currents_A"] = d.currents(w).tolist()
    if as_json:
        click.echo(json.dumps(out))
        return
    names = ("Fx N/A", "Fy N/A", "Fz N/A", "Tx Nm/A", "Ty Nm/A", "Tz Nm/A")
    pnames = [f"K+ {r}" for r in d.rows]
    if d.clamped:
        click.echo("the pose was clamped into the table (--clamp)")
    click.echo("K columns and K+ rows (K+ in A/N for force rows, A/(N m) for torque rows)")
    click.echo(f"{'slot':>4} {'coil':>5} " + " ".join(f"{n:>9}" for n in names) + " | "
               + " ".join(f"{n:>9}" for n in pnames) + ("  current A" if "currents_A" in out else ""))
    for m, c in enumerate(out["coils"]):
        cur = f"  {out['currents_A'][m]:>9.4f}" if "currents_A" in out else ""
        click.echo(f"{m:>4} {c:>5} " + " ".join(f"{v:>9.4f}" for v in d.K[:, m]) + " | "
                   + " ".join(f"{v:>9.4f}" for v in d.K_pinv[m]) + cur)


@main.command()
@click.argument("path", type=click.Path(dir_okay=False))
@click.option("--target", default="c", show_default=True, type=click.Choice(["c"]),
              help="What to export for: c = binary table + C99 decoupler (wrenchtab.h/.c).")
@click.option("--out", "out_dir", default=None, type=click.Path(file_okay=False), metavar="DIR",
              help="Output directory.  [default: PATH without .h5, plus _c]")
@click.option("--dtype", default=None, type=click.Choice(["float64", "float32"]),
              help="Type of the K values in the binary.  [default: the table's]")
@click.option("--embed", is_flag=True, help="Also write the table as a C array (wrenchtab_table_data.h) "
              "for targets without a file system.")
@click.option("--check", "check_n", default=0, type=click.IntRange(min=0), metavar="N",
              help="Compile the exported code (with $CC, default gcc) and compare it with the Python "
              "runtime on N random poses; exit 1 if they differ.")
@click.option("--force", is_flag=True, help="Overwrite files in DIR that an earlier export did not write.")
@click.option("--json", "as_json", is_flag=True, help="Print what was written as JSON.")
def export(path, target, out_dir, dtype, embed, check_n, force, as_json):
    """Compile a table for a real-time controller: binary table, C decoupler, example, Makefile.

    The C code (C99, libc + libm, no allocation after wt_load, reentrant) implements the same
    four steps as `wrenchtab decouple`; `make` in the output directory builds and runs a demo.
    """
    import os
    from pathlib import Path

    from wrenchtab.export.c_export import check_export, export_c
    from wrenchtab.runtime.table import load
    tbl = load(path)
    out_dir = out_dir or str(Path(path).with_suffix("")) + "_c"
    res = export_c(path, out_dir, dtype=dtype, embed=embed, table=tbl, force=force)
    if check_n:
        res["check"] = check_export(tbl, out_dir, n=check_n, cc=os.environ.get("CC", "gcc"), dtype=res["dtype"])
    if as_json:
        click.echo(json.dumps(res, indent=2))
    else:
        click.echo(f"wrote {out_dir}: {', '.join(Path(f).name for f in res['files'])} "
                   f"(table {res['binary_bytes'] / 2**20:.1f} MiB, K as {res['dtype']})")
        if check_n:
            c = res["check"]
            click.echo(f"check on {c['poses']} valid and {c['refused_poses']} refused poses (with and without "
                       f"clamping): {'OK' if c['ok'] else 'MISMATCH'} - status mismatches {c['status_mismatch']}, "
                       f"clamp mismatches {c['clamp_mismatch']}, coil mismatches {c['coil_mismatch']}, max rel. "
                       f"difference K {c['K_rel_max']:.1e}, K+ {c['K_pinv_rel_max']:.1e}")
            if "fleet_cases" in c:
                click.echo(f"fleet path on {c['fleet_cases']} pairs of movers side by side ({c['fleet_joint']} sharing "
                           f"coils, {c['fleet_refused']} refused): {c['fleet_mismatch']} not bit-identical")
    if check_n and not res["check"]["ok"]:
        sys.exit(1)


def _fmt_stats(d, scale=1.0, fmt="{:.2e}"):
    return " / ".join(fmt.format(d[k] * scale) for k in ("median", "p95", "max"))


@main.command()
@click.argument("path", type=click.Path(dir_okay=False))
@click.option("--samples", default=1000, show_default=True, type=click.IntRange(min=1),
              help="Random poses over the workspace.")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0), help="Seed of the pose sample.")
@click.option("--region", default=None, metavar="AXIS=LO:HI,...",
              help="Narrow the sampled workspace, e.g. x=-0.1:0.1,z=20mm:25mm,roll=-1deg:1deg (bare numbers in "
                   "--units, SI by default); gap=LO:HI draws the height from the clearance of the mover's lowest "
                   "magnet point.")
@_units_opt
@click.option("--plots", "plots", default=None, type=click.Path(file_okay=False), metavar="DIR",
              help="Write PNG maps over x-y and an error histogram into DIR.")
@click.option("--at", "at", default=None, metavar="z,roll,pitch,yaw",
              help="Where the x-y maps are cut: z (m) and angles (rad), or with units (20mm,0.5deg,0,5deg).  "
                   "[default: the middle of a grid cell on every axis, near mid z, level, yaw 0]")
@click.option("--current-limit", default=9.0, show_default=True, type=float, metavar="A",
              help="Coil current limit (A) the hover currents are counted and contoured against "
                   "(9 A: the seeds' amplifiers; the MagFloor's coils take 10 A).")
@click.option("--max-error", default=None, type=float, metavar="E",
              help="Exit with status 1 when the maximum K relative error exceeds E (for CI gates).")
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
@click.option("--quiet", "-q", is_flag=True, help="No progress bar.")
def verify(path, samples, seed, region, units, plots, at, current_limit, max_error, as_json, quiet):
    """How good a table is, and where: its K against the direct model over the workspace.

    Reports the relative error of K per row and overall (median / p95 / max), the decoupling
    error ||K_direct K+ - I||, the condition number of K on the controlled rows and the
    minimum-norm hover currents against the coil current limit.
    """
    from wrenchtab.analysis import verify as V
    from wrenchtab.runtime.table import load
    if max_error is not None and not max_error > 0:
        raise click.BadParameter(f"--max-error = {max_error}; expected a number > 0")
    if not (math.isfinite(current_limit) and current_limit > 0):
        raise click.BadParameter(f"--current-limit = {current_limit}; expected a current > 0 (A)")
    tbl = load(path)
    u = U.Units.parse(units)
    box = V.parse_region(U.region(region, u), tbl)
    ws = V.workspace(tbl)
    if at is not None:
        vals = U.values(at, ("length", "angle", "angle", "angle"), u, "--at", ("z", "roll", "pitch", "yaw"))
        at_d = dict(zip(("z", "roll", "pitch", "yaw"), vals))
        for k in ("z", "roll", "pitch"):
            lo, hi = ws[k]
            if not lo - 1e-12 <= at_d[k] <= hi + 1e-12:
                span = (f"[{lo:.6g}, {hi:.6g}] m" if k == "z" else
                        f"[{lo:.6g}, {hi:.6g}] rad ([{math.degrees(lo):.4g}, {math.degrees(hi):.4g}] deg)")
                raise click.BadParameter(f"--at {k} = {at_d[k]:.6g} {'m' if k == 'z' else 'rad'} is outside the "
                                         f"table's workspace {span}", param_hint="--at")
    else:
        at_d = V.default_cut(tbl)
    poses, m, box = V.evaluate(tbl, samples, seed, box, not quiet)
    rep = V.summarize(tbl, poses, m, box, seed, limit=current_limit)
    if plots:
        rep["plots"] = V.write_plots(tbl, plots, at_d, m["error"], limit=current_limit)
    failed = max_error is not None and rep["K_relative_error"]["overall"]["max"] > max_error
    rep["max_error_threshold"] = max_error
    rep["passed"] = not failed
    if as_json:
        click.echo(json.dumps(rep, indent=2))
    else:
        e = rep["K_relative_error"]
        click.echo(f"{rep['table']}: {rep['samples']} random poses (seed {seed}) over the workspace of "
                   f"{rep['mover']}; median / p95 / max")
        click.echo(f"  K relative error, overall     {_fmt_stats(e['overall'])}")
        for r, st in e["rows"].items():
            click.echo(f"    row {r:<3}                   {_fmt_stats(st)}")
        click.echo("  decoupling error K K+ - I, 2-norm of each block (a wanted force or torque -> the wrong one):")
        for name, b in rep["decoupling_error_blocks"].items():
            click.echo(f"    {name.replace('_', ' '):<22}    {_fmt_stats(b)} {b['units']}")
        click.echo(f"  condition number of K         {_fmt_stats(rep['condition_number'], fmt='{:.1f}')}")
        h = rep["hover"]
        click.echo(f"  hover max |i| (A)             {_fmt_stats(h['max_abs_current_A'], fmt='{:.2f}')}"
                   f"  ({100 * h['fraction_over_limit']:.1f} % of poses over {h['current_limit_A']:g} A)")
        click.echo(f"  hover total I^2 (A^2)         {_fmt_stats(h['total_I2_A2'], fmt='{:.1f}')}")
        we = h["wrench_error"]
        click.echo(f"  hover wrench error: force (N) {_fmt_stats(we['force_N'], fmt='{:.3f}')}, torque (N m) "
                   f"{_fmt_stats(we['torque_Nm'], fmt='{:.4f}')} (weight {h['wrench'][2]:.2f} N)")
        for key, what in (("near_invalid_nodes", "next to invalid grid nodes"),
                          ("faces_above_bottom_plane", "a coil face above the magnets' bottom plane"),
                          ("other_poses", "the other poses")):
            sub = rep[key]
            if sub["samples"] and sub["samples"] < rep["samples"]:
                click.echo(f"  {what}: {sub['samples']} samples, K error {_fmt_stats(sub['K_relative_error'])}")
        out = rep["outside_the_reference"]
        if out["samples"]:
            click.echo(f"  not in the statistics: {out['samples']} sampled poses with a coil within the reference "
                       "model's smallest served gap of the magnets (sample by clearance: --region gap=LO:HI)")
        for f in rep.get("plots", []):
            click.echo(f"  wrote {f}")
        if failed:
            click.echo(f"FAILED: max K relative error {e['overall']['max']:.3e} > --max-error {max_error}", err=True)
    if failed:
        sys.exit(1)


def _params(items, units):
    """--param NAME=VALUE items -> {name: SI value}; every experiment parameter is a length."""
    out = {}
    for item in items:
        key, sep, val = item.partition("=")
        if not sep or not key.strip():
            raise click.BadParameter(f"--param {item!r}; expected NAME=VALUE, e.g. z=26.35mm", param_hint="--param")
        out[key.strip()] = U.quantity(val, "length", units, f"--param {key.strip()}")
    return out


def _fail_coils(items):
    """--fail-coil IDX@T values -> [(coil, seconds)]."""
    out = []
    for text in items:
        idx, sep, when = str(text).partition("@")
        try:
            coil = int(idx)
            t = float(when.strip().removesuffix("s")) if sep else None
        except ValueError:
            coil = t = None
        if t is None or coil is None:
            raise click.BadParameter(f"{text!r}; expected IDX@T: a stator coil index and the time in s it fails, "
                                     "e.g. 16@0.5", param_hint="--fail-coil")
        out.append((coil, t))
    return out


@main.command()
@click.option("--mover", default=None, metavar="NAME|FILE",
              help="Mover preset or a TOML/JSON file.  [default: the experiment's; needed with --trajectory]")
@click.option("--table", "table_path", default=None, type=click.Path(dir_okay=False), metavar="PATH",
              help="The lookup table under test (required unless --exact).")
@click.option("--experiment", default=None, metavar="NAME",
              help="paper-single-translation, paper-single-rollpitch, paper-four-translation, paper-four-rollpitch, "
              "paper-four-yaw, thesis-step-x, thesis-ramp-x, thesis-yaw, calibration-four, calibration-magfloor; "
              "several Halbach movers: fleet-pass, fleet-swap, fleet-four.")
@click.option("--trajectory", "trajectories", multiple=True, type=click.Path(dir_okay=False), metavar="FILE.csv",
              help="Fly a user trajectory instead: CSV with t_s, x_mm|x_m, y_*, z_* [, roll_deg|roll_rad, pitch_*, yaw_*]. "
              "Repeat it, one per mover, to fly several Halbach movers with a coil table.")
@click.option("--fleet-allocation", default="joint", show_default=True,
              type=click.Choice(["joint", "separate", "exclusive"]),
              help="Several movers: one joint minimum-norm problem where their coils meet, each mover alone with "
              "shared coils summing the requests, or each shared coil given to the nearer mover.")
@click.option("--interaction", default=None, type=click.Path(dir_okay=False, exists=True), metavar="PATH",
              help="Several movers: the mover-mover interaction table (build-interaction), fed forward by the "
              "controller and used by the plant.  [default: none; the plant then uses the exact fields every 20 ms]")
@click.option("--clearance-mm", default=None, type=float, metavar="MM",
              help="Several movers: the experiment's closest edge-to-edge clearance.  [default: 50]")
@click.option("--param", "params", multiple=True, metavar="NAME=VALUE",
              help="Experiment parameter (a length), e.g. z=0.03635 or z=36.35mm (paper-single-translation), "
                   "stroke=150mm.")
@_units_opt
@click.option("--duration", default=None, type=float, metavar="S", help="Simulated time (s).  [default: the trajectory's]")
@click.option("--exact", is_flag=True, help="Exact decoupling: the direct model at the measured pose instead of the table.")
@click.option("--allocation", default="pinv", show_default=True, type=click.Choice(["pinv", "recalc", "optimal"]),
              help="Current allocation under the current limit.")
@click.option("--current-limit", default=None, type=float, metavar="A",
              help="The controller's current limit (A).  [default: the experiment's, 9 A]")
@click.option("--amplifier-limit", default=None, type=float, metavar="A",
              help="The amplifiers' current limit (A).  [default: 9 A paper, 10 A thesis]")
@click.option("--amplifier-bandwidth-hz", default=None, type=float, metavar="HZ",
              help="Small-signal bandwidth of the amplifiers' first-order lag.  [default: 756 Hz, thesis 3.3.2]")
@click.option("--amplifier-voltage", default=None, type=float, metavar="V",
              help="The amplifiers' output voltage saturation; 0 for a pure lag.  [default: 73 V, thesis 3.3.1]")
@click.option("--gains", default="design", show_default=True, metavar="design|paper|thesis|FILE",
              help="design: from mass and inertia at --bandwidth-hz; paper: Table 2; thesis: Table 4.1; or a "
              "JSON/TOML file with kp, ki, kd (6 values each: N/m, N m/rad; N/(m s), N m/(rad s); N s/m, N m s/rad).")
@click.option("--bandwidth-hz", default=6.0, show_default=True, type=float,
              help="Natural frequency (Hz) of each axis' PD pair for the designed gains.")
@click.option("--damping-ratio", default=0.8, show_default=True, type=float, help="Damping ratio of the designed gains.")
@click.option("--delay-ms", default=None, type=float, metavar="MS",
              help="Measurement delay (ms).  [default: 0 paper, 7 thesis]")
@click.option("--sample-rate-hz", default=None, type=float, metavar="HZ",
              help="Sensor sample rate (Hz), held between samples; the thesis' lasers report at 500.  "
              "[default: 1000, every control period]")
@click.option("--noise", default=None, metavar="none|PRESET|sx,...",
              help="Measurement noise: none, proto64-lasers, proto64-cameras, magfloor-cameras (thesis Table 5.3), or "
              "6 standard deviations in m and rad.  [default: none paper, magfloor-cameras thesis]")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0), help="Seed of the measurement noise.")
@click.option("--damping", default=None, metavar="cx,cy,cz,croll,cpitch,cyaw",
              help="Linear damping (N s/m x3, N m s/rad x3) for the cover sheet's eddy currents.  "
              "[default: none paper; thesis: the MagFloor sheet, 70,70,140.3,1.11,1.11,1.14]")
@click.option("--substeps", default=2, show_default=True, type=click.IntRange(min=1),
              help="RK4 steps per 1 ms control period.")
@click.option("--plant-tolerances", default=None, metavar="PRESET|FILE.json",
              help="Fly a machine as built: the plant's magnets, coil positions and gains drawn from tolerances "
                   "(typical, thesis-coil-heights, typical+thesis, or a JSON file of remanence, magnet_offset, coil_xy, "
                   "coil_z, coil_z_uniform, coil_gain in SI); the controller keeps the nominal table.")
@click.option("--tolerance-seed", default=0, show_default=True, type=click.IntRange(min=0),
              help="Seed of the machine drawn by --plant-tolerances.")
@click.option("--calibration", default=None, type=click.Path(file_okay=False, exists=True), metavar="DIR",
              help="What the controller knows of the machine: the mover.toml and stator.toml that wrenchtab calibrate "
                   "wrote into DIR (the --table must be built from that mover: calibrate --table-spec; its coil "
                   "positions and gains are applied). The plant stays the nominal mover, or --plant-tolerances'.")
@click.option("--fail-coil", "fail_coils", multiple=True, metavar="IDX@T",
              help="Stator coil IDX fails (carries no current) from T seconds on, e.g. 16@0.5; repeat for more.  "
                   "The controller drops it from the allocation at once (Table.set_disabled_coils).")
@click.option("--fault-unaware", is_flag=True,
              help="With --fail-coil: the controller is not told and keeps allocating current to the failed coil.")
@click.option("--strict-range", is_flag=True,
              help="A measured pose outside the table loses the mover (default: clamp it into the table and count).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON (SI units).")
@click.option("--plots", default=None, type=click.Path(file_okay=False), metavar="DIR",
              help="Write PNG plots (reference vs actual, errors, coil currents) into DIR.")
@click.option("--log", "log_path", default=None, type=click.Path(dir_okay=False), metavar="FILE.csv",
              help="Write the per-cycle log as CSV.")
@click.option("--quiet", "-q", is_flag=True, help="No progress bar.")
def simulate(mover, table_path, experiment, trajectories, fleet_allocation, interaction, clearance_mm, params, units,
             duration, exact, allocation, current_limit,
             amplifier_limit, amplifier_bandwidth_hz, amplifier_voltage, gains, bandwidth_hz, damping_ratio, delay_ms, sample_rate_hz, noise, seed, damping, substeps,
             plant_tolerances, tolerance_seed, calibration, fail_coils, fault_unaware, strict_range, as_json, plots, log_path,
             quiet):
    """Fly an experiment in closed loop: 1 kHz PIDs, the table's decoupling, the exact physics as plant.

    Reports per-axis RMS and max tracking error, coil current peak and RMS, saturation and whether
    (and when, and why) the mover was lost. Exit status 1 when it was lost.
    """
    from wrenchtab.sim import Amplifier, get_experiment, simulate as _simulate
    from wrenchtab.sim.fleet import FLEET_EXPERIMENTS
    if experiment in FLEET_EXPERIMENTS or len(trajectories) > 1:
        return _simulate_fleet(experiment, table_path, trajectories, fleet_allocation, allocation, interaction,
                               clearance_mm, duration, current_limit, noise, seed, substeps, as_json, plots, quiet)
    trajectory = trajectories[0] if trajectories else None
    if (experiment is None) == (trajectory is None):
        raise click.UsageError("give --experiment NAME or --trajectory FILE.csv (one of them)")
    if experiment is not None and params and not get_experiment(experiment).params:
        raise click.BadParameter(f"experiment {experiment!r} takes no parameters; leave out --param",
                                 param_hint="--param")
    if trajectory is not None and mover is None:
        raise click.UsageError("--trajectory needs --mover (the mover that flies it)")
    if table_path is None and not exact:
        raise click.UsageError("give --table PATH (a table of the mover, e.g. tables/four_disc.h5), or --exact to "
                               "decouple with the direct model instead of a table")
    amp = None
    amp_kw = {k: v for k, v in (("bandwidth", amplifier_bandwidth_hz), ("voltage", amplifier_voltage)) if v is not None}
    if amp_kw.get("voltage") == 0:
        amp_kw["voltage"] = None
    if amplifier_limit is not None or amp_kw:
        lim = amplifier_limit if amplifier_limit is not None else (
            get_experiment(experiment).amplifier_limit if experiment is not None else 9.0)
        amp = Amplifier(lim, **amp_kw)
    noise_v = noise
    if noise is not None and "," in noise:
        noise_v = _floats(noise, 6, "--noise")
    res = _simulate(experiment, table_path, trajectory=trajectory, mover=mover,
                    decoupling="exact" if exact else "table", allocation=allocation, current_limit=current_limit,
                    amplifier=amp,
                    duration=duration, params=_params(params, U.Units.parse(units)) or None, gains=None if gains == "design" else gains,
                    natural_frequency=bandwidth_hz, damping_ratio=damping_ratio,
                    delay=None if delay_ms is None else delay_ms * 1e-3, sample_rate=sample_rate_hz, noise=noise_v,
                    seed=seed, damping=None if damping is None else _floats(damping, 6, "--damping"), substeps=substeps,
                    table_edge="lose" if strict_range else "clamp", faults=_fail_coils(fail_coils),
                    fault_aware=not fault_unaware, plant_tolerances=plant_tolerances,
                    tolerance_seed=tolerance_seed, calibration=calibration, progress=not quiet)
    s = res.summary
    if log_path:
        s["log"] = res.write_csv(log_path)
    if plots:
        s["plots"] = res.write_plots(plots)
    if as_json:
        click.echo(json.dumps(s, indent=2))
    else:
        click.echo(f"{s['experiment']}: {s['mover']} on {s['stator']}, "
                   + ("exact decoupling" if exact else f"table {s['table']}")
                   + f", {s['allocation']} at {s['controller_current_limit_A']:g} A; {s['simulated_s']:.3f} s simulated "
                   f"in {s['wall_time_s']:.1f} s (RK4, h = {s['integrator']['step_s'] * 1e3:g} ms)")
        click.echo("  tracking error      RMS        max")
        for a, e in s["tracking_error"].items():
            k, u = (1e3, "mm") if e["units"] == "m" else (180 / 3.141592653589793, "deg")
            click.echo(f"    {a:<6}      {e['rms'] * k:>9.4f}  {e['max'] * k:>9.4f} {u}")
        c, sat = s["currents"], s["saturation"]
        click.echo(f"  coil current: peak {c['peak_A']:.2f} A, RMS {c['rms_A']:.2f} A; saturated cycles "
                   f"{sat['cycles']} in {sat['events']} events; clamped to the table {s['table_edge']['clamped_cycles']}; "
                   f"active array changes {s['active_array_changes']}")
        for f in s["faults"]:
            click.echo(f"  coil {f['coil']} failed at t = {f['time_s']:g} s; the controller "
                       + ("dropped it from the allocation" if s["fault_aware"] else "was not told"))
        click.echo(f"  lost at t = {s['lost']['time_s']:.4f} s: {s['lost']['reason']}" if s["lost"] else "  not lost")
        for f in ([s["log"]] if log_path else []) + s.get("plots", []):
            click.echo(f"  wrote {f}")
    if s["lost"]:
        sys.exit(1)


def _simulate_fleet(experiment, table_path, trajectories, fleet_allocation, method, interaction, clearance_mm, duration,
                    current_limit, noise, seed, substeps, as_json, plots, quiet):
    from wrenchtab.sim.fleet import simulate_fleet
    if table_path is None:
        raise click.UsageError("several movers need --table PATH (a coil table of the mover, e.g. tables/halbach.h5)")
    if experiment is not None and trajectories:
        raise click.UsageError("give --experiment NAME or --trajectory FILE.csv (one per mover), not both")
    res = simulate_fleet(experiment, table_path, allocation=fleet_allocation, method=method, interaction=interaction,
                         clearance=None if clearance_mm is None else clearance_mm * 1e-3,
                         trajectories=list(trajectories) or None, duration=duration,
                         noise="magfloor-cameras" if noise is None else noise, seed=seed, substeps=substeps,
                         current_limit=9.0 if current_limit is None else current_limit, progress=not quiet)
    s = res.summary
    if plots:
        s["plots"] = [str(p) for p in res.write_plots(plots)]
    if as_json:
        click.echo(json.dumps(s, indent=2))
    else:
        click.echo(f"{s['experiment']}: {s['n_movers']} {s['mover']} movers on {s['stator']}, {s['allocation']} "
                   f"allocation ({s['method']} at {s['controller_current_limit_A']:g} A); {s['simulated_s']:.3f} s "
                   f"simulated in {s['wall_time_s']:.1f} s; peak current {s['peak_current_A']:.2f} A")
        for k, m in enumerate(s["movers"]):
            e = m["tracking_error"]
            click.echo(f"  mover {k}: max error x {e['x']['max'] * 1e3:.3f} y {e['y']['max'] * 1e3:.3f} "
                       f"z {e['z']['max'] * 1e3:.3f} mm, yaw {math.degrees(e['yaw']['max']):.3f} deg; peak "
                       f"{m['peak_current_A']:.2f} A; saturated {100 * m['saturated_fraction']:.1f} % of cycles")
        click.echo(f"  lost at t = {s['lost']['time_s']:.4f} s (mover {s['lost']['mover']}): {s['lost']['reason']}"
                   if s["lost"] else "  no mover lost")
    if s["lost"]:
        sys.exit(1)


@main.command()
@click.option("--mover", required=True, metavar="NAME|FILE",
              help="The description the fit starts from: a mover preset or a TOML/JSON file.")
@_stator_opt
@click.option("--flight-log", "flight_logs", multiple=True, type=click.Path(dir_okay=False), metavar="LOG.csv",
              help="A flight log: t_s, meas_x_m .. meas_yaw_rad and i<coil>_A columns (simulate --log writes one). "
                   "Repeat for more.")
@click.option("--load-cell", "load_cells", multiple=True, type=click.Path(dir_okay=False), metavar="REC.csv",
              help="Load-cell records, one driven coil per row, with the columns x_m, y_m, z_m, roll_rad, pitch_rad, "
                   "yaw_rad, coil, current_A, Fx_N, Fy_N, Fz_N, Tx_Nm, Ty_Nm, Tz_Nm (the wrench the coil's current adds, "
                   "about the mover origin, system frame). Repeat for more.")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False), metavar="DIR",
              help="Where mover.toml, stator.toml and report.json are written.")
@click.option("--fit", "groups", default=None, metavar="GROUPS",
              help="Parameter groups to fit, comma-separated: remanence, magnet-offset, coil-position, coil-height "
                   "(z only), coil-gain, temperature-coefficient (needs a temperature_K column), damping (flight "
                   "logs: the eddy-current damping the moving mover feels), floor-height (a smooth floor-height "
                   "surface in place of one height per coil), magnet-tilt (each magnet's magnetisation direction). "
                   "Coil parameters are fitted for the coils "
                   "the records drive. Default: remanence, magnet-offset, coil-position, coil-gain, and damping when "
                   "there are flight logs.")
@click.option("--floor-grid", default="3,3", show_default=True, metavar="NX,NY",
              help="Grid lines of the floor-height surface (--fit floor-height) over the driven coils, when the "
                   "stator has no floor_heights grid of its own.")
@click.option("--smoothing-ms", default=100.0, show_default=True, type=click.FloatRange(min=0, min_open=True),
              help="Savitzky-Golay window of the flight logs' pose and currents.")
@click.option("--stride-ms", default=50.0, show_default=True, type=click.FloatRange(min=0, min_open=True),
              help="One flight-log record every this many ms.")
@click.option("--table-spec", default=None, metavar="NAME|FILE",
              help="Also rebuild this table spec (a shipped name such as four_disc, or a file) from the calibrated "
                   "mover: DIR/table.toml and DIR/table.h5.")
@click.option("--jobs", "-j", default=1, show_default=True, type=click.IntRange(min=1),
              help="Parallel workers of the table rebuild.")
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON (SI units).")
@click.option("--quiet", "-q", is_flag=True, help="No progress messages.")
def calibrate(mover, stator, flight_logs, load_cells, out_dir, groups, floor_grid, smoothing_ms, stride_ms, table_spec,
              jobs, as_json, quiet):
    """Fit the mover and stator description to flight logs and/or load-cell records.

    Estimates per-magnet remanence and offset and per-coil position (or height) and gain by least
    squares on the wrench balance, reports what the records identify (Jacobian rank, condition,
    standard errors) and refuses what they cannot. Writes DIR/mover.toml and DIR/stator.toml
    (usable as --mover / --stator anywhere) and DIR/report.json.
    """
    from wrenchtab.calibrate import calibrate as _calibrate, combine, parse_groups, read_flight_log, read_load_cell
    from wrenchtab.physics.presets import get_mover, get_stator
    if not flight_logs and not load_cells:
        raise click.UsageError("give at least one --flight-log LOG.csv or --load-cell REC.csv")
    groups = None if groups is None else parse_groups(groups)
    try:
        grid = tuple(int(v) for v in floor_grid.split(","))
        if len(grid) != 2 or min(grid) < 1:
            raise ValueError
    except ValueError:
        raise click.BadParameter(f"{floor_grid!r}; expected two counts of grid lines >= 1, e.g. 3,3",
                                 param_hint="--floor-grid") from None
    mv, st = get_mover(mover), get_stator(stator)
    say = (lambda m: None) if quiet else (lambda m: click.echo(m, err=True))
    parts = [read_load_cell(f, st) for f in load_cells]
    parts += [read_flight_log(f, mv, st, smoothing=smoothing_ms * 1e-3, stride=stride_ms * 1e-3) for f in flight_logs]
    obs = combine(parts)
    say(f"{len(obs)} records from {len(load_cells) + len(flight_logs)} file(s), {obs.used_coils.size} coils driven")
    cal = _calibrate(mv, st, obs, groups, progress=say, floor_grid=grid)
    files = cal.write(out_dir)
    if table_spec is not None:
        from wrenchtab.calibrate.rebuild import rebuild_table
        files.update(rebuild_table(table_spec, files["mover"], out_dir, jobs=jobs, progress=not quiet))
    cal.report["files"] = files
    Path(files["report"]).write_text(json.dumps(cal.report, indent=2))
    r = cal.report
    if as_json:
        click.echo(json.dumps(r, indent=2))
        return
    idf = r["identifiability"]
    click.echo(f"fitted {r['n_free']} parameters ({', '.join(r['groups'])}) to {r['records']['records']} records; "
               f"Jacobian rank {idf['rank']}, condition {idf['condition_number']:.3g}")
    click.echo("  residual rms     before      after")
    for row in r["residual_rms_before"]:
        u = "N" if row.startswith("F") else "N m"
        click.echo(f"    {row:<4}     {r['residual_rms_before'][row]:>9.4g}  {r['residual_rms_after'][row]:>9.4g} {u}")
    if r["not_fitted"]:
        names = ", ".join(q["name"] for q in r["not_fitted"][:6]) + (" ..." if len(r["not_fitted"]) > 6 else "")
        click.echo(f"  not fitted (the records do not determine them; held at their starting values): {names}")
    for grp in r["groups"]:
        ps = [p for p in r["parameters"] if p["group"] == grp]
        if not ps:
            continue
        big = max(ps, key=lambda p: abs(p["value"]))
        k, u = {"m": (1e3, "mm"), "1/K": (100.0, "%/K"), "N s/m": (1.0, "N s/m"),
                "N m s/rad": (1.0, "N m s/rad")}.get(big["units"], (100.0, "%"))
        click.echo(f"  {grp}: {len(ps)} parameters, largest {big['name']} = {big['value'] * k:+.3f} "
                   f"+- {big['std_error'] * k:.3f} {u}")
    for f in files.values():
        click.echo(f"  wrote {f}")


@main.command()
@click.option("--mover", required=True, metavar="NAME|FILE", help="Mover preset or a TOML/JSON file.")
@click.option("--stator", default=None, metavar="NAME|FILE",
              help="Stator preset or file.  [default: the table's, else proto64]")
@click.option("--table", "table_path", default=None, type=click.Path(exists=True, dir_okay=False), metavar="PATH",
              help="The controller's table: its active coils and its K+ (default: the model's own K+).")
@click.option("--pose", required=True, metavar="x,y,z,roll,pitch,yaw",
              help="Operating point: x, y, z (m), roll, pitch, yaw (rad), or with units (0,0,19.2mm,0,0,10deg).")
@_units_opt
@click.option("--delay-ms", default=0.0, show_default=True, type=float, metavar="MS",
              help="Measurement delay, as a Pade approximant per axis.")
@click.option("--pade-order", default=2, show_default=True, type=click.IntRange(1, 2), help="Order of the Pade delay.")
@click.option("--amplifier-bandwidth-hz", default=756.0, show_default=True, type=float, metavar="HZ",
              help="Small-signal bandwidth of the amplifiers' lag.")
@click.option("--damping", default=None, metavar="cx,cy,cz,croll,cpitch,cyaw",
              help="Linear damping (N s/m x3, N m s/rad x3).  [default: none]")
@_field_opt
@click.option("--stiffness-field", default="exact", show_default=True, type=click.Choice(["exact", "map", "nodes"]),
              help="Field model of the stiffness: exact (the direct model; about a minute for the Halbach mover) "
                   "or map (field maps: seconds, their height derivative within ~2e-3).")
@click.option("--json", "as_json", is_flag=True, help="Print the model as JSON (SI).")
@click.option("--mat", "mat_path", default=None, type=click.Path(dir_okay=False), metavar="FILE.mat",
              help="Write A, B, C, D, the stiffness, K, K+ and the decoupling gain to a MATLAB file.")
def linearize(mover, stator, table_path, pose, units, delay_ms, pade_order, amplifier_bandwidth_hz, damping, field,
              stiffness_field, as_json, mat_path):
    """The linear plant at a pose: magnetic stiffness dW/dpose at the hover currents and A, B, C, D
    (pose, rates, coil currents, the delay) with coil current commands as inputs.

    The stiffness is the wrench's derivative at constant currents, from the physics model. A
    controller that decouples at every measured pose moves the hover currents with the pose; that
    gain G = d(K+ w_hover)/dpose is reported too (K G = -S when the decoupling is exact).
    """
    import numpy as np

    from wrenchtab.physics.wrench_model import FieldModel
    from wrenchtab.sim import Amplifier
    from wrenchtab.sim.linear import AXES, linearize as _linearize
    p = U.pose(pose, U.Units.parse(units))
    lin = _linearize(mover, p, stator=stator, table=table_path, model=FieldModel(field),
                     amplifier=Amplifier(10.0, bandwidth=amplifier_bandwidth_hz), delay=delay_ms * 1e-3,
                     damping=None if damping is None else _floats(damping, 6, "--damping"), pade_order=pade_order,
                     stiffness_model=FieldModel(stiffness_field))
    d = lin.to_dict()
    if mat_path:
        from scipy.io import savemat
        savemat(mat_path, {k: np.asarray(d[k]) for k in ("A", "B", "C", "D", "stiffness", "K", "K_pinv",
                                                         "decoupling_gain", "mass_matrix", "pose", "coils",
                                                         "hover_currents_A")})
    if as_json:
        click.echo(json.dumps(d))
        return
    S = lin.stiffness
    click.echo(f"{lin.coils.size} active coils; hover currents |i| max {np.abs(lin.currents).max():.3f} A; "
               f"{lin.A.shape[0]} states (pose 6, rates 6, currents {lin.coils.size}, delay {lin.A.shape[0] - 12 - lin.coils.size})")
    click.echo("magnetic stiffness dW/dpose at constant currents (N/m, N/rad; N m/m, N m/rad):")
    click.echo("        " + " ".join(f"{a:>10}" for a in AXES))
    for r, name in enumerate(("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")):
        click.echo(f"  {name:<5} " + " ".join(f"{v:>10.4g}" for v in S[r]))
    ev = np.linalg.eigvals(lin.continuous_without_delay()[0])
    unstable = np.sort(ev.real[ev.real > 1e-9])[::-1]
    click.echo("open-loop unstable poles (1/s): " + (", ".join(f"{v:.3g}" for v in unstable) if unstable.size else "none"))
    resid = np.abs(lin.K @ lin.decoupling_gain + S).max() / max(np.abs(S).max(), 1e-300)
    click.echo(f"decoupling at the measured pose cancels the stiffness to {resid:.2e} (max |K G + S| / max |S|)")
    if mat_path:
        click.echo(f"wrote {mat_path}")


if __name__ == "__main__":
    main()
