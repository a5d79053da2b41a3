"""Permanent-magnet movers: magnets in the mover frame, mass properties, and the packed arrays the
field kernels take.

The mover frame {m} has its origin at the mover's reference point (the pose position p); a
mover point a_m sits at ``R a_m + p`` in the system frame, ``R = Rx(roll) Ry(pitch) Rz(yaw)``.
"""
from dataclasses import dataclass, field, replace
import math
from typing import NamedTuple, Optional, Tuple

import numpy as np

from wrenchtab.base.checks import vector
from wrenchtab.errors import GeometryError

from .kernels.magnet_fields import (KIND_DISC_EXACT, KIND_DISC_TRANSVERSE, KIND_PRISM_NODES, MULTIPOLE_TERMS,
                                    disc_multipole_coefficients, mover_field as _mover_field)
from .rotation import rotation_matrices


ROW_NAMES = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")
STANDARD_GRAVITY = 9.80665  # m/s^2: the weight of a mover is m g


@dataclass(frozen=True, eq=False)
class Magnet:
    """One uniformly magnetised magnet, rigidly fixed in the mover.

    Parameters
    ----------
    shape : {"disc", "cuboid"}
    center : array-like, shape (3,)
        Magnet centre in the mover frame (m).
    remanence : float
        B_r (T), > 0.
    diameter, height : float
        Disc dimensions (m).
    size : array-like, shape (3,)
        Cuboid side lengths along the magnet frame's x, y, z (m).
    rotation : array-like, shape (3, 3)
        Columns are the magnet frame's axes expressed in the mover frame (proper rotation).
    magnetization_axis : array-like, shape (3,)
        Unit magnetisation direction in the magnet frame: nominally +-z for a disc (axial) and one
        of +-x, +-y, +-z for a cuboid; any other direction (a tilted magnetisation) is the sum of
        its components along those axes (``magnetization_parts``), each with an exact field.
    """

    shape: str
    center: np.ndarray
    remanence: float
    diameter: Optional[float] = None
    height: Optional[float] = None
    size: Optional[np.ndarray] = None
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    magnetization_axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))

    def __post_init__(self):
        set_ = object.__setattr__
        if self.shape not in ("disc", "cuboid"):
            raise GeometryError(f"magnet shape = {self.shape!r}; expected 'disc' or 'cuboid'")
        set_(self, "center", vector(self.center, 3, "magnet center_m", "m", error=GeometryError))
        if not (isinstance(self.remanence, (int, float)) and math.isfinite(self.remanence)
                and self.remanence > 0):
            raise GeometryError(f"magnet remanence = {self.remanence!r} T; expected a number > 0")
        rot = np.asarray(self.rotation, dtype=float)
        if rot.shape != (3, 3) or not np.all(np.isfinite(rot)) or \
                not np.allclose(rot.T @ rot, np.eye(3), atol=1e-9) or np.linalg.det(rot) < 0:
            raise GeometryError(
                f"magnet rotation = {self.rotation!r}; expected a 3x3 proper rotation matrix")
        set_(self, "rotation", rot)
        axis = vector(self.magnetization_axis, 3, "magnet magnetization_axis", "unit vector", error=GeometryError)
        if not np.isclose(np.linalg.norm(axis), 1.0, atol=1e-9):
            raise GeometryError(f"magnet magnetization_axis = {axis.tolist()}; expected a unit vector")
        if self.shape == "disc":
            for name in ("diameter", "height"):
                v = getattr(self, name)
                if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                    raise GeometryError(f"disc {name} = {v!r} m; expected a number > 0")
        else:
            size = vector(self.size, 3, "cuboid size_m", "m", error=GeometryError)
            if np.any(size <= 0):
                raise GeometryError(f"cuboid size_m = {size.tolist()}; expected three lengths > 0")
            set_(self, "size", size)
        # components below rounding are rounding: a nominal +-x, +-y, +-z stays exactly that
        axis = np.where(np.abs(axis) < 1e-12, 0.0, axis)
        set_(self, "magnetization_axis", axis / np.linalg.norm(axis))

    @property
    def magnetization(self):
        """(3,) the unit magnetisation direction in the mover frame."""
        return self.rotation @ self.magnetization_axis

    def describe(self):
        d = {"shape": self.shape, "center_m": self.center.tolist(),
             "rotation": self.rotation.tolist()}
        if self.shape == "disc":
            d["diameter_m"] = self.diameter
            d["height_m"] = self.height
        else:
            d["size_m"] = self.size.tolist()
        d["remanence_T"] = self.remanence
        d["magnetization_axis"] = self.magnetization_axis.tolist()
        return d

    def kernel_frame(self):
        """Rotation and half sizes of the magnet's principal frame: its z is the disc's axis, or
        the cuboid axis nearest the magnetisation, signed so that the magnetisation has z > 0 there
        (exactly +z for a nominal magnet). The frame of the geometry (bounds, contact) and of the
        axial kernel.

        Returns (rotation (3, 3) in the mover frame, half sizes (3,) along its axes, m).
        """
        e = self.magnetization_axis
        k = 2 if self.shape == "disc" else int(np.argmax(np.abs(e)))
        sign = 1.0 if e[k] >= 0 else -1.0
        p = _axis_frame(k, sign)
        if self.shape == "disc":
            half = np.array([0.5 * self.diameter, 0.5 * self.diameter, 0.5 * self.height])
        else:
            half = np.abs(p.T) @ (0.5 * self.size)
        return self.rotation @ p, half

    def magnetization_parts(self):
        """The magnet as kernel magnets of one magnetisation axis each (superposition).

        Returns a list of (kind, rotation (3, 3) in the mover frame, half sizes (3,) m, remanence T):
        kind "axial" (magnetised along the frame's +z: a disc's axis or a cuboid's axis) or
        "transverse" (a disc magnetised along the frame's +x, across its axis).
        """
        e = self.magnetization_axis
        parts = []
        if self.shape == "disc":
            r, half = self.kernel_frame()
            if abs(e[2]) > 0.0:
                parts.append(("axial", r, half, self.remanence * abs(e[2])))
            t = math.hypot(e[0], e[1])
            if t > 0.0:
                a = math.atan2(e[1], e[0])
                rz = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
                parts.append(("transverse", self.rotation @ rz, half, self.remanence * t))
            return parts
        for k in range(3):
            if e[k] != 0.0:
                sign = 1.0 if e[k] > 0 else -1.0
                p = _axis_frame(k, sign)
                parts.append(("axial", self.rotation @ p, np.abs(p.T) @ (0.5 * self.size), self.remanence * abs(e[k])))
        return parts


