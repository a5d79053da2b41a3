"""Coil currents for a wanted wrench under amplifier current limits (thesis Section 4.3.1).

The layer over ``wrenchtab.runtime.kernels.allocation``: it validates and converts the inputs, allocates
the kernel's buffers and turns its status code into an :class:`Allocation`. Three methods:

``"pinv"``
    Minimum-norm currents A+ w (thesis eq. 4.6), clipped to the limits as an amplifier would.
``"recalc"``
    The thesis' recalculation (eqs. 4.8-4.10): coils whose current exceeds the limit are fixed
    at it (the saturated set only grows), their wrench w_sat = A[:, sat] i_sat is subtracted and
    the remaining coils are re-solved with the pseudoinverse of their columns on w - w_sat;
    repeated until no new coil saturates, or stopped once ``max_saturated`` (8) coils are
    saturated, when the remaining currents are clipped as they are.
``"optimal"``
    The exact minimum-norm currents with A i = w and |i_k| <= limit_k (a strictly convex QP,
    solved by an active-set method on the bounds). When no currents within the limits give w,
    the currents within the limits that minimise the equilibrated wrench error
    |D (A i - w)|, D = diag(1 / |row a of A|), and among those the least |i|.

Status of the returned currents: ``"ok"`` the wrench is met and no coil is at its limit;
``"saturated"`` the wrench is met with at least one coil at its limit; ``"clipped"`` the
currents (clipped to the limits) do not meet the wrench -- pinv and recalc do not say whether
other currents could ("optimal" answers that); ``"infeasible"`` ("optimal" only): no currents
within the limits meet the wrench. "Met" means |D (A i - w)| <= 1e-9 (|D w| + sum_k |D a_k| |i_k|).

For a control loop, call ``wrenchtab.runtime.kernels.allocation.allocate`` directly (P = 1) with
buffers of ``work_size`` / ``iwork_size``: it allocates nothing.
"""
from dataclasses import dataclass
import math

import numpy as np

from wrenchtab.errors import InputError
from wrenchtab.physics.mover import ROW_NAMES

from .kernels import allocation as _fast


METHODS = ("pinv", "recalc", "optimal")
STATUSES = ("ok", "saturated", "clipped", "infeasible")
CURRENT_LIMIT = 9.0  # A, the amplifiers' limit with margin below the 10 A fuses (thesis 4.3.1)
_METHOD_CODE = {"pinv": _fast.PINV, "recalc": _fast.RECALC, "optimal": _fast.OPTIMAL}


@dataclass(slots=True)
class Allocation:
    """Coil currents for a wanted wrench, and how well they meet it.

    Attributes
    ----------
    currents : ndarray, shape (n,)
        Coil currents (A), within the limits, in the order of K's columns.
    status : str
        ``"ok"``, ``"saturated"``, ``"clipped"`` or ``"infeasible"`` (module docstring).
    wrench_error : ndarray, shape (r,)
        A i - w on the controlled rows (N for forces, N m for torques).
    method : str
        ``"pinv"``, ``"recalc"`` or ``"optimal"``.
    rows : tuple of int
        The controlled rows (indices into Fx, Fy, Fz, Tx, Ty, Tz), order of ``wrench_error``.
    iterations : int
        Solves (pinv, recalc) or active-set iterations (optimal).
    converged : bool
        False only when "optimal" stopped at its iteration cap (its currents are then within
        the limits and at least as good as recalc's, but not proven optimal).
    """

    currents: np.ndarray
    status: str
    wrench_error: np.ndarray
    method: str
    rows: tuple
    iterations: int
    converged: bool

    @property
    def met(self):
        """True when the currents give the wanted wrench (status "ok" or "saturated")."""
        return self.status in ("ok", "saturated")


_ROWS_SEEN = {}  # (rows, element types) -> (row indices, their list): each tuple parsed once


