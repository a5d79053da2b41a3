"""Declarative table specs (TOML): what grid of Q1 poses a table holds and how K is computed.

A spec names the mover, the stator, the active-array size, the field model and the grid axes
x, y, z, roll, pitch (and yaw for a mover with a yaw axis), each as start / stop / step in the
units written in the file (``m`` or ``mm`` for x, y, z; ``rad`` or ``deg`` for angles).
Everything is checked before any work starts.
"""
from dataclasses import dataclass
import hashlib
import json
import math
from pathlib import Path
import re
import tomllib

import numpy as np

from wrenchtab.errors import GeometryError, PresetError, TableError, WrenchtabError
from wrenchtab.physics.coil import COIL_PERIOD
from wrenchtab.physics.presets import get_mover, get_stator
from wrenchtab.physics.stator import Stator
from wrenchtab.physics.symmetry import quarter_turn_sign
from wrenchtab.physics.fieldmap import MapSettings
from wrenchtab.physics.wrench_model import DEFAULT_QUADRATURE, FieldModel

from .tablefile import INTERPOLATIONS


LENGTH_UNITS = {"m": 1.0, "mm": 1e-3}
ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180}
AXES_5 = ("x", "y", "z", "roll", "pitch")
AXES_6 = AXES_5 + ("yaw",)
DTYPES = ("float64", "float32")


REPOSITORY_TABLES = Path(__file__).resolve().parents[2] / "tables"
"""The repository's tables/ folder (shipped specs; built tables land there by default)."""


def shipped_spec_dirs():
    """Where ``--mover NAME`` looks for ``NAME.toml``: ./tables, then the repository's tables/ (once
    when they are the same folder)."""
    out = []
    for d in (Path.cwd() / "tables", REPOSITORY_TABLES):
        if not any(d.resolve() == o.resolve() for o in out):
            out.append(d)
    return out


def find_shipped_spec(name):
    for d in shipped_spec_dirs():
        p = d / f"{name}.toml"
        if p.is_file():
            return p
    known = sorted({p.stem for d in shipped_spec_dirs() if d.is_dir() for p in d.glob("*.toml")})
    raise TableError(f"no shipped table spec for mover {name!r} (looked for {name}.toml in "
                     f"{', '.join(str(d) for d in shipped_spec_dirs())}); expected one of {', '.join(known)}, "
                     "or pass --spec FILE")


@dataclass(frozen=True, eq=False)
class Axis:
    name: str
    values: np.ndarray  # SI (m or rad)
    units: str          # SI units of ``values``
    source: dict        # as written in the spec
    interpolation: str = "linear"  # "linear" or "cubic" (``wrenchtab.tables.splines``)

    @property
    def size(self):
        return len(self.values)


def _axis(name, d, where):
    if not isinstance(d, dict):
        raise TableError(f"{where}: axis {name!r} must be a table with start, stop, step, units")
    missing = [k for k in ("start", "stop", "step", "units") if k not in d]
    if missing:
        raise TableError(f"{where}: axis {name!r} has no {', '.join(missing)}; expected start, stop, step, units")
    extra = sorted(set(d) - {"start", "stop", "step", "units", "interpolation"})
    if extra:
        raise TableError(f"{where}: axis {name!r} has unknown fields {extra}; expected start, stop, step, units "
                         "and optionally interpolation")
    angular = name in ("roll", "pitch", "yaw")
    units = ANGLE_UNITS if angular else LENGTH_UNITS
    if d["units"] not in units:
        raise TableError(f"{where}: axis {name!r} units = {d['units']!r}; expected one of {sorted(units)}")
    try:
        start, stop, step = (float(d[k]) for k in ("start", "stop", "step"))
    except (TypeError, ValueError):
        raise TableError(f"{where}: axis {name!r} start/stop/step must be numbers") from None
    if not all(map(math.isfinite, (start, stop, step))):
        raise TableError(f"{where}: axis {name!r} start/stop/step must be finite")
    if stop == start:
        raw = np.array([start])
    else:
        if step <= 0 or stop < start:
            raise TableError(f"{where}: axis {name!r} has start = {start}, stop = {stop}, step = {step}; "
                             "expected start < stop and step > 0 (or start = stop)")
        n = (stop - start) / step
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise TableError(f"{where}: axis {name!r}: (stop - start) / step = {n:.6g} is not a whole "
                             f"number; expected stop = start + k * step")
        raw = start + step * np.arange(round(n) + 1)
        raw[-1] = stop
    interp = d.get("interpolation", "linear")
    if interp not in INTERPOLATIONS:
        raise TableError(f"{where}: axis {name!r} interpolation = {interp!r}; expected one of "
                         f"{sorted(INTERPOLATIONS)}")
    if interp == "cubic" and len(raw) < (4 if name == "yaw" else 3):
        raise TableError(f"{where}: axis {name!r} has {len(raw)} values; cubic interpolation needs at least "
                         f"{4 if name == 'yaw' else 3}" + (" (3 distinct yaw nodes in the period)" if name == "yaw" else ""))
    return Axis(name, raw * units[d["units"]], "rad" if angular else "m", dict(d), interp)


