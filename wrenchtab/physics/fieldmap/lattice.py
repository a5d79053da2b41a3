"""The mover as the field maps see it: bottom plane, footprint, quarter-turn symmetry and the
lattice of its magnets' vertices (which lets the maps be built by convolution)."""
from dataclasses import dataclass, field
import math
from typing import Tuple

import numpy as np

from wrenchtab.errors import GeometryError
from wrenchtab.physics.mover import pack_mover
from wrenchtab.physics.symmetry import quarter_turn_sign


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


def mover_layout(mover):
    """Analyse a cuboid mover for the map builder: bottom plane, footprint, symmetry, vertex lattice."""
    why = map_support(mover)
    if why:
        raise GeometryError(f"mover {mover.name!r}: {why}")
    arrays = pack_mover(mover)
    verts = []  # (x, y, z, orientation key, weight)
    lows, xs, ys = [], [], []
    for m in range(len(arrays.kind)):      # each magnetisation part of each magnet
        r = arrays.rot[m]
        h = arrays.dims[m, 1]
        for face in range(2):
            zf = h if face == 0 else -h
            sig = 1.0 if face == 0 else -1.0
            for k in range(arrays.nvert[m]):
                v = arrays.center[m] + r @ np.array([arrays.verts[m, k, 0], arrays.verts[m, k, 1], zf])
                verts.append((v, m, sig * arrays.signs[m, k] * arrays.remanence[m]))
                xs.append(v[0])
                ys.append(v[1])
                lows.append(v[2])
    zb = float(min(lows))
    footprint = np.array([min(xs), max(xs), min(ys), max(ys)])
    symmetry = float(quarter_turn_sign(mover))
    px, ox = _lattice(xs)
    py, oy = _lattice(ys)
    pitch = px if (px > 0 and py > 0 and abs(px - py) < 1e-12) else 0.0
    layout = MoverLayout(arrays, zb, footprint, symmetry, pitch, np.array([ox, oy]), (0, 0))
    if pitch > 0:
        groups = {}
        for v, m, w in verts:
            r = arrays.rot[m]
            # the field is linear in the remanence: it is in the vertex weights, so magnets that differ only
            # in remanence (a machine's scatter, the parts of a tilted magnetisation) share a group
            key = (tuple(np.round(r.ravel(), 9)), round(v[2], 12))
            g = groups.setdefault(key, {"rot": r, "zv": v[2], "c": 1.0 / (4 * math.pi), "w": {}})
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


