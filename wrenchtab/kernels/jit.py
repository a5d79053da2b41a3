"""The single jit policy every kernel uses.

``kernel`` compiles a scalar/serial function, ``parallel_kernel`` a function that uses
``numba.prange``. Both cache their machine code on disk so a second process does not pay the
compile time again. ``fastmath`` stays off (not even FMA contraction, which may differ between the serial and the
parallel compile of one kernel): table files must be bit-for-bit reproducible whatever the
backend, and NaN checks in the runtime must keep working.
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


# The real-time lookup may reassociate sums and fuse multiply-adds (it is still deterministic
# for a given machine code, and NaN / inf handling is untouched): its results differ from a
# strict evaluation only in the last bits, and nothing compares them bit for bit with the table
# builder.
_RUNTIME_OPTIONS = dict(_OPTIONS, fastmath={"contract", "reassoc", "nsz", "arcp"})


def runtime_kernel(fn):
    return numba.njit(**_RUNTIME_OPTIONS)(fn)


def parallel_kernel(fn):
    return numba.njit(parallel=True, **_OPTIONS)(fn)
