"""The runtime's packed form of a table: the ``floats`` / ``ints`` / ``coeffs`` arrays that the
lookup kernels (and, through the exporter, the C decoupler) read, laid out as
``wrenchtab.runtime.kernels.layout`` says.

``pack`` turns a TableData (``wrenchtab.tables.tablefile.read_table``) into a PackedTable;
``with_coil_offsets`` re-lays it for measured coil positions (K coil-major, one 64-byte line per
coil and pose, and the offsets appended); ``PackedTable.decouple_many`` runs the lookup at many poses.
"""
from dataclasses import dataclass, replace
import math

import numpy as np

from wrenchtab.errors import TableError
from wrenchtab.physics.coil import COIL_PERIOD
from wrenchtab.physics.mover import ROW_NAMES
from wrenchtab.tables.splines import coefficient_count, fill_from_valid, spline_coefficients

from .kernels import layout as L, lookup as _lookup
from .kernels.lookup import KC_LANES


@dataclass(frozen=True, eq=False)
class PackedTable:
    """A table as the kernels take it.

    Attributes
    ----------
    floats : ndarray, float64
        ``floats``: float parameters and sections (grids, magnets, measured coil offsets).
    ints : ndarray, int64
        ``ints``: int parameters (``I_*``), then the column maps and coil index offsets.
    coeffs : ndarray, float64 or float32
        ``coeffs``: the interpolation coefficients from ``koff`` (the storage type of the table).
    layout : wrenchtab.runtime.kernels.layout.Layout
    coefficient_shape : tuple
        Shape of the coefficient grid (per axis), before the (6, n) of one pose.
    coil_major : bool
        True when the coefficients are held coil-major, (poses, n, KC_LANES) (measured coils).
    """

    floats: np.ndarray
    ints: np.ndarray
    coeffs: np.ndarray
    layout: L.Layout
    coefficient_shape: tuple
    coil_major: bool = False

    @property
    def n_coils(self):
        return self.layout.n_coils

    @property
    def koff(self):
        return int(self.ints[L.I_KOFF])

    @property
    def is_coil_table(self):
        return int(self.ints[L.I_KIND]) == 1

    @property
    def n_header_floats(self):
        """Length of the float parameters and sections before any measured coil offsets."""
        if self.is_coil_table:
            return int(self.ints[L.I_STATOR]) + 3 * int(self.ints[L.I_NSTATOR])
        return int(self.ints[L.I_MAGS]) + L.MAG_STRIDE * int(self.ints[L.I_NMAG])

    @property
    def n_header_ints(self):
        """Length of the int parameters and sections (what the C decoupler reads)."""
        if self.is_coil_table:
            return L.I_HEADER
        return int(self.ints[L.I_COILOFF]) + self.n_coils

    @property
    def coefficients(self):
        """The coefficients as (poses, 6, n) (a view, whatever the memory order; n = 1 for a coil
        table)."""
        n_poses = int(np.prod(self.coefficient_shape))
        nc = 1 if self.is_coil_table else self.n_coils
        if self.coil_major:
            KC = self.coeffs[self.koff:self.koff + n_poses * nc * KC_LANES].reshape(n_poses, nc, KC_LANES)
            return KC[:, :, :6].transpose(0, 2, 1)
        return self.coeffs[self.koff:self.koff + n_poses * 6 * nc].reshape(n_poses, 6, nc)

    @property
    def arrays(self):
        """(floats, ints, coeffs): the three arrays every lookup kernel takes first."""
        return self.floats, self.ints, self.coeffs

    def decouple_many(self, poses, clamp=False):
        """The lookup at many poses (P, 6): dict of ``coils`` (P, n), ``K`` (P, 6, n), ``K_pinv``
        (P, n, 6) (zero columns for uncontrolled rows), ``status`` (P,) and ``clamped`` (P,) bool
        (``clamp`` moved the pose into the table's range)."""
        P = np.ascontiguousarray(poses, dtype=np.float64)
        if P.ndim != 2 or P.shape[1] != 6:
            raise TableError(f"poses have shape {P.shape}; expected (n, 6)")
        n = self.n_coils
        out = {"coils": np.zeros((len(P), n), np.int64), "K": np.zeros((len(P), 6, n)),
               "K_pinv": np.zeros((len(P), n, 6)), "status": np.zeros(len(P), np.int64),
               "clamped": np.zeros(len(P), np.int64)}
        buf = np.zeros(self.layout.buf_size)
        ibuf = np.zeros(self.layout.ibuf_size, dtype=np.int64)
        _lookup.decouple_batch(P, bool(clamp), *self.arrays, buf, ibuf, out["coils"], out["K"], out["K_pinv"],
                               out["status"], out["clamped"])
        out["clamped"] = out["clamped"].astype(bool)
        return out


