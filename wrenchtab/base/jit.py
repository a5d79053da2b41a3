"""The single jit policy every kernel uses.

``kernel`` compiles a scalar/serial function, ``parallel_kernel`` a function that uses
``numba.prange``, ``realtime_kernel`` the allocation-free real-time lookup (no reference
counting). All cache their machine code on disk so a second process does not pay the compile
time again. ``fastmath`` stays off, FMA contraction included (it may differ between the serial
and the parallel compile of one kernel): table files must be bit-for-bit reproducible whatever
the backend, NaN checks in the runtime must keep working, and the exported C decoupler
(compiled strictly, as ISO C does by default) must reproduce the runtime bit for bit.
"""
import os
import sys


def _prefer_wide_vectors():
    """On CPUs with AVX-512, let LLVM use 512-bit vectors (it defaults to 256 bits there).

    Measured on this project's machines: the wrench kernel runs 1.2x faster and gives the same
    bits (no fastmath, so each lane does the same IEEE operations). Applied only when Numba is
    not imported yet and the user has not chosen a target (NUMBA_CPU_NAME / NUMBA_CPU_FEATURES).
    """
    if "numba" in sys.modules or "NUMBA_CPU_FEATURES" in os.environ or "NUMBA_CPU_NAME" in os.environ:
        return
    try:
        import llvmlite.binding as ll
        ll.initialize_native_target()
        features = ll.get_host_cpu_features()
    except Exception:  # no usable LLVM here: leave Numba's defaults
        return
    if features.get("avx512f", False):
        os.environ["NUMBA_CPU_FEATURES"] = features.flatten() + ",-prefer-256-bit"


_prefer_wide_vectors()

import numba  # noqa: E402  (after the target choice above)


_OPTIONS = dict(cache=True, fastmath=False, error_model="numpy", nogil=True)


def kernel(fn):
    return numba.njit(**_OPTIONS)(fn)


def parallel_kernel(fn):
    return numba.njit(parallel=True, **_OPTIONS)(fn)


def realtime_kernel(fn):
    """``kernel`` without Numba's reference counting, for the real-time lookup: every array view
    and every call with array arguments otherwise costs an atomic increment and decrement (a
    library call each). Such a kernel must not allocate (NumPy allocations need the reference
    counts); its views live no longer than the arrays the caller passed in."""
    return numba.njit(_nrt=False, **_OPTIONS)(fn)
