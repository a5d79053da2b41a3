"""What calibration fits to: records of the wrench that known coil currents produced at known poses.

Both sources reduce to one form, ``Observations``: at pose p_k the coils c_ks carried the
commanded currents i_ks and together produced the wrench w_k (force N and torque N m about the
mover origin, system frame)::

    w_k = sum_s  g(c_ks) i_ks K(p_k; c_ks)          (K per ampere carried, g the coil's gain)

**Load-cell records** (``read_load_cell``): a CSV with one row per measurement and the columns
``x_m,y_m,z_m,roll_rad,pitch_rad,yaw_rad,coil,current_A,Fx_N,Fy_N,Fz_N,Tx_Nm,Ty_Nm,Tz_Nm``: the
mover held at the pose, one coil driven, the wrench its current adds (the cell tared with every
coil off).

**Flight logs** (``read_flight_log``): the simulator's ``--log`` CSV, or any CSV with ``t_s``, the
measured pose ``meas_x_m ... meas_yaw_rad`` and one ``i<coil>_A`` column per coil. The wrench the
coils produced follows from the rigid body (``rigid_body_wrench``): F = m (a + g e_z) and T = dL/dt
about the mover origin, L = R I R^T w with I about the origin -- plus, with the centre of mass at
r = R c off the origin, m (dw/dt x r + w x (w x r)) in F and m r x (a + g e_z) in T. The pose
history is smoothed and differentiated by a Savitzky-Golay filter; the currents pass through the
same filter (the balance is linear in them, so filtering both sides keeps it), and the records are
taken every ``stride`` seconds. The velocities are kept for a fit of the damping the moving mover
feels (eddy currents in a cover sheet: the coils then supply D v more), the motion for a fit of
the mass and centre of mass.

Either kind may carry a ``temperature_K`` column, the magnets' temperature (K) at each record: a
fit of the ``temperature-coefficient`` needs it (K scales by 1 + a (T - T_ref)).
"""
import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wrenchtab.errors import InputError
from wrenchtab.physics.mover import STANDARD_GRAVITY
from wrenchtab.physics.rotation import rotation_matrices

POSE_COLUMNS = ("x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad")
WRENCH_COLUMNS = ("Fx_N", "Fy_N", "Fz_N", "Tx_Nm", "Ty_Nm", "Tz_Nm")
LOAD_CELL_COLUMNS = POSE_COLUMNS + ("coil", "current_A") + WRENCH_COLUMNS


class RecordError(InputError):
    """A load-cell record or flight log that cannot be used as it is."""


@dataclass(frozen=True)
class Observations:
    """Wrench-balance records (SI).

    poses : (P, 6) m, rad; coils : (P, S) int stator indices (-1: no coil in that slot);
    currents : (P, S) A commanded; wrench : (P, 6) N, N m, what the currents produced;
    kind : "load-cell" or "flight-log" per record (P,); source : the file of each record (P,);
    temperature : (P,) K of the magnets per record (NaN where not recorded), or None;
    velocity : (P, 6) the mover's velocity (m/s) and angular velocity (rad/s), system frame, at
    each record (zeros for a mover held still), or None (all held still): what a ``damping`` fit
    multiplies;
    motion : (P, 12) per record the specific force s = a + g e_z of the origin (m/s^2), the angular
    acceleration (rad/s^2) and velocity (rad/s), and dL/dt (N m), all system frame (zeros for a
    mover held still), or None: what a ``mass`` or ``center-of-mass`` fit needs. ``wrench`` holds
    the balance with the description's mass and centre of mass c (r = R c):
    F = m (s + dw/dt x r + w x (w x r)), T = dL/dt + m r x s.
    """

    poses: np.ndarray
    coils: np.ndarray
    currents: np.ndarray
    wrench: np.ndarray
    kind: np.ndarray
    source: np.ndarray
    temperature: object = None
    velocity: object = None
    motion: object = None

    def __len__(self):
        return len(self.poses)

    @property
    def used_coils(self):
        """Sorted stator indices of the coils that carry current in some record."""
        return np.unique(self.coils[(self.coils >= 0) & (self.currents != 0)])

    def describe(self):
        return {"records": len(self), "coils_driven": int(self.used_coils.size),
                "by_kind": {k: int(np.sum(self.kind == k)) for k in np.unique(self.kind)},
                "files": sorted({str(s) for s in self.source})}


