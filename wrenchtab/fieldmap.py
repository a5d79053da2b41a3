"""Field maps of a cuboid mover: the wrench matrix for many magnets at small gaps, in milliseconds.

The direct model costs (quadrature points) x (magnets) per pose; for the 120-magnet Halbach
array that is seconds, and its default quadrature is not converged below a few millimetres of
gap. The map model instead

* integrates the field **exactly along the coil height**: for a vertical line of the mover frame,
  int B dz and int z B_z dz have closed forms per cuboid vertex (``wrenchtab.kernels.columns``);
* tabulates those integrals **once per mover** on lateral grids at a ladder of depths below the
  magnets (the *field maps*: A = int B dz and P4, see ``kernels.columns``), built by a lattice
  convolution of per-vertex kernel grids, and, for tilted movers, the depth moments
  Q_n = int tau^n B (n = 1, 2, 3, the *moment maps*) by depth quadrature of A;
* sums the coil as **columns** of its planform on a rule chosen from the coil's effective gap
  (``wrenchtab.column_rules``), each column from map lookups (bicubic in-plane, quadratic over
  three depth levels), with a lateral Taylor series in the tilt for tilted columns
  (``kernels.mapwrench``).

Every map set is cached on disk, keyed by a hash of the mover's magnets, the map settings and
the coil height (``$WRENCHTAB_CACHE`` or ``~/.cache/wrenchtab``, ``fieldmaps/``); a corrupt or
foreign file is rebuilt. Poses or coils the maps do not cover raise ``PoseError`` naming the
quantity, its value and the covered range. The physics, the rules and the error budget are in
docs/field-map.md.
"""
from dataclasses import dataclass, field
import datetime
import hashlib
import json
import math
import os
from pathlib import Path
import sys
import time
from typing import Tuple

import numpy as np

from .column_rules import coil_column_rule
from .errors import GeometryError, PoseError
from .kernels import mapbuild as _build
from .kernels import mapcoverage as _cover
from .kernels import mapwrench as _fast

FORMAT = "wrenchtab-fieldmap"
FORMAT_VERSION = 2
DEG = math.pi / 180
ZFAR_DEPTH = 300.0        # m below the magnets: the antiderivatives' lower end (A(-inf) subtracted per vertex)
MOMENT_DEPTH = 1.0        # m: the moment integrals stop here (the neglected tail is ~ dipole / depth^2)
DEEP_DEPTH = 0.15         # m: below this the moments are integrated on a coarse grid
DEEP_SPACING = 0.0127     # m, that grid's target spacing
PANEL_WIDTH = 0.008       # m: widest depth-quadrature panel above DEEP_DEPTH
PANEL_GAUSS = 3           # Gauss points per depth panel

DEFAULT_COLUMN_SPACING = ((0.0, 1.4e-3), (1e-3, 1.5e-3), (2e-3, 2.6e-3), (4e-3, 3.0e-3), (8e-3, 3.5e-3))


def _pos(v, what, unit="m", allow_zero=False):
    if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            and (v > 0 or (allow_zero and v == 0))):
        raise GeometryError(f"map {what} = {v!r} {unit}; expected a number {'>= 0' if allow_zero else '> 0'}")
    return float(v)


def _count(v, what, lo, hi):
    if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and lo <= v <= hi):
        raise GeometryError(f"map {what} = {v!r}; expected an integer in {lo} .. {hi}")
    return int(v)


