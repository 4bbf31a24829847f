"""Node health from the frames themselves: heartbeat timeouts, counter gaps, checksum
failures, out-of-range values, wrong DLC, babbling. Pure: time comes in with each frame.

Counting rules (what the emulator's fault injection is checked against):

* a node is *lost* when nothing arrived from it for ``timeout_s``; each loss counts once, and
  the first frame after it is a *return*, whose counter re-synchronises without a gap;
* a *counter gap* is a data frame whose rolling counter is not the previous one + 1; it
  counts one gap and ``counter_gap()`` missing frames;
* a frame with a bad checksum or a wrong data length takes its slot in the counter sequence
  (the node did send a frame) but yields no samples;
* *babbling*: more than ``babble_factor`` x the expected data frames in one
  ``babble_window_s`` window; one episode until a window is back under half that;
* a *dropout* is a silence of a node's data frames, or of its heartbeats, longer than 3 of the
  stream's nominal periods (from the DBC) in which frames were missed
  (:mod:`~ruvifist_hil.bench.dropouts`): start, duration and estimated missing frames, per
  stream. A loss long enough to be a dropout is counted as one, not also as a counter gap
  (the counter wraps every 16 frames and cannot say how long it was). A node that reported
  STOPPED, or was told a publish rate of 0, is not expected to send data;
* *stopped*: every node heard from last reported the CANopen state STOPPED with no fault bit
  set (:meth:`HealthMonitor.all_stopped`), an orderly end: the emulator ends its script so.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

from firmware_protocol.database import cycle_time_s, data_frame_name, heartbeat_frame_name
from firmware_protocol.e2e import counter_gap
from ruvifist_hil.bench.dropouts import DATA, DROPOUT_PERIODS, HEARTBEAT, Dropout, StreamClock

DEFAULT_TIMEOUT_S = 0.35     # 3.5 heartbeat periods of 100 ms
BABBLE_WINDOW_S = 0.1
BABBLE_FACTOR = 4.0
TIMEOUT_CHECK_PERIOD_S = 0.01
#: heartbeat NodeState STOPPED (bench.dbc NodeStateTable; CANopen: no more data frames)
NODE_STOPPED = 4


@dataclass
class NodeHealth:
    """Counters of one node (all exact counts since the session started)."""

    node_id: int
    frames: int = 0
    data_frames: int = 0
    heartbeats: int = 0
    timeouts: int = 0
    returns: int = 0
    counter_gaps: int = 0
    missing_frames: int = 0
    checksum_failures: int = 0
    out_of_range: int = 0
    wrong_dlc: int = 0
    babbling_episodes: int = 0
    lost: bool = False
    babbling: bool = False
    last_seen_s: float | None = None
    last_counter: int | None = None
    node_state: int | None = None
    fault_bits: int = 0
    expected_rate_hz: float = 100.0
    _window_start_s: float | None = field(default=None, repr=False)
    _window_count: int = field(default=0, repr=False)

    def summary(self) -> dict:
        d = asdict(self)
        for k in ("_window_start_s", "_window_count"):
            d.pop(k, None)
        return d


@dataclass(frozen=True)
class HealthEvent:
    t_s: float
    node_id: int
    kind: str
    detail: dict


class HealthMonitor:
    """Tracks every node; each ``observe_*`` call returns the events it caused."""

    def __init__(self, node_ids, timeout_s: float = DEFAULT_TIMEOUT_S,
                 data_rate_hz: float | None = None, periods: dict | None = None,
                 stopped_is_orderly: bool = True):
        """``data_rate_hz`` None: each node's data and heartbeat periods from the DBC, or from
        ``periods`` (node -> (data period s, heartbeat period s), a CANopen node's EDS).
        ``stopped_is_orderly`` False (CANopen): a node in STOPPED is expected to send data, so
        its silence is a dropout (the bench protocol's nodes stop so at the end of a session)."""
        self.timeout_s = timeout_s
        self.stopped_is_orderly = stopped_is_orderly
        self.nodes, self.data_clock, self.heartbeat_clock = {}, {}, {}
        for n in node_ids:
            if periods is not None:
                data_period, heartbeat_period = periods[n]
            else:
                data_period = 1.0 / data_rate_hz if data_rate_hz else cycle_time_s(data_frame_name(n))
                heartbeat_period = cycle_time_s(heartbeat_frame_name(n))
            self.nodes[n] = NodeHealth(n, expected_rate_hz=1.0 / data_period if data_period else 100.0)
            self.data_clock[n] = StreamClock(n, DATA, data_period)
            self.heartbeat_clock[n] = StreamClock(n, HEARTBEAT, heartbeat_period)
        self._counter_any: dict[int, int | None] = dict.fromkeys(self.nodes)   # not reset by a loss
        self._clocks = list(self.data_clock.values()) + list(self.heartbeat_clock.values())
        self._last_check_s = float("-inf")

    @staticmethod
    def _dropout_event(d: Dropout, kind: str = "dropout") -> HealthEvent:
        detail = d.as_dict()
        return HealthEvent(d.start_s, d.node_id, kind, detail)

    def set_data_rate(self, node_id: int, rate_hz: float) -> None:
        """The node acknowledged a new publish rate (SET_PUBLISH_RATE); 0 stops its data."""
        self.data_clock[node_id].set_rate(rate_hz)
        if rate_hz > 0:
            self.nodes[node_id].expected_rate_hz = rate_hz

    def close(self, end_s: float) -> list[HealthEvent]:
        """End of session: a stream still silent (its node not STOPPED) is a dropout to ``end_s``."""
        self._last_check_s = float("-inf")
        events = self.check_timeouts(end_s)
        for clock in self._clocks:
            if not self.stopped_is_orderly or self.nodes[clock.node_id].node_state != NODE_STOPPED:
                d = clock.close(end_s)
                if d is not None:
                    events.append(self._dropout_event(d))
        return events

    def _seen(self, node: NodeHealth, t_s: float, events: list) -> bool:
        """Mark the node as heard from; True if this frame is its return after a loss."""
        node.frames += 1
        returned = node.lost
        if returned:
            node.lost = False
            node.returns += 1
            events.append(HealthEvent(t_s, node.node_id, "node_returned",
                                      {"silent_s": None if node.last_seen_s is None else t_s - node.last_seen_s}))
        node.last_seen_s = t_s
        return returned

    def check_timeouts(self, now_s: float) -> list[HealthEvent]:
        """Declare nodes lost that have been silent for longer than the timeout.

        Checked at most every ``TIMEOUT_CHECK_PERIOD_S`` of frame time (the logger's hot path);
        a loss is declared that much later at worst, and counted the same.
        """
        if now_s - self._last_check_s < TIMEOUT_CHECK_PERIOD_S:
            return []
        self._last_check_s = now_s
        events = []
        for clock in self._clocks:
            d = clock.silent(now_s)
            if d is not None:   # announced live, counted when the stream resumes (or at the end)
                events.append(HealthEvent(now_s, d.node_id, "dropout_start",
                                          {"stream": d.stream, "start_s": d.start_s}))
        for node in self.nodes.values():
            if not node.lost and node.last_seen_s is not None and now_s - node.last_seen_s > self.timeout_s:
                node.lost = True
                node.timeouts += 1
                node.last_counter = None
                events.append(HealthEvent(now_s, node.node_id, "node_lost",
                                          {"last_seen_s": node.last_seen_s, "timeout_s": self.timeout_s}))
        return events

    def _count_rate(self, node: NodeHealth, t_s: float, events: list) -> None:
        if node._window_start_s is None or t_s - node._window_start_s >= BABBLE_WINDOW_S:
            if node._window_start_s is not None:
                limit = BABBLE_FACTOR * node.expected_rate_hz * BABBLE_WINDOW_S
                if node._window_count > limit and not node.babbling:
                    node.babbling = True
                    node.babbling_episodes += 1
                    events.append(HealthEvent(t_s, node.node_id, "babbling_start",
                                              {"frames_in_window": node._window_count, "window_s": BABBLE_WINDOW_S}))
                elif node.babbling and node._window_count <= limit / 2:
                    node.babbling = False
                    events.append(HealthEvent(t_s, node.node_id, "babbling_end", {}))
            node._window_start_s = t_s
            node._window_count = 0
        node._window_count += 1

    def observe_data(self, node_id: int, t_s: float, counter: int | None, checksum_ok: bool,
                     out_of_range: tuple[str, ...] = (), wrong_dlc: bool = False) -> list[HealthEvent]:
        """A data frame (or one with the data frame's id but a wrong length) from ``node_id``.

        The logger's hot path: the common case (node alive, on time, counter + 1) is inlined.
        """
        events = self.check_timeouts(t_s) if t_s - self._last_check_s >= TIMEOUT_CHECK_PERIOD_S else []
        node = self.nodes[node_id]
        if node.lost:
            returned = self._seen(node, t_s, events)
        else:
            returned = False
            node.frames += 1
            node.last_seen_s = t_s
        node.data_frames += 1
        window = node._window_start_s
        if window is None or t_s - window >= BABBLE_WINDOW_S:
            self._count_rate(node, t_s, events)
        else:
            node._window_count += 1
        clock = self.data_clock[node_id]
        if wrong_dlc or not checksum_ok:
            if wrong_dlc:
                node.wrong_dlc += 1
                events.append(HealthEvent(t_s, node_id, "wrong_dlc", {}))
            else:
                node.checksum_failures += 1
                events.append(HealthEvent(t_s, node_id, "checksum_failure", {}))
            if node.last_counter is not None:  # it took a slot in the sequence
                node.last_counter = (node.last_counter + 1) % 16
            if self._counter_any[node_id] is not None:
                self._counter_any[node_id] = (self._counter_any[node_id] + 1) % 16
            d = clock.observe(t_s)
            if d is not None:
                events.append(self._dropout_event(d))
            return events
        if counter is None:   # no rolling counter (CANopen PDOs): time alone measures losses
            d = clock.observe(t_s)
            if d is not None:
                events.append(self._dropout_event(d))
            if out_of_range:
                node.out_of_range += 1
                events.append(HealthEvent(t_s, node_id, "out_of_range", {"signals": list(out_of_range)}))
            return events
        previous = self._counter_any[node_id]
        self._counter_any[node_id] = counter
        last, period = clock.last_s, clock.period_s
        if last is not None and period is not None and t_s - last <= DROPOUT_PERIODS * period:
            clock.last_s = t_s   # on time: StreamClock.observe's fast path, inlined
            clock._announced = False
            d = None
        else:
            d = clock.observe(t_s, None if previous is None else counter_gap(previous, counter))
        if d is not None:   # the counter's gap, if any, is this dropout (counted once, from time)
            events.append(self._dropout_event(d))
        elif node.last_counter is not None and not returned:
            missing = (counter - node.last_counter - 1) % 16   # e2e.counter_gap, inlined
            if missing:
                node.counter_gaps += 1
                node.missing_frames += missing
                events.append(HealthEvent(t_s, node_id, "counter_gap",
                                          {"expected": (node.last_counter + 1) % 16, "got": counter, "missing": missing}))
        node.last_counter = counter
        if out_of_range:
            node.out_of_range += 1
            events.append(HealthEvent(t_s, node_id, "out_of_range", {"signals": list(out_of_range)}))
        return events

    def observe_heartbeat(self, node_id: int, t_s: float, node_state: int, fault_bits: int) -> list[HealthEvent]:
        events = self.check_timeouts(t_s)
        node = self.nodes[node_id]
        self._seen(node, t_s, events)
        node.heartbeats += 1
        d = self.heartbeat_clock[node_id].observe(t_s)
        if d is not None:
            events.append(self._dropout_event(d))
        if node_state == NODE_STOPPED and self.stopped_is_orderly:   # no data: its silence is no dropout
            self.data_clock[node_id].pause()
        if node.node_state != node_state or node.fault_bits != fault_bits:
            events.append(HealthEvent(t_s, node_id, "node_state",
                                      {"state": node_state, "fault_bits": fault_bits}))
        node.node_state, node.fault_bits = node_state, fault_bits
        return events

    def observe_other(self, node_id: int, t_s: float) -> list[HealthEvent]:
        """Any other frame from the node (acks): it is alive."""
        events = self.check_timeouts(t_s)
        self._seen(self.nodes[node_id], t_s, events)
        return events

    def all_stopped(self) -> bool:
        """True once every node heard from has reported STOPPED without a fault bit."""
        heard = [n for n in self.nodes.values() if n.frames]
        return bool(heard) and all(n.node_state == NODE_STOPPED and not n.fault_bits for n in heard)

    def summary(self) -> dict:
        out = {}
        for n, h in self.nodes.items():
            out[str(n)] = d = h.summary()
            d["dropouts"] = {DATA: self.data_clock[n].summary(), HEARTBEAT: self.heartbeat_clock[n].summary()}
        return out
