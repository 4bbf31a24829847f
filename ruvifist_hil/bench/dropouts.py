"""Dropouts measured in time: each periodic stream against its nominal period. Pure (sans-IO).

A node's data frames and its heartbeats are two streams, each with the period the DBC gives
it (``GenMsgCycleTime``, cantools ``Message.cycle_time``: data 10 ms, heartbeat 100 ms). A
silence longer than ``DROPOUT_PERIODS`` periods in which frames were missed is a *dropout*:
start (when the first missing frame was due), duration, estimated missing frames.

The 4-bit rolling counter alone cannot see a loss of 16 frames or more (it wraps: a 0.5 s stop
at 100 Hz, 50 frames, reads as a gap of 2). The estimate combines both: of the losses the
counter allows (``c``, ``c + 16``, ``c + 32``, ...) it takes the one nearest to what the time
says (``gap / period - 1``). So a late frame whose counter follows on (jitter: a receiver that
stamps frames on arrival, a busy host) is no dropout, and a stop of any length is counted to
the frame while the period holds. Heartbeats carry no counter: their estimate is the time's.
"""
from __future__ import annotations

from dataclasses import dataclass

#: a silence of more than this many nominal periods is a dropout (if frames were missed)
DROPOUT_PERIODS = 3.0
#: dropouts kept in health.json per stream (every one is also an event in events.jsonl)
MAX_LISTED = 50
DATA, HEARTBEAT = "data", "heartbeat"


@dataclass(frozen=True)
class Dropout:
    """One silence of a stream. ``start_s`` is when its first missing frame was due."""

    node_id: int
    stream: str
    start_s: float
    duration_s: float
    missing_frames: int
    ongoing: bool = False      # still silent when the session ended

    def as_dict(self) -> dict:
        return {"stream": self.stream, "start_s": self.start_s, "duration_s": round(self.duration_s, 6),
                "missing_frames": self.missing_frames, "ongoing": self.ongoing}


def estimate_missing(gap_s: float, period_s: float, counter_missing: int | None = None,
                     modulo: int = 16) -> int:
    """Frames missing in a gap of ``gap_s`` between two received frames of a stream.

    >>> estimate_missing(0.51, 0.01, counter_missing=2)     # 0.5 s stop: 50, not 2
    50
    >>> estimate_missing(0.05, 0.01, counter_missing=0)     # late, but nothing lost
    0
    >>> estimate_missing(0.35, 0.1)                         # heartbeats: time only
    2
    """
    by_time = gap_s / period_s - 1.0
    if counter_missing is None:
        return max(0, round(by_time))
    wraps = max(0, round((by_time - counter_missing) / modulo))
    return counter_missing + modulo * wraps


def _due(silent_s: float, period_s: float) -> int:
    """Frames that were due in a silence that has not ended (no frame closes it)."""
    return int(silent_s / period_s + 1e-9)


class StreamClock:
    """The timing of one stream of one node; ``observe`` each frame, ``silent`` to ask."""

    __slots__ = ("node_id", "stream", "period_s", "last_s", "dropouts", "missing_frames",
                 "listed", "_announced")

    def __init__(self, node_id: int, stream: str, period_s: float | None):
        self.node_id = node_id
        self.stream = stream
        self.period_s = period_s       # None: the stream is not expected (publish rate 0)
        self.last_s: float | None = None
        self.dropouts = 0
        self.missing_frames = 0
        self.listed: list[dict] = []
        self._announced = False

    def set_rate(self, rate_hz: float) -> None:
        """The node was told a new publish rate (its ack says so); 0 stops the stream."""
        self.period_s = 1.0 / rate_hz if rate_hz > 0 else None
        self.pause()   # the gap across the change is measured against neither period

    def pause(self) -> None:
        """The stream ends on purpose (the node reported STOPPED): its silence is no dropout."""
        self.last_s = None
        self._announced = False

    def observe(self, t_s: float, counter_missing: int | None = None) -> Dropout | None:
        """A frame of the stream at ``t_s``; the dropout it ends, if any.

        ``counter_missing`` is what the rolling counter says was lost (data frames), or None.
        """
        last, self.last_s = self.last_s, t_s
        self._announced = False
        period = self.period_s
        if last is None or period is None:
            return None
        gap = t_s - last
        if gap <= DROPOUT_PERIODS * period:
            return None
        missing = estimate_missing(gap, period, counter_missing)
        if missing == 0:
            return None
        return self._record(Dropout(self.node_id, self.stream, last + period, gap - period, missing))

    def silent(self, now_s: float) -> Dropout | None:
        """The dropout in progress at ``now_s``, the first time it is asked for (else None)."""
        if self._announced or self.last_s is None or self.period_s is None:
            return None
        if now_s - self.last_s <= DROPOUT_PERIODS * self.period_s:
            return None
        self._announced = True
        return Dropout(self.node_id, self.stream, self.last_s + self.period_s,
                       now_s - self.last_s - self.period_s, _due(now_s - self.last_s, self.period_s), ongoing=True)

    def close(self, end_s: float) -> Dropout | None:
        """At the end of the session: a silence still going on is a dropout up to ``end_s``."""
        if self.last_s is None or self.period_s is None or end_s - self.last_s <= DROPOUT_PERIODS * self.period_s:
            return None
        gap = end_s - self.last_s
        d = Dropout(self.node_id, self.stream, self.last_s + self.period_s, gap - self.period_s,
                    _due(gap, self.period_s), ongoing=True)
        self.last_s = None
        return self._record(d)

    def _record(self, d: Dropout) -> Dropout:
        self.dropouts += 1
        self.missing_frames += d.missing_frames
        if len(self.listed) < MAX_LISTED:
            self.listed.append(d.as_dict())
        return d

    def summary(self) -> dict:
        return {"period_s": self.period_s, "dropouts": self.dropouts, "missing_frames": self.missing_frames,
                "list": list(self.listed)}