def combine(parts):
    """One Observations from several (their coil slots padded with -1)."""
    parts = [p for p in parts if len(p)]
    if not parts:
        raise RecordError("no records: expected at least one load-cell record or flight-log sample")
    S = max(p.coils.shape[1] for p in parts)

    def pad(a, fill):
        return np.concatenate([a, np.full((len(a), S - a.shape[1]), fill, dtype=a.dtype)], axis=1)
    temps = None
    if any(p.temperature is not None for p in parts):
        temps = np.concatenate([p.temperature if p.temperature is not None else np.full(len(p), np.nan) for p in parts])
    def stack(name, width):
        if all(getattr(p, name) is None for p in parts):
            return None
        return np.concatenate([getattr(p, name) if getattr(p, name) is not None else np.zeros((len(p), width))
                               for p in parts])
    vel, motion = stack("velocity", 6), stack("motion", 12)
    return Observations(np.concatenate([p.poses for p in parts]),
                        np.concatenate([pad(p.coils, -1) for p in parts]),
                        np.concatenate([pad(p.currents, 0.0) for p in parts]),
                        np.concatenate([p.wrench for p in parts]),
                        np.concatenate([p.kind for p in parts]), np.concatenate([p.source for p in parts]), temps,
                        vel, motion)


def _read_csv(path, what):
    p = Path(path)
    if not p.is_file():
        raise RecordError(f"{what} {str(p)!r} does not exist; expected a CSV file")
    with open(p, newline="") as f:
        rows = [r for r in csv.reader(f) if r and not r[0].lstrip().startswith("#")]
    if len(rows) < 2:
        raise RecordError(f"{what} {str(p)!r} has no data rows; expected a header line and one row per record")
    head = [h.strip() for h in rows[0]]
    return p, head, rows[1:]


def _numbers(p, head, rows, names, what):
    """The named columns as a float array (rows, names), refusing missing columns, bad or NaN cells."""
    missing = [n for n in names if n not in head]
    if missing:
        raise RecordError(f"{what} {str(p)!r} lacks the column(s) {', '.join(missing)}; expected the columns "
                          f"{', '.join(names)}")
    idx = [head.index(n) for n in names]
    out = np.empty((len(rows), len(names)))
    for k, r in enumerate(rows):
        if len(r) != len(head):
            raise RecordError(f"{what} {str(p)!r} row {k + 1} has {len(r)} cells; expected {len(head)} (the header's)")
        for j, i in enumerate(idx):
            try:
                out[k, j] = float(r[i])
            except ValueError:
                raise RecordError(f"{what} {str(p)!r} row {k + 1}, column {names[j]} = {r[i]!r}; expected a number"
                                  ) from None
    bad = np.argwhere(~np.isfinite(out))
    if bad.size:
        k, j = bad[0]
        raise RecordError(f"{what} {str(p)!r} row {k + 1}, column {names[j]} is {out[k, j]}; expected a finite number")
    return out


TEMPERATURE_COLUMN = "temperature_K"


def _temperature(p, head, rows, what):
    """The optional magnet temperature column (K) of a record file, or None."""
    if TEMPERATURE_COLUMN not in head:
        return None
    T = _numbers(p, head, rows, (TEMPERATURE_COLUMN,), what)[:, 0]
    if np.any(T <= 0):
        k = int(np.flatnonzero(T <= 0)[0])
        raise RecordError(f"{what} {str(p)!r} row {k + 1}: {TEMPERATURE_COLUMN} = {T[k]}; expected an absolute "
                          "temperature in kelvin (> 0)")
    return T


def _check_coils(coils, stator, p, what):
    bad = np.flatnonzero((coils < 0) | (coils >= stator.n_coils))
    if bad.size:
        raise RecordError(f"{what} {str(p)!r} names coil {int(coils.flat[bad[0]])}, which stator {stator.name!r} "
                          f"does not have; expected 0 .. {stator.n_coils - 1}")