def _axis_frame(k, sign):
    """Columns (x', y', z') of the right-handed frame with z' = sign e_k: for x, y' = y; for y,
    x' = x; for z, x' = x."""
    zp = np.zeros(3)
    zp[k] = sign
    if k == 2:
        return np.diag([1.0, sign, sign])
    if k == 0:
        yp = np.array([0.0, 1.0, 0.0])
        return np.column_stack([np.cross(yp, zp), yp, zp])
    xp = np.array([1.0, 0.0, 0.0])
    return np.column_stack([xp, np.cross(zp, xp), zp])


@dataclass(frozen=True, eq=False)
class Mover:
    """A rigid magnet mover.

    Parameters
    ----------
    name : str
    magnets : tuple of Magnet
    mass : float
        kg.
    inertia : array-like, shape (3,)
        Principal moments (Ixx, Iyy, Izz) about the mover origin (kg m^2).
    controlled_rows : tuple of str
        Wrench rows the controller decouples, e.g. 5 rows without "Tz" for an axisymmetric mover.
    yaw_period : float or None
        Smallest yaw rotation (rad) mapping the magnet layout onto itself; None when the mover has
        no yaw axis (axisymmetric, yaw not controlled).
    temperature_coefficient : float or None
        Relative change of every magnet's B_r per kelvin (1/K; NdFeB about -1e-3), the remanences
        holding at ``reference_temperature``; None when unknown (``at_temperature`` then refuses).
    reference_temperature : float
        K, the temperature of the magnets' remanence values (default 293.15 K).
    center_of_mass : array-like, shape (3,)
        The centre of mass in the mover frame (m); default the origin. ``inertia`` stays about
        the origin.
    """

    name: str
    magnets: Tuple[Magnet, ...]
    mass: float
    inertia: np.ndarray
    controlled_rows: Tuple[str, ...] = ROW_NAMES
    yaw_period: Optional[float] = None
    temperature_coefficient: Optional[float] = None
    reference_temperature: float = 293.15
    center_of_mass: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        set_ = object.__setattr__
        com = vector(self.center_of_mass, 3, "mover center_of_mass_m", "m", error=GeometryError)
        if np.abs(com).max() > 0.5:
            raise GeometryError(f"mover center_of_mass_m = {com.tolist()}; expected a point near the mover (m)")
        set_(self, "center_of_mass", com)
        set_(self, "magnets", tuple(self.magnets))
        if not self.magnets:
            raise GeometryError(f"mover {self.name!r} has no magnets; expected at least one")
        if not (isinstance(self.mass, (int, float)) and math.isfinite(self.mass) and self.mass > 0):
            raise GeometryError(f"mover mass = {self.mass!r} kg; expected a number > 0")
        set_(self, "inertia", vector(self.inertia, 3, "mover inertia_kg_m2", "kg m^2", error=GeometryError))
        rows = tuple(self.controlled_rows)
        bad = [r for r in rows if r not in ROW_NAMES]
        if bad or len(set(rows)) != len(rows) or not rows:
            raise GeometryError(
                f"controlled_rows = {list(rows)}; expected distinct names from {list(ROW_NAMES)}")
        set_(self, "controlled_rows", tuple(r for r in ROW_NAMES if r in rows))
        if self.yaw_period is not None and not (
                isinstance(self.yaw_period, (int, float)) and 0 < self.yaw_period <= 2 * math.pi + 1e-12):
            raise GeometryError(
                f"yaw_period = {self.yaw_period!r} rad; expected a number in (0, 2 pi] or null")
        a = self.temperature_coefficient
        if a is not None and not (isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a)
                                  and abs(a) < 0.05):
            raise GeometryError(f"temperature_coefficient = {a!r} 1/K; expected a relative change of remanence per "
                                "kelvin, |a| < 0.05 (NdFeB: about -0.001), or null")
        T = self.reference_temperature
        if not (isinstance(T, (int, float)) and not isinstance(T, bool) and math.isfinite(T) and T > 0):
            raise GeometryError(f"reference_temperature = {T!r} K; expected an absolute temperature > 0 K")

    def remanence_factor(self, temperature):
        """B_r(T) / B_r(reference) = 1 + a (T - T_ref) at ``temperature`` (K): the factor on every K."""
        if self.temperature_coefficient is None:
            raise GeometryError(f"mover {self.name!r} has no temperature_coefficient; expected one (1/K) in its "
                                "description (NdFeB: about -0.001), or fitted by wrenchtab calibrate")
        if not (isinstance(temperature, (int, float)) and math.isfinite(temperature) and temperature > 0):
            raise GeometryError(f"magnet temperature = {temperature!r} K; expected an absolute temperature > 0 K")
        f = 1.0 + self.temperature_coefficient * (temperature - self.reference_temperature)
        if f <= 0:
            raise GeometryError(f"magnet temperature {temperature:g} K leaves no remanence with the coefficient "
                                f"{self.temperature_coefficient:g} 1/K; expected a temperature near {self.reference_temperature:g} K")
        return f

    def at_temperature(self, temperature):
        """This mover with its magnets at ``temperature`` (K): every remanence times
        ``remanence_factor`` and the reference moved there."""
        f = self.remanence_factor(temperature)
        return replace(self, magnets=tuple(replace(m, remanence=m.remanence * f) for m in self.magnets),
                       reference_temperature=float(temperature))

    def xy_bounds(self):
        """(x_min, x_max, y_min, y_max) (m) of the magnets in the mover's own x-y plane: the
        footprint of the mover at zero tilt."""
        lo = np.full(2, np.inf)
        hi = np.full(2, -np.inf)
        for m in self.magnets:
            r, half = m.kernel_frame()
            ext = np.abs(r[:2]) @ half                  # half extent along the mover's x, y
            lo = np.minimum(lo, m.center[:2] - ext)
            hi = np.maximum(hi, m.center[:2] + ext)
        return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])

    @property
    def row_indices(self):
        return np.array([ROW_NAMES.index(r) for r in self.controlled_rows], dtype=np.int64)

    def describe(self):
        return {
            "name": self.name,
            "mass_kg": self.mass,
            "inertia_kg_m2": self.inertia.tolist(),
            "controlled_rows": list(self.controlled_rows),
            "yaw_period_rad": self.yaw_period,
            **({} if self.temperature_coefficient is None else {
                "temperature_coefficient_per_K": self.temperature_coefficient,
                "reference_temperature_K": self.reference_temperature}),
            **({} if not self.center_of_mass.any() else {"center_of_mass_m": self.center_of_mass.tolist()}),
            "magnets": [m.describe() for m in self.magnets],
        }

    def lowest_points(self, poses):
        """z (m) of the mover's lowest magnet point at each pose of ``poses`` (P, 6), system frame."""
        poses = np.atleast_2d(np.asarray(poses, dtype=float))
        row = rotation_matrices(poses[:, 3:6])[:, 2, :]  # third row of R: z of the mover's axes
        low = np.full(len(poses), np.inf)
        for m in self.magnets:
            q, half = m.kernel_frame()
            axes_z = row @ q  # z components of the magnet's axes, (P, 3)
            if m.shape == "disc":
                uz = np.abs(axes_z[:, 2])
                depth = half[2] * uz + half[0] * np.sqrt(np.maximum(0.0, 1.0 - uz * uz))
            else:
                depth = np.abs(axes_z) @ half
            low = np.minimum(low, poses[:, 2] + row @ m.center - depth)
        return low


