"""The session files' writer thread: receiving never waits on the disk.

The recorder builds whole lines in memory (:class:`LineBuffer`, which python-can's
``CanutilsLogWriter`` writes to like a file) and hands them over every flush interval;
:class:`DiskWriter` writes and flushes them, in order, on its own thread. A disk that stalls
(writeback throttling, a slow USB stick, NFS) then delays the files, not the receive thread:
frames keep being taken off the socket and decoded. What a kill -9 loses is what was handed
over but not yet written, which on a healthy disk is nothing (the writer writes at once), so the
loss window stays the flush interval plus the receive lag.
"""
from __future__ import annotations

import queue
import threading
import time

#: hand-overs waiting before the receive thread waits too (at 50 ms each: a disk stalled ~13 s)
MAX_PENDING = 256


class LineBuffer:
    """A file-like sink of whole lines: ``write`` is ``list.append`` (no I/O, no encoding)."""

    __slots__ = ("lines", "write")

    def __init__(self):
        self.lines: list[str] = []
        self.write = self.lines.append

    def take(self) -> str:
        """The lines written since the last take, as one string; the buffer is empty after."""
        text = "".join(self.lines)
        self.lines.clear()   # the same list: bound ``write`` methods stay valid
        return text

    def flush(self) -> None:   # python-can's writers flush and close their file
        pass

    def close(self) -> None:
        pass


class DiskWriter:
    """Writes ``[(file, text), ...]`` hand-overs in order on a thread; ``on_error(OSError)`` once
    if the disk fails (later hand-overs are dropped: the session is failing)."""

    def __init__(self, on_error, max_pending: int = MAX_PENDING):
        self._queue: queue.Queue = queue.Queue(max_pending)
        self._on_error = on_error
        self.error: OSError | None = None
        self.pending_peak = 0          # the most hand-overs that were waiting at once
        self.max_write_s = 0.0         # the longest write + flush of one hand-over
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="bench log disk writer", daemon=True)
        self._thread.start()

    def submit(self, items: list) -> None:
        """Queue one hand-over; waits only when ``max_pending`` are already waiting."""
        if self._closed:
            raise ValueError("the session files are closed")
        self._queue.put(items)
        pending = self._queue.qsize()
        if pending > self.pending_peak:
            self.pending_peak = pending

    def wait(self) -> None:
        """Until everything submitted so far is written (or dropped after a disk error)."""
        self._queue.join()

    def close(self) -> None:
        """Write what is queued, then end the thread. Idempotent."""
        if not self._closed:
            self._closed = True
            self._queue.put(None)
            self._thread.join()

    def _run(self) -> None:
        while True:
            items = self._queue.get()
            try:
                if items is None:
                    return
                if self.error is None:
                    t0 = time.monotonic()
                    for f, text in items:
                        if text:
                            f.write(text)
                    for f, _ in items:
                        f.flush()
                    elapsed = time.monotonic() - t0
                    if elapsed > self.max_write_s:
                        self.max_write_s = elapsed
            except OSError as exc:
                self.error = exc
                self._on_error(exc)
            finally:
                self._queue.task_done()