@dataclass(frozen=True)
class MapSettings:
    """Resolution and reach of a field-map model (SI units; every field is recorded by ``describe``).

    Parameters
    ----------
    min_gap, max_gap : float
        Depth range (m) of the top maps below the magnets' bottom plane: every coil's top face must
        lie within it (the gap is the smallest depth of the top face).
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
    tilt_column_spacing: Tuple[float, float, float] = (4e-3, 8e-3, 16e-3)

    def __post_init__(self):
        set_ = object.__setattr__
        for name in ("min_gap", "max_gap", "depth_scale", "spacing_factor", "max_spacing", "extent",
                     "far_spacing", "moment_spacing", "bottom_column_spacing"):
            set_(self, name, _pos(getattr(self, name), name, "" if name == "spacing_factor" else "m"))
        set_(self, "near_margin", _pos(self.near_margin, "near_margin", allow_zero=True))
        set_(self, "max_tilt", _pos(self.max_tilt, "max_tilt", "rad", allow_zero=True))
        if self.max_tilt > 10 * DEG:
            raise GeometryError(f"map max_tilt = {self.max_tilt!r} rad; expected at most 10 deg "
                                f"({10 * DEG:.4g} rad): the tilt series is validated to 2 deg")
        if self.max_gap <= self.min_gap:
            raise GeometryError(f"map max_gap = {self.max_gap} m is not above min_gap = {self.min_gap} m")
        set_(self, "levels_per_octave", _count(self.levels_per_octave, "levels_per_octave", 1, 32))
        set_(self, "bottom_levels_per_octave", _count(self.bottom_levels_per_octave, "bottom_levels_per_octave", 1, 64))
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
        return {"min_gap_m": self.min_gap, "max_gap_m": self.max_gap, "levels_per_octave": self.levels_per_octave,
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
        names = {"min_gap_m": "min_gap", "max_gap_m": "max_gap", "levels_per_octave": "levels_per_octave",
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


# ---------------------------------------------------------------------------------------------
# the mover as the maps see it


@dataclass
class MoverLayout:
    """What the map builder needs to know about a cuboid mover."""

    arrays: object            # pack_mover(...) arrays
    zb: float                 # z of the magnets' bottom plane, mover frame (m)
    footprint: np.ndarray     # (x0, x1, y0, y1) of the magnets, mover frame (m)
    symmetry: float           # -1: V(Rz90 x) = -Rz90 V(x); +1: = +Rz90 V(x); 0: none
    pitch: float              # lattice pitch of the magnet vertices in x and y (m), or 0: no lattice
    origin: np.ndarray        # lattice origin (x, y) (m)
    n_cells: Tuple[int, int]  # lattice cells spanned in x and y
    groups: list = field(default_factory=list)  # (rot, d, sd, c, zv, ci, cj, w) per group


def map_support(mover):
    """None when ``mover`` can use field maps, else the reason it cannot (a sentence)."""
    for k, m in enumerate(mover.magnets):
        if m.shape != "cuboid":
            return f"magnet {k} is a {m.shape}; field maps are built for cuboid magnets only"
        rot, _ = m.kernel_frame()
        if not np.any(np.isclose(np.abs(rot[2]), 1.0, atol=1e-9)):
            return (f"magnet {k} has no axis along the mover's z; the column integrals need every cuboid "
                    "to have one (no tilted magnets)")
    return None


def _lattice(values, tol=1e-9):
    """(pitch, origin) with every value = origin + integer * pitch, or (0, min) if there is none
    with a pitch of at least 1/64 of the smallest spacing."""
    v = np.unique(np.round(np.asarray(values) / tol) * tol)
    if len(v) == 1:
        return 1.0, float(v[0])
    diffs = np.diff(v)
    d0 = diffs.min()
    for k in range(1, 65):
        p = d0 / k
        n = (v - v[0]) / p
        if np.all(np.abs(n - np.round(n)) * p < tol):
            return float(p), float(v[0])
    return 0.0, float(v[0])


def _rz90_partner(mover, sign):
    """True when every magnet has a partner at Rz90 of its centre with magnetisation sign * Rz90 of its own."""
    rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    info = []
    for m in mover.magnets:
        rot, half = m.kernel_frame()
        ext = np.abs(rot) @ half  # half extents along the mover axes
        info.append((m.center, ext, rot[:, 2] * m.remanence))
    for c, ext, mag in info:
        c2 = rz @ c
        ext2 = np.array([ext[1], ext[0], ext[2]])
        mag2 = sign * (rz @ mag)
        if not any(np.abs(c2 - pc).max() < 1e-9 and np.abs(ext2 - pe).max() < 1e-9 and np.abs(mag2 - pm).max() < 1e-9
                   for pc, pe, pm in info):
            return False
    return True


def mover_layout(mover):
    """Analyse a cuboid mover for the map builder: bottom plane, footprint, symmetry, vertex lattice."""
    from .mover import pack_mover
    why = map_support(mover)
    if why:
        raise GeometryError(f"mover {mover.name!r}: {why}")
    arrays = pack_mover(mover)
    verts = []  # (x, y, z, orientation key, weight)
    lows, xs, ys = [], [], []
    for m in range(len(mover.magnets)):
        r = arrays.rot[m]
        h = arrays.dims[m, 1]
        for face in range(2):
            zf = h if face == 0 else -h
            sig = 1.0 if face == 0 else -1.0
            for k in range(arrays.nvert[m]):
                v = arrays.center[m] + r @ np.array([arrays.verts[m, k, 0], arrays.verts[m, k, 1], zf])
                verts.append((v, m, sig * arrays.signs[m, k]))
                xs.append(v[0])
                ys.append(v[1])
                lows.append(v[2])
    zb = float(min(lows))
    footprint = np.array([min(xs), max(xs), min(ys), max(ys)])
    symmetry = -1.0 if _rz90_partner(mover, -1.0) else (1.0 if _rz90_partner(mover, 1.0) else 0.0)
    px, ox = _lattice(xs)
    py, oy = _lattice(ys)
    pitch = px if (px > 0 and py > 0 and abs(px - py) < 1e-12) else 0.0
    layout = MoverLayout(arrays, zb, footprint, symmetry, pitch, np.array([ox, oy]), (0, 0))
    if pitch > 0:
        groups = {}
        for v, m, w in verts:
            r = arrays.rot[m]
            key = (tuple(np.round(r.ravel(), 9)), round(v[2], 12), arrays.remanence[m])
            g = groups.setdefault(key, {"rot": r, "zv": v[2], "c": arrays.remanence[m] / (4 * math.pi), "w": {}})
            ij = (int(round((v[0] - ox) / pitch)), int(round((v[1] - oy) / pitch)))
            g["w"][ij] = g["w"].get(ij, 0.0) + w
        ncx = int(round((footprint[1] - ox) / pitch))
        ncy = int(round((footprint[3] - oy) / pitch))
        layout.n_cells = (ncx, ncy)
        for g in groups.values():
            items = [(ij, w) for ij, w in g["w"].items() if w != 0.0]
            if not items:
                continue
            r = g["rot"]
            d = int(np.argmax(np.abs(r[2])))
            sd = 1.0 if r[2, d] > 0 else -1.0
            layout.groups.append((np.ascontiguousarray(r), d, sd, g["c"], g["zv"],
                                  np.array([ij[0] for ij, _ in items], dtype=np.int64),
                                  np.array([ij[1] for ij, _ in items], dtype=np.int64),
                                  np.array([w for _, w in items])))
    return layout


# ---------------------------------------------------------------------------------------------
# level plans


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


# ---------------------------------------------------------------------------------------------
# building


class _Builder:
    """Evaluates the map quantities on grids, by lattice convolution or directly, and reports progress.

    The per-vertex kernel at the far end (``ZFAR_DEPTH``) depends on the grid only, not on the
    depth, so it is computed once per group and grid and reused by every level on that grid.
    """

    def __init__(self, layout, bar=None):
        self.L = layout
        self.bar = bar
        self.zfar = layout.zb - ZFAR_DEPTH
        self._far = {}

    def _kernel_size(self, grid):
        n = int(round(self.L.pitch / grid.h))
        if abs(n * grid.h - self.L.pitch) > 1e-9 * self.L.pitch:
            raise GeometryError(f"map grid spacing {grid.h} m does not divide the lattice pitch {self.L.pitch} m")
        return n, self.L.n_cells[0] * n, self.L.n_cells[1] * n

    def cost(self, grid, with_far=False):
        """Work of one evaluation on ``grid`` (kernel evaluations), for the progress bar."""
        if self.L.pitch > 0:
            n, kx, ky = self._kernel_size(grid)
            return (grid.n + kx) * (grid.n + ky) * len(self.L.groups) * (2 if with_far else 1)
        return grid.n * grid.n * len(self.L.arrays.center) * 1.2

    def values(self, grid, s, nq=4):
        """(n, n, 4) float64: A0, A1, A2, P4 at depth ``s`` on ``grid`` (only the first ``nq`` filled)."""
        L = self.L
        z = L.zb - s
        out = np.zeros((grid.n, grid.n, 4))
        work = 0.0
        if L.pitch > 0:
            n, kx, ky = self._kernel_size(grid)
            kgrid = np.empty((grid.n + kx, grid.n + ky, 4))
            dx0 = grid.x0 - L.origin[0] - kx * grid.h
            dy0 = grid.x0 - L.origin[1] - ky * grid.h
            for g, (rot, d, sd, c, zv, ci, cj, w) in enumerate(L.groups):
                key = (g, grid.x0, grid.h, grid.n)
                far = self._far.get(key)
                if far is None:
                    far = np.empty_like(kgrid)
                    _build.vertex_kernel_grid(rot, d, sd, c, self.zfar - zv, dx0, dy0, grid.h, far)
                    self._far[key] = far
                    work += far.shape[0] * far.shape[1]
                _build.vertex_kernel_grid(rot, d, sd, c, z - zv, dx0, dy0, grid.h, kgrid)
                kgrid -= far
                work += kgrid.shape[0] * kgrid.shape[1]
                _build.scatter_vertex_weights(kgrid, ci, cj, w, n, kx, ky, nq, out)
        else:
            A = L.arrays
            _build.map_grid_direct(grid.x0, grid.x0, grid.h, z, self.zfar, A.center, A.rot, A.dims, A.remanence,
                                   A.verts, A.signs, A.nvert, out)
            work = self.cost(grid)
        if self.bar is not None:
            self.bar.update(work)
        return out

    def forget(self, grid):
        """Drop the far-end kernels of ``grid`` (no more levels on it)."""
        for key in [k for k in self._far if k[1:] == (grid.x0, grid.h, grid.n)]:
            del self._far[key]


def _pack(levels, zone_grids, arrays, per_u, u0, sc, x_in, sym):
    """A map set tuple (data, ilev, flev, par) from per-level zone grids and their float64 values;
    a zone given the same array as the other zone of its level shares that grid."""
    ilev = np.zeros((len(levels), 2, 2), dtype=np.int64)
    flev = np.zeros((len(levels), 2, 2))
    chunks = []
    off = 0
    for k in range(len(levels)):
        for zone in range(2):
            g, a = zone_grids[k][zone], arrays[k][zone]
            if zone == 1 and a is arrays[k][0]:
                ilev[k, 1] = ilev[k, 0]
                flev[k, 1] = flev[k, 0]
                continue
            ilev[k, zone] = (g.n, off)
            flev[k, zone] = (g.x0, 1.0 / g.h)
            chunks.append(np.ascontiguousarray(a, dtype=np.float32).ravel())
            off += chunks[-1].size
    data = np.concatenate(chunks) if chunks else np.zeros(1, np.float32)
    par = np.array([u0, per_u, sc, x_in, sym, float(len(levels))])
    return data, ilev, flev, par


def _empty_set():
    return (np.zeros(1, np.float32), np.zeros((1, 2, 2), dtype=np.int64), np.zeros((1, 2, 2)),
            np.array([0.0, 1.0, 1.0, 0.0, 0.0, 1.0]))


BOTTOM_DEPTH_SCALE = 1.0  # m: the bottom ladder is uniform in ln s


@dataclass
class MapPlan:
    """The depth ladders and zones of a map set (derived from the settings, the mover and the coil height)."""

    top: tuple      # (levels, u0, per_u) of the field maps at the coil tops (an even number of steps)
    bottom: tuple   # the same at the coil bottoms
    moments: bool   # moment maps at every second top level and at every bottom level
    x_in: float     # the near zone's half width (m)
    sc: float

    def describe(self):
        d = {"top_depth_m": [self.top[0][0], self.top[0][-1]], "top_levels": len(self.top[0]),
             "bottom_depth_m": [self.bottom[0][0], self.bottom[0][-1]], "bottom_levels": len(self.bottom[0]),
             "near_zone_m": float(self.x_in)}
        if self.moments:
            d["moment_levels"] = [len(self.top[0][::2]), len(self.bottom[0])]
        return d


def plan_maps(layout, settings, coil_height):
    s = settings
    levels, u0, per_u = depth_levels(s.min_gap, s.max_gap, s.levels_per_octave, s.depth_scale)
    if (len(levels) - 1) % 2:  # the moment integration takes the top levels in pairs
        levels.append(_s_of_u(u0 + len(levels) / per_u, s.depth_scale))
    ez_min = math.cos(s.max_tilt)
    bottom = depth_levels(s.min_gap + coil_height * ez_min, levels[-1] + coil_height,
                          s.bottom_levels_per_octave, BOTTOM_DEPTH_SCALE)
    x_in = float(min(s.extent, np.abs(layout.footprint).max() + s.near_margin))
    return MapPlan((levels, u0, per_u), bottom, s.max_tilt > 0, x_in, s.depth_scale)


def _mid_panels(plan):
    """Depth panels (a, b, deep) of the moment integration below the top maps, deepest first."""
    top_end = plan.top[0][-1]
    bots = plan.bottom[0]
    deep_start = max(DEEP_DEPTH, bots[-1] * 1.1)
    cps = {top_end, deep_start} | set(bots)
    s = top_end
    while s < deep_start:  # panels at most PANEL_WIDTH wide and sqrt(2) in ratio
        nxt = min(deep_start, s + min(PANEL_WIDTH, (math.sqrt(2) - 1) * s))
        inside = [c for c in cps if s < c < nxt]
        s = min(inside) if inside else nxt
        cps.add(s)
    s = deep_start
    while s < MOMENT_DEPTH:
        s = min(MOMENT_DEPTH, 2 * s)
        cps.add(s)
    cps = sorted(cps)
    return [(a, b, a >= deep_start - 1e-12) for a, b in zip(cps[:-1], cps[1:])][::-1]


def _moment_gauss(builder, q, grid, a, b):
    """Move the moment state ``q`` from depth b up to a, with Gauss nodes of A in ln(depth)."""
    _build.moment_step(q, b - a)
    xg, wg = np.polynomial.legendre.leggauss(PANEL_GAUSS)
    ua, ub = math.log(a), math.log(b)
    for x, w in zip(xg, wg):
        sg = math.exp(0.5 * (ua + ub) + 0.5 * (ub - ua) * x)
        _build.moment_add(q, builder.values(grid, sg, nq=3), 0.5 * (ub - ua) * w * sg, sg - a)


def _regrid(src, sgrid, dgrid):
    dst = np.empty((dgrid.n, dgrid.n, src.shape[2]))
    _build.regrid_bicubic(src, sgrid.x0, sgrid.h, dst, dgrid.x0, dgrid.h)
    return dst


def build_map_set(layout, settings, plan, progress=None):
    """Build the six map sets of a mover: the field maps at the coil tops and bottoms, and first-
    and higher-order moment maps at both (the higher orders on the far grid only).

    Order: the bottom field maps; the moments from MOMENT_DEPTH up to the deepest top level
    (Gauss panels on the far grid, coarser below DEEP_DEPTH), stored at the bottom levels; then
    the top field levels from the deepest up, the moments following them by Simpson's rule over
    pairs of levels (uniform in u) on the near and the far grid.
    """
    s = settings
    sym = layout.symmetry != 0.0
    pitch = layout.pitch
    far = Grid.covering(s.extent, _spacing(s.far_spacing, pitch), sym)
    near_m = Grid.covering(plan.x_in, _spacing(s.moment_spacing, pitch), sym)
    deep = Grid.covering(s.extent + 4 * DEEP_SPACING, _spacing(DEEP_SPACING, pitch), sym)
    levels, u0, per_u = plan.top

    def near_grid(lev):
        return Grid.covering(plan.x_in, _spacing(min(s.spacing_factor * lev, s.max_spacing), pitch), sym)

    est = _Builder(layout)
    total = sum(est.cost(near_grid(lev)) for lev in levels) + (len(levels) + len(plan.bottom[0])) * est.cost(far)
    grids = {near_grid(lev) for lev in levels} | {far}
    if plan.moments:
        mid = _mid_panels(plan)
        total += sum(PANEL_GAUSS * est.cost(deep if dp else far) for _, _, dp in mid)
        total += sum(est.cost(near_m) for lev in levels if near_grid(lev) != near_m)
        grids |= {deep, near_m}
    if layout.pitch > 0:
        total += sum(est.cost(g) for g in grids)  # the far-end kernels, once per grid
    bar = progress(total) if progress else None
    builder = _Builder(layout, bar)
    t0 = time.perf_counter()
    try:
        bl = plan.bottom[0]
        bvals = [builder.values(far, lev) for lev in bl]
        bottom = _pack(bl, [(far, far)] * len(bl), [(v, v) for v in bvals], plan.bottom[2], plan.bottom[1],
                       BOTTOM_DEPTH_SCALE, plan.x_in, layout.symmetry)
        m1bottom = m23bottom = m1top = m23top = _empty_set()
        q_far = q_near = None
        if plan.moments:
            q = np.zeros((deep.n, deep.n, 9))
            grid = deep
            stored = {}
            for a, b, dp in mid:
                if not dp and grid is deep:
                    q = _regrid(q, deep, far)
                    builder.forget(deep)
                    grid = far
                _moment_gauss(builder, q, grid, a, b)
                for lev in bl:
                    if abs(lev - a) < 1e-15:
                        stored[lev] = q.copy()
            m1 = [_first_order(stored[lev]) for lev in bl]
            m23 = [_higher_order(stored[lev]) for lev in bl]
            m1bottom = _pack(bl, [(far, far)] * len(bl), [(v, v) for v in m1], plan.bottom[2], plan.bottom[1],
                             BOTTOM_DEPTH_SCALE, plan.x_in, layout.symmetry)
            m23bottom = _pack(bl, [(far, far)] * len(bl), [(v, v) for v in m23], plan.bottom[2], plan.bottom[1],
                              BOTTOM_DEPTH_SCALE, plan.x_in, layout.symmetry)
            q_far = q
            q_near = _regrid(q_far, far, near_m)
        del bvals
        # top levels, deepest first
        K = len(levels) - 1
        tgrids, tvals = [None] * (K + 1), [None] * (K + 1)
        m1vals, m23vals = [], []
        recent = []  # (level index, A near-moment grid, A far grid) of the last levels
        for k in range(K, -1, -1):
            g0 = near_grid(levels[k])
            v0 = builder.values(g0, levels[k])
            v1 = builder.values(far, levels[k])
            tgrids[k] = (g0, far)
            tvals[k] = (v0.astype(np.float32), v1.astype(np.float32))
            if plan.moments:
                a_near = v0 if g0 == near_m else builder.values(near_m, levels[k], nq=3)
                recent.append((k, a_near, v1))
                if k == K or (K - k) % 2 == 0:
                    if k < K:  # Simpson over levels k, k + 1, k + 2 (uniform in u)
                        ds = levels[k + 2] - levels[k]
                        _build.moment_step(q_near, ds)
                        _build.moment_step(q_far, ds)
                        for (kk, an, af), wsimp in zip(recent[-3:], (1.0, 4.0, 1.0)):
                            sg = levels[kk]
                            w = wsimp / (3.0 * per_u) * sg * s.depth_scale / (s.depth_scale + sg)
                            _build.moment_add(q_near, an, w, sg - levels[k])
                            _build.moment_add(q_far, af, w, sg - levels[k])
                    m1vals.append((_first_order(q_near), _first_order(q_far)))
                    m23vals.append(_higher_order(q_far))
                    recent = recent[-1:]
            if g0 != far and g0 != near_m:
                builder.forget(g0)
        top = _pack(levels, tgrids, tvals, per_u, u0, plan.sc, plan.x_in, layout.symmetry)
        if plan.moments:
            mlev = levels[::2]
            m1top = _pack(mlev, [(near_m, far)] * len(mlev), m1vals[::-1], per_u / 2, u0, plan.sc, plan.x_in,
                          layout.symmetry)
            m23top = _pack(mlev, [(far, far)] * len(mlev), [(v, v) for v in m23vals[::-1]], per_u / 2, u0, plan.sc,
                           plan.x_in, layout.symmetry)
    finally:
        if bar is not None:
            bar.close()
    return {"top": top, "bottom": bottom, "m1top": m1top, "m23top": m23top, "m1bottom": m1bottom,
            "m23bottom": m23bottom, "seconds": time.perf_counter() - t0}


def _first_order(q):
    """The first-order moment map values (Q1 x, y, z, Q2_z) of a moment state (Q1, Q2, Q3), float32."""
    return np.ascontiguousarray(q[..., [0, 1, 2, 5]], dtype=np.float32)


def _higher_order(q):
    """The higher-order moment map values (Q2, Q3) of a moment state, float32."""
    return np.ascontiguousarray(q[..., 3:9], dtype=np.float32)


# ---------------------------------------------------------------------------------------------
# cache


def cache_dir():
    """Where field maps are cached: ``$WRENCHTAB_CACHE``, else ``$XDG_CACHE_HOME/wrenchtab``, else
    ``~/.cache/wrenchtab``; maps live in its ``fieldmaps/``."""
    root = os.environ.get("WRENCHTAB_CACHE")
    if not root:
        root = os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
                            "wrenchtab")
    return Path(root) / "fieldmaps"


def map_identity(mover, settings, coil_height):
    """The content the cache key is a hash of: the magnets, the settings, the coil height, the format."""
    maps = {k: v for k, v in settings.describe().items() if k not in _RULE_FIELDS}
    return {"format": FORMAT, "format_version": FORMAT_VERSION,
            "magnets": [m.describe() for m in mover.magnets], "settings": maps, "coil_height_m": coil_height}


_RULE_FIELDS = ("column_spacing_m", "bottom_column_spacing_m", "tilt_column_spacing_m")  # not in the maps


def map_key(identity):
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()


_SETS = ("top", "bottom", "m1top", "m23top", "m1bottom", "m23bottom")
_PARTS = ("data", "ilev", "flev", "par")


def _digest(maps):
    h = hashlib.sha256()
    for name in _SETS:
        for part, arr in zip(_PARTS, maps[name]):
            h.update(name.encode() + part.encode())
            h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


def _save(path, maps, meta):
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    arrays = {f"{n}_{p}": a for n in _SETS for p, a in zip(_PARTS, maps[n])}
    with open(tmp, "wb") as f:
        np.savez(f, meta=np.array(json.dumps(meta)), **arrays)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _load(path, key):
    """The cached maps at ``path`` if they are complete, ours and intact, else (None, reason)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("format") != FORMAT or meta.get("format_version") != FORMAT_VERSION:
                return None, "written by another format version"
            if meta.get("key") != key:
                return None, "built for another mover or other settings"
            maps = {n: tuple(z[f"{n}_{p}"] for p in _PARTS) for n in _SETS}
    except (OSError, ValueError, KeyError, EOFError, json.JSONDecodeError) as exc:
        return None, f"unreadable ({type(exc).__name__}: {exc})"
    except Exception as exc:  # zipfile.BadZipFile and friends: a damaged file
        return None, f"damaged ({type(exc).__name__})"
    if _digest(maps) != meta.get("sha256"):
        return None, "its checksum does not match (damaged)"
    maps["meta"] = meta
    return maps, None


