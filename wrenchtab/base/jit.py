"""The single jit policy every kernel uses.

``kernel`` compiles a scalar/serial function, ``parallel_kernel`` a function that uses
``numba.prange``, ``realtime_kernel`` the allocation-free real-time lookup (no reference
counting). All cache their machine code on disk so a second process does not pay the compile
time again. ``fastmath`` stays off, FMA contraction included (it may differ between the serial
and the parallel compile of one kernel): table files must be bit-for-bit reproducible whatever
the backend, NaN checks in the runtime must keep working, and the exported C decoupler
(compiled strictly, as ISO C does by default) must reproduce the runtime bit for bit.

**The on-disk cache is keyed by the kernels' sources.** Numba invalidates a cached kernel only when
the kernel's own file changes, yet a kernel compiles in the constants and the functions it
imports from other files (the packed layout's offsets, the map lookups): edit one of those and
the cached machine code reads the old offsets. So every kernel of wrenchtab caches under
``<cache>/numba/<digest>``, the digest a SHA-256 of every kernel source file and of this policy
(``<cache>``: ``$WRENCHTAB_CACHE``, else ``$XDG_CACHE_HOME/wrenchtab``, else ``~/.cache/wrenchtab``);
any edit to a kernel file gives a fresh cache. Where that folder cannot be created, kernels are
compiled without a disk cache.
"""
import hashlib
import os
from pathlib import Path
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


_PACKAGE = Path(__file__).resolve().parent.parent


def kernel_sources():
    """The files whose contents key the kernels' disk cache: this policy and every ``kernels``
    package of wrenchtab."""
    files = [Path(__file__).resolve()]
    for d in sorted(p for p in _PACKAGE.rglob("kernels") if p.is_dir() and "__pycache__" not in p.parts):
        files += sorted(d.glob("*.py"))
    return files


def kernel_digest():
    """SHA-256 (hex) of the kernel sources (``kernel_sources``): the key of the disk cache."""
    h = hashlib.sha256()
    for f in kernel_sources():
        h.update(str(f.relative_to(_PACKAGE)).encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def cache_root():
    """``$WRENCHTAB_CACHE``, else ``$XDG_CACHE_HOME/wrenchtab``, else ``~/.cache/wrenchtab``."""
    root = os.environ.get("WRENCHTAB_CACHE")
    if not root:
        root = os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
                            "wrenchtab")
    return Path(root)


def _keyed_cache_dir():
    d = cache_root() / "numba" / kernel_digest()[:20]
    try:
        d.mkdir(parents=True, exist_ok=True)
        probe = d / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError:
        return None
    return d


_prefer_wide_vectors()
KERNEL_CACHE = _keyed_cache_dir()
if KERNEL_CACHE is not None:  # read by Numba at import, and again whenever it reloads its configuration
    os.environ["NUMBA_CACHE_DIR"] = str(KERNEL_CACHE)

import numba  # noqa: E402  (after the target choice above)

if KERNEL_CACHE is not None:  # each kernel looks its cache folder up when it is first compiled
    numba.config.CACHE_DIR = str(KERNEL_CACHE)

_OPTIONS = dict(cache=KERNEL_CACHE is not None, fastmath=False, error_model="numpy", nogil=True)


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