def disc_staircase(radius, n_nodes):
    """Rectilinear staircase polygon approximating a circle, keeping its area column by column.

    Parameters
    ----------
    radius : float
        Disc radius (m).
    n_nodes : int
        Number of vertices M = 8 n + 4 (12, 20, 28, ..., 60, 68, ...), n columns per quadrant.

    Returns
    -------
    vertices : ndarray (M, 2)
        Counter-clockwise, m.
    signs : ndarray (M,)
        Alternating node weights +1 / -1 (paper eq. 5's (-1)^k).

    Notes
    -----
    Each quadrant is cut into n columns at equal angles; every column's height is the mean height
    of the arc over it, so each column holds exactly the disc's area and the charge error is a
    local dipole: the field error falls ~ 1/M^2 (nodes placed on the circle lose ~ 2/M of the
    area). The other quadrants are the first rotated by 90 degrees, so the face keeps the disc's
    four-fold symmetry.
    """
    if not (isinstance(n_nodes, (int, np.integer)) and n_nodes >= 12 and n_nodes % 8 == 4):
        raise GeometryError(
            f"nodes_per_face = {n_nodes!r}; expected M = 8 n + 4 >= 12 (12, 20, 28, ..., 60, 68)")
    n = (n_nodes - 4) // 8
    r = float(radius)
    xs = r * np.cos(np.arange(n + 1) * 0.5 * math.pi / n)  # column edges, r .. 0
    xs[-1] = 0.0

    def prim(x):
        return 0.5 * (x * math.sqrt(max(r * r - x * x, 0.0)) + r * r * math.asin(min(x / r, 1.0)))

    heights = [(prim(xs[i]) - prim(xs[i + 1])) / (xs[i] - xs[i + 1]) for i in range(n)]
    quarter = [(r, 0.0), (r, heights[0])]
    for i in range(1, n):
        quarter.append((xs[i], heights[i - 1]))
        quarter.append((xs[i], heights[i]))
    quarter.append((0.0, heights[-1]))
    quarter = np.array(quarter)
    verts = []
    for q in range(4):
        c, s = [(1, 0), (0, 1), (-1, 0), (0, -1)][q]
        verts.append(quarter @ np.array([[c, s], [-s, c]], dtype=float))
    v = np.ascontiguousarray(np.concatenate(verts))
    # (r, 0) is the lower-right corner of the right-most column: weight -1, then alternate
    signs = np.where(np.arange(len(v)) % 2 == 0, -1.0, 1.0)
    return v, signs


