"""Runtime decoupling from a table file: ``load(path).decouple(pose)`` -> coils, K, K+.

The layer over ``wrenchtab.runtime.kernels.lookup``: it loads and validates the file, packs the table
for the kernel, compiles the kernel at load (or loads it from Numba's cache) and turns status
codes into exceptions that name the axis, the value and the range.
"""
from dataclasses import dataclass, field
import math
import os
from pathlib import Path
import time

import numpy as np

from wrenchtab.errors import GeometryError, InputError, OutOfTableError, PoseError, TableError
from wrenchtab.physics.mover import ROW_NAMES
from wrenchtab.tables.coil_frame import active_coils
from wrenchtab.tables.spec import shipped_spec_dirs
from wrenchtab.tables.tablefile import read_K, read_table

from .kernels import coil_lookup as _fast_coil, layout as L, lookup as _fast
from .packed_table import pack, with_coil_offsets, with_coil_scale, with_stator_positions


DEFAULT_TABLE_ENV = "WRENCHTAB_TABLE"
AXIS_NAMES = ("x", "y", "z", "roll", "pitch", "yaw")
_F64 = np.dtype(np.float64)  # the native float64 dtype is a singleton: an `is` test suffices
_I64 = np.dtype(np.int64)
_STATUS_AXIS = {L.ERR_X_RANGE: 0, L.ERR_Y_RANGE: 1, L.ERR_Z_RANGE: 2,
                L.ERR_ROLL_RANGE: 3, L.ERR_PITCH_RANGE: 4}


def _disabled_columns(mask, coils):
    """(n,) bool: the columns of ``coils`` that the stator-wide disabled ``mask`` drops (empty slots,
    coil -1, are not disabled), or None without a mask."""
    return None if mask is None else mask[np.maximum(coils, 0)] & (coils >= 0)


@dataclass(slots=True)
class Decoupling:
    """The result of one decoupling.

    Attributes
    ----------
    coils : ndarray (n,) int
        Stator indices of the active coils, in the order of K's columns. A coil table's empty
        slots (fewer coils in the activation square than the table has slots) hold -1: never index
        a stator array with ``coils`` without ``active`` (numpy reads -1 as the last coil).
    K : ndarray (6, n)
        Wrench matrix: Fx, Fy, Fz (N/A), Tx, Ty, Tz (N m/A) about the mover origin (zero columns in
        empty slots).
    K_pinv : ndarray (n, r)
        Right pseudoinverse K_c^T (K_c K_c^T)^-1 of the r controlled rows K_c (a transposed
        view: Fortran-ordered; ``np.ascontiguousarray`` it if C order matters).
    rows : tuple of str
        The controlled rows, e.g. ("Fx", "Fy", "Fz", "Tx", "Ty").
    clamped : bool
        True when ``clamp=True`` moved the pose into the table's range (the K is that of the
        nearest pose the table covers, not of the pose asked for).
    disabled : ndarray (n,) bool or None
        The columns of coils disabled by ``Table.set_disabled_coils`` (zero in K, zero rows in K+);
        None when no coil of the table is disabled.
    """

    coils: np.ndarray
    K: np.ndarray
    K_pinv: np.ndarray
    rows: tuple
    clamped: bool = False
    disabled: object = None
    _buf: object = field(default=None, repr=False, compare=False)    # the buffer K and K+ view
    _owner: object = field(default=None, repr=False, compare=False)  # the Table that wrote it

    @property
    def condition_number(self):
        """The 2-norm condition number of K on the controlled rows over the coils that carry
        current (active, not disabled), in SI (N/A and N m/A rows): how much the allocation
        amplifies a wrench error; it grows as coils are dropped."""
        use = self.active if self.disabled is None else self.active & ~self.disabled
        rows = [ROW_NAMES.index(r) for r in self.rows]
        return float(np.linalg.cond(self.K[np.ix_(rows, np.flatnonzero(use))]))

    @property
    def active(self):
        """(n,) bool: the slots that hold a coil (False for a coil table's empty slots)."""
        return self.coils >= 0

    def stator_currents(self, wrench, n_coils, limit=None, method="pinv"):
        """``currents`` scattered into a stator-wide (n_coils,) array (A): zero for every coil that is
        not active, empty slots dropped."""
        i = self.currents(wrench, limit, method)
        out = np.zeros(int(n_coils))
        a = self.active
        out[self.coils[a]] = i[a]
        return out

    def currents(self, wrench, limit=None, method="pinv"):
        """Coil currents (A) giving ``wrench`` on the controlled rows.

        ``wrench`` has one value per controlled row (N, N m), or all six (uncontrolled rows are
        then ignored). Without ``limit``: the minimum-norm currents K+ w. With ``limit`` (A, a
        scalar or one per coil): currents within |i_k| <= limit_k by ``method`` -- "pinv"
        (K+ w clipped), "recalc" (the thesis' recalculation when coils saturate) or "optimal"
        (exact minimum norm within the limits); ``allocate`` also says whether the wrench is met.
        """
        if limit is not None:
            return self.allocate(wrench, limit, method).currents
        w = wrench_on_rows(wrench, self.rows)
        with np.errstate(over="ignore", invalid="ignore"):
            i = self.K_pinv @ w
        if not np.all(np.isfinite(i)):
            raise InputError(f"wrench = {w.tolist()} (N, N m) is too large: its currents overflow")
        return i

    def allocate(self, wrench, limit, method="optimal"):
        """``wrenchtab.allocate_currents`` for this K: an Allocation with the currents within
        ``limit`` (A), their status ("ok", "saturated", "clipped", "infeasible") and the
        remaining wrench error."""
        from .allocation import allocate_currents
        return allocate_currents(self.K, wrench, self.rows, limit, method)


