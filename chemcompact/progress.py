"""Progress bars with ETA on stderr (no dependency).

``Progress`` reports a fraction of work done (e.g. simulated time on a log
scale) and estimates the remaining wall time from the rate so far. Bars are
drawn only on a terminal (a log file gets the one-line messages alone), and
:meth:`Progress.message` clears a half-drawn bar before writing a line, so a
message never lands on a stale bar tail.
"""

from __future__ import annotations

import sys
import time

__all__ = ["Progress"]


class Progress:
    """A one-line progress bar: ``label [#####-----] 50% 12s elapsed, ETA 12s``.

    ``quiet``: nothing at all, not even messages. ``tty``: draw bars (default: whether the
    stream is a terminal). Children (:meth:`child`) share the screen line with their parent.
    """

    def __init__(self, label: str, total: float = 1.0, quiet: bool = False, stream=None, min_interval: float = 0.5,
                 tty: bool | None = None, _screen: dict | None = None):
        self.label, self.total, self.quiet = label, float(total), quiet
        self.stream = stream or sys.stderr
        isatty = getattr(self.stream, "isatty", None)
        self.tty = bool(isatty and isatty()) if tty is None else bool(tty)
        self.t0 = time.perf_counter()
        self.done = 0.0
        self._last = -1e9
        self.min_interval = min_interval
        self._screen = _screen if _screen is not None else {"dirty": False}

    def child(self, label: str, total: float) -> Progress:
        return Progress(label, total, self.quiet, self.stream, self.min_interval, self.tty, self._screen)

    def clear(self) -> None:
        """Erase a bar that is on the current line (no newline was written after it)."""
        if self._screen["dirty"]:
            self.stream.write("\r\x1b[K")
            self.stream.flush()
            self._screen["dirty"] = False

    def message(self, text: str) -> None:
        """Write one line, on a line of its own (a half-drawn bar is erased first)."""
        if self.quiet:
            return
        self.clear()
        self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        """Finish the bar's line (the next output starts on a fresh line)."""
        self.clear()

    def set(self, done: float, note: str = "") -> None:
        self.done = min(float(done), self.total)
        now = time.perf_counter()
        if self.quiet or not self.tty or (now - self._last < self.min_interval and self.done < self.total):
            return
        self._last = now
        frac = self.done / self.total if self.total > 0 else 1.0
        elapsed = now - self.t0
        eta = f"ETA {elapsed * (1 - frac) / frac:6.0f}s" if frac > 0 else "ETA     ?"
        bar = "#" * int(20 * frac) + "-" * (20 - int(20 * frac))
        self.stream.write(f"\r\x1b[K{self.label} [{bar}] {100 * frac:5.1f}% {elapsed:6.0f}s elapsed, {eta} {note}")
        self._screen["dirty"] = True
        self.stream.flush()

    def update(self, n: float = 1.0, note: str = "") -> None:
        self.set(self.done + n, note)