_GRID_SOURCES = {}


@dataclass(frozen=True, eq=False)
class TableSpec:
    """A validated table spec. ``axes`` in table order; values in SI."""

    name: str
    mover: object
    stator: Stator
    model: FieldModel
    axes: tuple
    dtype: str
    source: dict  # the spec as read (JSON-able)
    kind: str = "array"        # "array": K of the active n x n array; "coil": one coil's wrench (mover frame)
    activation: tuple = None   # coil tables: (half side of the activation square (m), slots)
    quarter_sign: int = 0      # coil tables: W(Rz90 c, Rz90 Q) = s Rz90 W(c, Q) with s = +-1; 0 = none

    @property
    def shape(self):
        return tuple(a.size for a in self.axes)

    @property
    def n_poses(self):
        return int(np.prod(self.shape))

    @property
    def n_coils(self):
        """Columns per grid node: the active array's coils, or 1 (one coil) for a coil table."""
        return 1 if self.kind == "coil" else self.stator.array_size ** 2

    @property
    def interpolation(self):
        """The interpolation of each axis, in table order."""
        return tuple(a.interpolation for a in self.axes)

    @property
    def yaw_wraps(self):
        """True when the last yaw value is the first one again (the axis spans one period)."""
        return len(self.axes) == 6 and self.axes[5].size > 1

    @property
    def grid_sources(self):
        """Which grid nodes a build computes and where the others are copied from
        (``wrenchtab.tables.grid_symmetry.GridSources``: yaw period and x <-> y mirror)."""
        key = self.digest()  # cached per process, not on the spec: a spec travels to every worker
        cached = _GRID_SOURCES.get(key)
        if cached is None:
            from .grid_symmetry import GridSources
            if len(_GRID_SOURCES) >= 4:
                _GRID_SOURCES.clear()
            cached = _GRID_SOURCES[key] = GridSources(self)
        return cached

    @property
    def n_computed(self):
        return self.grid_sources.n_computed

    def computed_poses(self, start, stop):
        """Poses of the computed nodes start .. stop-1 (in flat C order of the grid)."""
        return self._poses_at(self.grid_sources.computed_nodes(start, stop))

    def canonical(self):
        """The spec as canonical JSON text (sorted keys): what the file stores and hashes."""
        return json.dumps(self.source, sort_keys=True, separators=(",", ":"))

    def digest(self):
        return hashlib.sha256(self.canonical().encode()).hexdigest()

    def local_coil_centers(self):
        """(n_coils, 3) centres of the active array's coils relative to its centre (m), row-major
        from the top-left coil: the columns of the table's K (a coil table: its one coil, at the
        origin of its own frame)."""
        if self.kind == "coil":
            return np.zeros((1, 3))
        n = self.stator.array_size
        off = (np.arange(n) - 0.5 * (n - 1)) * self.stator.pitch
        xx, yy = np.meshgrid(off, off[::-1])
        return np.column_stack([xx.ravel(), yy.ravel(), np.zeros(n * n)])

    def poses(self, start, stop):
        """Grid poses with flat (C-order) indices start .. stop-1, shape (stop - start, 6)."""
        return self._poses_at(np.arange(start, stop))

    def _poses_at(self, flat):
        idx = np.unravel_index(flat, self.shape)
        out = np.zeros((len(flat), 6))
        for k, a in enumerate(self.axes):
            out[:, k] = a.values[idx[k]]
        return out


SPEC_KEYS = ("name", "kind", "mover", "stator", "array_size", "dtype", "model", "activation", "axes")
MODEL_KEYS = ("field", "nodes_per_face", "quadrature_order", "map")
ACTIVATION_KEYS = ("side", "units", "slots")
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


def _known(d, keys, where):
    extra = sorted(set(d) - set(keys))
    if extra:
        raise TableError(f"{where} has unknown fields {extra}; expected some of {list(keys)}")


