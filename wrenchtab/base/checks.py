"""Argument validators shared by every layer: each returns the checked value or raises the error
class it is given, with the message template of ``wrenchtab.errors`` -- what was wrong (name and
the value received, with its unit) and what was expected.
"""
import math
import numbers

import numpy as np

from wrenchtab.errors import InputError


def _is_real(value):
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def number(value, what, unit="", *, minimum=None, strict=False, allow_none=False, error=InputError,
           expected="a finite number"):
    """``value`` as a float: a real number (not a bool, not a string), finite, and at least
    ``minimum`` (above it when ``strict``); None passes when ``allow_none``."""
    if value is None and allow_none:
        return None
    bound = "" if minimum is None else f" {'>' if strict else '>='} {minimum:g}"
    u = f" {unit}" if unit else ""
    if not _is_real(value):
        raise error(f"{what} = {value!r}; expected {expected}{bound}{f' ({unit})' if unit else ''}")
    v = float(value)
    if not math.isfinite(v) or (minimum is not None and (v < minimum or (strict and v == minimum))):
        raise error(f"{what} = {value!r}{u}; expected {expected}{bound}")
    return v


def count(value, what, lo, hi, error=InputError):
    """``value`` as an int in lo .. hi (an integer, not a bool)."""
    if not (isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)) and lo <= value <= hi):
        raise error(f"{what} = {value!r}; expected an integer in {lo} .. {hi}")
    return int(value)


def vector(value, n, what, unit, *, nonnegative=False, error=InputError):
    """``value`` as a float64 array of ``n`` finite numbers (each >= 0 when ``nonnegative``)."""
    try:
        v = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        v = None
    if v is None or v.shape != (n,) or not np.all(np.isfinite(v)) or (nonnegative and np.any(v < 0)):
        shown = np.asarray(value).tolist() if v is not None else repr(value)
        raise error(f"{what} = {shown}; expected {n} finite numbers{' >= 0' if nonnegative else ''} ({unit})")
    return v
