"""Units at the command line's edge: poses and ranges typed with units, converted to SI.

A value may carry its unit (``20mm``, ``5deg``, ``0.02m``, ``1.5e-3rad``); a bare number is in the
command's default units, SI unless ``--units LENGTH,ANGLE`` (e.g. ``--units mm,deg``) says
otherwise. The library below the CLI only ever sees SI (m, rad).
"""
import math
import re

import click

LENGTH = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "in": 0.0254}
ANGLE = {"rad": 1.0, "mrad": 1e-3, "deg": math.pi / 180, "°": math.pi / 180}
POSE_KINDS = ("length",) * 3 + ("angle",) * 3
POSE_NAMES = ("x", "y", "z", "roll", "pitch", "yaw")
_TOKEN = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?inf|nan)\s*([^\d\s.+-]\S*)?\s*$",
                    re.IGNORECASE)

UNITS_HELP = ("Units of bare numbers in poses and ranges: LENGTH,ANGLE with LENGTH one of m, cm, mm, um, in "
              "and ANGLE one of rad, mrad, deg (e.g. mm,deg).  A value may also carry its own unit "
              "(20mm, 5deg).  [default: m,rad]")


class Units:
    """The units of bare numbers: (length name, factor to m), (angle name, factor to rad)."""

    def __init__(self, length="m", angle="rad"):
        self.length, self.angle = length, angle

    @classmethod
    def parse(cls, text):
        if text is None:
            return cls()
        parts = [p.strip() for p in str(text).split(",")]
        if len(parts) != 2 or parts[0] not in LENGTH or parts[1] not in ANGLE:
            raise click.BadParameter(f"--units {text!r}; expected LENGTH,ANGLE with LENGTH one of "
                                     f"{', '.join(LENGTH)} and ANGLE one of {', '.join(ANGLE)} (e.g. mm,deg)",
                                     param_hint="--units")
        return cls(*parts)

    def default(self, kind):
        return self.length if kind == "length" else self.angle


def quantity(text, kind, units, what):
    """One value typed at the CLI -> SI (m or rad). ``kind`` is "length" or "angle"."""
    m = _TOKEN.match(str(text))
    if not m:
        raise click.BadParameter(f"{what} = {text!r}; expected a number with an optional unit "
                                 f"({'m, cm, mm, um, in' if kind == 'length' else 'rad, mrad, deg'})")
    value, unit = float(m.group(1)), m.group(2) or units.default(kind)
    table = LENGTH if kind == "length" else ANGLE
    if unit not in table:
        other = "an angle" if unit in ANGLE else "a length" if unit in LENGTH else "not a unit wrenchtab knows"
        raise click.BadParameter(f"{what} = {text!r}: {unit!r} is {other}; expected a {kind} in "
                                 f"{', '.join(table)}")
    if not math.isfinite(value):
        raise click.BadParameter(f"{what} = {text!r}; expected a finite number")
    return value * table[unit]


def values(text, kinds, units, what, names=None):
    """Comma-separated values of the given kinds (one kind per value) -> SI floats."""
    parts = str(text).split(",")
    if len(parts) != len(kinds):
        raise click.BadParameter(f"{what} = {text!r} has {len(parts)} values; expected {len(kinds)}"
                                 + (f" ({', '.join(names)})" if names else ""))
    names = names or [f"value {k + 1}" for k in range(len(kinds))]
    return [quantity(p, k, units, f"{what} {n}") for p, k, n in zip(parts, kinds, names)]


def pose(text, units, what="--pose"):
    """x,y,z,roll,pitch,yaw with units -> 6 SI floats."""
    return values(text, POSE_KINDS, units, what, POSE_NAMES)


def axis_kind(name):
    return "angle" if name in ("roll", "pitch", "yaw") else "length"


def region(text, units):
    """``AXIS=LO:HI,...`` with units -> the same text in SI (m, rad), for ``verify.parse_region``."""
    if not text:
        return text
    out = []
    for part in text.split(","):
        name, sep, rng = part.partition("=")
        lo, sep2, hi = rng.partition(":")
        if not sep or not sep2:
            raise click.BadParameter(f"--region {part!r}; expected AXIS=LO:HI, e.g. z=20mm:25mm or roll=-1deg:1deg",
                                     param_hint="--region")
        name = name.strip()
        kind = axis_kind(name)
        a = quantity(lo, kind, units, f"--region {name} low")
        b = quantity(hi, kind, units, f"--region {name} high")
        out.append(f"{name}={a!r}:{b!r}")
    return ",".join(out)
