"""Progress reporting of long work (table builds, field maps, verification, planning, simulation).

One place decides how progress looks and where it goes (standard error), so that every long job
of the library and the CLI reports the same way:

* on a terminal, a tqdm bar;
* anywhere else (a CI log, a notebook's captured output, a file), one plain line per 10 % of the
  work (or every 10 s when the total is unknown), so a log shows that a long job is alive and how
  far it got;
* short jobs stay silent: nothing is shown before ``delay`` seconds (lines: at least 2 s) have passed.

Every public function that runs long takes ``progress``: True (the default: the above), False or
None (silent), or a callable ``progress(done, total)`` called as the work advances.
"""
import sys
import time

LINE_DELAY = 2.0  # s: a job shorter than this writes no progress lines


class _Silent:
    total = None
    n = 0

    def update(self, n=1):
        pass

    def set_total(self, total):
        pass

    def close(self):
        pass


class _Callback(_Silent):
    """Calls ``fn(done, total)`` as work advances (at most every 0.2 s, and at the end)."""

    def __init__(self, fn, total, initial):
        self.fn, self.total, self.n, self._last = fn, total, initial, 0.0

    def update(self, n=1):
        self.n += n
        now = time.monotonic()
        if now - self._last >= 0.2:
            self._last = now
            self.fn(self.n, self.total)

    def set_total(self, total):
        self.total = total

    def close(self):
        self.fn(self.n, self.total)


class LineProgress(_Silent):
    """Progress as plain lines on a stream that is not a terminal: ``desc: 30 % (700/2,325 pose),
    12 s, ~28 s left``, one per 10 % of the work (every 10 s when the total is unknown), the first
    only after ``delay`` seconds, and a last line when the work ends (if any line was written)."""

    def __init__(self, total, desc, unit, initial=0, delay=0.0, stream=None):
        self.total, self.desc, self.unit, self.n, self.delay = total, desc, unit, initial, delay
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = time.monotonic()
        self._start = initial
        self._next_tenth = self._tenth() + 1
        self._last_line = self.t0
        self._wrote = False

    def _tenth(self):
        return int(10 * self.n / self.total) if self.total else 0

    def _line(self, final=False):
        el = time.monotonic() - self.t0
        if self.total:
            pct = 100.0 * self.n / self.total
            text = f"{self.desc}: {pct:.0f} % ({self.n:,}/{self.total:,} {self.unit}), {el:.0f} s"
            done = self.n - self._start
            if not final and done > 0 and self.n < self.total:
                text += f", ~{el / done * (self.total - self.n):.0f} s left"
        else:
            text = f"{self.desc}: {self.n:,} {self.unit}, {el:.0f} s"
        if final:
            text += ", done"
        print(text, file=self.stream, flush=True)
        self._wrote = True
        self._last_line = time.monotonic()

    def update(self, n=1):
        self.n += n
        now = time.monotonic()
        if now - self.t0 < self.delay:
            return
        if self.total:
            if self._tenth() >= self._next_tenth:
                self._next_tenth = self._tenth() + 1
                if self.n < self.total:
                    self._line()
        elif now - self._last_line >= 10.0:
            self._line()

    def set_total(self, total):
        self.total = total
        self._next_tenth = self._tenth() + 1

    def close(self):
        if self._wrote:
            self._line(final=True)


class _Tqdm(_Silent):
    def __init__(self, bar):
        self.bar = bar

    @property
    def n(self):
        return self.bar.n

    @property
    def total(self):
        return self.bar.total

    def update(self, n=1):
        self.bar.update(n)

    def set_total(self, total):
        self.bar.total = total
        self.bar.refresh()

    def close(self):
        self.bar.close()


def progress_bar(total, desc, unit, initial=0, delay=0.0, leave=True):
    """The default progress display on standard error (``update(n)``, ``set_total(t)``,
    ``close()``): a tqdm bar on a terminal, ``LineProgress`` lines otherwise. ``total`` may be None
    (unknown); ``initial`` counts work already done (a resumed build); nothing shows before
    ``delay`` seconds; ``leave`` keeps the finished bar on the terminal."""
    stream = sys.stderr
    if not (hasattr(stream, "isatty") and stream.isatty()):
        return LineProgress(total, desc, unit, initial, max(delay, LINE_DELAY), stream)
    from tqdm import tqdm
    return _Tqdm(tqdm(total=total, initial=initial, desc=desc, unit=unit, unit_scale=True, dynamic_ncols=True,
                      delay=delay, leave=leave, file=stream, mininterval=1.0 if delay else 0.1))


def reporter(progress, desc, unit, total=None, initial=0, delay=0.0, leave=True):
    """Resolve a public ``progress`` argument into an object with ``update(n)``, ``set_total(t)``
    and ``close()``: True -> ``progress_bar``; False or None -> silent; a callable -> it is called
    as ``progress(done, total)``; an object that already has ``update`` and ``close`` is used as is."""
    if progress is True:
        return progress_bar(total, desc, unit, initial, delay, leave)
    if progress is None or progress is False:
        return _Silent()
    if hasattr(progress, "update") and hasattr(progress, "close"):
        return progress
    if callable(progress):
        return _Callback(progress, total, initial)
    from wrenchtab.errors import InputError
    raise InputError(f"progress = {progress!r}; expected True, False or a callable progress(done, total)")
