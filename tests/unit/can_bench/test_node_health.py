"""Node health counting rules, driven frame by frame with explicit times (no bus, no clock)."""
from __future__ import annotations

import pytest

from ruvifist_hil.bench.health import HealthMonitor
from ruvifist_hil.bench.status import LiveStep


def feed(monitor, node, times_counters, **kw):
    events = []
    for t, c in times_counters:
        events += monitor.observe_data(node, t, c, True, **kw)
    return events


def test_counter_wraps_without_a_gap_and_a_skip_counts_the_missing_frames():
    m = HealthMonitor([1])
    feed(m, 1, [(0.01 * i, i % 16) for i in range(40)])
    assert m.nodes[1].counter_gaps == 0
    events = feed(m, 1, [(0.40, 8), (0.41, 9)])        # expected 8 after 7? last was 39 % 16 = 7
    assert m.nodes[1].counter_gaps == 0 and not events
    events = feed(m, 1, [(0.42, 13)])                   # 10, 11, 12 missing
    assert (m.nodes[1].counter_gaps, m.nodes[1].missing_frames) == (1, 3)
    assert events[0].kind == "counter_gap" and events[0].detail["missing"] == 3


def test_a_bad_checksum_takes_its_counter_slot_so_no_false_gap_follows():
    m = HealthMonitor([2])
    feed(m, 2, [(0.0, 0), (0.01, 1)])
    m.observe_data(2, 0.02, 2, False)                   # corrupted frame, counter 2
    feed(m, 2, [(0.03, 3)])
    h = m.nodes[2]
    assert (h.checksum_failures, h.counter_gaps) == (1, 0)


def test_silence_longer_than_the_timeout_is_one_loss_and_the_return_resyncs_the_counter():
    m = HealthMonitor([1, 3], timeout_s=0.35)
    feed(m, 1, [(0.0, 0)])
    feed(m, 3, [(0.0, 0)])
    for i in range(1, 100):                             # node 3 keeps talking, node 1 is silent
        m.observe_data(3, 0.01 * i, i % 16, True)
    assert (m.nodes[1].lost, m.nodes[1].timeouts) == (True, 1)
    events = feed(m, 1, [(1.0, 11)])                    # back, counter moved on meanwhile
    assert m.nodes[1].returns == 1 and m.nodes[1].counter_gaps == 0
    # the loss itself is one data dropout (counted from the time, not as a counter gap)
    assert [e.kind for e in events] == ["node_returned", "dropout"]
    assert events[1].detail["stream"] == "data" and events[1].detail["start_s"] == 0.01


def test_babbling_is_one_episode_per_burst():
    m = HealthMonitor([4], data_rate_hz=100.0)
    t, c = 0.0, 0
    for rate, duration in ((100, 0.5), (2000, 0.3), (100, 0.5), (2000, 0.3), (100, 0.5)):
        for _ in range(int(rate * duration)):
            m.observe_data(4, t, c, True)
            t += 1.0 / rate
            c = (c + 1) % 16
    assert m.nodes[4].babbling_episodes == 2 and not m.nodes[4].babbling


def test_live_step_progress_counts_held_plateaus():
    step = LiveStep(hold_s=0.6)
    assert step.update(0.0, 0.0) == "ramping"
    assert step.update(0.3, 0.1) == "settling"
    assert step.update(0.7, 0.2).startswith("plateau 1: 0.0")
    assert step.update(0.8, 50.0) == "ramping"
    assert step.update(1.5, 50.3).startswith("plateau 2: 5.1")


def test_all_stopped_needs_every_node_heard_from_stopped_without_a_fault_bit():
    m = HealthMonitor([1, 2, 3, 4])
    assert not m.all_stopped()                 # nothing heard yet
    m.observe_heartbeat(1, 0.0, 5, 0)
    m.observe_heartbeat(2, 0.0, 5, 0)
    m.observe_heartbeat(1, 0.1, 4, 0)
    assert not m.all_stopped()                 # node 2 is still operational
    m.observe_heartbeat(2, 0.1, 4, 1)
    assert not m.all_stopped()                 # stopped with a fault: not an orderly end
    m.observe_heartbeat(2, 0.2, 4, 0)
    assert m.all_stopped()                     # nodes 3 and 4 were never heard: not waited for


