"""Where the maps are: the depth ladders below the magnets and the lateral grids of each level."""
from dataclasses import dataclass
import math

import numpy as np


def _u(s, sc):
    return math.log(s) + s / sc


def _s_of_u(u, sc):
    s = math.exp(u)
    for _ in range(100):
        f = math.log(s) + s / sc - u
        s -= f / (1.0 / s + 1.0 / sc)
        if abs(f) < 1e-15:
            break
    return s


def depth_levels(s_lo, s_hi, per_octave, sc):
    """Depths s_0 = s_lo < ... <= s_K, K >= 2, uniform in u with ``per_octave`` levels per ln 2,
    the last at or below ... s_K >= s_hi. Returns (levels, u0, levels per unit u)."""
    per_u = per_octave / math.log(2.0)
    u0 = _u(s_lo, sc)
    k = max(2, int(math.ceil((_u(s_hi, sc) - u0) * per_u - 1e-9)))
    return [_s_of_u(u0 + i / per_u, sc) for i in range(k + 1)], u0, per_u


def _spacing(target, pitch):
    """The largest divisor of the lattice pitch not above ``target`` (or ``target`` without a lattice)."""
    if pitch <= 0:
        return target
    return pitch / max(1, int(math.ceil(pitch / target - 1e-9)))


@dataclass(frozen=True)
class Grid:
    """A square lateral grid: nodes x0 + i h (the same in y), i < n."""

    x0: float
    h: float
    n: int

    @classmethod
    def covering(cls, half, h, symmetric):
        if symmetric:
            return cls(-2.0 * h, h, int(math.ceil(half / h - 1e-9)) + 5)
        return cls(-half - 2.0 * h, h, int(math.ceil(2.0 * half / h - 1e-9)) + 5)



BOTTOM_DEPTH_SCALE = 1.0  # m: the bottom ladder is uniform in ln s


@dataclass
class MapPlan:
    """The depth ladders and zones of a map set (derived from the settings, the mover and the coil height)."""

    top: tuple      # (levels, u0, per_u) of the field maps' logarithmic ladder at the coil tops (even steps)
    bottom: tuple   # the same at the coil bottoms
    moments: bool   # moment maps at every second top level and at every bottom level
    x_in: float     # the near zone's half width (m)
    sc: float
    upper: tuple = (0, 0.0)  # (n_up, h): levels s_0 - n_up h .. s_0 - h above the ladder (n_up even)

    @property
    def top_levels(self):
        """Every top level, from the highest (most negative depth) down: the upper levels, then the ladder."""
        n_up, h = self.upper
        s0 = self.top[0][0]
        return [s0 - (n_up - i) * h for i in range(n_up)] + list(self.top[0])

    def describe(self):
        lev = self.top_levels
        d = {"top_depth_m": [lev[0], lev[-1]], "top_levels": len(lev), "upper_levels": int(self.upper[0]),
             "bottom_depth_m": [self.bottom[0][0], self.bottom[0][-1]], "bottom_levels": len(self.bottom[0]),
             "near_zone_m": float(self.x_in)}
        if self.moments:
            d["moment_levels"] = [len(lev[::2]), len(self.bottom[0])]
        return d


def plan_maps(layout, settings, coil_height):
    s = settings
    levels, u0, per_u = depth_levels(s.min_gap, s.max_gap, s.levels_per_octave, s.depth_scale)
    if (len(levels) - 1) % 2:  # the moment integration takes the top levels in pairs
        levels.append(_s_of_u(u0 + len(levels) / per_u, s.depth_scale))
    n_up = int(math.ceil((s.min_gap + s.max_height) / s.height_step - 1e-9)) if s.max_height > 0 else 0
    n_up += n_up % 2  # in pairs too
    top_min = levels[0] - n_up * s.height_step
    ez_min = math.cos(s.max_tilt)
    bottom = depth_levels(top_min + coil_height * ez_min, levels[-1] + coil_height,
                          s.bottom_levels_per_octave, BOTTOM_DEPTH_SCALE)
    x_in = float(min(s.extent, np.abs(layout.footprint).max() + s.near_margin))
    return MapPlan((levels, u0, per_u), bottom, s.max_tilt > 0, x_in, s.depth_scale, (n_up, float(s.height_step)))
