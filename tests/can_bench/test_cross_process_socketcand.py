"""Emulator and logger as separate processes over TCP, python-can's socketcand driver in the
logger (as against a socketcand server next to a real rig); kill -9 of the logger."""
from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time

import can
import pytest

from firmware_protocol import decode
from ruvifist_hil.bench import sessions
from ruvifist_hil.bench.logger import EVENTS_FILE, HEALTH_FILE, RAW_LOG

TRUTH_TO_HEALTH = {"dropouts": "timeouts", "counter_gaps": "counter_gaps", "missing_frames": "missing_frames",
                   "bad_checksum": "checksum_failures", "out_of_range": "out_of_range",
                   "wrong_dlc": "wrong_dlc", "babbling": "babbling_episodes"}


def _cli(*args):
    return [sys.executable, "-m", "ruvifist_hil.cli", "bench", *args]


def _start(cmd, **kwargs):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL, text=True, **kwargs)


def _stop(proc):
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout=30)


@pytest.fixture
def processes():
    """Every process a test starts, killed and reaped at the end even on failure."""
    started = []
    yield started
    for proc in started:
        _stop(proc)


def start_emulator(processes, tmp_path, script, speed):
    truth = tmp_path / "truth.json"
    proc = _start(_cli("emulate", "--serve-socketcand", "127.0.0.1:0", "--script", script,
                       "--speed", str(speed), "--truth", str(truth)),
                  stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    processes.append(proc)
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: lines.put(proc.stdout.readline()), daemon=True).start()
    line = lines.get(timeout=60)
    assert line.startswith("socketcand server listening on"), line
    port = int(line.split()[4].rsplit(":", 1)[1])
    return proc, port, truth


def start_logger(processes, port, out, *extra):
    proc = _start(_cli("log", "--interface", "socketcand", "--channel", "can0", "--host", "127.0.0.1",
                       "--port", str(port), "--out", str(out), "--quiet", *extra),
                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    processes.append(proc)
    return proc


def test_cross_process_session_counts_every_fault_and_reports_the_dead_transport(processes, tmp_path):
    emulator, port, truth_path = start_emulator(processes, tmp_path, "faults_demo", speed=0)
    out = tmp_path / "session"
    logger = start_logger(processes, port, out, "--silence-timeout", "1.0")
    assert emulator.wait(timeout=120) == 0
    # the emulator has exited and closed the TCP link: python-can's socketcand driver does not
    # notice (it reads EOF as "no data"), the logger's silence watchdog must
    _, stderr = logger.communicate(timeout=120)
    assert logger.returncode == 1
    assert "no CAN frame for" in stderr and "transport" in stderr
    truth = json.loads(truth_path.read_text())
    health = json.loads((out / HEALTH_FILE).read_text())
    assert health["frames"] == truth["frames_sent"]
    for node, counts in health["nodes"].items():
        expected = {h: truth["injected"].get(node, {}).get(t, 0) for t, h in TRUTH_TO_HEALTH.items()}
        assert {h: counts[h] for h in TRUTH_TO_HEALTH.values()} == expected, f"node {node}"
    with can.LogReader(out / RAW_LOG) as reader:
        assert sum(1 for _ in reader) == truth["frames_sent"]
    assert len(sessions.tests_from_session(out)) == 1


def _count_lines(path):
    try:
        with open(path, "rb") as f:
            return sum(1 for _ in f)
    except FileNotFoundError:
        return 0


def test_kill_9_of_the_logger_leaves_readable_files_and_loses_little(processes, tmp_path):
    emulator, port, _ = start_emulator(processes, tmp_path, "thesis_ch7", speed=1)
    out = tmp_path / "session"
    logger = start_logger(processes, port, out)
    deadline = time.monotonic() + 60
    while _count_lines(out / RAW_LOG) < 600:      # ~1.4 s of bench traffic on disk
        assert logger.poll() is None and time.monotonic() < deadline, "logger did not record"
        time.sleep(0.05)
    os.kill(logger.pid, signal.SIGKILL)
    killed_at = time.time()
    logger.wait(timeout=30)
    _stop(emulator)

    with can.LogReader(out / RAW_LOG) as reader:   # every line parses
        frames = list(reader)
    assert len(frames) >= 600
    # no hole anywhere: each node's rolling counter runs on without a gap up to the kill
    last_counter = {}
    for m in frames:
        if 0x181 <= m.arbitration_id <= 0x184:
            frame = decode(m.arbitration_id, bytes(m.data))
            assert frame.checksum_ok
            previous = last_counter.get(m.arbitration_id)
            assert previous is None or frame.counter == (previous + 1) % 16
            last_counter[m.arbitration_id] = frame.counter
    lost_s = killed_at - frames[-1].timestamp
    print(f"kill -9: {len(frames)} frames kept, last frame {lost_s * 1e3:.0f} ms before the kill")
    assert lost_s < 1.0     # flushed every 50 ms; generous for a loaded CI machine
    samples = sessions.read_samples(out / sessions.SAMPLES_FILE)
    assert len(samples[(2, "joint_angle")].t_s) > 100
    for line in (out / EVENTS_FILE).read_text().splitlines():
        json.loads(line)
    if (out / HEALTH_FILE).exists():   # rewritten atomically once a second
        assert json.loads((out / HEALTH_FILE).read_text())["running"] is True


SLCAN_SCRIPT = """
hold_s: 0.5
ramp_s: 0.1
rest_s: 0.6
tests:
  - {preload_kg: 5, loads_kg: [10]}
faults:
  - {at_s: 0.5, node: 2, kind: counter_gap, frames: 5}
  - {at_s: 0.7, node: 3, kind: bad_checksum, frames: 2}
  - {at_s: 0.9, node: 4, kind: wrong_dlc, frames: 1}
  - {at_s: 1.1, node: 1, kind: out_of_range, frames: 1}
"""


def test_cross_process_over_slcan_the_usb_adapter_protocol(processes, tmp_path):
    script = tmp_path / "slcan.yaml"
    script.write_text(SLCAN_SCRIPT)
    truth_path = tmp_path / "truth.json"
    emulator = _start(_cli("emulate", "--serve-slcan", "127.0.0.1:0", "--script", str(script),
                           "--speed", "1", "--truth", str(truth_path)),
                      stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    processes.append(emulator)
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: lines.put(emulator.stdout.readline()), daemon=True).start()
    line = lines.get(timeout=60)
    assert line.startswith("slcan server listening on"), line
    port = int(line.split()[4].rsplit(":", 1)[1])
    out = tmp_path / "session"
    logger = _start(_cli("log", "--interface", "slcan", "--channel", f"socket://127.0.0.1:{port}",
                         "--bitrate", "500000", "--out", str(out), "--quiet", "--silence-timeout", "1.0"),
                    stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    processes.append(logger)
    assert emulator.wait(timeout=120) == 0
    _, stderr = logger.communicate(timeout=120)
    # the adapter "went away": python-can's slcan driver raises, or the link falls silent
    assert logger.returncode == 1 and ("interface reported an error" in stderr or "no CAN frame" in stderr)
    truth = json.loads(truth_path.read_text())
    health = json.loads((out / HEALTH_FILE).read_text())
    assert health["frames"] == truth["frames_sent"]
    for node, counts in health["nodes"].items():
        injected = truth["injected"].get(node, {})
        for t, h in TRUTH_TO_HEALTH.items():
            if t not in ("dropouts", "babbling"):   # slcan stamps frames on arrival: timing-free faults only
                assert counts[h] == injected.get(t, 0), f"node {node} {h}"
