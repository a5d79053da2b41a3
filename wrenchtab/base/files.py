"""Files that several processes share: exclusive locks and atomic writes.

``exclusive_lock`` holds a lock file next to what it guards (``fcntl.flock``, released when the
process ends, however it ends), waiting for it or failing at once with the holder named;
``atomic_write`` replaces a file by a complete new one or leaves it as it was.
"""
from contextlib import contextmanager
import datetime
import os
from pathlib import Path
import socket


class Locked(Exception):
    """The lock is held by another process; ``holder`` says which (pid, host, since when)."""

    def __init__(self, path, holder):
        super().__init__(f"{path} is locked by {holder}")
        self.path = path
        self.holder = holder


@contextmanager
def exclusive_lock(path, wait=True):
    """Hold the lock file ``path`` for the ``with`` block. ``wait=False`` raises ``Locked`` when another
    process holds it. Where the file system has no flock the block runs unlocked."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    f = open(path, "a+")
    try:
        try:
            import fcntl
            fcntl.flock(f, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "another process"
            raise Locked(path, holder) from None
        except (ImportError, OSError):
            pass
        f.seek(0)
        f.truncate()
        now = datetime.datetime.now(datetime.timezone.utc).astimezone().isoformat(timespec="seconds")
        f.write(f"process {os.getpid()} on {socket.gethostname()} since {now}")
        f.flush()
        yield
    finally:
        f.close()  # releases the lock


def atomic_write(path, data):
    """Write ``data`` (bytes) to ``path`` through a temporary file of this process, synced, then renamed."""
    path = Path(path)
    tmp = path.with_name(f"{path.name}.tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
