"""The progress line of a sweep: cases done / total, rate, ETA, failures so far.

On a terminal the line is redrawn in place; otherwise (a log, CI) a line is printed at most
every ``interval_s`` and at the end.
"""
from __future__ import annotations

import sys
import time


def format_line(done: int, total: int, failures: int, rate: float | None) -> str:
    pct = 100.0 * done / total if total else 100.0
    if rate and rate > 0:
        eta = (total - done) / rate
        speed = f"{rate:.1f} cases/s, ETA {_duration(eta)}"
    else:
        speed = "rate -, ETA -"
    return f"{done}/{total} cases ({pct:.0f}%), {speed}, {failures} failed"


def _duration(s: float) -> str:
    s = int(round(s))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


class Progress:
    def __init__(self, total: int, done: int = 0, failures: int = 0, stream=None,
                 interval_s: float = 2.0, clock=time.monotonic) -> None:
        self.total, self.done, self.failures = total, done, failures
        self._start_done = done
        self._stream = stream if stream is not None else sys.stderr
        self._tty = bool(getattr(self._stream, "isatty", lambda: False)())
        self._clock = clock
        self._t0 = clock()
        self._last = -1e9
        self._interval = interval_s

    @property
    def rate(self) -> float | None:
        """Cases per second since the first finished chunk once a second has passed since it
        (the cluster's start-up and the kernel's first compile are not the rate: they made the
        first ETA of the example 58 min for 4.5 min of work, operator trial 7); before that,
        since the start."""
        now = self._clock()
        first = getattr(self, "_first", None)
        if first is not None and now - first[0] >= 1.0 and self.done > first[1]:
            return (self.done - first[1]) / (now - first[0])
        elapsed = now - self._t0
        new = self.done - self._start_done
        return new / elapsed if elapsed > 0 and new > 0 else None

    def line(self) -> str:
        return format_line(self.done, self.total, self.failures, self.rate)

    def _padded(self) -> str:
        """The line, padded with blanks over what is left of a longer one drawn before ("ETA
        1 min 05 s" then "ETA 0 s" left "ed" on screen: operator trial 7)."""
        line = self.line()
        width, self._width = getattr(self, "_width", 0), len(line)
        return line.ljust(width)

    def update(self, done: int, failures: int) -> None:
        self.done += done
        self.failures += failures
        now = self._clock()
        if getattr(self, "_first", None) is None:
            self._first = (now, self.done)
        if self._tty:
            self._stream.write("\r" + self._padded())
            self._stream.flush()
        elif now - self._last >= self._interval:
            self._last = now
            self._printed = self.line()
            print(self._printed, file=self._stream, flush=True)

    def close(self) -> None:
        if self.done == self._start_done and not hasattr(self, "_printed"):
            return  # nothing flown in this run (an error, a stop before the first chunk)
        if self._tty:
            self._stream.write("\r" + self._padded() + "\n")
        elif self.line() != getattr(self, "_printed", None):
            print(self.line(), file=self._stream)
        self._stream.flush()