def _session(m, node, t_end, data_gap=None, hb_gap=None, *, data_period=0.01, hb_period=0.1):
    """Feed one node's data (counter running on, as a real node's does) and heartbeats
    in time order; frames whose time falls in ``data_gap`` / ``hb_gap`` (start, end) are lost."""
    frames = [(round(i * data_period, 6), "data", i % 16) for i in range(int(t_end / data_period))]
    frames += [(round(i * hb_period + 0.0005, 6), "hb", None) for i in range(int(t_end / hb_period))]
    events = []
    for t, kind, counter in sorted(frames):
        gap = data_gap if kind == "data" else hb_gap
        if gap and gap[0] <= t < gap[1]:
            continue
        events += (m.observe_data(node, t, counter, True) if kind == "data"
                   else m.observe_heartbeat(node, t, 5, 0))
    return events


def test_a_data_stop_longer_than_the_counter_period_is_one_dropout_measured_in_time():
    """0.5 s of data lost while the heartbeat goes on: 50 frames (the 4-bit counter alone says
    2), its start and duration, announced live, and no counter gap or node loss on top."""
    m = HealthMonitor([3])
    events = _session(m, 3, 2.0, data_gap=(0.3, 0.8))
    h, d = m.nodes[3], m.summary()["3"]["dropouts"]
    assert (h.counter_gaps, h.missing_frames, h.timeouts) == (0, 0, 0)
    assert d["data"]["dropouts"] == 1 and d["data"]["missing_frames"] == 50
    (drop,) = d["data"]["list"]
    assert drop["start_s"] == pytest.approx(0.30) and drop["duration_s"] == pytest.approx(0.50)
    assert d["heartbeat"]["dropouts"] == 0
    kinds = [e.kind for e in events]
    assert kinds.count("dropout_start") == 1 and kinds.index("dropout_start") < kinds.index("dropout")


def test_heartbeat_and_data_dropouts_are_counted_separately():
    m = HealthMonitor([1])
    _session(m, 1, 2.0, hb_gap=(0.5, 0.8))             # 3 heartbeats lost, data fine
    d = m.summary()["1"]["dropouts"]
    assert (d["heartbeat"]["dropouts"], d["heartbeat"]["missing_frames"]) == (1, 3)
    assert d["data"]["dropouts"] == 0


def test_a_late_frame_whose_counter_follows_on_is_no_dropout():
    """Arrival jitter (a receiver stamping frames on arrival, a busy host): 50 ms late, nothing
    lost, as the counter proves; a short loss stays a counter gap."""
    m = HealthMonitor([2])
    t = [0.0, 0.01, 0.02, 0.07, 0.071, 0.072, 0.08, 0.09]
    feed(m, 2, [(x, i % 16) for i, x in enumerate(t)])
    feed(m, 2, [(0.10, 8), (0.12, 10)])                 # one frame lost: a counter gap
    assert m.summary()["2"]["dropouts"]["data"]["dropouts"] == 0
    assert (m.nodes[2].counter_gaps, m.nodes[2].missing_frames) == (1, 1)


def test_a_stream_still_silent_at_the_end_is_an_ongoing_dropout_unless_the_node_stopped():
    m = HealthMonitor([1, 2])
    feed(m, 1, [(0.01 * i, i % 16) for i in range(50)])
    feed(m, 2, [(0.01 * i, i % 16) for i in range(50)])
    m.observe_heartbeat(2, 0.495, 4, 0)                 # node 2 stops the CANopen way
    for i in range(50, 100):                            # node 1's data stops at 0.49 s
        m.observe_heartbeat(1, 0.01 * i, 5, 0) if i % 10 == 0 else None
    events = m.close(1.0)
    drops = [e for e in events if e.kind == "dropout"]
    assert [(e.node_id, e.detail["stream"], e.detail["ongoing"]) for e in drops] == [(1, "data", True)]
    assert m.summary()["2"]["dropouts"]["data"]["dropouts"] == 0


def test_a_publish_rate_of_zero_stops_the_data_without_a_dropout():
    m = HealthMonitor([4])
    feed(m, 4, [(0.01 * i, i % 16) for i in range(10)])
    m.set_data_rate(4, 0)
    m.close(5.0)
    m.set_data_rate(4, 50)                              # and a new rate sets the new period
    feed(m, 4, [(5.0, 10), (5.02, 11), (5.2, (12 + 8) % 16)])  # 8 frames of 20 ms missing
    d = m.summary()["4"]["dropouts"]["data"]
    assert (d["period_s"], d["dropouts"], d["missing_frames"]) == (0.02, 1, 8)
