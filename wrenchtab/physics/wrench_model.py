"""The wrench matrix K(pose): force and torque on the mover per ampere in each coil.

This is the validating layer over the kernels: it resolves presets, picks the field model
(``FieldModel``: the direct quadrature over the coil volume, ``wrenchtab.physics.kernels.direct_wrench``, or
field maps of a cuboid mover, ``wrenchtab.physics.fieldmap``), builds what the model needs once and checks
poses and coil indices.
"""
from dataclasses import dataclass
import json
from typing import Optional, Tuple

import numpy as np

from wrenchtab.errors import GeometryError, InputError, PoseError

from .coil import coil_quadrature_rule
from .fieldmap import MapSettings, MapWrenchModel, map_support
from .kernels import direct_wrench as _fast
from .mover import pack_mover
from .presets import get_mover, get_stator


DEFAULT_QUADRATURE = (6, 4, 6)
DEFAULT_NODES = 60


FIELDS = ("auto", "exact", "nodes", "map")


@dataclass(frozen=True)
class FieldModel:
    """How K is computed.

    Parameters
    ----------
    field : {"auto", "exact", "nodes", "map"}
        ``"exact"``: the direct model, Gauss-Legendre quadrature of the coil volume with the exact
        closed-form fields (disc: elliptic integrals; cuboid: its eight corner nodes).
        ``"nodes"``: the same with the paper's magnetic-node discs. ``"map"``: field maps of a
        cuboid mover (``wrenchtab.physics.fieldmap``: exact integrals along the coil height, tabulated once
        per mover; milliseconds per K for the 120-magnet Halbach array and converged at 0.5 mm
        gaps). ``"auto"`` (default) resolves per mover: ``"map"`` for movers made of cuboids that
        maps can serve, ``"exact"`` otherwise (discs).
    nodes_per_face : int or None
        M for node discs (8 n + 4); None unless ``field="nodes"``.
    quadrature_order : (int, int, int)
        Gauss-Legendre points per coil section along the winding, radially, over the height
        (the direct models; the map model has its own column rules in ``map``).
    map : MapSettings or None
        Resolution and reach of the field maps (``field="map"``; default ``MapSettings()``).
    """

    field: str = "auto"
    nodes_per_face: Optional[int] = None
    quadrature_order: Tuple[int, int, int] = DEFAULT_QUADRATURE
    map: Optional[MapSettings] = None

    def __post_init__(self):
        if self.field not in FIELDS:
            raise GeometryError(f"field model = {self.field!r}; expected one of {', '.join(map(repr, FIELDS))}")
        if self.field == "nodes" and self.nodes_per_face is None:
            object.__setattr__(self, "nodes_per_face", DEFAULT_NODES)
        if self.field != "nodes" and self.nodes_per_face is not None:
            raise GeometryError("nodes_per_face is only used with field = 'nodes'; leave it unset")
        order = tuple(self.quadrature_order)
        if len(order) != 3 or not all(isinstance(v, (int, np.integer)) and 1 <= v <= 64 for v in order):
            raise GeometryError(
                f"quadrature_order = {list(order)}; expected three integers in 1 .. 64 "
                "(along, radial, height)")
        object.__setattr__(self, "quadrature_order", tuple(int(v) for v in order))
        m = self.map
        if isinstance(m, dict):
            m = MapSettings.from_dict(m)
        if m is not None and not isinstance(m, MapSettings):
            raise GeometryError(f"map = {self.map!r}; expected a wrenchtab.physics.fieldmap.MapSettings or its dict")
        if self.field == "map" and m is None:
            m = MapSettings()
        if self.field in ("exact", "nodes") and m is not None:
            raise GeometryError(f"map settings are only used with field = 'map' (or 'auto'); got field = {self.field!r}")
        object.__setattr__(self, "map", m)

    def resolve(self, mover):
        """The concrete model for ``mover``: ``"auto"`` becomes ``"map"`` for a mover field maps can
        serve (all cuboids, each with an axis along the mover's z), else ``"exact"``."""
        if self.field == "auto":
            if map_support(mover) is None:
                return FieldModel("map", None, self.quadrature_order, self.map)
            return FieldModel("exact", None, self.quadrature_order)
        if self.field == "map":
            why = map_support(mover)
            if why:
                raise GeometryError(f"field = 'map' cannot serve mover {mover.name!r}: {why}; use field 'exact'")
        return self

    def describe(self):
        d = {"field": self.field, "nodes_per_face": self.nodes_per_face,
             "quadrature_order": list(self.quadrature_order)}
        if self.map is not None:
            d["map"] = self.map.describe()
        return d

    @classmethod
    def from_description(cls, d):
        """Inverse of ``describe`` (a table file's or ``wrenchtab describe --json``'s "model")."""
        if not isinstance(d, dict):
            raise GeometryError(f"model = {d!r}; expected a table with field, nodes_per_face, quadrature_order")
        return cls(d.get("field", "exact"), d.get("nodes_per_face"),
                   tuple(d.get("quadrature_order", DEFAULT_QUADRATURE)),
                   MapSettings.from_dict(d["map"]) if d.get("map") is not None else None)