def read_load_cell(path, stator):
    """Observations from a load-cell CSV (columns ``LOAD_CELL_COLUMNS``, SI units in their names)."""
    p, head, rows = _read_csv(path, "load-cell record file")
    a = _numbers(p, head, rows, LOAD_CELL_COLUMNS, "load-cell record file")
    coil = a[:, 6]
    if np.any(coil != np.round(coil)):
        k = int(np.flatnonzero(coil != np.round(coil))[0])
        raise RecordError(f"load-cell record file {str(p)!r} row {k + 1}: coil = {coil[k]}; expected a coil index")
    coil = coil.astype(np.int64)
    _check_coils(coil, stator, p, "load-cell record file")
    if np.any(a[:, 7] == 0):
        k = int(np.flatnonzero(a[:, 7] == 0)[0])
        raise RecordError(f"load-cell record file {str(p)!r} row {k + 1}: current_A = 0; a record needs a driven "
                          "coil (the cell is tared with all coils off)")
    n = len(a)
    temps = _temperature(p, head, rows, "load-cell record file")
    return Observations(a[:, :6].copy(), coil[:, None], a[:, 7:8].copy(), a[:, 8:14].copy(),
                        np.full(n, "load-cell", dtype=object), np.full(n, str(p), dtype=object), temps)


