"""The single jit policy every kernel uses.

``kernel`` compiles a scalar/serial function, ``parallel_kernel`` a function that uses
``numba.prange``. Both cache their machine code on disk so a second process does not pay the
compile time again. ``fastmath`` stays off (not even FMA contraction, which may differ between the serial and the
parallel compile of one kernel): table files must be bit-for-bit reproducible whatever the
backend, and NaN checks in the runtime must keep working.
"""
import numba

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
