"""Rounded-corner square air-core coil: geometry and its Gauss-Legendre volume quadrature rule.

The winding fills the space between an inner and an outer rounded square whose quarter-circle
corners are concentric (paper Section 3.4). The coil frame {c} has its origin at the centre of
the coil's top surface, z up; the winding occupies z in [-height, 0]. Positive current flows
counter-clockwise seen from +z, so the coil's magnetic moment points along +z.
"""
from dataclasses import dataclass
from functools import lru_cache
import math

import numpy as np

from wrenchtab.errors import GeometryError


COIL_PERIOD = 0.5 * math.pi
"""Yaw period (rad) of a coil: a square coil is the same part after a quarter turn about its axis."""


@dataclass(frozen=True)
class CoilGeometry:
    """Dimensions of one coil, SI.

    Parameters
    ----------
    outer_width : float
        Outer side length of the winding (m).
    inner_width : float
        Side length of the air core (m).
    inner_corner_radius : float
        Radius of the core's rounded corners (m); the outer corner radius follows from
        concentric corners: ``inner_corner_radius + (outer_width - inner_width) / 2``.
    height : float
        Winding height (m); the winding occupies z in [-height, 0] of the coil frame.
    turns : int
        Number of turns. The current density per ampere is ``turns / (winding_thickness * height)``.
    """

    outer_width: float
    inner_width: float
    inner_corner_radius: float
    height: float
    turns: int

    def __post_init__(self):
        for name in ("outer_width", "inner_width", "height"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise GeometryError(f"coil {name} = {v!r} m; expected a finite number > 0")
        if self.outer_width <= self.inner_width:
            raise GeometryError(
                f"coil outer_width = {self.outer_width} m is not larger than inner_width = "
                f"{self.inner_width} m; expected outer_width > inner_width")
        r = self.inner_corner_radius
        if not (isinstance(r, (int, float)) and math.isfinite(r) and 0 <= r <= self.inner_width / 2):
            raise GeometryError(
                f"coil inner_corner_radius = {r!r} m; expected 0 <= r <= inner_width / 2 = "
                f"{self.inner_width / 2} m")
        if not (isinstance(self.turns, int) and self.turns > 0):
            raise GeometryError(f"coil turns = {self.turns!r}; expected a positive integer")

    @property
    def winding_thickness(self):
        """R_c, the radial thickness of the winding (m)."""
        return 0.5 * (self.outer_width - self.inner_width)

    @property
    def outer_corner_radius(self):
        """R_out = R_in + R_c (m): the corners are concentric."""
        return self.inner_corner_radius + self.winding_thickness

    @property
    def straight_half_length(self):
        """Half length of each straight section, = offset of the corner centres (m)."""
        return 0.5 * self.inner_width - self.inner_corner_radius

    @property
    def current_density_per_ampere(self):
        """|J| per ampere of coil current (A/m^2 per A)."""
        return self.turns / (self.winding_thickness * self.height)

    def describe(self):
        return {
            "outer_width_m": self.outer_width,
            "inner_width_m": self.inner_width,
            "inner_corner_radius_m": self.inner_corner_radius,
            "outer_corner_radius_m": self.outer_corner_radius,
            "height_m": self.height,
            "turns": self.turns,
        }


def _gauss(n):
    x, w = np.polynomial.legendre.leggauss(n)
    return x, w


@lru_cache(maxsize=32)
def coil_quadrature_rule(coil, order):
    """Quadrature points and current elements of one coil (paper eqs. 7-11).

    Parameters
    ----------
    coil : CoilGeometry
    order : tuple of 3 int
        Gauss-Legendre points per section along the winding, across it (radial) and over the
        height.

    Returns
    -------
    points : ndarray, shape (8 * na * nr * nh, 3)
        Quadrature points in the coil frame (m).
    current : ndarray, same shape
        Current element per ampere at each point, ``weight * J`` (A*m per A): the Jacobian of each
        section (including rho in the corners) is folded in, so ``sum(current x B)`` is the force
        integral.

    Notes
    -----
    Points are ordered by depth, top layer first (within a layer: right straight section,
    upper-right corner, top straight, ... counter-clockwise). Straight sections of zero length
    (a circular coil) get zero weight. The arrays are cached per (geometry, order) and returned read-only.
    """
    na, nr, nh = (int(v) for v in order)
    a = coil.straight_half_length
    rc = coil.winding_thickness
    r_in = coil.inner_corner_radius
    h = coil.height
    jmag = coil.current_density_per_ampere
    xa, wa = _gauss(na)
    xr, wr = _gauss(nr)
    xh, wh = _gauss(nh)
    z = -0.5 * h + 0.5 * h * xh
    wz = 0.5 * h * wh
    pts = []
    cur = []
    # quarter 0: right straight section (x in [inner/2, outer/2], y in [-a, a], current +y)
    # and the upper-right corner (centre (a, a), angle 0..pi/2, current tangential CCW).
    x_s = 0.5 * coil.inner_width + 0.5 * rc * (1.0 + xr)
    y_s = a * xa
    rho = r_in + 0.5 * rc * (1.0 + xr)
    phi = 0.25 * math.pi * (1.0 + xa)
    quarter_pts = []
    quarter_cur = []
    for i in range(na):
        for j in range(nr):
            for k in range(nh):
                w = wa[i] * a * wr[j] * 0.5 * rc * wz[k]
                quarter_pts.append((x_s[j], y_s[i], z[k]))
                quarter_cur.append((0.0, w * jmag, 0.0))
    for i in range(na):
        c, s = math.cos(phi[i]), math.sin(phi[i])
        for j in range(nr):
            for k in range(nh):
                w = wa[i] * 0.25 * math.pi * wr[j] * 0.5 * rc * rho[j] * wz[k]
                quarter_pts.append((a + rho[j] * c, a + rho[j] * s, z[k]))
                quarter_cur.append((-s * w * jmag, c * w * jmag, 0.0))
    qp = np.array(quarter_pts)
    qc = np.array(quarter_cur)
    for quarter in range(4):
        c, s = [(1, 0), (0, 1), (-1, 0), (0, -1)][quarter]
        rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=float)
        pts.append(qp @ rot.T)
        cur.append(qc @ rot.T)
    points = np.concatenate(pts)
    current = np.concatenate(cur)
    # order by depth (top layer first): points that the field kernels process together then lie
    # at similar distances from a magnet above, which lets far-away blocks use short series
    order = np.argsort(-points[:, 2], kind="stable")
    points = np.ascontiguousarray(points[order])
    current = np.ascontiguousarray(current[order])
    points.flags.writeable = False
    current.flags.writeable = False
    return points, current