def column_maps(local, pitch):
    """Per quadrant rotation k = 0..3 and active coil m: the table column j holding coil m, i.e.
    the coil at S_k q_m (paper eq. 26, derived from the coil positions ``local`` (n, 3) relative
    to the array centre rather than hard-coded). Shape (4, n)."""
    n = len(local)
    out = np.zeros((4, n), dtype=np.int64)
    for k in range(4):
        ang = -k * math.pi / 2
        S = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
        rotated = local[:, :2] @ S.T
        for m in range(n):
            j = np.flatnonzero(np.all(np.abs(local[:, :2] - rotated[m]) < 1e-9 * pitch, axis=1))
            if len(j) != 1:
                raise TableError("the active array is not four-fold symmetric about its centre")
            out[k, m] = j[0]
    return out


def pack(data, dtype=np.float64):
    """PackedTable of a TableData: the node values along linear axes, the interpolating cubic
    B-spline's coefficients along cubic ones (``wrenchtab.tables.splines``), stored as ``dtype``
    (float64, or float32 for half the memory)."""
    if data.kind == "coil":
        return pack_coil(data, dtype)
    names = list(data.axes)
    st = data.stator
    n = st.array_size
    nc = n * n
    periodic = [bool(a == "yaw" and data.yaw_period) for a in names]
    fl = np.zeros(L.F_HEADER)
    it = np.zeros(L.I_HEADER, dtype=np.int64)
    orders, coef_shape, coefficients = _axis_params(data, periodic, fl, it)
    lay = L.Layout(nc, orders)
    xg, yg = st.array_centers()
    fl[L.F_YAW_PERIOD] = float(data.yaw_period) if (data.yaw_period and "yaw" in names) else 0.0
    fl[L.F_MOVER_YAW_PERIOD] = fl[L.F_YAW_PERIOD]
    fl[L.F_TOL] = 1e-9
    mags = _magnet_records(data.mover)
    it[L.I_NCOIL] = nc
    it[L.I_ARRAY] = n
    it[L.I_NCOLUMNS] = st.n_columns
    it[L.I_NXG] = len(xg)
    it[L.I_NYG] = len(yg)
    it[L.I_NROWS] = len(data.controlled_rows)
    it[L.I_NMAG] = len(mags)
    for j, r in enumerate(data.controlled_rows):
        it[L.I_ROWS + j] = ROW_NAMES.index(r)
    it[L.I_NCORNER] = lay.n_corners
    it[L.I_NANGLE] = lay.n_angle_corners
    it[L.I_GRIDS] = L.F_HEADER
    it[L.I_MAGS] = L.F_HEADER + len(xg) + len(yg)
    head = np.concatenate([fl, xg, yg] + mags)
    it[L.I_CAL] = 0
    it[L.I_PERM] = L.I_HEADER
    it[L.I_COILOFF] = L.I_HEADER + 4 * nc
    for name, off in lay.buffer_offsets().items():
        it[getattr(L, "I_" + name)] = off
    perm = column_maps(data.coil_centers, st.pitch).ravel()
    coil_off = np.array([(m // n) * st.n_columns + m % n for m in range(nc)], dtype=np.int64)
    coeffs, ints_koff = aligned(coefficients, dtype)
    it[L.I_KOFF] = ints_koff
    ints = np.concatenate([it, perm, coil_off])
    return PackedTable(head, ints, coeffs, lay, coef_shape)


def aligned(values, dtype):
    """(array, offset): ``values`` flattened into a new ``dtype`` array from element ``offset``,
    which starts on a 64-byte boundary (so that each corner's run of values spans the fewest
    cache lines)."""
    item = np.dtype(dtype).itemsize
    n = int(np.prod(values.shape))
    buf = np.zeros(64 // item + n, dtype=dtype)
    koff = (-(buf.ctypes.data // item)) % (64 // item)
    buf[koff:koff + n] = values.reshape(-1)
    return buf, int(koff)


def with_coil_offsets(packed, offsets):
    """``packed`` for measured coil positions: ``offsets`` (stator coils, 3) m of each coil from
    its ideal place, or None (or all zero) for the ideal array.

    With offsets the coefficients are held coil-major, (poses, n, KC_LANES) from a 64-byte
    boundary: the six rows of one coil at one pose, then two zero lanes, so that each corner of a
    column is one cache line (half of one in float32; six strided lines in the (poses, 6, n)
    layout); the offsets are appended to the float parameters.
    """
    C = packed.coefficients
    head = packed.floats[:packed.n_header_floats]
    ints = packed.ints.copy()
    nc = packed.n_coils
    if offsets is None or not np.any(offsets):
        coeffs, ints[L.I_KOFF] = aligned(C, C.dtype)
        ints[L.I_CAL] = 0
        return replace(packed, floats=head.copy(), ints=ints, coeffs=coeffs, coil_major=False)
    off = np.ascontiguousarray(offsets, dtype=np.float64)
    lanes = KC_LANES
    n_poses = C.shape[0]
    item = C.dtype.itemsize
    coeffs = np.zeros(64 // item + n_poses * nc * lanes, dtype=C.dtype)
    koff = (-(coeffs.ctypes.data // item)) % (64 // item)
    KC = coeffs[koff:koff + n_poses * nc * lanes].reshape(n_poses, nc, lanes)
    KC[:, :, :6] = C.transpose(0, 2, 1)
    ints[L.I_KOFF] = koff
    ints[L.I_CAL] = len(head)
    return replace(packed, floats=np.concatenate([head, off.ravel()]), ints=ints, coeffs=coeffs, coil_major=True)


def with_coil_scale(packed, scale):
    """``packed`` with a factor per stator coil on its column of K (``scale`` (stator coils,): 0 for a
    disabled coil, else its gain) appended to its floats (``I_COIL_SCALE``), or as it is when every
    factor is 1 (or ``scale`` is None). ``packed`` must carry no factors yet."""
    if scale is None or np.all(np.asarray(scale) == 1.0):
        return packed
    ints = packed.ints.copy()
    ints[L.I_COIL_SCALE] = len(packed.floats)
    return replace(packed, floats=np.concatenate([packed.floats, np.asarray(scale, dtype=np.float64)]), ints=ints)


def rounded(packed, dtype):
    """``packed`` with its coefficients stored as ``dtype`` (what a float32 export holds)."""
    return replace(packed, coeffs=packed.coeffs.astype(dtype))


def _axis_params(data, periodic, fl, it):
    """Axis slots (origins, steps, sizes, coefficient counts, orders, strides) of a TableData;
    returns (orders, coefficient shape, the coefficients as float64)."""
    names = list(data.axes)
    nd = len(names)
    orders = tuple(L.ORDER_CODES[o] for o in data.interpolation)
    cubic = [d for d in range(nd) if orders[d] == L.ORDER_CUBIC]
    for d in cubic:
        if len(data.axes[names[d]]) < (4 if periodic[d] else 3):
            raise TableError(f"{data.path!r}: axis {names[d]!r} has {len(data.axes[names[d]])} nodes; a cubic "
                             f"axis needs at least {4 if periodic[d] else 3}")
    coef_shape = tuple(coefficient_count(len(data.axes[a]), periodic[d]) if d in cubic else len(data.axes[a])
                       for d, a in enumerate(names))
    for d, a in enumerate(names):
        v = data.axes[a]
        fl[L.F_ORIGIN + d] = float(v[0])
        fl[L.F_STEP + d] = float(v[1] - v[0]) if len(v) > 1 else 0.0
        it[L.I_SIZE + d] = len(v)
        it[L.I_NCOEF + d] = coef_shape[d]
        it[L.I_ORDER + d] = orders[d]
        it[L.I_PERIODIC + d] = int(periodic[d])
    it[L.I_STRIDE:L.I_STRIDE + nd] = np.cumprod((1,) + coef_shape[::-1])[:-1][::-1]
    it[L.I_NDIM] = nd
    if cubic:  # the splines read valid nodes only (``splines.fill_from_valid``)
        values = data.K if data.valid.all() else fill_from_valid(data.K, data.valid, cubic, periodic)[0]
        coefficients = spline_coefficients(values, cubic, periodic)
    else:
        coefficients = data.K
    eff = tuple(o if len(data.axes[a]) > 1 else L.ORDER_LINEAR for o, a in zip(orders, names))
    return eff, coef_shape, coefficients


def _magnet_records(mover):
    recs = []
    for m in mover.magnets:
        q, half = m.kernel_frame()
        rec = np.zeros(L.MAG_STRIDE)
        rec[L.MAG_CENTER:L.MAG_CENTER + 3] = m.center
        rec[L.MAG_AXES:L.MAG_AXES + 9] = q.ravel()
        rec[L.MAG_HALF:L.MAG_HALF + 3] = half
        rec[L.MAG_IS_DISC] = 1.0 if m.shape == "disc" else 0.0
        recs.append(rec)
    return recs


def pack_coil(data, dtype=np.float64, stator_xyz=None):
    """PackedTable of a coil table (``wrenchtab.runtime.kernels.coil_lookup``): the coefficients held as
    (nodes, KC_LANES) from a 64-byte boundary, the stator's coil positions (``stator_xyz``: the
    ideal grid by default, measured ones when given) and the activation square."""
    names = list(data.axes)
    st = data.stator
    half, slots = data.activation
    periodic = [a == "yaw" for a in names]
    fl = np.zeros(L.F_HEADER)
    it = np.zeros(L.I_HEADER, dtype=np.int64)
    orders, coef_shape, coefficients = _axis_params(data, periodic, fl, it)
    lay = L.Layout(slots, orders)
    fl[L.F_YAW_PERIOD] = COIL_PERIOD
    fl[L.F_MOVER_YAW_PERIOD] = float(data.yaw_period) if data.yaw_period else 0.0
    fl[L.F_TOL] = 1e-9
    fl[L.F_HALF_SIDE] = half
    x = st.column_x()
    y = st.row_y()
    fl[L.F_STATOR_X0] = x[0]
    fl[L.F_STATOR_Y0] = y[0]
    fl[L.F_PITCH] = st.pitch
    ideal = st.ideal_coil_centers()
    xyz = ideal if stator_xyz is None else np.asarray(stator_xyz, dtype=np.float64)
    fl[L.F_MARGIN] = float(np.abs(xyz - ideal).max()) if stator_xyz is not None else 0.0
    mags = _magnet_records(data.mover)
    it[L.I_KIND] = 1
    it[L.I_NCOIL] = slots
    it[L.I_ARRAY] = 1
    it[L.I_NCOLUMNS] = st.n_columns
    it[L.I_NROWS_ST] = st.n_rows
    it[L.I_NSTATOR] = st.n_coils
    it[L.I_NXG] = it[L.I_NYG] = 0
    it[L.I_NROWS] = len(data.controlled_rows)
    for j, r in enumerate(data.controlled_rows):
        it[L.I_ROWS + j] = ROW_NAMES.index(r)
    it[L.I_NMAG] = len(mags)
    it[L.I_QSIGN] = int(data.quarter_sign)
    it[L.I_NCORNER] = lay.n_corners
    it[L.I_NANGLE] = lay.n_angle_corners
    it[L.I_GRIDS] = L.F_HEADER
    it[L.I_MAGS] = L.F_HEADER
    it[L.I_STATOR] = L.F_HEADER + L.MAG_STRIDE * len(mags)
    it[L.I_CAL] = 0
    it[L.I_PERM] = L.I_HEADER
    it[L.I_COILOFF] = L.I_HEADER
    for name, off in lay.buffer_offsets().items():
        it[getattr(L, "I_" + name)] = off
    head = np.concatenate([fl] + mags + [xyz.ravel()])
    n_nodes = int(np.prod(coef_shape))
    item = np.dtype(dtype).itemsize
    coeffs = np.zeros(64 // item + n_nodes * KC_LANES, dtype=dtype)
    koff = (-(coeffs.ctypes.data // item)) % (64 // item)
    coeffs[koff:koff + n_nodes * KC_LANES].reshape(n_nodes, KC_LANES)[:, :6] = coefficients.reshape(n_nodes, 6)
    it[L.I_KOFF] = koff
    return PackedTable(head, it, coeffs, lay, coef_shape, coil_major=True)


def with_stator_positions(packed, xyz):
    """A coil table's ``packed`` with the stator's coil top centres ``xyz`` (stator coils, 3), m
    (measured positions, or the ideal grid): each active coil is looked up at its own pose."""
    floats = packed.floats.copy()
    at = int(packed.ints[L.I_STATOR])
    ideal = floats[at:at + xyz.size].reshape(-1, 3)
    floats[at:at + xyz.size] = np.asarray(xyz, dtype=np.float64).ravel()
    return replace(packed, floats=floats), ideal
