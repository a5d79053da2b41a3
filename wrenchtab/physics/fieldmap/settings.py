"""Map settings: the resolution and reach of a field-map model, recorded in every table built from it."""
from dataclasses import dataclass
import math
from typing import Tuple

from wrenchtab.base.checks import count, number
from wrenchtab.errors import GeometryError


DEG = math.pi / 180
DEFAULT_COLUMN_SPACING = ((0.0, 1.1e-3), (0.6e-3, 1.4e-3), (1e-3, 1.5e-3), (2e-3, 2.6e-3), (4e-3, 3.0e-3),
                          (8e-3, 3.5e-3))


def _positive(v, what, unit, allow_zero=False):
    return number(v, f"map {what}", unit, minimum=0.0, strict=not allow_zero, error=GeometryError,
                  expected="a number")


@dataclass(frozen=True)
class MapSettings:
    """Resolution and reach of a field-map model (SI units; every field is recorded by ``describe``).

    Parameters
    ----------
    min_gap, max_gap : float
        Depth range (m) below the magnets' bottom plane of the top maps' logarithmic ladder (fine
        near the plane, where the field varies on the scale of the depth).
    max_height, height_step, upper_spacing : float
        The top maps also reach ``max_height`` (m) *above* the magnets' bottom plane, on levels
        ``height_step`` (m) apart and in-plane grids ``upper_spacing`` (m) apart: beside a tilted
        mover a coil's top face rises above the plane extended (a coil beyond the mover's lower
        edge), and a column there is served like any other. Under the magnets these levels lie
        inside them, which no physically possible pose reaches.
    levels_per_octave : int
        Field-map depth levels per doubling of depth (at small depth; ``depth_scale`` below).
    depth_scale : float
        sc (m): levels are uniform in u = ln s + s / sc, so deeper than sc they are ~ sc ln2 / L apart.
    spacing_factor, max_spacing : float
        In-plane spacing of a field-map level at depth s: min(spacing_factor * s, max_spacing) (m),
        rounded down to a divisor of the magnet lattice pitch.
    extent : float
        Half width (m) of the square |x|, |y| <= extent of the mover frame the maps cover.
    near_margin : float
        The fine spacing is used up to this far (m) beyond the magnet footprint; outside, and for
        the bottom maps (the coils' lower ends), ``far_spacing``.
    far_spacing : float
        In-plane spacing (m) far from the magnets and of the bottom maps.
    max_tilt : float
        Largest angle (rad) between the coil axis and the mover's z the tilt expansion serves
        (validated to 2 deg: roll, pitch within +-2 deg; checked up to this value); 0 builds no
        moment maps and serves only untilted movers.
    moment_spacing : float
        In-plane spacing (m) of the moment maps near the magnets (they sit at every second depth
        level of the field maps).
    bottom_levels_per_octave : int
        Depth levels per doubling of depth of the bottom maps (uniform in ln s).
    column_spacing : tuple of (gap, spacing)
        Column rule of the vertical term: a coil whose effective gap (m) is at least ``gap`` uses
        columns ``spacing`` (m) apart; gaps ascending, the first 0.
    bottom_column_spacing : float
        Column spacing (m) of the coils' lower ends.
    tilt_column_spacing : (float, float, float)
        Column spacings (m) of the first-order and of the second/third-order tilt terms of the coils'
        tops, and of the tilt terms of their lower ends.
    """

    min_gap: float = 0.45e-3
    max_gap: float = 0.030
    max_height: float = 8e-3
    height_step: float = 0.5e-3
    upper_spacing: float = 1.27e-3
    levels_per_octave: int = 3
    depth_scale: float = 0.006
    spacing_factor: float = 1.0
    max_spacing: float = 1.27e-3
    extent: float = 0.37
    near_margin: float = 0.03
    far_spacing: float = 2.54e-3
    max_tilt: float = 3.0 * DEG
    moment_spacing: float = 1.27e-3
    bottom_levels_per_octave: int = 6
    column_spacing: Tuple[Tuple[float, float], ...] = DEFAULT_COLUMN_SPACING
    bottom_column_spacing: float = 8e-3
    tilt_column_spacing: Tuple[float, float, float] = (3e-3, 8e-3, 16e-3)

    def __post_init__(self):
        set_ = object.__setattr__
        for name in ("min_gap", "max_gap", "depth_scale", "spacing_factor", "max_spacing", "extent", "height_step",
                     "upper_spacing",
                     "far_spacing", "moment_spacing", "bottom_column_spacing"):
            set_(self, name, _positive(getattr(self, name), name, "" if name == "spacing_factor" else "m"))
        set_(self, "near_margin", _positive(self.near_margin, "near_margin", "m", allow_zero=True))
        set_(self, "max_height", _positive(self.max_height, "max_height", "m", allow_zero=True))
        set_(self, "max_tilt", _positive(self.max_tilt, "max_tilt", "rad", allow_zero=True))
        if self.max_tilt > 10 * DEG:
            raise GeometryError(f"map max_tilt = {self.max_tilt!r} rad; expected at most 10 deg "
                                f"({10 * DEG:.4g} rad): the tilt series is validated to 2 deg")
        if self.max_gap <= self.min_gap:
            raise GeometryError(f"map max_gap = {self.max_gap} m is not above min_gap = {self.min_gap} m")
        set_(self, "levels_per_octave", count(self.levels_per_octave, "map levels_per_octave", 1, 32, GeometryError))
        set_(self, "bottom_levels_per_octave", count(self.bottom_levels_per_octave, "map bottom_levels_per_octave", 1, 64, GeometryError))
        try:
            cs = tuple((float(g), float(d)) for g, d in self.column_spacing)
        except (TypeError, ValueError):
            raise GeometryError(f"map column_spacing = {self.column_spacing!r}; expected (gap, spacing) "
                                "pairs in m") from None
        if not cs or cs[0][0] != 0.0 or any(b[0] <= a[0] for a, b in zip(cs[:-1], cs[1:])) or \
                any(not (math.isfinite(d) and d > 0) for _, d in cs):
            raise GeometryError(f"map column_spacing = {[list(c) for c in cs]}; expected (gap, spacing) pairs "
                                "with gaps ascending from 0 and spacings > 0 (m)")
        set_(self, "column_spacing", cs)
        try:
            ts = tuple(float(v) for v in self.tilt_column_spacing)
        except (TypeError, ValueError):
            ts = ()
        if len(ts) != 3 or not all(math.isfinite(v) and v > 0 for v in ts):
            raise GeometryError(f"map tilt_column_spacing = {self.tilt_column_spacing!r}; expected three "
                                "spacings > 0 (m): first order, higher orders, lower ends")
        set_(self, "tilt_column_spacing", ts)

    def describe(self):
        return {"min_gap_m": self.min_gap, "max_gap_m": self.max_gap, "max_height_m": self.max_height,
                "height_step_m": self.height_step, "upper_spacing_m": self.upper_spacing,
                "levels_per_octave": self.levels_per_octave,
                "depth_scale_m": self.depth_scale, "spacing_factor": self.spacing_factor,
                "max_spacing_m": self.max_spacing, "extent_m": self.extent, "near_margin_m": self.near_margin,
                "far_spacing_m": self.far_spacing, "max_tilt_rad": self.max_tilt,
                "moment_spacing_m": self.moment_spacing, "bottom_levels_per_octave": self.bottom_levels_per_octave,
                "column_spacing_m": [list(c) for c in self.column_spacing],
                "bottom_column_spacing_m": self.bottom_column_spacing,
                "tilt_column_spacing_m": list(self.tilt_column_spacing)}

    @classmethod
    def from_dict(cls, d):
        """Inverse of ``describe`` (missing keys take their defaults)."""
        if not isinstance(d, dict):
            raise GeometryError(f"map settings = {d!r}; expected a table of the fields `describe` prints")
        names = {"min_gap_m": "min_gap", "max_gap_m": "max_gap", "max_height_m": "max_height",
                 "height_step_m": "height_step", "upper_spacing_m": "upper_spacing", "levels_per_octave": "levels_per_octave",
                 "depth_scale_m": "depth_scale", "spacing_factor": "spacing_factor",
                 "max_spacing_m": "max_spacing", "extent_m": "extent", "near_margin_m": "near_margin",
                 "far_spacing_m": "far_spacing", "max_tilt_rad": "max_tilt", "moment_spacing_m": "moment_spacing",
                 "bottom_levels_per_octave": "bottom_levels_per_octave", "column_spacing_m": "column_spacing",
                 "bottom_column_spacing_m": "bottom_column_spacing", "tilt_column_spacing_m": "tilt_column_spacing"}
        extra = sorted(set(d) - set(names))
        if extra:
            raise GeometryError(f"map settings have unknown fields {extra}; expected some of {sorted(names)}")
        kw = {names[k]: v for k, v in d.items()}
        if "column_spacing" in kw:
            kw["column_spacing"] = tuple(tuple(c) for c in kw["column_spacing"])
        if "tilt_column_spacing" in kw:
            kw["tilt_column_spacing"] = tuple(kw["tilt_column_spacing"])
        return cls(**kw)