def spec_model(m, where):
    """The FieldModel of a spec's ``[model]`` table (fields as ``FieldModel.describe`` writes them;
    missing fields take the library's defaults, ``field = "auto"`` among them)."""
    if not isinstance(m, dict):
        raise TableError(f"{where}: model = {m!r}; expected a table such as [model] with field = "
                         "\"exact\" | \"map\" | \"nodes\" | \"auto\" (and optionally nodes_per_face, "
                         "quadrature_order, [model.map])")
    _known(m, MODEL_KEYS, f"{where}: [model]")
    try:
        order = m.get("quadrature_order", DEFAULT_QUADRATURE)
        if not isinstance(order, (list, tuple)):
            raise GeometryError(f"quadrature_order = {order!r}; expected three integers (along, radial, height)")
        return FieldModel(m.get("field", "auto"), m.get("nodes_per_face"), tuple(order),
                          MapSettings.from_dict(m["map"]) if m.get("map") is not None else None)
    except (WrenchtabError, TypeError) as exc:
        raise TableError(f"{where}: model: {exc}") from None


def spec_from_dict(d, where="spec", dtype=None):
    """Validate a spec dict (as read from TOML) into a TableSpec. Unknown fields are errors."""
    if not isinstance(d, dict):
        raise TableError(f"{where}: expected a table of fields")
    _known(d, SPEC_KEYS, where)
    for k in ("name", "mover", "stator", "axes"):
        if k not in d:
            raise TableError(f"{where} has no field {k!r}; expected name, mover, stator, axes "
                             "(see tables/four_disc.toml)")
    name = d["name"]
    if not (isinstance(name, str) and _NAME.fullmatch(name)):
        raise TableError(f"{where}: name = {name!r}; expected letters, digits, '_', '-' or '.' (it names "
                         "the output file tables/<name>.h5), starting with a letter or digit")
    src = json.loads(json.dumps(d))  # plain JSON types
    try:
        mover = get_mover(d["mover"])
        stator = get_stator(d["stator"])
    except PresetError as exc:
        raise TableError(f"{where}: {exc}") from None
    n = d.get("array_size", stator.array_size)
    if not (isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= min(stator.n_columns, stator.n_rows)):
        raise TableError(f"{where}: array_size = {n!r}; expected an integer in 1 .. "
                         f"{min(stator.n_columns, stator.n_rows)}")
    stator = Stator(stator.name, stator.n_columns, stator.n_rows, stator.pitch, stator.coil, n)
    model = spec_model(d.get("model", {}), where)
    dt = dtype or d.get("dtype", "float64")
    if dt not in DTYPES:
        raise TableError(f"{where}: dtype = {dt!r}; expected one of {list(DTYPES)}")
    src["dtype"] = dt
    src["model"] = model.describe()
    src["array_size"] = n
    kind = d.get("kind", "array")
    if kind not in ("array", "coil"):
        raise TableError(f"{where}: kind = {kind!r}; expected 'array' (the paper's table of the active array) "
                         "or 'coil' (one coil's wrench against its pose in the mover frame)")
    if kind == "array" and "activation" in d:
        raise TableError(f"{where}: [activation] is a coil table's (kind = \"coil\"); an array table's active "
                         "coils are the nearest array_size x array_size array")
    names = AXES_6 if (mover.yaw_period is not None or kind == "coil") else AXES_5
    axes_d = d["axes"]
    if not isinstance(axes_d, dict):
        raise TableError(f"{where}: axes must be a table of axis tables")
    missing = [a for a in names if a not in axes_d]
    if missing:
        raise TableError(f"{where}: missing axes {missing}; a {len(names)}-D table of "
                         f"{mover.name!r} needs {list(names)}")
    extra = sorted(set(axes_d) - set(names))
    if extra:
        why = (" (mover %r has no yaw axis)" % mover.name) if "yaw" in extra else ""
        raise TableError(f"{where}: unexpected axes {extra}{why}; expected {list(names)}")
    axes = tuple(_axis(a, axes_d[a], where) for a in names)
    if kind == "coil":
        return _coil_spec(d, where, src, mover, stator, model, axes, dt)
    x, y = axes[0].values, axes[1].values
    if x.shape != y.shape or not np.allclose(x, y, rtol=0, atol=1e-12) or axes[0].interpolation != axes[1].interpolation:
        raise TableError(f"{where}: axes x and y must be identical, interpolation included (the quadrant "
                         f"rotations swap them); got x {axes[0].source} and y {axes[1].source}")
    if x.min() < 0 or y.min() < 0:
        raise TableError(f"{where}: x and y must cover the first quadrant (>= 0); got x from "
                         f"{x.min()} m, y from {y.min()} m")
    half = 0.5 * stator.pitch
    if x.max() < half or y.max() < half:
        raise TableError(f"{where}: x and y must reach at least half the pitch ({half} m) so that "
                         f"every pose maps into the table; got x up to {x.max()} m, y up to {y.max()} m")
    if "yaw" in names:
        yaw = axes[5].values
        if not (math.isclose(yaw[0], 0.0, abs_tol=1e-12)
                and math.isclose(yaw[-1] - yaw[0], mover.yaw_period, rel_tol=1e-9)):
            raise TableError(f"{where}: yaw axis must span one symmetry period of {mover.name!r}, "
                             f"0 .. {mover.yaw_period:.6g} rad; got {yaw[0]:.6g} .. {yaw[-1]:.6g} rad")
    if axes[2].values.min() <= 0:
        raise TableError(f"{where}: z must be above the coil top (> 0); got z from {axes[2].values.min()} m")
    return TableSpec(str(d["name"]), mover, stator, model, axes, dt, src)