def check_poses(pose):
    """Validate a pose (6,) or poses (P, 6); returns a C-contiguous float64 (P, 6) array."""
    try:
        arr = np.array(pose, dtype=float, ndmin=1)
    except (TypeError, ValueError):
        raise PoseError(f"pose = {pose!r}; expected 6 numbers (x, y, z m; roll, pitch, yaw rad)") from None
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 6:
        raise PoseError(f"pose has shape {np.shape(pose)}; expected (6,) or (n, 6): "
                        "x, y, z (m), roll, pitch, yaw (rad)")
    bad = ~np.isfinite(arr)
    if bad.any():
        p, k = np.argwhere(bad)[0]
        axis = ("x", "y", "z", "roll", "pitch", "yaw")[k]
        raise PoseError(f"pose {axis} = {arr[p, k]} is not finite; expected a finite number")
    return np.ascontiguousarray(arr)


def check_batch(poses, coil_xyz):
    """Validate the arrays of ``WrenchModel.compute``: poses (P, 6) and coil top centres (P or 1, C, 3),
    finite; returns them as C-contiguous float64."""
    try:
        P = np.ascontiguousarray(np.asarray(poses, dtype=np.float64))
    except (TypeError, ValueError):
        raise PoseError(f"poses = {poses!r:.80}; expected an (n, 6) array of numbers: x, y, z (m), roll, pitch, "
                        "yaw (rad)") from None
    if P.ndim != 2 or P.shape[1] != 6 or P.shape[0] == 0:
        raise PoseError(f"poses have shape {P.shape}; expected (n, 6) with n >= 1: x, y, z (m), roll, pitch, yaw (rad)")
    if not np.all(np.isfinite(P)):
        p, k = np.argwhere(~np.isfinite(P))[0]
        raise PoseError(f"pose {p} {('x', 'y', 'z', 'roll', 'pitch', 'yaw')[k]} = {P[p, k]} is not finite; "
                        "expected a finite number")
    try:
        C = np.ascontiguousarray(np.asarray(coil_xyz, dtype=np.float64))
    except (TypeError, ValueError):
        raise InputError(f"coil_xyz = {coil_xyz!r:.80}; expected an (n or 1, coils, 3) array of coil top centres "
                         "(m)") from None
    if C.ndim != 3 or C.shape[2] != 3 or C.shape[0] not in (1, P.shape[0]) or C.shape[1] == 0:
        raise InputError(f"coil_xyz has shape {C.shape}; expected ({P.shape[0]} or 1, coils >= 1, 3) for "
                         f"{P.shape[0]} poses: coil top centres (m)")
    if not np.all(np.isfinite(C)):
        raise InputError("coil_xyz has a NaN or infinite value; expected finite coil top centres (m)")
    return P, C


MAX_HEIGHT = 1.0  # m: above it no coil exerts a measurable force on a mover; the check catches unit slips


