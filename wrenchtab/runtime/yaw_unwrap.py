"""Unlimited yaw from a wrapped yaw measurement (thesis Section 4.4.1, Algorithm 4.2).

A motion-capture system reports yaw in (-pi, pi]: turning through 180 degrees the measurement
jumps by a full turn, which a controller would see as a step. Algorithm 4.2 removes the jump by
adding the whole number of turns between the previous (already unwrapped) yaw and the new
measurement::

    N_revs = round((yaw_prev - yaw_meas) / 2 pi)
    yaw    = yaw_meas + 2 pi N_revs
    yaw_prev = yaw

so the unwrapped yaw follows every step smaller than half a turn between two samples, over any
number of turns, and a reference such as 720 degrees (two turns) becomes reachable.
"""
import math

import numpy as np

from wrenchtab.errors import InputError, PoseError


TWO_PI = 2.0 * math.pi


def _period(period):
    try:
        p = float(period)
    except (TypeError, ValueError):
        raise InputError(f"period = {period!r}; expected a finite angle > 0 (2 pi rad)") from None
    if not (math.isfinite(p) and p > 0.0):
        raise InputError(f"period = {period!r}; expected a finite angle > 0 (2 pi rad)")
    return p


def _angle(value, what):
    if isinstance(value, (bool, np.bool_)):
        raise PoseError(f"{what} = {value!r}; expected a finite angle in rad")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise PoseError(f"{what} = {value!r}; expected a finite angle in rad (one number)") from None
    if not math.isfinite(v):
        raise PoseError(f"{what} = {v} rad is not finite; expected a finite angle in rad")
    return v


class YawUnwrapper:
    """Stateful Algorithm 4.2: feed it each yaw measurement, get the unlimited yaw.

    Parameters
    ----------
    yaw : float, optional
        Unwrapped yaw (rad) to continue from: the first measurement is unwrapped to the turn
        nearest it. Without it, the first measurement is returned as it is.
    period : float
        Period of the measurement (rad), default 2 pi (use 360.0 for degrees).

    Examples
    --------
    >>> import math
    >>> u = YawUnwrapper()
    >>> [round(math.degrees(u(math.radians(d))), 6) for d in (170, 179, -179, -170, 0)]
    [170.0, 179.0, 181.0, 190.0, 360.0]
    """

    def __init__(self, yaw=None, period=TWO_PI):
        self.period = _period(period)
        self.reset(yaw)

    def reset(self, yaw=None):
        """Forget the history; with ``yaw`` (rad), continue from that unwrapped yaw."""
        self._prev = None if yaw is None else _angle(yaw, "yaw")

    @property
    def yaw(self):
        """The last unwrapped yaw (rad), or None before the first measurement."""
        return self._prev

    def __call__(self, measured_yaw):
        """Unwrapped yaw (rad) for one measurement ``measured_yaw`` (rad, any range)."""
        y = _angle(measured_yaw, "measured yaw")
        if self._prev is not None:
            turns = (self._prev - y) / self.period
            if not math.isfinite(turns) or abs(turns) > 2.0 ** 52:
                raise PoseError(f"measured yaw = {y!r} rad after {self._prev!r} rad is {turns:.3g} periods of "
                                f"{self.period!r} away; expected a yaw within 2^52 periods of the last one")
            y += self.period * round(turns)
        self._prev = y
        return y


def unwrap_yaw(yaw, period=TWO_PI, axis=-1):
    """Algorithm 4.2 over a whole recording (offline), vectorised.

    Parameters
    ----------
    yaw : array_like, shape (..., m, ...)
        Measured yaw samples (rad), in time order along ``axis``.
    period : float
        Period of the measurement (rad), default 2 pi.
    axis : int
        The time axis.

    Returns
    -------
    ndarray, same shape
        Unwrapped yaw (rad): the first sample as measured, every later one shifted by whole
        periods to within half a period of its predecessor -- the same as a ``YawUnwrapper``
        fed the samples in order, and as ``numpy.unwrap`` wherever the true steps are smaller
        than half a period.

    Raises
    ------
    PoseError
        When a sample is not finite or not a number.
    """
    p = _period(period)
    try:
        y = np.asarray(yaw, dtype=np.float64)
    except (TypeError, ValueError):
        raise PoseError(f"yaw is not numeric ({type(yaw).__name__}); expected angles in rad") from None
    if not np.all(np.isfinite(y)):
        bad = y[~np.isfinite(y)].flat[0]
        raise PoseError(f"yaw contains {bad} (sample {int(np.flatnonzero(~np.isfinite(y.ravel()))[0])} "
                        "in flat order); expected finite angles in rad")
    if y.ndim == 0 or y.shape[axis] < 2:
        return y.copy()
    # N_n = round((yaw_{n-1} - m_n) / p); with yaw_{n-1} = m_{n-1} + p C_{n-1} (C whole),
    # C_n = C_{n-1} + round((m_{n-1} - m_n) / p)
    with np.errstate(over="ignore", invalid="ignore"):
        steps = -np.diff(y, axis=axis) / p
    if steps.size and (not np.all(np.isfinite(steps)) or np.abs(steps).max() > 2.0 ** 52):
        raise PoseError(f"yaw steps of up to {np.nanmax(np.abs(steps)):.3g} periods of {p!r}; expected steps between "
                        "samples within 2^52 periods (finite, in rad)")
    turns = np.round(steps)
    shape = list(y.shape)
    shape[axis] = 1
    turns = np.concatenate([np.zeros(shape), np.cumsum(turns, axis=axis)], axis=axis)
    with np.errstate(over="ignore", invalid="ignore"):
        out = y + p * turns
    if out.size and not np.all(np.isfinite(out)):
        raise PoseError(f"the unwrapped yaw leaves the range of float64 (samples up to {np.abs(y).max():.3g} rad, "
                        f"period {p!r}); expected angles in rad of a physical motion")
    return out
