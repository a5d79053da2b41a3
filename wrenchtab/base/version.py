"""The library version: recorded in table files and cache keys, checked against Dask workers."""
__version__ = "0.1.0"


def code_digest(*packages):
    """SHA-256 (hex) of the Python sources of the given subpackages of wrenchtab (e.g. "physics"):
    what caches and resumable build parts are keyed by besides the version, so that a result made
    by other code is never taken for this code's."""
    import hashlib
    from pathlib import Path
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256(__version__.encode())
    for pkg in packages:
        for f in sorted((root / pkg).rglob("*.py")):
            h.update(str(f.relative_to(root)).encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()
