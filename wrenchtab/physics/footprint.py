"""Magnet footprints: where a mover flying level covers the floor, and how far apart two are."""
import numpy as np

from .kernels import footprint as _fast


def footprint(mover, pose):
    """Corners (4, 2) of ``mover``'s magnet footprint (its magnets' x-y bounding box) at ``pose``
    (m, rad), system frame, counter-clockwise (tilt ignored: the movers fly level)."""
    out = np.empty((4, 2))
    _fast.corners(np.array([mover.xy_bounds()]), np.array([pose], dtype=float), 0, out)
    return out


def edge_clearance(a, b):
    """Smallest distance (m) between two footprints a, b (4, 2 corners, counter-clockwise); 0 when
    they overlap."""
    a = np.ascontiguousarray(a, dtype=float)
    b = np.ascontiguousarray(b, dtype=float)
    return float(_fast.gap(a, b)) if _fast.separated(a, b) else 0.0
