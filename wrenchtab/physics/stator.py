"""Planar coil-array stators and the choice of the active coil array (paper Step 1, eqs. 19-22).

Coil index order: row-major in reading order seen from above -- row 0 is the largest y, column 0
the smallest x; ``index = row * n_columns + column``. Coil centres are the centres of the coils'
top surfaces, which lie in the system plane z = 0 for an ideal stator. A real stator may carry
measured coil positions (thesis Section 4.4.2): ``coil_centers()`` then returns them, while the
choice of the active array and the lookup tables keep the ideal grid.

Each stator has one activation rule, the coils that act on a mover at a pose: the ``array_size``
x ``array_size`` array nearest the mover (the paper's rule), or the coils whose centres lie in a
square of side ``activation_side`` that turns with the mover (the thesis' rule on the MagFloor,
406.4 mm, at most ``activation_slots`` coils). ``wrench_matrix``, ``describe``, the simulator and
coil tables all use it; ``with_activation("array")`` selects the array rule on any stator.
"""
from dataclasses import dataclass, replace
import math
from typing import Optional

import numpy as np

from wrenchtab.errors import CoilIndexError, GeometryError

from .coil import CoilGeometry


def _hat_weights(nodes, v):
    """(len(v), len(nodes)) linear-interpolation weights of the values ``v`` on 1-D ``nodes``,
    constant beyond the outermost nodes."""
    w = np.zeros((len(v), len(nodes)))
    if len(nodes) == 1:
        w[:, 0] = 1.0
        return w
    u = np.clip(v, nodes[0], nodes[-1])
    k = np.clip(np.searchsorted(nodes, u, side="right") - 1, 0, len(nodes) - 2)
    f = (u - nodes[k]) / (nodes[k + 1] - nodes[k])
    w[np.arange(len(v)), k] = 1.0 - f
    w[np.arange(len(v)), k + 1] = f
    return w


@dataclass(frozen=True, eq=False)
class FloorHeights:
    """A smooth floor-height surface: the coils' height offsets measured (or fitted) at a few
    points of a rectilinear grid and interpolated bilinearly between them (thesis Section 4.4.2
    measured the MagFloor's coil heights to vary by +-2 mm).

    Parameters
    ----------
    x, y : array-like, shape (nx,), (ny,)
        Strictly increasing grid lines (m, system frame); one line makes the surface constant
        along that axis.
    dz : array-like, shape (ny, nx)
        Height offsets (m) at the grid points; beyond the outermost lines the edge value holds.
    """

    x: np.ndarray
    y: np.ndarray
    dz: np.ndarray

    def __post_init__(self):
        for k in ("x", "y"):
            a = np.array(getattr(self, k), dtype=float).reshape(-1)
            if a.size == 0 or not np.all(np.isfinite(a)) or np.any(np.diff(a) <= 0):
                raise GeometryError(f"floor heights {k}_m = {a.tolist()}; expected strictly increasing finite "
                                    "grid lines (m)")
            a.setflags(write=False)
            object.__setattr__(self, k, a)
        dz = np.array(self.dz, dtype=float)
        if dz.shape != (self.y.size, self.x.size) or not np.all(np.isfinite(dz)) or np.any(np.abs(dz) > 0.05):
            raise GeometryError(f"floor heights dz_m has shape {dz.shape}; expected ({self.y.size}, {self.x.size}) "
                                "finite offsets (m, one per grid point, rows along y), each within +-50 mm")
        dz.setflags(write=False)
        object.__setattr__(self, "dz", dz)

    def weights(self, xy):
        """(n, ny * nx) bilinear weights of the points ``xy`` (n, 2) (m) on the grid points (row-major
        along y): ``heights = weights @ dz.ravel()``."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        wx, wy = _hat_weights(self.x, xy[:, 0]), _hat_weights(self.y, xy[:, 1])
        return (wy[:, :, None] * wx[:, None, :]).reshape(len(xy), -1)

    def at(self, xy):
        """(n,) the surface's height offset (m) at the points ``xy`` (n, 2) (m)."""
        return self.weights(xy) @ self.dz.ravel()

    def with_values(self, dz):
        return replace(self, dz=np.asarray(dz, dtype=float).reshape(self.y.size, self.x.size))

    def describe(self):
        return {"x_m": self.x.tolist(), "y_m": self.y.tolist(), "dz_m": self.dz.tolist()}