def write_load_cell(path, poses, coils, currents, wrench, temperature=None):
    """Write load-cell records (the format ``read_load_cell`` reads; ``temperature`` (P,) K adds the
    ``temperature_K`` column); returns the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    temps = [None] * len(poses) if temperature is None else list(temperature)
    with open(p, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(LOAD_CELL_COLUMNS + (() if temperature is None else (TEMPERATURE_COLUMN,)))
        for q, c, i, wr, T in zip(poses, coils, currents, wrench, temps):
            w.writerow([f"{v:.12g}" for v in q] + [int(c), f"{i:.12g}"] + [f"{v:.12g}" for v in wr]
                       + ([] if T is None else [f"{T:.12g}"]))
    return str(p)


FLIGHT_POSE_COLUMNS = tuple(f"meas_{c}" for c in POSE_COLUMNS)
SMOOTHING = 0.1     # s: the Savitzky-Golay window of a flight log
STRIDE = 0.05       # s: one record every STRIDE seconds
ACTIVE_TOLERANCE = 0.02   # a current on an inactive coil above this share of the sample's largest is an error


def _angular_momentum(angles, rates, inertia):
    """(L, w) (P, 3) each, system frame: the angular momentum about the mover origin R I R^T w and
    the angular velocity w of R = Rx(roll) Ry(pitch) Rz(yaw) from the Euler angles and their rates."""
    R = rotation_matrices(angles)
    roll, pitch = angles[:, 0], angles[:, 1]
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    # w = roll' e_x + pitch' Rx e_y + yaw' Rx Ry e_z
    w = (rates[:, 0:1] * np.array([1.0, 0.0, 0.0])
         + rates[:, 1:2] * np.column_stack([np.zeros_like(cr), cr, sr])
         + rates[:, 2:3] * np.column_stack([sp, -sr * cp, cr * cp]))
    body = np.einsum("pji,pj->pi", R, w) * inertia
    return np.einsum("pij,pj->pi", R, body), w


def rigid_body_wrench(mass, r, sf, alpha, w, dL):
    """(F, T) (P, 3) each: the wrench on a rigid body whose centre of mass sits at r (P, 3) from its
    origin (system frame), from the origin's specific force ``sf``, the angular acceleration
    ``alpha`` and velocity ``w`` and dL/dt (torque about the origin): F = m (s + dw/dt x r + w x (w x r)),
    T = dL/dt + m r x s."""
    F = mass * (sf + np.cross(alpha, r) + np.cross(w, np.cross(w, r)))
    return F, dL + mass * np.cross(r, sf)


def read_flight_log(path, mover, stator, smoothing=SMOOTHING, stride=STRIDE, gravity=STANDARD_GRAVITY):
    """Observations from a flight log (module docstring): one record every ``stride`` s (SI)."""
    from scipy.signal import savgol_filter
    p, head, rows = _read_csv(path, "flight log")
    t = _numbers(p, head, rows, ("t_s",), "flight log")[:, 0]
    pose = _numbers(p, head, rows, FLIGHT_POSE_COLUMNS, "flight log")
    cur_cols = [h for h in head if h.startswith("i") and h.endswith("_A") and h[1:-2].isdigit()]
    if not cur_cols:
        raise RecordError(f"flight log {str(p)!r} has no coil current columns; expected one i<coil>_A column per "
                          "coil (the current each coil's amplifier carried, A)")
    coils = np.array([int(h[1:-2]) for h in cur_cols], dtype=np.int64)
    _check_coils(coils, stator, p, "flight log")
    cur = _numbers(p, head, rows, tuple(cur_cols), "flight log")
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.flatnonzero(dt <= 0)[0])
        raise RecordError(f"flight log {str(p)!r}: time goes from {t[k]:.6g} s to {t[k + 1]:.6g} s at row {k + 2}; "
                          "expected strictly increasing t_s")
    h = float(np.median(dt))
    if np.max(np.abs(dt - h)) > 1e-3 * h:
        raise RecordError(f"flight log {str(p)!r} is not evenly sampled (steps {dt.min():.6g} .. {dt.max():.6g} s); "
                          "expected one row per control cycle at a fixed rate")
    win = int(round(smoothing / h)) | 1
    if not (isinstance(smoothing, (int, float)) and smoothing > 0 and win >= 5):
        raise RecordError(f"smoothing = {smoothing!r} s; expected a window of at least 5 samples ({5 * h:.3g} s)")
    if len(t) < 2 * win:
        raise RecordError(f"flight log {str(p)!r} holds {len(t)} samples ({t[-1] - t[0]:.3g} s); expected at least "
                          f"{2 * win} for a {smoothing:g} s smoothing window")
    pose[:, 5] = np.unwrap(pose[:, 5])
    # the coils the stator's rule activates at each sample: a current elsewhere means the log and
    # the stator disagree (a wrong --stator, or coils missing from the log)
    peak = np.abs(cur).max(axis=1)
    for k in range(0, len(t), max(1, win // 2)):
        act = set(stator.active_coils_at(pose[k]).tolist())
        off = [j for j in range(len(coils)) if coils[j] not in act and abs(cur[k, j]) > ACTIVE_TOLERANCE * peak[k]]
        if off and k > 0:  # (a switch of the active set lets the old coils' currents decay for a cycle)
            j = off[0]
            raise RecordError(f"flight log {str(p)!r} at t = {t[k]:.6g} s: coil {int(coils[j])} carries "
                              f"{cur[k, j]:.4g} A but is not active at the measured pose on stator {stator.name!r}; "
                              "expected currents only on the coils the stator's rule activates (check --stator)")
    sg = dict(window_length=win, polyorder=3, axis=0, mode="interp")
    q = savgol_filter(pose, **sg)
    a = savgol_filter(pose[:, :3], deriv=2, delta=h, **sg)
    rates = savgol_filter(pose[:, 3:], deriv=1, delta=h, **sg)
    L, w = _angular_momentum(q[:, 3:], rates, mover.inertia)
    v = savgol_filter(pose[:, :3], deriv=1, delta=h, **sg)
    dL = savgol_filter(L, deriv=1, delta=h, **sg)
    alpha = savgol_filter(w, deriv=1, delta=h, **sg)
    sf = a + np.array([0.0, 0.0, gravity])
    F, T = rigid_body_wrench(mover.mass, rotation_matrices(q[:, 3:]) @ mover.center_of_mass, sf, alpha, w, dL)
    i_s = savgol_filter(cur, **sg)
    step = max(1, int(round(stride / h)))
    keep = np.arange(win // 2, len(t) - win // 2, step)   # away from the ends, where the filter extrapolates
    n = len(keep)
    on = i_s[keep] != 0                 # each record lists only the coils that carried current
    S = max(1, int(on.sum(axis=1).max()))
    rc, ri = np.full((n, S), -1, dtype=np.int64), np.zeros((n, S))
    for k in range(n):
        j = np.flatnonzero(on[k])
        rc[k, :j.size], ri[k, :j.size] = coils[j], i_s[keep[k], j]
    temps = _temperature(p, head, rows, "flight log")
    return Observations(q[keep], rc, ri, np.column_stack([F, T])[keep], np.full(n, "flight-log", dtype=object),
                        np.full(n, str(p), dtype=object), None if temps is None else temps[keep],
                        np.column_stack([v, w])[keep], np.column_stack([sf, alpha, w, dL])[keep])
