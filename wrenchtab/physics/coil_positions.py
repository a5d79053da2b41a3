"""Measured coil locations (thesis Section 4.4.2): read them from a CSV or TOML file.

CSV: a header naming the columns with their units, then one row per measured coil::

    coil,x_mm,y_mm,z_mm
    0,-267.1,266.9,0.4

(``x_m``, ``y_m``, ``z_m`` for metres). TOML::

    units = "mm"            # or "m"
    [coils]                 # coil index = [x, y, z]
    0 = [-267.1, 266.9, 0.4]

Coils that are not listed keep their ideal place. Positions are those of the coil's top-surface
centre in the system frame; the result is in m.
"""
import csv
from pathlib import Path
import tomllib

from wrenchtab.errors import GeometryError


_SCALE = {"m": 1.0, "mm": 1e-3}


def read_coil_positions(path):
    """{coil index: (x, y, z) in m} from a CSV or TOML file (format in the module docstring)."""
    p = Path(path)
    if not p.is_file():
        raise GeometryError(f"coil position file {str(p)!r} does not exist")
    if p.suffix.lower() == ".toml":
        with open(p, "rb") as f:
            try:
                d = tomllib.load(f)
            except tomllib.TOMLDecodeError as e:
                raise GeometryError(f"{str(p)!r} is not valid TOML: {e}") from None
        units = d.get("units")
        if units not in _SCALE:
            raise GeometryError(f"{str(p)!r}: units = {units!r}; expected 'm' or 'mm'")
        rows = [(k, v) for k, v in d.get("coils", {}).items()]
        scale = _SCALE[units]
    elif p.suffix.lower() == ".csv":
        with open(p, newline="") as f:
            lines = [r for r in csv.reader(f) if r and not r[0].lstrip().startswith("#")]
        head = [h.strip() for h in lines[0]] if lines else []
        units = {h.split("_", 1)[1] if "_" in h else None for h in head[1:]}
        if len(head) != 4 or head[0] != "coil" or [h.split("_")[0] for h in head[1:]] != ["x", "y", "z"] \
                or len(units) != 1 or not units <= set(_SCALE):
            raise GeometryError(f"{str(p)!r}: header {head}; expected coil,x_mm,y_mm,z_mm or coil,x_m,y_m,z_m")
        scale = _SCALE[units.pop()]
        rows = [(r[0], r[1:]) for r in lines[1:]]
    else:
        raise GeometryError(f"coil position file {str(p)!r}; expected a .csv or .toml file")
    out = {}
    for k, v in rows:
        try:
            idx = int(str(k).strip())
            xyz = tuple(float(x) * scale for x in v)
        except (TypeError, ValueError):
            raise GeometryError(f"{str(p)!r}: coil {k!r} = {v!r}; expected an integer index and x, y, z numbers") from None
        if len(xyz) != 3:
            raise GeometryError(f"{str(p)!r}: coil {idx} has {len(xyz)} values; expected x, y, z")
        if idx in out:
            raise GeometryError(f"{str(p)!r}: coil {idx} is listed twice")
        out[idx] = xyz
    if not out:
        raise GeometryError(f"{str(p)!r} lists no coil positions")
    return out
