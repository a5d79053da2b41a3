"""In-plane column rules of the coil winding: where the field-map model integrates along the coil axis.

The map model integrates the field exactly along the coil height (``wrenchtab.physics.fieldmap.kernels.map_wrench``),
so a coil reduces to *columns*: points of the winding's planform with the current per unit length
of winding height they carry. The rules here are composite Gauss-Legendre rules with a prescribed
point spacing: every straight section gets round(length / spacing) points along and across the
winding, every corner the same radial points and, per radial point, angular points in proportion
to its arc length (so the corners are as fine as the straight sections).
"""
from functools import lru_cache
import math

import numpy as np

from wrenchtab.errors import GeometryError


def _gauss_points(a, b, n, order):
    """n Gauss points on [a, b]: ceil(n / order) equal panels with orders as equal as possible."""
    panels = max(1, int(math.ceil(n / order)))
    orders = [n // panels + (1 if i < n % panels else 0) for i in range(panels)]
    edges = np.linspace(a, b, panels + 1)
    pts, wts = [], []
    for (e0, e1), o in zip(zip(edges[:-1], edges[1:]), orders):
        x, w = np.polynomial.legendre.leggauss(o)
        pts.append(0.5 * (e0 + e1) + 0.5 * (e1 - e0) * x)
        wts.append(0.5 * (e1 - e0) * w)
    return np.concatenate(pts), np.concatenate(wts)


@lru_cache(maxsize=64)
def coil_column_rule(coil, spacing, order=6):
    """Columns of the winding of ``coil`` at point spacing ``spacing``.

    Parameters
    ----------
    coil : CoilGeometry
    spacing : float
        Target distance between neighbouring columns (m), > 0.
    order : int
        Largest Gauss order per panel.

    Returns
    -------
    xy : ndarray, shape (N, 2)
        Column positions in the coil frame (m).
    current : ndarray, shape (N, 2)
        Current per unit winding height of each column per ampere, area weight * J * tangent
        (A m / m per A), counter-clockwise seen from +z. Both read-only.

    Notes
    -----
    The corners' Jacobian (rho) is folded into the weights; the weights of each section sum to
    its area exactly. Quarter 0 (right straight section and upper-right corner) is rotated by
    0, 90, 180 and 270 degrees for the others.
    """
    if not (isinstance(spacing, (int, float)) and math.isfinite(spacing) and spacing > 0):
        raise GeometryError(f"column spacing = {spacing!r} m; expected a number > 0")
    rc = coil.winding_thickness
    a = coil.straight_half_length
    r_in = coil.inner_corner_radius
    jmag = coil.current_density_per_ampere
    n_along = max(2, int(round(2 * a / spacing)))
    n_rad = max(2, int(round(rc / spacing)))
    along, w_along = _gauss_points(-a, a, n_along, order)
    rad, w_rad = _gauss_points(0.0, rc, n_rad, order)
    if a <= 0:
        w_along = np.zeros_like(w_along)
    R, PH, WC = [], [], []
    for r, wr in zip(r_in + rad, w_rad):
        n_phi = max(2, int(round(r * 0.5 * math.pi / spacing)))
        phi, w_phi = _gauss_points(0.0, 0.5 * math.pi, n_phi, order)
        R.append(np.full(n_phi, r))
        PH.append(phi)
        WC.append(wr * w_phi * r)
    R, PH, WC = np.concatenate(R), np.concatenate(PH), np.concatenate(WC)
    X, Y = np.meshgrid(0.5 * coil.inner_width + rad, along, indexing="ij")
    W = np.outer(w_rad, w_along)
    q_xy = np.concatenate([np.column_stack([X.ravel(), Y.ravel()]),
                           np.column_stack([a + R * np.cos(PH), a + R * np.sin(PH)])])
    q_j = np.concatenate([np.column_stack([np.zeros(W.size), W.ravel() * jmag]),
                          np.column_stack([-np.sin(PH), np.cos(PH)]) * (WC * jmag)[:, None]])
    xy, cur = [], []
    for q in range(4):
        c, s = [(1, 0), (0, 1), (-1, 0), (0, -1)][q]
        rot = np.array([[c, -s], [s, c]], dtype=float)
        xy.append(q_xy @ rot.T)
        cur.append(q_j @ rot.T)
    xy = np.ascontiguousarray(np.concatenate(xy))
    cur = np.ascontiguousarray(np.concatenate(cur))
    xy.flags.writeable = False
    cur.flags.writeable = False
    return xy, cur
