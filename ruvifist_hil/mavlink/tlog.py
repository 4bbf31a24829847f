"""``.tlog`` recording: every frame sent or received, as pymavlink / MAVProxy / QGC write it.

Format: for each frame an 8-byte big-endian timestamp (µs since the Unix epoch) followed by the
raw MAVLink frame. ``mavlogdump.py FILE.tlog`` and ``mavutil.mavlink_connection(FILE)`` read it.
"""
from __future__ import annotations

import struct
import time
from pathlib import Path
from typing import Callable

_TS = struct.Struct(">Q")


class TlogWriter:
    """Append frames to a .tlog file (flushed by :meth:`flush`, at least once a second)."""

    FLUSH_S = 1.0

    def __init__(self, path: str | Path, clock: Callable[[], float] = time.time) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "ab")
        self._clock = clock
        self._last_flush = clock()
        self.frames = 0

    def __call__(self, frame: bytes) -> None:
        now = self._clock()
        self._f.write(_TS.pack(int(now * 1e6)) + frame)
        self.frames += 1
        if now - self._last_flush >= self.FLUSH_S:
            self.flush()

    def flush(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._last_flush = self._clock()

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._f.close()
