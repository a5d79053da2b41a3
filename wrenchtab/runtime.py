"""Runtime decoupling from a table file: ``load(path).decouple(pose)`` -> coils, K, K+.

The layer over ``wrenchtab.kernels.lookup``: it loads and validates the file, packs the table
for the kernel, compiles the kernel at load (or loads it from Numba's cache) and turns status
codes into exceptions that name the axis, the value and the range.
"""
from dataclasses import dataclass
import hashlib
import json
import math
import os
from pathlib import Path
import time

import h5py
import numpy as np

from .errors import GeometryError, OutOfTableError, PoseError, TableError
from .kernels import lookup as _fast
from .mover import ROW_NAMES
from .presets import mover_from_dict, stator_from_dict
from .tablefile import describe_file

DEFAULT_TABLE_ENV = "WRENCHTAB_TABLE"
AXIS_NAMES = ("x", "y", "z", "roll", "pitch", "yaw")
_F64 = np.dtype(np.float64)  # the native float64 dtype is a singleton: an `is` test suffices
_STATUS_AXIS = {_fast.ERR_X_RANGE: 0, _fast.ERR_Y_RANGE: 1, _fast.ERR_Z_RANGE: 2,
                _fast.ERR_ROLL_RANGE: 3, _fast.ERR_PITCH_RANGE: 4}


@dataclass(slots=True)
class Decoupling:
    """The result of one decoupling.

    Attributes
    ----------
    coils : ndarray (n,) int
        Stator indices of the active coils, in the order of K's columns.
    K : ndarray (6, n)
        Wrench matrix: Fx, Fy, Fz (N/A), Tx, Ty, Tz (N m/A) about the mover origin.
    K_pinv : ndarray (n, r)
        Right pseudoinverse K_c^T (K_c K_c^T)^-1 of the r controlled rows K_c (a transposed
        view: Fortran-ordered; ``np.ascontiguousarray`` it if C order matters).
    rows : tuple of str
        The controlled rows, e.g. ("Fx", "Fy", "Fz", "Tx", "Ty").
    """

    coils: np.ndarray
    K: np.ndarray
    K_pinv: np.ndarray
    rows: tuple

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
        w = np.asarray(wrench, dtype=float).reshape(-1)
        if w.size == 6 and len(self.rows) != 6:
            w = w[[ROW_NAMES.index(r) for r in self.rows]]
        if w.size != len(self.rows) or not np.all(np.isfinite(w)):
            raise PoseError(f"wrench = {np.asarray(wrench).tolist()}; expected {len(self.rows)} finite "
                            f"values ({', '.join(self.rows)}) or 6")
        return self.K_pinv @ w

    def allocate(self, wrench, limit, method="optimal"):
        """``wrenchtab.allocate_currents`` for this K: an Allocation with the currents within
        ``limit`` (A), their status ("ok", "saturated", "clipped", "infeasible") and the
        remaining wrench error."""
        from .allocation import allocate_currents
        return allocate_currents(self.K, wrench, self.rows, limit, method)