def wrench_on_rows(wrench, rows):
    """``wrench`` (one value per controlled row, or all six) as the float array on ``rows``."""
    n = len(rows)
    what = (f"{n} finite values ({', '.join(rows)}; N, N m)" if n == 6 else
            f"{n} finite values ({', '.join(rows)}; N, N m), or all six (Fx, Fy, Fz, Tx, Ty, Tz)")
    try:
        w = np.asarray(wrench, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"wrench = {wrench!r}; expected {what}") from None
    if w.size == 6 and n != 6:
        w = w[[ROW_NAMES.index(r) for r in rows]]
    if w.size != n:
        raise InputError(f"wrench = {w.tolist()} has {w.size} value{'s' * (w.size != 1)}; expected {what}")
    if not np.all(np.isfinite(w)):
        raise InputError(f"wrench = {w.tolist()} is not finite; expected {what}")
    return w


class Table:
    """A loaded lookup table, ready for real-time decoupling. Use ``wrenchtab.load(path)``.

    Attributes
    ----------
    path, info : str, dict
        The file and its metadata (``wrenchtab info``).
    mover, stator
        The table's mover and its stator (with measured coil positions after
        ``set_coil_positions``).
    axes : dict
        Axis name -> node values (m, rad), in table order.
    K : ndarray, shape (poses, 6, n)
        The table's node values, flat over the grid (``grid_shape``).
    valid : ndarray of bool, shape grid_shape
        Nodes where the mover is physically possible.
    n_coils, controlled_rows, yaw_period, interpolation
        Active coils per decoupling, the decoupled rows, the mover's yaw period (rad or None),
        the interpolation of each axis.
    """

    def __init__(self, path, verify=True):
        t0 = time.perf_counter()
        data = read_table(path, verify)
        self.path = data.path
        self.info = data.info
        self.mover = data.mover
        self.stator = data.stator
        self.axes = data.axes
        self.valid = data.valid
        self.controlled_rows = data.controlled_rows
        self.yaw_period = data.yaw_period
        self.interpolation = data.interpolation
        self.kind = data.kind
        self.grid_shape = data.K.shape[:-2]
        self._ideal = pack(data, data.K.dtype)
        self._disabled_mask = None
        self._temperature = None      # K, the magnets' temperature (set_magnet_temperature); None: the table's
        self._temperature_factor = 1.0
        self._use(self._ideal)
        self._nodes = None  # node values of a table with cubic axes, read on demand (``K``)
        lay = self._ideal.layout
        #: K's columns per decoupling: the active array's coils, or a coil table's slots
        self.n_coils = lay.n_coils
        #: a coil table's activation: (half side of the square (m), slots); None for an array table
        self.activation = data.activation
        #: a coil table's reach (m): the half side of the square, centred on the mover and turning
        #: with it, within which it gives any coil's column (its x, y range; at least the activation's
        #: half side). A fleet gives a mover the columns of other movers' coils within it. None for
        #: an array table (its reach is its active array).
        self.reach = None
        if self.kind == "coil":
            self.reach = _fast_coil.table_reach(self._ideal.floats, self._ideal.ints)
        n = self.n_coils
        self._bshape = (lay.buf_size // (6 * n), 6, n)  # decouple's buffer: blocks of (6, n)
        self._kblock = lay.k_block                     # K, then K+^T in the next block
        r = len(self.controlled_rows)
        rows = [ROW_NAMES.index(x) for x in self.controlled_rows]
        self._prows = slice(0, r) if rows == list(range(r)) else np.array(rows)
        self._all_rows = r == 6
        # the active coils of each array (decouple_pose returns the array's number)
        ints = self._ideal.ints
        self._coil_sets = []
        if self.kind == "array":
            offs = ints[int(ints[L.I_COILOFF]):int(ints[L.I_COILOFF]) + n]
            n_xg = int(ints[L.I_NXG])
            ids = np.arange(n_xg * int(ints[L.I_NYG]))
            first = (ids // n_xg) * self.stator.n_columns + ids % n_xg
            for f0 in first:
                c = (f0 + offs).astype(np.int64)
                c.setflags(write=False)
                self._coil_sets.append(c)
        b = lay.buffer_offsets()
        self._nbuf, self._nibuf = lay.buf_size, lay.ibuf_size
        self._coil_slice = slice(b["B_COILS"], b["B_COILS"] + n)
        #: flat offsets in ``buf`` for ``decouple_into``: pose, K (6, n), K+ transposed (6, n)
        self.layout = {"pose": slice(L.B_POSE, L.B_POSE + 6), "K": slice(b["B_K"], b["B_K"] + 6 * n),
                       "K_pinv_T": slice(b["B_KPT"], b["B_KPT"] + 6 * n),
                       "coils": slice(L.IB_COILS, L.IB_COILS + n), "status": L.IB_STATUS, "clamp": L.IB_CLAMP,
                       "clamped": L.IB_CLAMPED}
        self.load_seconds = time.perf_counter() - t0
        t1 = time.perf_counter()
        self._warm_up()
        self.compile_seconds = time.perf_counter() - t1

    @property
    def K(self):
        """The node values (poses, 6, n): for an all-linear table a view of the coefficients the
        lookup reads; for one with cubic axes read from the file when first asked for (the
        runtime holds only the spline coefficients)."""
        if set(self.interpolation) == {"linear"}:
            return self._ideal.coefficients
        if self._nodes is None:
            self._nodes = read_K(self.path, self.info["K_sha256"]).reshape(-1, 6, self.n_coils)
        return self._nodes

    @property
    def packed(self):
        """The table as the kernels take it (``wrenchtab.runtime.packed_table.PackedTable``): what the exporter
        writes and what ``decouple`` reads."""
        return self._packed

    # ---- measured coil locations ----------------------------------------------------------------

    def coil_offset_limits(self):
        """(xy, z) (m): the largest measured coil offsets the table can serve. In x and y the
        table reaches beyond the active array's half pitch by ``xy``; in z an offset shifts the
        usable height range, and must stay below half the table's z span."""
        xy = float(self.axes["x"][-1]) - 0.5 * self.stator.pitch
        z = 0.5 * float(self.axes["z"][-1] - self.axes["z"][0])
        return xy, z

    def set_coil_positions(self, positions):
        """Decouple with measured coil positions (thesis Section 4.4.2) from this ideal-array table.

        ``positions``: an (n_coils, 3) array of coil top-centre positions (m) in stator index
        order, a dict {coil index: (x, y, z)} (unlisted coils stay ideal), a CSV/TOML file (see
        ``wrenchtab.physics.coil_positions``), a Stator with measured positions, or None to go back to the
        ideal array. Each column of K is then the table's column at the pose relative to that
        coil. Offsets beyond ``coil_offset_limits()`` are refused.

        With measured positions the table is held coil-major, one 64-byte line per coil and pose
        (4/3 of the memory: 217 MiB instead of 163 MiB for four_disc), which makes each
        column's lookup one cache line per corner.
        """
        from wrenchtab.physics.coil_positions import read_coil_positions
        from wrenchtab.physics.stator import Stator
        ideal = self.stator.with_coil_positions(None)
        if isinstance(positions, Stator):
            positions = positions.coil_centers()
        elif isinstance(positions, (str, os.PathLike)):
            positions = read_coil_positions(positions)
        st = ideal.with_coil_positions(positions)
        off = st.coil_offsets()
        if self.kind == "coil":  # every coil is looked up at its own pose anyway: new coil positions
            self._use(with_stator_positions(self._ideal, st.coil_centers())[0] if np.any(off) else self._ideal)
            self.stator = st
            return
        lim_xy, lim_z = self.coil_offset_limits()
        for d, lim in ((0, lim_xy), (1, lim_xy), (2, lim_z)):
            worst = int(np.argmax(np.abs(off[:, d])))
            if abs(off[worst, d]) > lim * (1 + 1e-9):
                raise GeometryError(
                    f"coil {worst} is measured {off[worst, d] * 1e3:+.3f} mm from its ideal {'xyz'[d]}; this "
                    f"table serves offsets up to {lim * 1e3:.3f} mm in {'x and y' if d < 2 else 'z'} "
                    + ("(its x, y axes reach that far beyond the active array's half pitch)" if d < 2 else
                       "(half its z range)") + "; build a table with wider axes")
        self._use(self._ideal if not np.any(off) else with_coil_offsets(self._ideal, off))
        self.stator = st

    def _use(self, packed):
        self._base = packed  # the ideal or measured-coil table; the coils' factors (gains, disabled) go on top
        scale = None
        gains = self.stator.coil_gains
        if gains is not None or self._disabled_mask is not None or self._temperature_factor != 1.0:
            scale = self.stator.gains() * self._temperature_factor
            if self._disabled_mask is not None:
                scale[self._disabled_mask] = 0.0
        self._packed = with_coil_scale(packed, scale)
        self._arrays = self._packed.arrays  # the hot path's (floats, ints, coeffs)

    @property
    def measured(self):
        """True when decoupling uses measured coil positions."""
        if self.kind == "coil":
            return self._base is not self._ideal
        return self._base.coil_major

    # ---- coil gains ------------------------------------------------------------------------------

    @property
    def coil_gains(self):
        """(stator coils,) current each coil carries per ampere commanded (``set_coil_gains``), or None (all 1)."""
        return None if self.stator.coil_gains is None else self.stator.coil_gains.copy()

    def set_coil_gains(self, gains):
        """Decouple for coils whose current per ampere commanded is not 1 (turns, amplifier gain: a
        calibrated stator, ``wrenchtab calibrate``). ``gains``: an (n_coils,) array, a Stator (its
        ``coil_gains``), or None for all 1. K's columns are then per ampere commanded, so K+ and the
        allocation give the amplifier commands and the current limits apply to them."""
        from wrenchtab.physics.stator import Stator
        if isinstance(gains, Stator):
            gains = gains.coil_gains
        self.stator = self.stator.with_coil_gains(gains)    # (validated there)
        self._use(self._base)

    @property
    def magnet_temperature(self):
        """K: the magnets' temperature ``set_magnet_temperature`` set, or None (the table's own)."""
        return self._temperature

    def set_magnet_temperature(self, temperature):
        """Decouple with the magnets at ``temperature`` (K; None: the temperature the table was built
        for): K scales by B_r(T) / B_r(T_ref) = 1 + a (T - T_ref) with the mover's
        ``temperature_coefficient`` a (refused when the description has none). The factor goes on
        every column, as the coil gains do (the C decoupler: ``wt_set_coil_gain`` with each coil's
        gain times it)."""
        if temperature is None:
            self._temperature, self._temperature_factor = None, 1.0
        else:
            self._temperature_factor = self.mover.remanence_factor(temperature)
            self._temperature = float(temperature)
        self._use(self._base)

    def set_machine(self, stator):
        """Decouple for a calibrated stator (a Stator or a TOML/JSON description): its coil positions
        (``set_coil_positions``) and gains (``set_coil_gains``)."""
        from wrenchtab.physics.presets import get_stator
        st = get_stator(stator)
        if (st.n_columns, st.n_rows, st.pitch) != (self.stator.n_columns, self.stator.n_rows, self.stator.pitch):
            raise GeometryError(f"stator {st.name!r} ({st.n_columns} x {st.n_rows} coils at {st.pitch * 1e3:g} mm) is "
                                f"not this table's {self.stator.name!r} ({self.stator.n_columns} x {self.stator.n_rows} "
                                f"at {self.stator.pitch * 1e3:g} mm)")
        self.set_coil_positions(st)
        self.set_coil_gains(st)

    # ---- failed coils -------------------------------------------------------------------------

    @property
    def disabled_coils(self):
        """Stator indices of the coils dropped from the allocation (``set_disabled_coils``)."""
        return () if self._disabled_mask is None else tuple(int(c) for c in np.flatnonzero(self._disabled_mask))

    def set_disabled_coils(self, coils):
        """Drop failed coils from the allocation: from now on their columns of K are zero and K+
        spreads every wrench over the remaining coils (they get zero current). ``coils``: stator
        indices (an iterable; empty or None enables every coil again). A pose where the remaining
        coils cannot produce every controlled row is refused as singular (``ERR_SINGULAR``);
        ``Decoupling.condition_number`` tells how close a pose comes to that. The exported C
        decoupler has the same switch (``wt_set_coil_disabled``)."""
        if coils is None or (not isinstance(coils, np.ndarray) and len(list(coils)) == 0):
            self._disabled_mask = None
        else:
            idx = self.stator.check_coils(np.asarray(list(coils) if not isinstance(coils, np.ndarray) else coils))
            mask = np.zeros(self.stator.n_coils, dtype=bool)
            mask[idx] = True
            self._disabled_mask = mask
        self._use(self._base)

    def buffers(self):
        """Fresh (buf, ibuf) for ``decouple_into``: float64 and int64 scratch of the right size
        (where the results are: ``layout``)."""
        lay = self._packed.layout
        return np.zeros(lay.buf_size), np.zeros(lay.ibuf_size, dtype=np.int64)

    def _warm_up(self):
        """Compile (or load from cache) the hot path now, not in the first control cycle."""
        if self.kind == "coil":
            z = self.axes["z"]
            pose = np.array([0.0, 0.0, -0.5 * float(z[0] + z[-1]), 0.0, 0.0, 0.0])
        else:
            xg, yg = self.stator.array_centers()
            pose = np.array([xg[0], yg[0], float(self.axes["z"][-1]), 0.0, 0.0, 0.0])
        buf, ibuf = self.buffers()
        buf[:6] = pose
        self.decouple_into(buf, ibuf)
        self.decouple_many(pose[None])
        try:
            self.decouple(pose)
        except PoseError:
            pass

    # ---- the hot path -------------------------------------------------------------------------

    def decouple_into(self, buf, ibuf):
        """Allocation-free decoupling in caller-owned buffers (from ``buffers()``); returns the
        status code (0 = OK, else ``wrenchtab.runtime.kernels.layout.ERR_*``; ``describe_status``
        explains it).

        Write the pose (m, rad) into ``buf[table.layout["pose"]]`` and the clamp flag into
        ``ibuf[table.layout["clamp"]]``; read the coil indices from ``ibuf[table.layout["coils"]]``,
        K (6, n) from ``buf[table.layout["K"]]`` and K+ transposed (6, n: row r is K+'s column
        for wrench row r, zero for uncontrolled rows) from ``buf[table.layout["K_pinv_T"]]``,
        both row-major; ``ibuf[table.layout["clamped"]]`` is 1 when the clamp moved the pose into the
        table's range. Buffers of another type, size or memory order are refused (InputError).
        """
        if not (type(buf) is np.ndarray and buf.dtype is _F64 and buf.ndim == 1 and buf.shape[0] >= self._nbuf
                and type(ibuf) is np.ndarray and ibuf.dtype is _I64 and ibuf.ndim == 1
                and ibuf.shape[0] >= self._nibuf and buf.flags.c_contiguous and ibuf.flags.c_contiguous
                and buf.flags.writeable and ibuf.flags.writeable):
            raise self._bad_buffers(buf, ibuf)
        floats, ints, coeffs = self._arrays
        return _fast.decouple_packed(floats, ints, coeffs, buf, ibuf)

    def _bad_buffers(self, buf, ibuf):
        def what(a, dtype, n):
            if not isinstance(a, np.ndarray):
                return f"a {type(a).__name__}"
            return (f"{a.dtype} {a.shape}" + ("" if a.flags.c_contiguous else ", not C-contiguous")
                    + ("" if a.flags.writeable else ", read-only"))
        return InputError(f"decouple_into(buf, ibuf) got buf = {what(buf, _F64, self._nbuf)} and ibuf = "
                          f"{what(ibuf, _I64, self._nibuf)}; expected writable C-contiguous 1-D arrays: buf float64 "
                          f"of >= {self._nbuf} values and ibuf int64 of >= {self._nibuf} (from table.buffers())")

    def decouple(self, pose, clamp=False, out=None):
        """Coils, K and K+ at ``pose`` (x, y, z m; roll, pitch, yaw rad), paper Steps 1-4.

        Raises OutOfTableError (a PoseError) naming the axis, value and range when the pose is
        outside the table, PoseError for a non-finite pose or one where the mover would cut
        into the coils. ``clamp=True`` clamps x, y, z, roll and pitch into the table instead.

        ``out``: a Decoupling this table returned before, to be overwritten and returned (its K
        and K+ arrays are reused, nothing is allocated for them): the control loop's way to pay
        little more than the kernel. After a refused pose its contents are undefined.
        """
        try:  # six Python floats: the cheapest way into the kernel from a list or an array
            if type(pose) is np.ndarray and pose.dtype is _F64 and pose.ndim == 1:
                x, y, z, roll, pitch, yaw = pose.tolist()
            else:
                x, y, z, roll, pitch, yaw = map(float, pose)
        except (ValueError, TypeError):
            raise PoseError(f"pose has shape {np.shape(pose)}; expected 6 numbers: x, y, z (m), "
                            "roll, pitch, yaw (rad)") from None
        if out is None:
            buf = np.empty(self._bshape)
        elif type(out) is Decoupling and out._owner is self:
            buf = out._buf
        else:
            raise InputError(f"out = {type(out).__name__}; expected a Decoupling this table returned "
                             "(table.decouple(pose) once, then decouple(pose, out=d))")
        floats, ints, coeffs = self._arrays
        code = _fast.decouple_pose(floats, ints, coeffs, buf, x, y, z, roll, pitch, yaw, clamp)
        if code & 15:
            raise self._error(code & 15, np.array([x, y, z, roll, pitch, yaw]))
        kb = self._kblock
        mask = self._disabled_mask
        if out is not None:
            if self._coil_sets:
                out.coils = coils = self._coil_sets[code >> 5]
            else:
                coils = out.coils
                coils[:] = buf.reshape(-1)[self._coil_slice]
            if not isinstance(self._prows, slice):  # rows that are not a leading block: K+ is a copy
                out.K_pinv[...] = buf[kb + 1][self._prows].T
            out.clamped = bool(code & 16)
            out.disabled = _disabled_columns(mask, coils)
            return out
        coils = self._coil_sets[code >> 5] if self._coil_sets else buf.reshape(-1)[self._coil_slice].astype(np.int64)
        return Decoupling(coils, buf[kb], buf[kb + 1].T if self._all_rows else buf[kb + 1][self._prows].T,
                          self.controlled_rows, bool(code & 16),
                          _disabled_columns(mask, coils), buf, self)

    def decouple_many(self, poses, clamp=False):
        """Batched ``decouple`` for offline analysis.

        Returns a dict with ``coils`` (P, n), ``K`` (P, 6, n), ``K_pinv`` (P, n, r), ``status``
        (P,) (0 = OK; the other entries of a failed pose are undefined) and ``clamped`` (P,). A
        non-finite pose gets its status (ERR_NONFINITE) like any other refusal.
        """
        try:
            P = np.asarray(poses, dtype=float)
        except (TypeError, ValueError):
            raise PoseError(f"poses = {poses!r:.60}; expected an (n, 6) array of numbers: x, y, z (m), roll, pitch, "
                            "yaw (rad)") from None
        if P.ndim != 2 or P.shape[1] != 6:
            raise PoseError(f"poses have shape {np.shape(poses)}; expected (n, 6): x, y, z (m), roll, pitch, yaw (rad)")
        out = self._packed.decouple_many(P, clamp)
        out["K_pinv"] = out["K_pinv"][:, :, self._prows]
        return out

    def q1_pose(self, pose):
        """(Q1-equivalent pose (6,), active array first column, first row, quadrant k) of a
        finite pose, without range checks."""
        q = np.zeros(6)
        info = np.zeros(4)
        p = np.asarray(pose, dtype=float)
        st = _fast.q1_pose_of(p, self._packed.floats, self._packed.ints, q, info)
        if st:
            raise self._error(st, p)
        return q, int(info[0]), int(info[1]), int(info[2])

    # ---- errors -------------------------------------------------------------------------------

    def describe_status(self, status, pose):
        """A sentence saying what status code ``status`` means for ``pose``."""
        return str(self.status_error(status, pose))

    def status_error(self, status, pose):
        """The exception (PoseError, OutOfTableError, ...) ``decouple`` raises for status code
        ``status`` at ``pose``: for callers of ``decouple_into`` that raise it themselves."""
        return self._error(status, np.asarray(pose, dtype=float))

    def coil_poses(self, pose):
        """A coil table's active coils at ``pose``: (stator indices (m,), their top centres in the
        mover frame (m, 3), m), the rotating-square rule of the table, in slot order."""
        idx, c, _ = active_coils(self.stator.coil_centers(), self.activation[0], 0, pose)
        return idx, c

    def _coil_error(self, status, pose):
        half, slots = self.activation
        if status == L.ERR_OFF_STATOR:
            x, y = self.stator.column_x(), self.stator.row_y()
            h = 0.5 * self.stator.pitch
            return OutOfTableError(f"pose (x, y) = ({pose[0]:.6g}, {pose[1]:.6g}) m is beyond the stator's coils; "
                                   f"expected x in [{x[0] - h:.6g}, {x[-1] + h:.6g}] m and y in "
                                   f"[{y[-1] - h:.6g}, {y[0] + h:.6g}] m")
        if status == L.ERR_SLOTS:
            n = len(self.coil_poses(pose)[0])
            return OutOfTableError(f"{n} coils lie in the activation square at this pose; the table has {slots} slots")
        idx, c = self.coil_poses(pose)
        d = _STATUS_AXIS.get(status)
        if d == 2:
            v = self.axes["z"]
            worst = int(np.argmax(np.maximum(v[0] - c[:, 2], c[:, 2] - v[-1])))
            return OutOfTableError(
                f"at pose z = {pose[2]:.6g} m (roll {pose[3]:.4g}, pitch {pose[4]:.4g} rad) coil {idx[worst]}'s top is at "
                f"z = {c[worst, 2]:.6g} m in the mover frame, outside the table range [{v[0]:.6g}, {v[-1]:.6g}] m")
        if d in (3, 4):
            return self._tilt_error(d, pose) or OutOfTableError(
                f"pose roll = {_rad(pose[3])}, pitch = {_rad(pose[4])} tilts the coils in the mover frame beyond the "
                f"table's {AXIS_NAMES[d]} range {_rad_range(self.axes[AXIS_NAMES[d]])}")
        if d in (0, 1):
            v = self.axes[AXIS_NAMES[d]]
            return OutOfTableError(f"an active coil's {AXIS_NAMES[d]} in the mover frame is outside the table range "
                                   f"[{v[0]:.6g}, {v[-1]:.6g}] m (measured coil positions beyond the table's margin)")
        return PoseError(f"decoupling failed with status {status}")

    def _error(self, status, pose):
        if self.kind == "coil" and status not in (L.ERR_NONFINITE, L.ERR_IMPOSSIBLE, L.ERR_SINGULAR):
            return self._coil_error(status, pose)
        if status == L.ERR_NONFINITE:
            k = int(np.flatnonzero(~np.isfinite(pose))[0])
            return PoseError(f"pose {AXIS_NAMES[k]} = {pose[k]} is not finite; expected a finite number")
        if status == L.ERR_IMPOSSIBLE:
            low = float(self.mover.lowest_points(pose[None])[0])
            return PoseError(f"at this pose the mover's lowest magnet point would be at z = {low:.4g} m, "
                             "below the coil top (z = 0): the mover cannot be there")
        if status == L.ERR_SINGULAR:
            why = (f" with coils {', '.join(map(str, self.disabled_coils))} disabled" if self.disabled_coils else "")
            return PoseError(f"K K^T is numerically singular at this pose{why} (a controlled row lies within 1e-6 "
                             "of the span of the others); the controlled rows cannot be decoupled here")
        d = _STATUS_AXIS.get(status)
        if d is None:
            return PoseError(f"decoupling failed with status {status}")
        q = np.zeros(6)
        info = np.zeros(4)
        _fast.q1_pose_of(pose, self._packed.floats, self._packed.ints, q, info)
        name = AXIS_NAMES[d]
        v = self.axes[name]
        if d < 2:
            xg, yg = self.stator.array_centers()
            c = (xg if d == 0 else yg)[int(info[d])]
            return OutOfTableError(
                f"pose {name} = {pose[d]:.6g} m is beyond the outermost active array: it is "
                f"{abs(pose[d] - c):.6g} m from the nearest array centre ({c:.6g} m) and the table covers "
                f"{v[-1]:.6g} m from a centre")
        if d == 2 and self.measured:
            dz = self.stator.coil_offsets()[self.stator.active_coils(pose[0], pose[1]), 2]
            return OutOfTableError(f"pose z = {pose[2]:.6g} m is outside the range the table covers for the "
                                   f"active coils at their measured heights, [{v[0] + dz.max():.6g}, "
                                   f"{v[-1] + dz.min():.6g}] m (table z range [{v[0]:.6g}, {v[-1]:.6g}] m)")
        if d == 2:
            return OutOfTableError(f"pose z = {pose[2]:.6g} m is outside the table range "
                                   f"[{v[0]:.6g}, {v[-1]:.6g}] m ({v[0] * 1e3:.4g} to {v[-1] * 1e3:.4g} mm); "
                                   "positions are in metres")
        return self._tilt_error(d, pose) or OutOfTableError(
            f"pose {name} maps to {name} = {_rad(q[d])} in the first quadrant (pose roll = {_rad(pose[3])}, "
            f"pitch = {_rad(pose[4])}), outside the table range {_rad_range(v)}")

    def _tilt_error(self, d, pose):
        """The error for a pose whose own roll or pitch lies beyond every tilt the table holds (None
        when the pose's angles are within it and only their first-quadrant image is not)."""
        for k in (3, 4):
            v = self.axes[AXIS_NAMES[k]]
            reach = max(abs(v[0]), abs(v[-1]))
            if abs(pose[k]) > reach * (1 + 1e-12):
                span = f"+-{reach:.4g} rad (+-{math.degrees(reach):.4g} deg)" if math.isclose(-v[0], v[-1]) \
                    else _rad_range(v)
                return OutOfTableError(f"pose {AXIS_NAMES[k]} = {_rad(pose[k])} is outside the table's {span}; "
                                       "angles are in radians")
        return None


def _rad(v):
    """An angle for a message: rad and deg."""
    return f"{v:.6g} rad ({math.degrees(v):.4g} deg)"


def _rad_range(v):
    return f"[{v[0]:.6g}, {v[-1]:.6g}] rad ([{math.degrees(v[0]):.4g}, {math.degrees(v[-1]):.4g}] deg)"


def load(path, verify=True):
    """Load and validate a table file; returns a Table ready for ``decouple``.

    The checksum is verified unless ``verify=False``; the hot path is compiled (or loaded from
    Numba's cache) before this returns.
    """
    return Table(path, verify=verify)


def default_table_path():
    """``$WRENCHTAB_TABLE``, else tables/four_disc.h5 in the working directory, else in the
    repository next to the package."""
    env = os.environ.get(DEFAULT_TABLE_ENV)
    if env:
        return Path(env)
    for d in shipped_spec_dirs():
        if (d / "four_disc.h5").is_file():
            return d / "four_disc.h5"
    raise TableError(f"no default table: set {DEFAULT_TABLE_ENV} to a table file or build one with "
                     "`wrenchtab build --mover four_disc`")


_DEFAULT = {}


def decouple(pose, clamp=False):
    """``Table.decouple`` on the default table (see ``default_table_path``), loaded once."""
    path = str(default_table_path())
    tbl = _DEFAULT.get(path)
    if tbl is None:
        tbl = _DEFAULT[path] = load(path)
    return tbl.decouple(pose, clamp)