def _coil_spec(d, where, src, mover, stator, model, axes, dt):
    """The checks of a coil-frame table: its axes are the coil's top centre in the mover frame and
    the x-y-z Euler angles of its orientation there, reduced by the quarter-turn symmetry of the
    mover (when it has one) and by the coil's own (yaw modulo 90 deg)."""
    act = d.get("activation", {})
    if not isinstance(act, dict):
        raise TableError(f"{where}: activation must be a table with side, units, slots")
    _known(act, ACTIVATION_KEYS, f"{where}: [activation]")
    units = act.get("units", "mm")
    if units not in LENGTH_UNITS:
        raise TableError(f"{where}: activation units = {units!r}; expected one of {sorted(LENGTH_UNITS)}")
    try:
        default_side = stator.activation_side if stator.activation_side is not None else 0.4064  # the thesis' square
        side = float(act["side"]) * LENGTH_UNITS[units] if "side" in act else default_side
        slots = act.get("slots", stator.activation_slots)
    except (TypeError, ValueError):
        raise TableError(f"{where}: activation side must be a number") from None
    if not (math.isfinite(side) and side > 0) or not (isinstance(slots, int) and not isinstance(slots, bool)
                                                        and 1 <= slots <= 64):
        raise TableError(f"{where}: activation side = {side} m, slots = {slots!r}; expected a side > 0 and "
                         "1 to 64 slots")
    src["activation"] = {"side": side, "units": "m", "slots": slots}
    src["kind"] = "coil"
    sign = quarter_turn_sign(mover)
    x, y = axes[0].values, axes[1].values
    if x.shape != y.shape or not np.allclose(x, y, rtol=0, atol=1e-12) or axes[0].interpolation != axes[1].interpolation:
        raise TableError(f"{where}: axes x and y must be identical, interpolation included (quarter turns swap "
                         f"them); got x {axes[0].source} and y {axes[1].source}")
    half = 0.5 * side
    lo = 0.0 if sign else -half
    if x[0] > lo + 1e-12 or x[-1] < half - 1e-12:
        what = ("the first quadrant, 0 .." if sign else f"{-half:.6g} ..")
        raise TableError(f"{where}: x and y must cover {what} {half:.6g} m (every coil in the activation "
                         f"square{'' if not sign else ', turned into the first quadrant'}); got {x[0]:.6g} .. "
                         f"{x[-1]:.6g} m")
    yaw = axes[5].values
    if not (math.isclose(yaw[0], 0.0, abs_tol=1e-12) and math.isclose(yaw[-1], COIL_PERIOD, rel_tol=1e-9)):
        raise TableError(f"{where}: yaw axis must span the coil's quarter turn, 0 .. {COIL_PERIOD:.6g} rad; got "
                         f"{yaw[0]:.6g} .. {yaw[-1]:.6g} rad")
    if axes[2].values.max() >= 0:
        raise TableError(f"{where}: z is the coil top in the mover frame and must be below the mover origin "
                         f"(< 0); got up to {axes[2].values.max():.6g} m")
    return TableSpec(str(d["name"]), mover, stator, model, axes, dt, src, "coil", (half, slots), sign)


def load_spec(path, dtype=None):
    p = Path(path)
    if not p.is_file():
        raise TableError(f"spec file {str(path)!r} does not exist; expected a TOML table spec")
    try:
        d = tomllib.loads(p.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise TableError(f"spec file {str(path)!r} is not valid TOML: {exc}") from None
    return spec_from_dict(d, str(path), dtype)