class _Lock:
    """An exclusive lock file next to the cache entry, so that parallel workers build a map once."""

    def __init__(self, path):
        self.path = path.with_name(path.name + ".lock")
        self.f = None

    def __enter__(self):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.f = open(self.path, "a+")
        try:
            import fcntl
            fcntl.flock(self.f, fcntl.LOCK_EX)
        except (ImportError, OSError):
            pass
        return self

    def __exit__(self, *exc):
        try:
            import fcntl
            fcntl.flock(self.f, fcntl.LOCK_UN)
        except (ImportError, OSError):
            pass
        self.f.close()


def _tqdm_progress(desc):
    def make(total):
        try:
            from tqdm import tqdm
        except ImportError:
            return None
        return tqdm(total=total, desc=desc, unit="eval", unit_scale=True, delay=3.0, mininterval=1.0, file=sys.stderr,
                    dynamic_ncols=True, leave=False)
    return make


_LOADED = {}


def cache_path(mover, settings, coil_height):
    """Path of the cache file of ``mover``'s maps (it may not exist yet)."""
    return cache_dir() / f"{map_key(map_identity(mover, settings, coil_height))[:24]}.npz"


def load_or_build(mover, settings, coil_height, progress="tqdm", log=None):
    """The map set of ``mover`` for ``settings`` and coils of height ``coil_height`` (m): from this
    process, from the disk cache, or built (and cached). Returns a dict of map-set tuples and ``meta``."""
    identity = map_identity(mover, settings, coil_height)
    key = map_key(identity)
    if key in _LOADED:
        return _LOADED[key]
    path = cache_path(mover, settings, coil_height)
    with _Lock(path):
        maps, why = (None, "not built yet") if not path.exists() else _load(path, key)
        if maps is None:
            if log is not None and path.exists():
                log(f"field map cache {path} is {why}; rebuilding it")
            layout = mover_layout(mover)
            plan = plan_maps(layout, settings, coil_height)
            make = _tqdm_progress(f"field map of {mover.name}") if progress == "tqdm" else progress
            built = build_map_set(layout, settings, plan, make)
            meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "key": key, "identity": identity,
                    "plan": plan.describe(), "symmetry": layout.symmetry, "lattice_pitch_m": layout.pitch,
                    "zb_m": layout.zb, "footprint_m": layout.footprint.tolist(),
                    "build_seconds": built["seconds"],
                    "created": datetime.datetime.now(datetime.timezone.utc).astimezone().isoformat(timespec="seconds")}
            maps = {n: built[n] for n in _SETS}
            meta["sha256"] = _digest(maps)
            meta["bytes"] = int(sum(a.nbytes for n in _SETS for a in maps[n]))
            try:
                _save(path, maps, meta)
                meta["path"] = str(path)
            except OSError as exc:  # a read-only cache still gives a working model
                if log is not None:
                    log(f"could not write the field map cache {path}: {exc}")
            maps["meta"] = meta
        else:
            maps["meta"]["path"] = str(path)
    maps["meta"]["cache_path"] = str(path)
    _LOADED[key] = maps
    return maps