def _rows(rows):
    """(row indices tuple, list, slice when they are a run or None) for a rows argument."""
    key = None
    if rows is None or type(rows) is tuple:
        key = (rows, tuple(map(type, rows)) if rows is not None else None)  # True == 1 otherwise
        try:
            hit = _ROWS_SEEN.get(key)
        except TypeError:  # unhashable entries: parse (and reject) below
            key = hit = None
        if hit is not None:
            return hit
    if rows is None:
        out = list(range(6))
    else:
        try:
            items = [rows] if isinstance(rows, (str, int, np.integer)) else list(rows)
        except TypeError:
            items = [rows]
        out = []
        for r in items:
            if isinstance(r, str) and r in ROW_NAMES:
                out.append(ROW_NAMES.index(r))
            elif isinstance(r, (int, np.integer)) and not isinstance(r, (bool, np.bool_)) and 0 <= r < 6:
                out.append(int(r))
            else:
                raise InputError(f"rows = {rows!r}; expected distinct row indices 0..5 or names from "
                                f"{list(ROW_NAMES)}")
        if not out or len(set(out)) != len(out):
            raise InputError(f"rows = {rows!r}; expected 1 to 6 distinct row indices 0..5 or names from "
                            f"{list(ROW_NAMES)}")
    first = out[0]
    run = slice(first, first + len(out)) if out == list(range(first, first + len(out))) else None
    parsed = (tuple(out), out, run)
    if key is not None and len(_ROWS_SEEN) < 64:
        _ROWS_SEEN[key] = parsed
    return parsed


