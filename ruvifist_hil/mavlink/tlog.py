"""``.tlog`` recording: every frame sent or received, as pymavlink / MAVProxy / QGC write it.

Format: for each frame an 8-byte big-endian timestamp (µs since the Unix epoch) followed by the
raw MAVLink frame. ``mavlogdump.py FILE.tlog`` and ``mavutil.mavlink_connection(FILE)`` read it.
"""
from __future__ import annotations

import logging
import struct
import time
from pathlib import Path
from typing import Callable

_TS = struct.Struct(">Q")
log = logging.getLogger(__name__)


class TlogWriter:
    """Append frames to a .tlog file (flushed by :meth:`flush`, at least once a second).

    A write that fails (disk full, the file's disk gone) stops the recording, not the vehicle:
    the reason (the OS's words) is in :attr:`error`, logged, and passed to ``on_error`` once."""

    FLUSH_S = 1.0

    def __init__(self, path: str | Path, clock: Callable[[], float] = time.time,
                 on_error: Callable[[str], None] | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "ab")
        self._clock = clock
        self._last_flush = clock()
        self._on_error = on_error
        self.frames = 0
        self.error: str | None = None

    def __call__(self, frame: bytes) -> None:
        if self.error is not None:
            return
        now = self._clock()
        try:
            self._f.write(_TS.pack(int(now * 1e6)) + frame)
            self.frames += 1
            if now - self._last_flush >= self.FLUSH_S:
                self.flush()
        except OSError as exc:
            self._fail(exc)

    def _fail(self, exc: OSError) -> None:
        self.error = str(exc.strerror or exc)
        log.error("telemetry log %s stopped after %d frames: %s", self.path, self.frames, self.error)
        try:
            self._f.close()
        except OSError:
            pass
        if self._on_error is not None:
            self._on_error(self.error)

    def flush(self) -> None:
        if not self._f.closed:
            try:
                self._f.flush()
            except OSError as exc:
                self._fail(exc)
                return
            self._last_flush = self._clock()

    def close(self) -> None:
        if not self._f.closed:
            self.flush()
            if not self._f.closed:
                self._f.close()
