"""``.tlog`` recording: what one ground station would have recorded, as pymavlink / MAVProxy / QGC write it.

Format: for each frame an 8-byte big-endian timestamp (µs since the Unix epoch) followed by the
raw MAVLink frame. ``mavlogdump.py FILE.tlog``, MAVExplorer and ``mavutil.mavlink_connection(FILE)``
read it.

A file records ONE link, both directions (what the vehicle sent on it and what it received on
it), in the order the frames crossed the link: each :class:`~.link.Link` has its own sequence
numbers, so a file mixing links would show every message once per link and interleaved sequence
numbers (pymavlink's ``packet_loss()``, counted per source system/component, would report most
of them as lost). Which links (:func:`tlog_paths`):

* ``gcs`` (default): the first ground-station link, in FILE - a ground station's view, no HIL;
* ``each``: every link in its own file, FILE's stem + ``.<index>-<role>`` + its suffix
  (``out/sim.tlog`` -> ``out/sim.0-gcs.tlog``, ``out/sim.1-gcs.tlog``, ``out/sim.2-controller.tlog``);
* ``hil``: the first controller link (the HIL traffic), in FILE.

Timestamps (:func:`wall_stamps`, :func:`sim_stamps`): ``wall`` - the wall clock, read once at
the start and carried on by a monotonic clock (never goes back); ``sim`` - the wall-clock epoch
of the sim's start plus the simulated time, so a lockstep run replays at the simulated pace.
"""
from __future__ import annotations

import logging
import struct
import time
from pathlib import Path
from typing import Callable, Sequence

from ruvifist_hil.mavlink.message import Role

_TS = struct.Struct(">Q")
log = logging.getLogger(__name__)

#: ``--tlog-links`` values: which links go into which file (see the module docstring)
TLOG_LINKS = ("gcs", "each", "hil")
#: ``--tlog-clock`` values
TLOG_CLOCKS = ("wall", "sim")


def tlog_paths(path: str | Path, links: str, roles: Sequence[Role]) -> dict[int, Path]:
    """Link index -> the file that records it, for ``--tlog-links links``; ``roles`` are the
    links' roles in link order. ValueError (in words) if there is no link to record."""
    path = Path(path)
    if links == "each":
        suffix = path.suffix or ".tlog"
        return {i: path.with_name(f"{path.stem}.{i}-{role.value}{suffix}") for i, role in enumerate(roles)}
    if links not in TLOG_LINKS:
        raise ValueError(f"unknown tlog links {links!r}: one of {', '.join(TLOG_LINKS)}")
    want = Role.GCS if links == "gcs" else Role.CONTROLLER
    for i, role in enumerate(roles):
        if role is want:
            return {i: path}
    raise ValueError(f"{links!r} records the first {'ground-station' if want is Role.GCS else 'controller'} "
                     "link, and there is none")


def wall_stamps(clock: Callable[[], float] = time.monotonic) -> Callable[[], float]:
    """Wall-clock timestamps, s since the epoch: ``time.time()`` now, then advanced by ``clock``
    (monotonic), so a clock step (NTP, a manual change) never makes a file go back in time."""
    epoch, start = time.time(), clock()
    return lambda: epoch + (clock() - start)


def sim_stamps(sim_time: Callable[[], float], epoch: float | None = None) -> Callable[[], float]:
    """Simulated timestamps: ``epoch`` (default the wall clock now) plus ``sim_time()``, s."""
    epoch = time.time() if epoch is None else epoch
    return lambda: epoch + sim_time()


class TlogWriter:
    """Append frames to a .tlog file (flushed by :meth:`flush`, at least once a second of
    ``flush_clock`` while frames come).

    ``clock`` gives each frame's timestamp (s since the epoch; :func:`wall_stamps`,
    :func:`sim_stamps`). A write that fails (disk full, the file's disk gone) stops the
    recording, not the vehicle: the reason (the OS's words) is in :attr:`error`, logged, and
    passed to ``on_error`` once."""

    FLUSH_S = 1.0

    def __init__(self, path: str | Path, clock: Callable[[], float] = time.time,
                 on_error: Callable[[str], None] | None = None,
                 flush_clock: Callable[[], float] = time.monotonic) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "ab")
        self._clock = clock
        self._flush_clock = flush_clock  # (not the stamps: a simulated clock may stand still)
        self._last_flush = flush_clock()
        self._on_error = on_error
        self.frames = 0
        self.error: str | None = None

    def __call__(self, frame: bytes) -> None:
        if self.error is not None:
            return
        try:
            self._f.write(_TS.pack(int(self._clock() * 1e6)) + frame)
            self.frames += 1
            if self._flush_clock() - self._last_flush >= self.FLUSH_S:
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
            self._last_flush = self._flush_clock()

    def close(self) -> None:
        if not self._f.closed:
            self.flush()
            if not self._f.closed:
                self._f.close()
