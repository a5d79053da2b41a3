"""Building the map sets: the field and moment maps of a mover, level by level, by lattice
convolution of per-vertex kernel grids (``kernels.map_build``) or by direct sums."""
import math
import time

import numpy as np

from wrenchtab.base.progress import reporter
from wrenchtab.errors import GeometryError
from wrenchtab.physics.fieldmap.kernels import map_build as _build
from wrenchtab.physics.fieldmap.plan import BOTTOM_DEPTH_SCALE, Grid, _spacing


ZFAR_DEPTH = 300.0        # m below the magnets: the antiderivatives' lower end (A(-inf) subtracted per vertex)
MOMENT_DEPTH = 1.0        # m: the moment integrals stop here (the neglected tail is ~ dipole / depth^2)
DEEP_DEPTH = 0.15         # m: below this the moments are integrated on a coarse grid
DEEP_SPACING = 0.0127     # m, that grid's target spacing
PANEL_WIDTH = 0.008       # m: widest depth-quadrature panel above DEEP_DEPTH
PANEL_GAUSS = 3           # Gauss points per depth panel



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


def _pack(levels, zone_grids, arrays, per_u, u0, sc, x_in, sym, n_up=0, h_up=0.0):
    """A map set tuple (data, ilev, flev, par) from per-level zone grids and their float64 values;
    a zone given the same array as the other zone of its level shares that grid. The first ``n_up``
    levels are the linear upper levels ``h_up`` apart; the ladder starts at ``levels[n_up]``."""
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
    par = np.array([u0, per_u, sc, x_in, sym, float(len(levels)), float(n_up), h_up, levels[n_up]])
    return data, ilev, flev, par


def _empty_set():
    return (np.zeros(1, np.float32), np.zeros((1, 2, 2), dtype=np.int64), np.zeros((1, 2, 2)),
            np.array([0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0]))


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


def build_map_set(layout, settings, plan, progress=None, desc="field map"):
    """Build the six map sets of a mover: the field maps at the coil tops and bottoms, and first-
    and higher-order moment maps at both (the higher orders on the far grid only).

    Order: the bottom field maps; the moments from MOMENT_DEPTH up to the deepest top level
    (Gauss panels on the far grid, coarser below DEEP_DEPTH), stored at the bottom levels; then
    the top field levels from the deepest up to the highest upper level, the moments following them
    by Simpson's rule over pairs of levels (uniform in u on the ladder, in s above it) on the near
    and the far grid.
    """
    s = settings
    sym = layout.symmetry != 0.0
    pitch = layout.pitch
    far = Grid.covering(s.extent, _spacing(s.far_spacing, pitch), sym)
    near_m = Grid.covering(plan.x_in, _spacing(s.moment_spacing, pitch), sym)
    deep = Grid.covering(s.extent + 4 * DEEP_SPACING, _spacing(DEEP_SPACING, pitch), sym)
    _, u0, per_u = plan.top
    n_up, h_up = plan.upper
    levels = plan.top_levels  # the upper levels (above the ladder), then the ladder

    def near_grid(lev):
        h = s.upper_spacing if lev < levels[n_up] else min(s.spacing_factor * lev, s.max_spacing)
        return Grid.covering(plan.x_in, _spacing(h, pitch), sym)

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
    bar = reporter(progress, desc, "eval", total=total, delay=3.0, leave=False)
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
                    if k < K:  # Simpson over levels k, k + 1, k + 2 (uniform in u, or in s above the ladder)
                        ds = levels[k + 2] - levels[k]
                        _build.moment_step(q_near, ds)
                        _build.moment_step(q_far, ds)
                        for (kk, an, af), wsimp in zip(recent[-3:], (1.0, 4.0, 1.0)):
                            sg = levels[kk]
                            if k >= n_up:  # ds = s sc / (sc + s) du on the ladder
                                w = wsimp / (3.0 * per_u) * sg * s.depth_scale / (s.depth_scale + sg)
                            else:
                                w = wsimp / 3.0 * h_up
                            _build.moment_add(q_near, an, w, sg - levels[k])
                            _build.moment_add(q_far, af, w, sg - levels[k])
                    m1vals.append((_first_order(q_near), _first_order(q_far)))
                    m23vals.append(_higher_order(q_far))
                    recent = recent[-1:]
            if g0 != far and g0 != near_m:
                builder.forget(g0)
        top = _pack(levels, tgrids, tvals, per_u, u0, plan.sc, plan.x_in, layout.symmetry, n_up, h_up)
        if plan.moments:
            mlev = levels[::2]
            m1top = _pack(mlev, [(near_m, far)] * len(mlev), m1vals[::-1], per_u / 2, u0, plan.sc, plan.x_in,
                          layout.symmetry, n_up // 2, 2 * h_up)
            m23top = _pack(mlev, [(far, far)] * len(mlev), [(v, v) for v in m23vals[::-1]], per_u / 2, u0, plan.sc,
                           plan.x_in, layout.symmetry, n_up // 2, 2 * h_up)
    finally:
        bar.close()
    return {"top": top, "bottom": bottom, "m1top": m1top, "m23top": m23top, "m1bottom": m1bottom,
            "m23bottom": m23bottom, "seconds": time.perf_counter() - t0}


def _first_order(q):
    """The first-order moment map values (Q1 x, y, z, Q2_z) of a moment state (Q1, Q2, Q3), float32."""
    return np.ascontiguousarray(q[..., [0, 1, 2, 5]], dtype=np.float32)


def _higher_order(q):
    """The higher-order moment map values (Q2, Q3) of a moment state, float32."""
    return np.ascontiguousarray(q[..., 3:9], dtype=np.float32)


