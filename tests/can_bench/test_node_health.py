"""Node health counting rules, driven frame by frame with explicit times (no bus, no clock)."""
from __future__ import annotations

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
    assert [e.kind for e in events] == ["node_returned"]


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