def forget_loaded():
    """Drop the maps held in this process (the disk cache stays)."""
    _LOADED.clear()


# ---------------------------------------------------------------------------------------------
# the model


def _pack_rules(coil, settings):
    rules = [coil_column_rule(coil, d) for _, d in settings.column_spacing]
    rules.append(coil_column_rule(coil, settings.bottom_column_spacing))
    rules += [coil_column_rule(coil, d) for d in settings.tilt_column_spacing]
    xy = np.ascontiguousarray(np.concatenate([r[0] for r in rules]))
    jv = np.ascontiguousarray(np.concatenate([r[1] for r in rules]))
    off = np.cumsum([0] + [len(r[0]) for r in rules]).astype(np.int64)
    edges = np.array([g for g, _ in settings.column_spacing])
    return (xy, jv, off, edges)


class MapWrenchModel:
    """Field-map wrench of a cuboid mover over a stator's coils (the ``field="map"`` model)."""

    def __init__(self, mover, coil, settings, progress="tqdm", log=None):
        self.mover = mover
        self.coil = coil
        self.settings = settings
        log = log if log is not None else (lambda m: print(m, file=sys.stderr))
        maps = load_or_build(mover, settings, coil.height, progress=progress, log=log)
        self.meta = maps["meta"]
        self.maps = tuple(maps[n] for n in _SETS)
        plan = self.meta["plan"]
        fp = np.asarray(self.meta["footprint_m"])
        a = coil.straight_half_length
        self.geo = np.array([a, coil.outer_corner_radius, coil.height, self.meta["zb_m"], *fp])
        self.rules = _pack_rules(coil, settings)
        self.top_range = tuple(plan["top_depth_m"])
        self.bottom_range = tuple(plan["bottom_depth_m"])
        self.limits = np.array([settings.max_tilt, *self.top_range, *self.bottom_range, settings.extent])

    def describe(self):
        """What was built: ranges, levels, size, where it is cached (not part of the model's identity)."""
        m = self.meta
        return {"cache_path": m.get("cache_path"), "bytes": m.get("bytes"), "build_seconds": m.get("build_seconds"),
                "plan": m.get("plan"), "symmetry": m.get("symmetry"), "lattice_pitch_m": m.get("lattice_pitch_m"),
                "columns": [int(v) for v in np.diff(self.rules[2])]}

    def check_coverage(self, poses, coil_xyz):
        """Raise PoseError when a coil at a pose is outside what the maps cover."""
        s = self.settings
        info = np.zeros(4)
        code = _cover.coverage_status(poses, coil_xyz, self.geo, self.limits, info)
        if code == _cover.COVERED:
            return
        p, c, v, v2 = int(info[0]), int(info[1]), info[2], info[3]
        q = poses[p]
        where = (f"at pose {p} (x, y, z) = ({q[0]:.6g}, {q[1]:.6g}, {q[2]:.6g}) m, (roll, pitch, yaw) = "
                 f"({q[3]:.6g}, {q[4]:.6g}, {q[5]:.6g}) rad")
        if code == _cover.TILT:
            if s.max_tilt == 0:
                raise PoseError(f"{where}: the mover is tilted by {v / DEG:.4g} deg, and this field map was built "
                                "without tilt maps (max_tilt = 0); expected roll = pitch = 0, a map with "
                                "max_tilt > 0, or FieldModel('exact')")
            raise PoseError(f"{where}: mover tilt (angle between its z axis and the coils' axis) = {v / DEG:.4g} deg "
                            f"is beyond the field map's {s.max_tilt / DEG:.4g} deg (the tilt series is validated for "
                            "roll and pitch within +-2 deg); expected a smaller tilt, or FieldModel('exact')")
        cc = coil_xyz[p if coil_xyz.shape[0] != 1 else 0, c]
        where += f", coil of K column {c} (top centre ({cc[0]:.6g}, {cc[1]:.6g}, {cc[2]:.6g}) m)"
        lo, hi = self.top_range
        if code == _cover.TOP_SHALLOW:
            if v <= 0:
                raise PoseError(f"{where}: the coil top reaches {-v * 1e3:.4g} mm above the magnets' bottom plane; "
                                "expected every coil below the magnets, with a gap of at least "
                                f"{lo * 1e3:.4g} mm (the field map's smallest depth)")
            raise PoseError(f"{where}: coil gap = {v * 1e3:.4g} mm (smallest depth of its top below the magnets' "
                            f"bottom plane) is below the field map's range [{lo * 1e3:.4g}, {hi * 1e3:.4g}] mm; "
                            "expected a larger gap, or FieldModel('exact')")
        if code == _cover.TOP_DEEP:
            raise PoseError(f"{where}: the coil top reaches {v * 1e3:.4g} mm below the magnets' bottom plane, "
                            f"beyond the field map's range [{lo * 1e3:.4g}, {hi * 1e3:.4g}] mm; expected a smaller "
                            "gap, a map with a larger max_gap, or FieldModel('exact')")
        if code == _cover.BOTTOM:
            blo, bhi = self.bottom_range
            raise PoseError(f"{where}: the coil bottom spans depths [{v * 1e3:.4g}, {v2 * 1e3:.4g}] mm below the "
                            f"magnets, outside the field map's [{blo * 1e3:.4g}, {bhi * 1e3:.4g}] mm; expected a "
                            "coil of the height the map was built for")
        raise PoseError(f"{where}: the coil reaches |x| or |y| = {v:.4g} m in the mover frame, outside the field "
                        f"map's extent |x|, |y| <= {s.extent:.4g} m; expected a coil nearer the mover, or a map "
                        "with a larger extent")

    def compute(self, poses, coil_xyz, serial=False):
        """K (P, 6, C) for poses (P, 6) and coil top centres (P or 1, C, 3), system frame."""
        poses = np.ascontiguousarray(poses, dtype=float)
        coil_xyz = np.ascontiguousarray(coil_xyz, dtype=float)
        self.check_coverage(poses, coil_xyz)
        out = np.empty((poses.shape[0], 6, coil_xyz.shape[1]))
        fn = _fast.map_wrench_batch_serial if serial else _fast.map_wrench_batch
        fn(poses, coil_xyz, self.geo, self.rules, *self.maps, out)
        return out
