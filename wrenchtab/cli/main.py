"""``wrenchtab`` command line. Commands parse, call the library, and print; no numerics here.

Machine-readable output (``--json``) is in SI units: m, rad, T, A, N, N m, kg.
"""
import json
import sys

import click

from ..errors import WrenchtabError


def _floats(text, n, what):
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise click.BadParameter(f"{what} = {text!r}; expected {n} comma-separated numbers") from None
    if len(vals) != n:
        raise click.BadParameter(f"{what} = {text!r} has {len(vals)} values; expected {n}")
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


@main.command()
@_mover_opt
@_stator_opt
@click.option("--json", "as_json", is_flag=True, help="Print JSON (SI units).")
def describe(mover, stator, as_json):
    """Describe a mover, a stator and the default field model."""
    from .. import describe as _describe
    d = _describe(mover, stator)
    if as_json:
        click.echo(json.dumps(d, indent=2))
        return
    m, s, mo = d["mover"], d["stator"], d["model"]
    click.echo(f"mover {m['name']}: {len(m['magnets'])} magnets, {m['mass_kg']} kg, "
               f"controlled rows {', '.join(m['controlled_rows'])}, yaw period "
               f"{'none' if m['yaw_period_rad'] is None else '%.4g rad' % m['yaw_period_rad']}")
    click.echo(f"stator {s['name']}: {s['n_columns']} x {s['n_rows']} coils at "
               f"{s['pitch_m'] * 1e3:g} mm pitch, active array {s['array_size']} x {s['array_size']}")
    c = s["coil"]
    click.echo(f"coil: {c['outer_width_m'] * 1e3:g} / {c['inner_width_m'] * 1e3:g} mm wide, corner radii "
               f"{c['inner_corner_radius_m'] * 1e3:g} / {c['outer_corner_radius_m'] * 1e3:g} mm, "
               f"{c['height_m'] * 1e3:g} mm high, {c['turns']} turns")
    click.echo(f"model: field {mo['field']}, quadrature {mo['quadrature_order']} (along, radial, height)")


@main.command()
@_mover_opt
@_stator_opt
@click.option("--pose", required=True, metavar="x,y,z,roll,pitch,yaw",
              help="Mover pose: x, y, z in m and roll, pitch, yaw in rad.")
@click.option("--coils", default=None, metavar="i,j,...",
              help="Stator coil indices (default: the active array for the pose).")
@click.option("--json", "as_json", is_flag=True, help="Print JSON (SI units).")
def wrench(mover, stator, pose, coils, as_json):
    """Direct wrench matrix K (6 x n): force (N/A) and torque (N m/A) per coil."""
    import numpy as np
    from ..wrench import WrenchModel
    p = _floats(pose, 6, "--pose")
    wm = WrenchModel(mover, stator)
    idx = (wm.stator.check_coils(np.array(_ints(coils, "--coils"))) if coils
           else wm.stator.active_coils(p[0], p[1]))
    K = wm.wrench_matrix(p, idx)
    if as_json:
        click.echo(json.dumps({"pose": p, "coils": idx.tolist(), "K": K.tolist()}))
        return
    rows = ("Fx N/A", "Fy N/A", "Fz N/A", "Tx Nm/A", "Ty Nm/A", "Tz Nm/A")
    click.echo("coil     " + " ".join(f"{i:>9d}" for i in idx))
    for name, row in zip(rows, K):
        click.echo(f"{name:<8} " + " ".join(f"{v:>9.4f}" for v in row))