@dataclass(frozen=True, eq=False)
class Stator:
    """A rectangular array of identical coils at a regular pitch, centred on the system origin.

    Parameters
    ----------
    name : str
    n_columns, n_rows : int
        Coils along x and along y.
    pitch : float
        Centre-to-centre spacing (m).
    coil : CoilGeometry
    array_size : int
        Side of the square active array used for decoupling (4 in the paper).
    measured_centers : ndarray (n_coils, 3) or None
        Measured coil top-centre positions (m) in stator index order; None = the ideal grid.
    activation_side : float or None
        Side (m) of the rotating activation square; None = the nearest ``array_size`` array.
    activation_slots : int
        Most coils the rotating square can hold (the K columns of a coil table).
    coil_gains : ndarray (n_coils,) or None
        Current each coil carries per ampere commanded (turns, amplifier gain: a calibrated
        machine); None = 1 for every coil. ``wrench_matrix`` scales each coil's column by it.
    floor : FloorHeights or None
        The floor-height surface the coil heights were set from (``with_floor_heights``); the
        coil positions already include it, so it is a record of how they were obtained.
    """

    name: str
    n_columns: int
    n_rows: int
    pitch: float
    coil: CoilGeometry
    array_size: int = 4
    measured_centers: object = None
    activation_side: Optional[float] = None
    activation_slots: int = 36
    coil_gains: object = None
    floor: object = None

    def __post_init__(self):
        for k in ("n_columns", "n_rows", "array_size"):
            v = getattr(self, k)
            if not (isinstance(v, int) and v > 0):
                raise GeometryError(f"stator {k} = {v!r}; expected a positive integer")
        if self.array_size > min(self.n_columns, self.n_rows):
            raise GeometryError(
                f"stator array_size = {self.array_size} is larger than the stator "
                f"({self.n_columns} x {self.n_rows} coils)")
        if not (isinstance(self.pitch, (int, float)) and math.isfinite(self.pitch) and self.pitch > 0):
            raise GeometryError(f"stator pitch = {self.pitch!r} m; expected a number > 0")
        if self.pitch < self.coil.outer_width:
            raise GeometryError(
                f"stator pitch = {self.pitch} m is smaller than the coil outer width "
                f"{self.coil.outer_width} m; coils would overlap")
        side = self.activation_side
        if side is not None and not (isinstance(side, (int, float)) and not isinstance(side, bool)
                                     and math.isfinite(side) and side >= self.pitch):
            raise GeometryError(f"stator activation_side = {side!r} m; expected a side of at least one pitch "
                                f"({self.pitch:g} m), or None for the nearest {self.array_size} x {self.array_size} array")
        if not (isinstance(self.activation_slots, int) and not isinstance(self.activation_slots, bool)
                and 1 <= self.activation_slots <= 64):
            raise GeometryError(f"stator activation_slots = {self.activation_slots!r}; expected an integer in 1 .. 64")
        if self.measured_centers is not None:
            c = np.array(self.measured_centers, dtype=float)
            if c.shape != (self.n_coils, 3) or not np.all(np.isfinite(c)):
                raise GeometryError(f"measured coil centres have shape {c.shape}; expected ({self.n_coils}, 3) "
                                    "finite positions (m), one per coil in stator index order")
            c.setflags(write=False)
            object.__setattr__(self, "measured_centers", c)
        if self.coil_gains is not None:
            g = np.array(self.coil_gains, dtype=float)
            if g.shape != (self.n_coils,) or not np.all(np.isfinite(g)) or np.any(g <= 0):
                raise GeometryError(f"coil gains have shape {g.shape}; expected ({self.n_coils},) finite numbers > 0 "
                                    "(A carried per A commanded), one per coil in stator index order")
            g.setflags(write=False)
            object.__setattr__(self, "coil_gains", g)

    @property
    def n_coils(self):
        return self.n_columns * self.n_rows

    def column_x(self):
        return (np.arange(self.n_columns) - 0.5 * (self.n_columns - 1)) * self.pitch

    def row_y(self):
        return (0.5 * (self.n_rows - 1) - np.arange(self.n_rows)) * self.pitch

    def coil_centers(self):
        """(n_coils, 3) coil top-centre positions (m) in stator index order: the measured ones
        when the stator has them, else the ideal grid."""
        if self.measured_centers is not None:
            return self.measured_centers.copy()
        return self.ideal_coil_centers()

    def coil_offsets(self):
        """(n_coils, 3) measured minus ideal coil positions (m); zeros for an ideal stator."""
        return self.coil_centers() - self.ideal_coil_centers()

    def with_coil_positions(self, positions):
        """This stator with measured coil positions: an (n_coils, 3) array (m), or a dict
        {coil index: (x, y, z)} whose unlisted coils keep their ideal place; None = ideal."""
        if positions is None:
            return replace(self, measured_centers=None)
        if isinstance(positions, dict):
            c = self.coil_centers()
            for k, v in positions.items():
                i = int(self.check_coils([k])[0])
                v = np.asarray(v, dtype=float)
                if v.shape != (3,):
                    raise GeometryError(f"position of coil {k} = {v.tolist()}; expected (x, y, z) in m")
                c[i] = v
            positions = c
        return replace(self, measured_centers=positions)

    def with_floor_heights(self, floor):
        """This stator with its coils raised by the surface ``floor`` (FloorHeights) at their ideal
        x, y, in place of the surface it had: z = (z - old surface) + new surface."""
        if floor is not None and not isinstance(floor, FloorHeights):
            raise GeometryError(f"floor = {floor!r}; expected FloorHeights or None")
        xy = self.ideal_coil_centers()[:, :2]
        c = self.coil_centers()
        if self.floor is not None:
            c[:, 2] -= self.floor.at(xy)
        if floor is not None:
            c[:, 2] += floor.at(xy)
        st = replace(self, floor=floor)
        return st.with_coil_positions(None if np.array_equal(c, self.ideal_coil_centers()) else c)

    def gains(self):
        """(n_coils,) current each coil carries per ampere commanded: the calibrated gains, else ones."""
        return np.ones(self.n_coils) if self.coil_gains is None else self.coil_gains.copy()

    def with_coil_gains(self, gains):
        """This stator with per-coil gains ((n_coils,) array, A carried per A commanded); None = 1."""
        if gains is not None and np.shape(gains) == (self.n_coils,) and np.all(np.asarray(gains) == 1.0):
            gains = None
        return replace(self, coil_gains=gains)

    def ideal_coil_centers(self):
        """(n_coils, 3) coil top-centre positions (m) of the ideal grid."""
        xx, yy = np.meshgrid(self.column_x(), self.row_y())
        return np.column_stack([xx.ravel(), yy.ravel(), np.zeros(self.n_coils)])

    def array_centers(self):
        """Centres of all possible active arrays: (x_grid (m), y_grid (m)), paper eqs. 19-20."""
        n = self.array_size
        x = self.column_x()
        y = self.row_y()
        xg = np.array([x[s:s + n].mean() for s in range(self.n_columns - n + 1)])
        yg = np.array([y[s:s + n].mean() for s in range(self.n_rows - n + 1)])
        return xg, yg

    def active_array(self, x, y):
        """Nearest active array to the mover at (x, y) (m).

        Returns (first column, first row, centre x, centre y) (paper eqs. 21-22).
        """
        xg, yg = self.array_centers()
        ix = int(np.argmin(np.abs(xg - x)))
        iy = int(np.argmin(np.abs(yg - y)))
        return ix, iy, float(xg[ix]), float(yg[iy])

    def active_coils(self, x, y):
        """Stator indices of the active array's coils, row-major from its top-left coil."""
        c0, r0, _, _ = self.active_array(x, y)
        n = self.array_size
        rows = np.arange(r0, r0 + n)[:, None]
        cols = np.arange(c0, c0 + n)[None, :]
        return (rows * self.n_columns + cols).ravel()

    @property
    def activation(self):
        """The activation rule as plain data: {"rule": "array", "array_size": n} or
        {"rule": "square", "side_m": s, "slots": k}."""
        if self.activation_side is None:
            return {"rule": "array", "array_size": self.array_size}
        return {"rule": "square", "side_m": float(self.activation_side), "slots": self.activation_slots}

    def activation_text(self):
        """The activation rule in words (``wrenchtab describe``)."""
        if self.activation_side is None:
            n = self.array_size
            return f"active array: the nearest {n} x {n} coils ({n * n} columns)"
        return (f"active coils: those in the {self.activation_side * 1e3:g} mm square that turns with the mover, "
                f"up to {self.activation_slots}")

    def with_activation(self, rule, side=None, slots=None):
        """This stator with another activation rule: ``"array"`` (the nearest ``array_size`` array)
        or ``"square"`` (rotating square of ``side`` m, default 406.4 mm, up to ``slots`` coils)."""
        if rule == "array":
            return replace(self, activation_side=None)
        if rule == "square":
            return replace(self, activation_side=float(side if side is not None else self.activation_side or 0.4064),
                           activation_slots=int(slots if slots is not None else self.activation_slots))
        raise GeometryError(f"activation rule = {rule!r}; expected 'array' or 'square'")

    def active_coils_at(self, pose):
        """Stator indices of the coils the stator's rule activates for a mover at ``pose`` (6,):
        the nearest array (row-major from its top-left coil) or, for the rotating square, the
        coils whose (measured) centres lie in it, in index order."""
        if self.activation_side is None:
            return self.active_coils(pose[0], pose[1])
        from .kernels.coil_frame import active_coil_points
        from .coil import COIL_PERIOD
        c = np.ascontiguousarray(self.coil_centers())
        idx = np.empty(len(c), dtype=np.int64)
        m = active_coil_points(c, np.ascontiguousarray(pose, dtype=float), 0.5 * float(self.activation_side), 0,
                               COIL_PERIOD, idx, np.empty((len(c), 3)), np.empty((len(c), 6)))
        return idx[:m].copy()

    def check_coils(self, coils):
        """Validate coil indices; returns an int64 array."""
        try:
            idx = np.asarray(coils)
        except Exception:
            raise CoilIndexError(f"coils = {coils!r}; expected integer coil indices") from None
        if idx.ndim != 1 or idx.size == 0 or not np.issubdtype(idx.dtype, np.integer):
            raise CoilIndexError(f"coils = {coils!r}; expected a non-empty 1-D list of integers")
        bad = idx[(idx < 0) | (idx >= self.n_coils)]
        if bad.size:
            raise CoilIndexError(
                f"coil index {int(bad[0])} is outside stator {self.name!r}; expected 0 .. "
                f"{self.n_coils - 1}")
        return idx.astype(np.int64)

    def describe(self):
        return {
            "name": self.name,
            "pitch_m": self.pitch,
            "n_columns": self.n_columns,
            "n_rows": self.n_rows,
            "array_size": self.array_size,
            "activation": self.activation,
            "coil_centers_m": self.coil_centers().tolist(),
            **({} if self.coil_gains is None else {"coil_gains": self.coil_gains.tolist()}),
            **({} if self.floor is None else {"floor_heights": self.floor.describe()}),
            "coil": self.coil.describe(),
        }
