"""Preset movers, stators and coil from the seeds, and loading custom ones from TOML / JSON.

Every number below comes from the paper (Trakarnchaiyo & Khamesee 2023) or the thesis; the
ones neither gives are marked ASSUMED, and this docstring is the one place they are listed:

* coil: outer width 75 mm, height 86.5 mm, 960 turns (paper). Inner width 25 mm and inner corner
  radius 5 mm are ASSUMED; the outer corner radius follows from concentric corners (30 mm).
* ``single_disc``: one N50 disc, 101.6 mm x 12.7 mm, B_r = 1.45 T, centred on the mover origin,
  magnetised +z; 0.90 kg, I = (0.0006, 0.0006, 0.0012) kg m^2 (paper Table 1). 5-DOF (no Tz).
* ``four_disc``: four N52 discs, 50.8 mm x 12.7 mm, B_r = 1.48 T; 0.99 kg,
  I = (0.0012, 0.0012, 0.0024) kg m^2 (paper). ASSUMED: centres 40 mm from the origin at
  45/135/225/315 degrees in the mover's z = 0 plane, all magnetised +z (the paper's quadrant
  transform keeps yaw, which needs four-fold symmetry) -> yaw period 90 degrees.
* ``halbach``: 2-D Halbach array, 6 x 6 poles, 120 cuboid magnets, 337 x 337 x 26 mm, 6.6 kg
  (thesis). ASSUMED: 13 x 13 cells of 25.4 mm cubes (330.2 mm of magnet inside the 337 mm frame);
  cells with both indices odd are vertical poles in a checkerboard (36), cells with exactly one
  odd index are horizontal magnets pointing toward the neighbouring down-pole (84; this puts
  the strong side down, toward the coils), cells with both indices even are empty; B_r = 1.45 T;
  inertia of a uniform 337 x 337 x 26 mm plate; the pattern repeats after 180 degrees of yaw.
* ``proto64``: 8 x 8 coils at 76.2 mm pitch centred on the origin (paper, thesis).
* ``magfloor``: 32 x 24 coils (8 sections of 8 x 12) at 76.2 mm, centred on the origin (thesis).
"""
from dataclasses import replace
import json
import math
from pathlib import Path
import tomllib

import numpy as np

from wrenchtab.errors import PresetError, WrenchtabError

from .coil import CoilGeometry
from .mover import ROW_NAMES, Magnet, Mover
from .stator import FloorHeights, Stator


INCH = 0.0254

COIL = CoilGeometry(outer_width=0.075, inner_width=0.025, inner_corner_radius=0.005,
                    height=0.0865, turns=960)


def _single_disc():
    disc = Magnet("disc", [0.0, 0.0, 0.0], 1.45, diameter=4 * INCH, height=0.5 * INCH)
    return Mover("single_disc", (disc,), 0.90, (0.0006, 0.0006, 0.0012),
                 controlled_rows=ROW_NAMES[:5], yaw_period=None)


def _four_disc():
    r = 0.040
    mags = []
    for deg in (45, 135, 225, 315):
        a = math.radians(deg)
        mags.append(Magnet("disc", [r * math.cos(a), r * math.sin(a), 0.0], 1.48,
                           diameter=2 * INCH, height=0.5 * INCH))
    return Mover("four_disc", tuple(mags), 0.99, (0.0012, 0.0012, 0.0024),
                 controlled_rows=ROW_NAMES, yaw_period=0.5 * math.pi)