class WrenchModel:
    """A mover, a stator and a field model, with everything the kernel needs built once.

    ``progress`` (True: on standard error; False: silent; or ``progress(done, total)``) reports the
    one-off build of a mover's field maps (about a minute, then cached on disk)."""

    def __init__(self, mover, stator, model=None, progress=True):
        self.mover = get_mover(mover)
        self.stator = get_stator(stator)
        model = model if model is not None else FieldModel()
        if not isinstance(model, FieldModel):
            raise GeometryError(f"model = {model!r}; expected a wrenchtab.FieldModel")
        self.model = model.resolve(self.mover)
        self.field_map = None
        if self.model.field == "map":
            self.field_map = MapWrenchModel(self.mover, self.stator.coil, self.model.map, progress=progress)
        self.arrays = pack_mover(self.mover, "exact" if self.model.field == "map" else self.model.field,
                                 self.model.nodes_per_face)
        self.rule = coil_quadrature_rule(self.stator.coil, self.model.quadrature_order)

    def compute(self, poses, coil_xyz, serial=False, strict=True, near_exact=False):
        """Batch: poses (P, 6), coil_xyz (P or 1, C, 3) coil top centres (m) -> K (P, 6, C).

        Shapes and finiteness are checked (a PoseError or InputError names what is wrong); whether
        the mover is physically possible is not (see ``wrench_matrix``): a table build evaluates
        nodes where a coil cuts the magnets too. The map model checks that its maps reach every
        coil at every pose and raises PoseError otherwise; with ``strict`` (default) also where a coil
        comes closer to the magnets than they serve (``strict=False``: a table's nodes next to contact),
        unless ``near_exact``: then those (pose, coil) pairs are computed with the exact fields and
        the model's coil quadrature, a coil cutting a magnet too (for a fit's trial steps; whether
        the pose is possible is not checked, as with ``strict=False``).
        ``serial=True`` runs on the calling thread only (for callers that are threads themselves); the
        result is the same bit for bit.
        """
        poses, coil_xyz = check_batch(poses, coil_xyz)
        fn = _fast.wrench_batch_serial if serial else _fast.wrench_batch
        if self.field_map is not None:
            near = None
            if near_exact:
                def near(p, c):
                    out = np.empty((p.shape[0], 6, 1))
                    fn(p, c, self.rule[0], self.rule[1], *self.arrays, out)
                    return out
            return self.field_map.compute(poses, coil_xyz, serial, strict, near)
        out = np.empty((poses.shape[0], 6, coil_xyz.shape[1]))
        fn(poses, coil_xyz, self.rule[0], self.rule[1], *self.arrays, out)
        return out

    @property
    def min_coil_depth(self):
        """Smallest depth (m) below the magnets' bottom plane at which this model computes a
        coil's top face; None when it computes any coil (the direct model)."""
        return None if self.field_map is None else float(self.field_map.top_range[0])

    def check_clearance(self, poses):
        clear = self.mover.lowest_points(poses)
        bad = np.flatnonzero(clear < 0)
        if bad.size:
            p = poses[bad[0]]
            raise PoseError(
                f"at pose (x, y, z) = ({p[0]:.4g}, {p[1]:.4g}, {p[2]:.4g}) m, (roll, pitch, yaw) = "
                f"({p[3]:.4g}, {p[4]:.4g}, {p[5]:.4g}) rad the mover's lowest magnet point is at "
                f"z = {clear[bad[0]]:.4g} m, below the coil top (z = 0); expected a pose where "
                "every magnet stays above the coils")

    def check_over_stator(self, poses):
        """Raise PoseError for a mover centre beyond the stator's coils or absurdly high above them
        (where K is ~0: most often a unit slip, millimetres typed as metres)."""
        st = self.stator
        x, y, h = st.column_x(), st.row_y(), 0.5 * st.pitch
        xlo, xhi, ylo, yhi = x[0] - h, x[-1] + h, y[-1] - h, y[0] + h
        off = (poses[:, 0] < xlo) | (poses[:, 0] > xhi) | (poses[:, 1] < ylo) | (poses[:, 1] > yhi)
        if off.any():
            p = poses[np.flatnonzero(off)[0]]
            raise PoseError(f"pose (x, y) = ({p[0]:.6g}, {p[1]:.6g}) m is off stator {st.name!r}: its coils span "
                            f"x in [{xlo:.6g}, {xhi:.6g}] m and y in [{ylo:.6g}, {yhi:.6g}] m; positions are in "
                            "metres (20 mm = 0.02)")
        high = poses[:, 2] > MAX_HEIGHT
        if high.any():
            z = poses[np.flatnonzero(high)[0], 2]
            raise PoseError(f"pose z = {z:.6g} m puts the mover {z:.6g} m above the coils, where they exert no "
                            f"measurable force (expected z <= {MAX_HEIGHT:g} m); positions are in metres "
                            "(20 mm = 0.02)")

    def wrench_matrix(self, pose, coils=None, return_coils=False):
        """K at ``pose`` (6,) or poses (P, 6) for ``coils`` (default: the stator's activation rule
        at each pose); see ``wrenchtab.wrench_matrix``."""
        poses = check_poses(pose)
        self.check_over_stator(poses)
        self.check_clearance(poses)
        centers = self.stator.coil_centers()
        if coils is None:
            sets = [self.stator.active_coils_at(p) for p in poses]
            m = max(len(c) for c in sets)
            idx = np.full((len(poses), m), -1, dtype=np.int64)  # a rotating square holds fewer coils at times
            for k, c in enumerate(sets):
                idx[k, :len(c)] = c
            if (idx < 0).all(axis=1).any():
                p = poses[int(np.flatnonzero((idx < 0).all(axis=1))[0])]
                raise PoseError(f"no coil of stator {self.stator.name!r} is active at pose ({p[0]:.6g}, {p[1]:.6g}, "
                                f"{p[2]:.6g}) m")
            xyz = centers[np.where(idx >= 0, idx, idx[:, :1])]   # an empty slot repeats the pose's first coil
            K = self.compute(poses, xyz)
            K[np.broadcast_to((idx < 0)[:, None, :], K.shape)] = 0.0  # empty slots: zero columns
        else:
            idx = self.stator.check_coils(coils)
            K = self.compute(poses, centers[idx][None])
            idx = np.broadcast_to(idx, (len(poses), len(idx)))
        if self.stator.coil_gains is not None:  # per ampere commanded: each column times its coil's gain
            K *= np.where(idx >= 0, self.stator.coil_gains[np.maximum(idx, 0)], 0.0)[:, None, :]
        if np.ndim(pose) == 1:
            K, idx = K[0], idx[0]
        return (K, np.array(idx)) if return_coils else K