def _rows_of(K, rows, run, extra_dims):
    """A = K[..., rows, :] as writable C-contiguous float64 (a view when the rows are a run),
    K checked for shape (the kernel reports non-finite entries)."""
    want = "(P, 6, n)" if extra_dims else "(6, n)"
    if not (isinstance(K, np.ndarray) and K.dtype == np.float64):
        try:
            K = np.asarray(K, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(f"K is not numeric ({type(K).__name__}); expected an array of shape {want}") from None
    if K.ndim != 2 + extra_dims or K.shape[-2] != 6 or K.shape[-1] < 1:
        raise InputError(f"K has shape {K.shape}; expected {want}: rows Fx, Fy, Fz (N/A), Tx, Ty, Tz "
                        "(N m/A), one column per coil")
    if run is None:
        A = K[..., rows, :]
    elif len(rows) == 6:
        A = K
    else:
        A = K[..., run, :]
    # (a read-only or strided array would make Numba compile another specialisation)
    return A if A.flags.c_contiguous and A.flags.writeable else np.array(A, order="C")


def _wrench(wrench, rows, lead):
    """w (lead + (r,)) C-contiguous float64, checked for shape (the kernel reports non-finite)."""
    r = len(rows)
    try:
        w = np.asarray(wrench, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"wrench = {wrench!r}; expected {r} numbers "
                        f"({', '.join(ROW_NAMES[k] for k in rows)}) or 6, in N and N m") from None
    if w.shape[-1:] == (6,) and r != 6 and w.shape[:-1] == lead:
        w = w[..., rows]
    if w.shape != lead + (r,):
        raise InputError(f"wrench has shape {w.shape}; expected {lead + (r,)} "
                        f"({', '.join(ROW_NAMES[k] for k in rows)}) or {lead + (6,)} (Fx..Tz), in N and N m")
    return w if w.flags.c_contiguous and w.flags.writeable else np.array(w, order="C")


_LIMITS_SEEN = {}  # (limit A, n) -> (n,) array; the kernel only reads it


def _limits(limit, n):
    if isinstance(limit, (float, int)) and not isinstance(limit, bool):
        lim = _LIMITS_SEEN.get((limit, n))
        if lim is not None:
            return lim
        if not (math.isfinite(limit) and limit > 0.0):
            raise InputError(f"limit = {float(limit)} A; expected finite current limits > 0 A")
        lim = np.full(n, float(limit))
        if len(_LIMITS_SEEN) < 64:
            _LIMITS_SEEN[(limit, n)] = lim
        return lim
    try:
        lim = np.asarray(limit, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"limit = {limit!r}; expected a current limit in A > 0, or {n} of them") from None
    if lim.ndim == 0:
        lim = np.full(n, float(lim))
    if lim.shape != (n,):
        raise InputError(f"limit has shape {lim.shape}; expected a scalar or ({n},) per-coil limits in A")
    if not np.all(np.isfinite(lim)) or not np.all(lim > 0.0):
        shown = float(lim[0]) if np.ndim(limit) == 0 else lim.tolist()
        raise InputError(f"limit = {shown} A; expected finite current limits > 0 A")
    return lim if lim.flags.c_contiguous and lim.flags.writeable else np.array(lim, order="C")


_PARAMS_SEEN = {}  # (method, max_saturated, max_iter, n) -> iwork template


def _params(method, max_saturated, max_iter, n):
    """A fresh iwork for the kernel: method code, max_sat, max_iter, then n coil states."""
    key = (method, max_saturated, max_iter, n)
    try:
        return _PARAMS_SEEN[key].copy()
    except (KeyError, TypeError):
        pass
    code = _METHOD_CODE.get(method) if isinstance(method, str) else None
    if code is None:
        raise InputError(f"method = {method!r}; expected one of {list(METHODS)}")
    if isinstance(max_saturated, (bool, np.bool_)) or not isinstance(max_saturated, (int, np.integer)) \
            or max_saturated < 1:
        raise InputError(f"max_saturated = {max_saturated!r}; expected an integer >= 1 (thesis: 8)")
    if max_iter is None:
        max_iter = 10 * n + 20
    if isinstance(max_iter, (bool, np.bool_)) or not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
        raise InputError(f"max_iter = {max_iter!r}; expected an integer >= 1 or None")
    iwork = np.zeros(_fast.iwork_size(n), dtype=np.int64)
    iwork[0] = code
    iwork[1] = max_saturated
    iwork[2] = max_iter
    if len(_PARAMS_SEEN) < 64 and type(key[1]) is int and type(key[2]) in (int, type(None)):
        _PARAMS_SEEN[key] = iwork
    return iwork.copy()


def _nonfinite(A, w):
    if not np.all(np.isfinite(A)):
        return InputError("K contains non-finite values (or entries so large that their squares "
                         "overflow); expected finite N/A and N m/A entries")
    shown = np.asarray(w).tolist() if np.size(w) <= 6 else "..."
    return InputError(f"wrench = {shown} is not finite; expected finite forces (N) and torques (N m)")


def allocate_currents(K, wrench, rows=None, limit=CURRENT_LIMIT, method="optimal", *,
                      max_saturated=8, max_iter=None):
    """Coil currents within current limits that give a wanted wrench.

    Parameters
    ----------
    K : array_like, shape (6, n)
        Wrench matrix: rows Fx, Fy, Fz (N/A), Tx, Ty, Tz (N m/A), one column per coil.
    wrench : array_like, shape (r,) or (6,)
        Wanted wrench on the controlled rows, in their order (N, N m); with 6 values and
        r < 6, the uncontrolled rows are ignored.
    rows : sequence of int or str, optional
        The r controlled rows as indices 0..5 or names ("Fx", ..., "Tz"); default all six.
        A = K[rows] is the (r, n) matrix the currents act through.
    limit : float or array_like, shape (n,)
        Current limit (A, > 0), one for all coils or one per coil: |i_k| <= limit_k.
    method : {"pinv", "recalc", "optimal"}
        See the module docstring.
    max_saturated : int
        "recalc" stops once this many coils are saturated (thesis: 8).
    max_iter : int, optional
        Iteration cap of "optimal" (default 10 n + 20).

    Returns
    -------
    Allocation
        ``currents`` (n,) A, ``status``, ``wrench_error`` (r,) = A i - w in N and N m, ...

    Raises
    ------
    InputError
        For a K, wrench, rows, limit or method that is malformed or not finite.

    Notes
    -----
    "pinv" equals numpy.linalg.pinv(A) @ w (then clipped) when A has full row rank; all
    methods solve the row-equilibrated system D A i = D w (thesis eqs. 4.6, 4.8-4.10).

    Examples
    --------
    >>> import numpy as np
    >>> K = np.eye(6, 16) + 0.5 * np.eye(6, 16, 8)    # coils 2 and 10 lift: 1 and 0.5 N/A
    >>> a = allocate_currents(K, [0, 0, 10, 0, 0, 0], limit=7.0, method="optimal")
    >>> a.status, np.round(a.currents[[2, 10]], 9).tolist()
    ('saturated', [7.0, 6.0])
    >>> allocate_currents(K, [0, 0, 10, 0, 0, 0], limit=7.0, method="pinv").status  # 8 A, 4 A
    'clipped'
    """
    rows, rlist, run = _rows(rows)
    A = _rows_of(K, rlist, run, 0)
    w = _wrench(wrench, rlist, ())
    return _allocate(A, w, rows, limit, method, max_saturated, max_iter)


def allocate_stacked(A, wrench, limit=CURRENT_LIMIT, method="optimal", *, max_saturated=8, max_iter=None):
    """``allocate_currents`` for a matrix of any number of rows: A (r, n) acting on n coils, e.g.
    the controlled rows of several movers stacked (``wrenchtab.Fleet``); ``wrench`` (r,) in the
    rows' units. The Allocation's ``rows`` are 0 .. r-1."""
    try:
        A = np.asarray(A, dtype=np.float64)
        w = np.asarray(wrench, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("A and wrench must be numeric; expected an (r, n) matrix and r wrench values") from None
    if A.ndim != 2 or A.shape[0] < 1 or A.shape[1] < 1 or w.shape != (A.shape[0],):
        raise InputError(f"A has shape {A.shape} and wrench {w.shape}; expected (r, n) and (r,)")
    A = A if A.flags.c_contiguous and A.flags.writeable else np.array(A, order="C")
    w = w if w.flags.c_contiguous and w.flags.writeable else np.array(w, order="C")
    return _allocate(A, w, tuple(range(A.shape[0])), limit, method, max_saturated, max_iter)


def _allocate(A, w, rows, limit, method, max_saturated, max_iter):
    r, n = A.shape
    lim = _limits(limit, n)
    iwork = _params(method, max_saturated, max_iter, n)
    out = np.empty((1, n + r))
    info = np.empty((1, 2), dtype=np.int64)
    st = _fast.allocate(A[None], w[None], lim, out, info, np.empty(_fast.work_size(r, n)), iwork)
    if st == _fast.NONFINITE:
        raise _nonfinite(A, w)
    its = int(info[0, 1])
    return Allocation(out[0, :n], STATUSES[st], out[0, n:], method, rows, abs(its), its > 0)


def allocate_many(K, wrenches, rows=None, limit=CURRENT_LIMIT, method="optimal", *, max_saturated=8,
                  max_iter=None):
    """``allocate_currents`` for P (K, wrench) pairs in one compiled loop (offline analysis).

    Parameters
    ----------
    K : array_like, shape (P, 6, n)
        Wrench matrices (N/A, N m/A).
    wrenches : array_like, shape (P, r) or (P, 6)
        Wanted wrenches (N, N m).
    rows, limit, method, max_saturated, max_iter
        As in ``allocate_currents`` (one limit or one per coil, shared by all P).

    Returns
    -------
    dict
        ``currents`` (P, n) A, ``status`` (P,) str, ``wrench_error`` (P, r) N and N m,
        ``met`` (P,) bool, ``iterations`` (P,) int, ``converged`` (P,) bool.
    """
    rows, rlist, run = _rows(rows)
    A = _rows_of(K, rlist, run, 1)
    P, r, n = A.shape
    w = _wrench(wrenches, rlist, (P,))
    lim = _limits(limit, n)
    iwork = _params(method, max_saturated, max_iter, n)
    out = np.empty((P, n + r))
    info = np.zeros((P, 2), dtype=np.int64)
    _fast.allocate(A, w, lim, out, info, np.empty(_fast.work_size(r, n)), iwork)
    status = info[:, 0]
    if np.any(status == _fast.NONFINITE):
        raise _nonfinite(A, w)
    return {"currents": out[:, :n], "status": np.array(STATUSES)[status], "wrench_error": out[:, n:],
            "met": status <= _fast.SATURATED, "iterations": np.abs(info[:, 1]), "converged": info[:, 1] > 0}


def met_fraction(K, wrenches, rows=None, limit=CURRENT_LIMIT, methods=METHODS):
    """Fraction of (K, wrench) pairs whose wrench each method meets within the limit.

    Parameters
    ----------
    K : array_like, shape (P, 6, n)
        Wrench matrices (N/A, N m/A).
    wrenches : array_like, shape (P, r) or (P, 6)
        Wanted wrenches (N, N m).
    rows : sequence of int or str, optional
        Controlled rows (default all six).
    limit : float or array_like, shape (n,)
        Current limit (A), default 9 A.
    methods : sequence of str
        Methods to compare.

    Returns
    -------
    dict
        {method: fraction in [0, 1]}. "optimal"'s fraction is the fraction that is feasible at
        all, an upper bound for every method.
    """
    return {m: float(np.mean(allocate_many(K, wrenches, rows, limit, m)["met"])) for m in methods}