def _halbach():
    cell = INCH
    n = 13
    mags = []
    for i in range(n):          # x index
        for j in range(n):      # y index
            if i % 2 == 0 and j % 2 == 0:
                continue
            center = [(i - 6) * cell, (j - 6) * cell, 0.0]
            if i % 2 == 1 and j % 2 == 1:
                up = ((i - 1) // 2 + (j - 1) // 2) % 2 == 0
                axis = [0.0, 0.0, 1.0 if up else -1.0]
            elif i % 2 == 1:    # between poles (i, j-1) and (i, j+1): point toward the down pole
                jj = j + 1 if j + 1 < n else j - 1
                down_is_next = ((i - 1) // 2 + (jj - 1) // 2) % 2 == 1
                toward = jj - j if down_is_next else j - jj
                axis = [0.0, float(np.sign(toward)), 0.0]
            else:               # between poles (i-1, j) and (i+1, j)
                ii = i + 1 if i + 1 < n else i - 1
                down_is_next = ((ii - 1) // 2 + (j - 1) // 2) % 2 == 1
                toward = ii - i if down_is_next else i - ii
                axis = [float(np.sign(toward)), 0.0, 0.0]
            mags.append(Magnet("cuboid", center, 1.45, size=[cell, cell, cell],
                               magnetization_axis=axis))
    m, a, h = 6.6, 0.337, 0.026
    inertia = (m * (a * a + h * h) / 12, m * (a * a + h * h) / 12, m * (2 * a * a) / 12)
    return Mover("halbach", tuple(mags), m, inertia, controlled_rows=ROW_NAMES, yaw_period=math.pi)


MOVERS = {"single_disc": _single_disc, "four_disc": _four_disc, "halbach": _halbach}
STATORS = {
    "proto64": lambda: Stator("proto64", 8, 8, 3 * INCH, COIL),
    "magfloor": lambda: Stator("magfloor", 32, 24, 3 * INCH, COIL, activation_side=16 * INCH, activation_slots=36),
}


def _read_file(path):
    p = Path(path)
    if not p.is_file():
        raise PresetError(f"file {str(path)!r} does not exist; expected a TOML or JSON file")
    text = p.read_bytes()
    try:
        if p.suffix.lower() == ".json":
            return json.loads(text)
        return tomllib.loads(text.decode())
    except (ValueError, UnicodeDecodeError) as exc:
        raise PresetError(f"file {str(path)!r} is not valid {'JSON' if p.suffix.lower() == '.json' else 'TOML'}: {exc}") from None


def _field(d, key, where, default=KeyError):
    if key in d:
        return d[key]
    if default is KeyError:
        raise PresetError(f"{where} has no field {key!r}; expected it (see `wrenchtab describe --json`)")
    return default


def mover_from_dict(d, where="mover"):
    """Build a Mover from the fields ``wrenchtab describe --json`` prints under "mover"."""
    try:
        magnets = []
        for k, md in enumerate(_field(d, "magnets", where)):
            w = f"{where}.magnets[{k}]"
            shape = _field(md, "shape", w)
            kw = dict(rotation=md.get("rotation", np.eye(3)),
                      magnetization_axis=md.get("magnetization_axis", [0.0, 0.0, 1.0]))
            if shape == "disc":
                kw.update(diameter=_field(md, "diameter_m", w), height=_field(md, "height_m", w))
            elif shape == "cuboid":
                kw.update(size=_field(md, "size_m", w))
            magnets.append(Magnet(shape, _field(md, "center_m", w), _field(md, "remanence_T", w), **kw))
        return Mover(str(_field(d, "name", where)), tuple(magnets), _field(d, "mass_kg", where),
                     _field(d, "inertia_kg_m2", where),
                     controlled_rows=tuple(d.get("controlled_rows", ROW_NAMES)),
                     yaw_period=d.get("yaw_period_rad"),
                     temperature_coefficient=d.get("temperature_coefficient_per_K"),
                     reference_temperature=d.get("reference_temperature_K", 293.15),
                     center_of_mass=d.get("center_of_mass_m", (0.0, 0.0, 0.0)))
    except PresetError:
        raise
    except (WrenchtabError, TypeError, AttributeError) as exc:
        raise PresetError(f"{where}: {exc}") from None


def stator_from_dict(d, where="stator"):
    """Build a Stator from the fields ``wrenchtab describe --json`` prints under "stator"."""
    try:
        cd = _field(d, "coil", where)
        w = f"{where}.coil"
        coil = CoilGeometry(_field(cd, "outer_width_m", w), _field(cd, "inner_width_m", w),
                            _field(cd, "inner_corner_radius_m", w), _field(cd, "height_m", w),
                            _field(cd, "turns", w))
        if "outer_corner_radius_m" in cd and not math.isclose(
                cd["outer_corner_radius_m"], coil.outer_corner_radius, rel_tol=1e-9, abs_tol=1e-12):
            raise PresetError(
                f"{w}.outer_corner_radius_m = {cd['outer_corner_radius_m']} m; concentric corners "
                f"need inner_corner_radius + (outer_width - inner_width) / 2 = {coil.outer_corner_radius} m")
        act = d.get("activation", {"rule": "array"})
        if not isinstance(act, dict) or act.get("rule") not in ("array", "square"):
            raise PresetError(f"{where}.activation = {act!r}; expected {{rule = \"array\"}} or "
                              "{rule = \"square\", side_m = S, slots = N}")
        st = Stator(str(_field(d, "name", where)), _field(d, "n_columns", where),
                    _field(d, "n_rows", where), _field(d, "pitch_m", where), coil,
                    d.get("array_size", 4),
                    activation_side=_field(act, "side_m", f"{where}.activation") if act["rule"] == "square" else None,
                    activation_slots=act.get("slots", 36))
        if "coil_centers_m" in d:  # measured coil locations (thesis Section 4.4.2) when not ideal
            given = np.asarray(d["coil_centers_m"], dtype=float)
            if given.shape != (st.n_coils, 3):
                raise PresetError(f"{where}.coil_centers_m has shape {given.shape}; expected "
                                  f"({st.n_coils}, 3) for {st.n_columns} x {st.n_rows} coils")
            if not np.allclose(given, st.ideal_coil_centers(), rtol=0, atol=1e-12):
                st = st.with_coil_positions(given)
        if "floor_heights" in d:  # a floor-height surface: applied to the ideal grid, or the record of
            fd = d["floor_heights"]  # how the given coil_centers_m were obtained (they include it)
            w = f"{where}.floor_heights"
            floor = FloorHeights(_field(fd, "x_m", w), _field(fd, "y_m", w), _field(fd, "dz_m", w))
            st = replace(st, floor=floor) if "coil_centers_m" in d else st.with_floor_heights(floor)
        if "coil_gains" in d:  # calibrated per-coil gains (A carried per A commanded)
            g = np.asarray(d["coil_gains"], dtype=float)
            if g.shape != (st.n_coils,):
                raise PresetError(f"{where}.coil_gains has shape {g.shape}; expected ({st.n_coils},), one per coil")
            st = st.with_coil_gains(g)
        return st
    except PresetError:
        raise
    except (WrenchtabError, TypeError, AttributeError) as exc:
        raise PresetError(f"{where}: {exc}") from None


def _resolve(obj, cls, presets, from_dict, kind):
    if isinstance(obj, cls):
        return obj
    if isinstance(obj, str) and obj in presets:
        return presets[obj]()
    if isinstance(obj, (str, Path)) and Path(obj).suffix.lower() in (".toml", ".json"):
        d = _read_file(obj)
        return from_dict(d[kind] if kind in d else d, f"{obj}: {kind}")
    raise PresetError(f"unknown {kind} {obj!r}; expected one of {sorted(presets)} or a .toml/.json file")


def get_mover(mover):
    """A Mover from a preset name, a TOML/JSON file path, or a Mover (returned as is)."""
    return _resolve(mover, Mover, MOVERS, mover_from_dict, "mover")


def get_stator(stator):
    """A Stator from a preset name, a TOML/JSON file path, or a Stator (returned as is)."""
    return _resolve(stator, Stator, STATORS, stator_from_dict, "stator")