def wrench_matrix(mover, stator, pose, coils=None, model=None, return_coils=False):
    """Wrench matrix K of the mover at ``pose``: force and torque per ampere of each coil.

    Parameters
    ----------
    mover : str, path or Mover
        Preset name (``"single_disc"``, ``"four_disc"``, ``"halbach"``), a TOML/JSON file, or a Mover.
    stator : str, path or Stator
        Preset name (``"proto64"``, ``"magfloor"``), a TOML/JSON file, or a Stator.
    pose : array-like, shape (6,) or (P, 6)
        x, y, z (m) of the mover origin in the system frame; roll, pitch, yaw (rad),
        R = Rx(roll) Ry(pitch) Rz(yaw). A mover off the stator's coils, or more than 1 m above
        them, is a PoseError (positions are metres: 20 mm is 0.02).
    coils : array-like of int, optional
        Stator coil indices (the columns of K). Default: the coils the stator's activation rule
        picks at each pose (``Stator.activation``): the nearest 4 x 4 array on ``proto64``
        (row-major from its top-left coil), the thesis' rotating 406.4 mm square on ``magfloor``
        (up to 36 coils in index order; for several poses the shorter sets are padded with coil
        -1 and zero columns).
    model : FieldModel, optional
        Default ``FieldModel()``: field maps for movers of cuboids (``"map"``, built and cached on
        first use), the exact direct model for movers with discs.
    return_coils : bool
        Also return the stator index of each column.

    Returns
    -------
    K : ndarray, shape (6, n) or (P, 6, n)
        Rows Fx, Fy, Fz (N/A) and Tx, Ty, Tz (N m/A) about the mover origin, system frame.
    coils : ndarray of int, shape (n,) or (P, n)
        With ``return_coils``: the coil of each column (-1: an empty column).

    Notes
    -----
    Paper eqs. 1-2 and 8-14: F = -sum j x B, T = -sum (a - p) x (j x B) over each coil's Gauss
    points (direct models) or columns (map model, docs/field-map.md). Many poses at once are
    computed in one parallel kernel call.

    Examples
    --------
    >>> import wrenchtab
    >>> K, coils = wrenchtab.wrench_matrix("four_disc", "proto64", [0.01, 0.0, 0.02, 0, 0, 0], return_coils=True)
    >>> K.shape, coils[:4].tolist()
    ((6, 16), [18, 19, 20, 21])
    """
    return cached_model(mover, stator, model).wrench_matrix(pose, coils, return_coils)


_MODELS = {}
_MODELS_KEPT = 4


def cached_model(mover, stator, model=None):
    """The ``WrenchModel`` of (mover, stator, model), built once per process and kept for the next
    calls (the few most recent ones): what the functional API uses, so that it costs what holding
    a ``WrenchModel`` costs."""
    mv, st = get_mover(mover), get_stator(stator)
    model = model if model is not None else FieldModel()
    if not isinstance(model, FieldModel):
        raise GeometryError(f"model = {model!r}; expected a wrenchtab.FieldModel")
    key = json.dumps([mv.describe(), st.describe(), model.describe()], sort_keys=True)
    wm = _MODELS.pop(key, None)
    if wm is None:
        wm = WrenchModel(mv, st, model)
        while len(_MODELS) >= _MODELS_KEPT:
            _MODELS.pop(next(iter(_MODELS)))
    _MODELS[key] = wm  # most recent last
    return wm


def describe(mover, stator="proto64", model=None):
    """The mover, stator and field model (resolved for the mover) as plain data (SI), as
    ``wrenchtab describe --json``."""
    model = model if model is not None else FieldModel()
    if not isinstance(model, FieldModel):
        raise GeometryError(f"model = {model!r}; expected a wrenchtab.FieldModel")
    mv = get_mover(mover)
    return {"mover": mv.describe(), "stator": get_stator(stator).describe(),
            "model": model.resolve(mv).describe()}