class MoverArrays(NamedTuple):
    """The mover as the kernels take it (see ``wrenchtab.physics.kernels.magnet_fields``)."""

    kind: np.ndarray       # (Mg,) int64
    center: np.ndarray     # (Mg, 3) m, mover frame
    rot: np.ndarray        # (Mg, 3, 3) kernel frame axes in the mover frame
    dims: np.ndarray       # (Mg, 2): disc (radius, half height); prism (unused, half height)
    remanence: np.ndarray  # (Mg,) T
    verts: np.ndarray      # (Mg, V, 2) face polygon vertices, m
    signs: np.ndarray      # (Mg, V)
    nvert: np.ndarray      # (Mg,) int64
    mpole: np.ndarray      # (Mg, MULTIPOLE_TERMS) exterior multipole coefficients of exact discs


def pack_mover(mover, field="exact", nodes_per_face=None):
    """Pack ``mover`` into kernel arrays for the chosen disc field model: one entry per
    magnetisation part of each magnet (``Magnet.magnetization_parts``; one for a nominal magnet)."""
    entries = [(m, part) for m in mover.magnets for part in m.magnetization_parts()]
    n = len(entries)
    polys = []
    kind = np.zeros(n, dtype=np.int64)
    center = np.zeros((n, 3))
    rot = np.zeros((n, 3, 3))
    dims = np.zeros((n, 2))
    rem = np.zeros(n)
    for i, (m, (what, r, half, br)) in enumerate(entries):
        center[i] = m.center
        rot[i] = r
        rem[i] = br
        dims[i] = (half[0], half[2])
        if what == "transverse":
            kind[i] = KIND_DISC_TRANSVERSE
            polys.append(None)
        elif m.shape == "disc" and field == "exact":
            kind[i] = KIND_DISC_EXACT
            polys.append(None)
        else:
            kind[i] = KIND_PRISM_NODES
            if m.shape == "disc":
                polys.append(disc_staircase(half[0], nodes_per_face))
            else:
                a, b = half[0], half[1]
                polys.append((np.array([[a, b], [-a, b], [-a, -b], [a, -b]]),
                              np.array([1.0, -1.0, 1.0, -1.0])))
    vmax = max([len(p[0]) for p in polys if p is not None] or [1])
    verts = np.zeros((n, vmax, 2))
    signs = np.zeros((n, vmax))
    nvert = np.zeros(n, dtype=np.int64)
    mpole = np.zeros((n, MULTIPOLE_TERMS))
    for i in range(n):
        if kind[i] == KIND_DISC_EXACT:
            disc_multipole_coefficients(dims[i, 0], dims[i, 1], rem[i], mpole[i])
    for i, p in enumerate(polys):
        if p is not None:
            nvert[i] = len(p[0])
            verts[i, :nvert[i]] = p[0]
            signs[i, :nvert[i]] = p[1]
    return MoverArrays(kind, center, rot, dims, rem, verts, signs, nvert, mpole)


def field_at(mover, pose, points, field="exact"):
    """Flux density B (T) of ``mover``'s magnets at ``points`` in the system frame.

    Parameters
    ----------
    mover : Mover
    pose : array-like, shape (6,)
        Mover pose (x, y, z in m; roll, pitch, yaw in rad; R = Rx Ry Rz).
    points : array-like, shape (n, 3)
        Field points in the system frame (m), outside the magnets.
    field : {"exact", "nodes"}
        Disc field model (``pack_mover``); cuboids are always exact.

    Returns
    -------
    ndarray, shape (n, 3)
        B in the system frame (T).
    """
    p = vector(pose, 6, "pose", "m, rad")
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    R = rotation_matrices(p[3:6])[0]
    local = np.ascontiguousarray((pts - p[:3]) @ R)       # R^T (s - t), row-wise
    out = np.empty_like(local)
    _mover_field(local, *pack_mover(mover, field), out)
    return out @ R.T