class Table:
    """A loaded lookup table, ready for real-time decoupling. Use ``wrenchtab.load(path)``."""

    def __init__(self, path, verify=True):
        t0 = time.perf_counter()
        # metadata and format checks first; the checksums are verified on the arrays read below,
        # so the 100+ MB of K are read once
        self.info = describe_file(path, verify=False)
        self.path = str(path)
        desc = self.info["description"]
        self.mover = mover_from_dict(desc["mover"], "table mover")
        sd = dict(desc["stator"])
        sd.pop("coil_centers_m", None)
        self.stator = stator_from_dict(sd, "table stator")
        with h5py.File(path, "r") as f:
            names = json.loads(f.attrs["axes"])
            self.axes = {a: f["axes"][a][...] for a in names}
            K = f["K"][...]
            valid_raw = f["valid"][...]
            self.valid = valid_raw.astype(bool)
            local = f["coil_centers"][...]
            self.controlled_rows = tuple(json.loads(f.attrs["controlled_rows"]))
            self.yaw_period = json.loads(f.attrs["yaw_period_rad"])
            if verify:
                for name, arr in (("K", K), ("valid", valid_raw)):
                    le = np.ascontiguousarray(arr, dtype=arr.dtype.newbyteorder("<"))
                    digest = hashlib.sha256(memoryview(le).cast("B")).hexdigest()
                    if digest != str(f[name].attrs["sha256"]):
                        raise TableError(f"{str(path)!r} fails its checksum: the data are corrupt; "
                                         "rebuild it with `wrenchtab build --force`")
                self.info["checksum"] = "ok"
        self.grid_shape = K.shape[:-2]
        self.n_coils = K.shape[-1]
        fp, ip = self._pack(names, local)
        ip[_fast.I_KOFF] = len(fp)
        self._nfp = len(fp)
        # one contiguous float64 array: parameters, then K (n_poses, 6 * n_coils)
        self._tf = np.concatenate([fp, K.astype(np.float64, copy=False).ravel()])
        self._ti = ip
        self.K = self._tf[len(fp):].reshape(-1, 6, self.n_coils)
        self._rows = np.array([ROW_NAMES.index(r) for r in self.controlled_rows])
        r = len(self._rows)
        n = self.n_coils
        self._nbuf = _fast.buf_size(n)
        self._nibuf = _fast.ibuf_size(n)
        p = _fast.pose_rows(n)
        self._bshape = (_fast.buf_rows(n) // 6, 6, n)  # decouple's buffer: blocks of (6, n)
        self._kblock = p // 6                           # K, then K+^T in the next block
        self._prows = slice(0, r) if list(self._rows) == list(range(r)) else self._rows
        self._all_rows = r == 6 and list(self._rows) == list(range(6))
        # the active coils of each array (decouple_pose returns the array's number)
        offs = ip[_fast.I_PERM + 4 * n:_fast.I_PERM + 5 * n]
        ids = np.arange(ip[_fast.I_NXG] * ip[_fast.I_NYG])
        first = (ids // ip[_fast.I_NXG]) * ip[_fast.I_NCOLUMNS] + ids % ip[_fast.I_NXG]
        self._coil_sets = []
        for f0 in first:
            c = (f0 + offs).astype(np.int64)
            c.setflags(write=False)
            self._coil_sets.append(c)
        #: flat offsets in ``buf`` for ``decouple_into``: pose, K (6, n), K+ transposed (6, n)
        self.layout = {"pose": slice(0, 6), "K": slice(p * n, (p + 6) * n), "K_pinv_T": slice((p + 6) * n, (p + 12) * n)}
        self.load_seconds = time.perf_counter() - t0
        t1 = time.perf_counter()
        self._warm_up()
        self.compile_seconds = time.perf_counter() - t1

    def _pack(self, names, local):
        st = self.stator
        n = st.array_size
        if local.shape != (n * n, 3):
            raise TableError(f"{self.path!r}: coil_centers has shape {local.shape}; expected ({n * n}, 3)")
        xg, yg = st.array_centers()
        fp = [0.0] * _fast.F_GRIDS
        ip = [0] * _fast.I_PERM
        for d, a in enumerate(names):
            v = self.axes[a]
            fp[_fast.F_ORIGIN + d] = float(v[0])
            step = float(v[1] - v[0]) if len(v) > 1 else 0.0
            if len(v) > 1 and not np.allclose(np.diff(v), step, rtol=1e-9, atol=1e-15):
                raise TableError(f"{self.path!r}: axis {a!r} is not evenly spaced; rebuild the table")
            fp[_fast.F_STEP + d] = step
            ip[_fast.I_SIZE + d] = len(v)
        fp[_fast.F_YAW_PERIOD] = float(self.yaw_period) if (self.yaw_period and "yaw" in names) else 0.0
        fp[_fast.F_TOL] = 1e-9
        fp += list(xg) + list(yg)
        for m in self.mover.magnets:
            q, half = m.kernel_frame()
            fp += list(m.center) + list(q.ravel()) + list(half) + [1.0 if m.shape == "disc" else 0.0]
        strides = np.cumprod([1] + [len(self.axes[a]) for a in names][::-1])[:-1][::-1]
        ip[_fast.I_NDIM] = len(names)
        ip[_fast.I_NCOIL] = n * n
        ip[_fast.I_ARRAY] = n
        ip[_fast.I_NCOLUMNS] = st.n_columns
        ip[_fast.I_NXG] = len(xg)
        ip[_fast.I_NYG] = len(yg)
        ip[_fast.I_NROWS] = len(self.controlled_rows)
        ip[_fast.I_NMAG] = len(self.mover.magnets)
        for d, s in enumerate(strides):
            ip[_fast.I_STRIDE + d] = int(s)
        for j, r in enumerate(self.controlled_rows):
            ip[_fast.I_ROWS + j] = ROW_NAMES.index(r)
        # column map per quadrant k: the active coil m sits, in the Q1 frame, at S_k q_m, which is
        # table column j (paper eq. 26, derived from the coil positions rather than hard-coded)
        for k in range(4):
            ang = -k * math.pi / 2
            S = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
            rotated = local[:, :2] @ S.T
            for m in range(n * n):
                j = np.flatnonzero(np.all(np.abs(local[:, :2] - rotated[m]) < 1e-9 * st.pitch, axis=1))
                if len(j) != 1:
                    raise TableError(f"{self.path!r}: the active array is not four-fold symmetric")
                ip.append(int(j[0]))
        ip += [(m // n) * st.n_columns + m % n for m in range(n * n)]
        ip.append(0)  # measured coil offsets: none (see set_coil_positions)
        return np.array(fp, dtype=np.float64), np.array(ip, dtype=np.int64)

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
        ``wrenchtab.calibration``), a Stator with measured positions, or None to go back to the
        ideal array. Each column of K is then the table's column at the pose relative to that
        coil. Offsets beyond ``coil_offset_limits()`` are refused.

        With measured positions the table is held coil-major, one 64-byte line per coil and pose
        (4/3 of the memory: 217 MiB instead of 163 MiB for four_disc), which makes each
        column's lookup one cache line per corner; ``self.K`` stays a (poses, 6, n) view of it.
        """
        from .calibration import read_coil_positions
        from .stator import Stator
        ideal = self.stator.with_coil_positions(None)
        if isinstance(positions, Stator):
            positions = positions.coil_centers()
        elif isinstance(positions, (str, os.PathLike)):
            positions = read_coil_positions(positions)
        st = ideal.with_coil_positions(positions)
        off = st.coil_offsets()
        lim_xy, lim_z = self.coil_offset_limits()
        for d, lim in ((0, lim_xy), (1, lim_xy), (2, lim_z)):
            worst = int(np.argmax(np.abs(off[:, d])))
            if abs(off[worst, d]) > lim * (1 + 1e-9):
                raise GeometryError(
                    f"coil {worst} is measured {off[worst, d] * 1e3:+.3f} mm from its ideal {'xyz'[d]}; this "
                    f"table serves offsets up to {lim * 1e3:.3f} mm in {'x and y' if d < 2 else 'z'} "
                    + ("(its x, y axes reach that far beyond the active array's half pitch)" if d < 2 else
                       "(half its z range)") + "; build a table with wider axes")
        nc = self.n_coils
        fp = self._tf[:self._nfp]
        if np.any(off != 0.0):
            # K coil-major (poses, n, KC_LANES) from a 64-byte boundary, then the offsets: each
            # column's corner is then one cache line (six strided lines in the (poses, 6, n) layout)
            lanes = _fast.KC_LANES
            n_poses = self.K.shape[0]
            tf = np.zeros(self._nfp + lanes + n_poses * nc * lanes + off.size)
            koff = self._nfp + (-(tf.ctypes.data // 8 + self._nfp)) % lanes
            KC = tf[koff:koff + n_poses * nc * lanes].reshape(n_poses, nc, lanes)
            tf[:self._nfp] = fp
            KC[:, :, :6] = self.K.transpose(0, 2, 1)
            cal = koff + KC.size
            tf[cal:cal + off.size] = off.ravel()
            K = KC[:, :, :6].transpose(0, 2, 1)  # the (poses, 6, n) view of the same data
        else:
            tf = np.concatenate([fp, self.K.ravel()])
            koff, cal = self._nfp, 0
            K = tf[koff:].reshape(-1, 6, nc)
        self._tf, self.K = tf, K
        self._ti[_fast.I_KOFF] = koff
        self._ti[_fast.I_PERM + 5 * nc] = cal
        self.stator = st

    @property
    def measured(self):
        """True when decoupling uses measured coil positions."""
        return bool(self._ti[_fast.I_PERM + 5 * self.n_coils])

    def buffers(self):
        """Fresh (buf, ibuf) for ``decouple_into``: float64 and int64 scratch of the right size
        (offsets of the results in ``buf``: ``layout``)."""
        return np.zeros(self._nbuf), np.zeros(self._nibuf, dtype=np.int64)

    def _warm_up(self):
        """Compile (or load from cache) the hot path now, not in the first control cycle."""
        xg, yg = self.stator.array_centers()
        pose = np.array([xg[0], yg[0], float(self.axes["z"][-1]), 0.0, 0.0, 0.0])
        buf, ibuf = self.buffers()
        buf[:6] = pose
        _fast.decouple_packed(self._tf, self._ti, buf, ibuf)
        self.decouple_many(pose[None])
        try:
            self.decouple(pose)
        except PoseError:
            pass

    # ---- the hot path -------------------------------------------------------------------------

    def decouple_into(self, buf, ibuf):
        """Allocation-free decoupling in caller-owned buffers (from ``buffers()``); returns the
        status code (0 = OK, else ``wrenchtab.kernels.lookup.ERR_*``; ``describe_status``
        explains it).

        Write the pose (m, rad) into ``buf[0:6]`` and the clamp flag into ``ibuf[0]``; read the
        coil indices from ``ibuf[2:2+n]``, K (6, n) from ``buf[table.layout["K"]]`` and K+
        transposed (6, n: row r is K+'s column for wrench row r, zero for uncontrolled rows)
        from ``buf[table.layout["K_pinv_T"]]``, both row-major.
        """
        return _fast.decouple_packed(self._tf, self._ti, buf, ibuf)

    def decouple(self, pose, clamp=False):
        """Coils, K and K+ at ``pose`` (x, y, z m; roll, pitch, yaw rad), paper Steps 1-4.

        Raises OutOfTableError (a PoseError) naming the axis, value and range when the pose is
        outside the table, PoseError for a non-finite pose or one where the mover would cut
        into the coils. ``clamp=True`` clamps x, y, z, roll and pitch into the table instead.
        """
        try:  # six Python floats: the cheapest way into the kernel from a list or an array
            if type(pose) is np.ndarray and pose.dtype is _F64 and pose.ndim == 1:
                x, y, z, roll, pitch, yaw = pose.tolist()
            else:
                x, y, z, roll, pitch, yaw = map(float, pose)
        except (ValueError, TypeError):
            raise PoseError(f"pose has shape {np.shape(pose)}; expected 6 numbers: x, y, z (m), "
                            "roll, pitch, yaw (rad)") from None
        buf = np.empty(self._bshape)
        code = _fast.decouple_pose(self._tf, self._ti, buf, x, y, z, roll, pitch, yaw, clamp)
        if code & 15:
            raise self._error(code & 15, np.array([x, y, z, roll, pitch, yaw]))
        kb = self._kblock
        return Decoupling(self._coil_sets[code >> 4], buf[kb],
                          buf[kb + 1].T if self._all_rows else buf[kb + 1][self._prows].T, self.controlled_rows)

    def decouple_many(self, poses, clamp=False):
        """Batched ``decouple`` for offline analysis.

        Returns a dict with ``coils`` (P, n), ``K`` (P, 6, n), ``K_pinv`` (P, n, r) and
        ``status`` (P,) (0 = OK; the other entries of a failed pose are undefined).
        """
        P = np.ascontiguousarray(np.asarray(poses, dtype=float))
        if P.ndim != 2 or P.shape[1] != 6:
            raise PoseError(f"poses have shape {np.shape(poses)}; expected (n, 6)")
        n = len(P)
        coils = np.zeros((n, self.n_coils), np.int64)
        K = np.zeros((n, 6, self.n_coils))
        Kp = np.zeros((n, self.n_coils, 6))
        status = np.zeros(n, np.int64)
        buf, ibuf = self.buffers()
        _fast.decouple_batch(P, clamp, self._tf, self._ti, buf, ibuf, coils, K, Kp, status)
        r = len(self._rows)
        cols = slice(0, r) if list(self._rows) == list(range(r)) else self._rows
        return {"coils": coils, "K": K, "K_pinv": Kp[:, :, cols], "status": status}

    def q1_pose(self, pose):
        """(Q1-equivalent pose (6,), active array first column, first row, quadrant k)."""
        q = np.zeros(6)
        info = np.zeros(4)
        st = _fast.q1_pose(np.asarray(pose, dtype=float), self._tf, self._ti, q, info)
        if st:
            raise self._error(st, np.asarray(pose, dtype=float))
        return q, int(info[0]), int(info[1]), int(info[2])

    # ---- errors -------------------------------------------------------------------------------

    def describe_status(self, status, pose):
        """A sentence saying what status code ``status`` means for ``pose``."""
        return str(self._error(status, np.asarray(pose, dtype=float)))

    def _error(self, status, pose):
        if status == _fast.ERR_NONFINITE:
            k = int(np.flatnonzero(~np.isfinite(pose))[0])
            return PoseError(f"pose {AXIS_NAMES[k]} = {pose[k]} is not finite; expected a finite number")
        if status == _fast.ERR_IMPOSSIBLE:
            low = float(self.mover.lowest_points(pose[None])[0])
            return PoseError(f"at this pose the mover's lowest magnet point would be at z = {low:.4g} m, "
                             "below the coil top (z = 0): the mover cannot be there")
        if status == _fast.ERR_SINGULAR:
            return PoseError("K K^T is singular at this pose; the controlled rows cannot be decoupled")
        d = _STATUS_AXIS.get(status)
        if d is None:
            return PoseError(f"decoupling failed with status {status}")
        q = np.zeros(6)
        info = np.zeros(4)
        _fast.q1_pose(pose, self._tf, self._ti, q, info)
        name = AXIS_NAMES[d]
        v = self.axes[name]
        unit = "m" if d < 3 else "rad"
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
                                   f"[{v[0]:.6g}, {v[-1]:.6g}] m")
        return OutOfTableError(
            f"pose {name} maps to {name} = {q[d]:.6g} rad in the first quadrant (pose roll = "
            f"{pose[3]:.6g}, pitch = {pose[4]:.6g} rad), outside the table range [{v[0]:.6g}, {v[-1]:.6g}] {unit}")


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
    for d in (Path.cwd() / "tables", Path(__file__).resolve().parent.parent / "tables"):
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
