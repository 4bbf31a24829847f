"""Emulator and logger as separate processes over TCP, python-can's socketcand driver in the
logger (as against a socketcand server next to a real rig); how a session ends; kill -9."""
from __future__ import annotations

import fcntl
import json
import os
import pty
import signal
import struct
import subprocess
import termios
import threading
import time

import can
import pytest

from firmware_protocol import decode, encode
from ruvifist_hil.bench import sessions
from ruvifist_hil.bench.logger import EVENTS_FILE, HEALTH_FILE, RAW_LOG
from ruvifist_hil.bench.socketcand_server import SocketcandServer

TRUTH_TO_HEALTH = {"dropouts": "timeouts", "counter_gaps": "counter_gaps", "missing_frames": "missing_frames",
                   "bad_checksum": "checksum_failures", "out_of_range": "out_of_range",
                   "wrong_dlc": "wrong_dlc", "babbling": "babbling_episodes"}
EMULATOR_END = "the bench emulator ended its script"


def start_emulator(processes, tmp_path, script, speed, serve="--serve-socketcand"):
    truth = tmp_path / "truth.json"
    proc = processes.bench("emulate", serve, "127.0.0.1:0", "--script", str(script),
                           "--speed", str(speed), "--truth", str(truth),
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    line = processes.lines(proc.stdout).wait_for("server listening on", timeout=60)
    port = int(line.split()[4].rsplit(":", 1)[1])
    return proc, port, truth


def start_logger(processes, port, out, *extra, quiet=True, **kwargs):
    kwargs.setdefault("stdout", subprocess.DEVNULL)
    kwargs.setdefault("stderr", subprocess.PIPE)
    return processes.bench("log", "--interface", "socketcand", "--channel", "can0", "--host", "127.0.0.1",
                           "--port", str(port), "--out", str(out), *(["--quiet"] if quiet else []), *extra,
                           **kwargs)


def session_end(out):
    """The logger's end-of-session record (the last line of events.jsonl)."""
    last = json.loads((out / EVENTS_FILE).read_text().splitlines()[-1])
    assert last["type"] == "session_end", last
    return last


def test_cross_process_session_counts_every_fault_and_ends_cleanly_with_the_script(processes, tmp_path):
    emulator, port, truth_path = start_emulator(processes, tmp_path, "faults_demo", speed=0)
    out = tmp_path / "session"
    logger = start_logger(processes, port, out, "--silence-timeout", "1.0")
    assert emulator.wait(timeout=120) == 0
    # the emulator ends its script with a STOPPED heartbeat from every node: a normal end
    _, stderr = logger.communicate(timeout=120)
    assert logger.returncode == 0, stderr
    assert f"stopped: {EMULATOR_END}" in stderr and "adapter unplugged" not in stderr
    assert session_end(out)["reason"].startswith(EMULATOR_END)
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


def wait_for_frames(path, n, *procs, timeout=60):
    """Until the raw log holds ``n`` frames (the logger is recording), while ``procs`` run."""
    deadline = time.monotonic() + timeout
    while _count_lines(path) < n:
        assert all(p.poll() is None for p in procs) and time.monotonic() < deadline, "logger did not record"
        time.sleep(0.05)


def test_kill_9_of_the_logger_leaves_readable_files_and_loses_little(processes, tmp_path):
    emulator, port, _ = start_emulator(processes, tmp_path, "thesis_ch7", speed=1)
    out = tmp_path / "session"
    logger = start_logger(processes, port, out)
    wait_for_frames(out / RAW_LOG, 600, logger)      # ~1.4 s of bench traffic on disk
    os.kill(logger.pid, signal.SIGKILL)
    killed_at = time.time()
    logger.wait(timeout=30)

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


def start_slcan_logger(processes, port, out):
    return processes.bench("log", "--interface", "slcan", "--channel", f"socket://127.0.0.1:{port}",
                           "--bitrate", "500000", "--out", str(out), "--quiet", "--silence-timeout", "1.0",
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def test_cross_process_over_slcan_the_usb_adapter_protocol(processes, tmp_path):
    script = tmp_path / "slcan.yaml"
    script.write_text(SLCAN_SCRIPT)
    emulator, port, truth_path = start_emulator(processes, tmp_path, script, speed=1, serve="--serve-slcan")
    out = tmp_path / "session"
    logger = start_slcan_logger(processes, port, out)
    assert emulator.wait(timeout=120) == 0
    _, stderr = logger.communicate(timeout=120)
    # the STOPPED heartbeats arrive before the "adapter" goes away: a normal end
    assert logger.returncode == 0 and f"stopped: {EMULATOR_END}" in stderr, stderr
    truth = json.loads(truth_path.read_text())
    health = json.loads((out / HEALTH_FILE).read_text())
    assert health["frames"] == truth["frames_sent"]
    for node, counts in health["nodes"].items():
        injected = truth["injected"].get(node, {})
        for t, h in TRUTH_TO_HEALTH.items():
            if t not in ("dropouts", "babbling"):   # slcan stamps frames on arrival: timing-free faults only
                assert counts[h] == injected.get(t, 0), f"node {node} {h}"


def test_an_slcan_adapter_that_goes_away_mid_session_is_a_failure(processes, tmp_path):
    """kill -9 of the emulator: the serial "adapter" vanishes without the nodes stopping first."""
    emulator, port, _ = start_emulator(processes, tmp_path, "thesis_ch7", speed=1, serve="--serve-slcan")
    out = tmp_path / "session"
    logger = start_slcan_logger(processes, port, out)
    wait_for_frames(out / RAW_LOG, 300, logger, emulator)
    os.killpg(emulator.pid, signal.SIGKILL)
    _, stderr = logger.communicate(timeout=120)
    assert logger.returncode == 1, stderr
    assert "ruvifist-hil bench log: " in stderr
    assert "interface reported an error" in stderr or "no CAN frame" in stderr
    assert not session_end(out)["reason"].startswith(EMULATOR_END)


def _heartbeat(node, t):
    return can.Message(arbitration_id=0x700 + node, is_extended_id=False, timestamp=t, data=encode(
        f"Heartbeat_{node}", {"NodeState": 5, "FaultBits": 0, "FirmwareMajor": 1, "FirmwareMinor": 2, "Uptime": t}))


@pytest.mark.parametrize("server_then, code, reason", [
    ("closes", 0, "socketcand server closed the connection"),
    ("falls silent", 1, "no CAN frame for"),   # the connection stays open: as an unplugged adapter
])
def test_a_socketcand_server_that_closes_ends_the_session_one_that_falls_silent_fails_it(
        processes, tmp_path, server_then, code, reason):
    out = tmp_path / "session"
    with SocketcandServer("127.0.0.1", 0, "can0") as server:
        logger = start_logger(processes, server.port, out, "--silence-timeout", "1.0")
        assert server.wait_for_clients(1, timeout_s=60)
        for i in range(40):
            server.send(_heartbeat(1 + i % 4, 100.0 + 0.01 * i))
        if server_then == "closes":
            server.shutdown()
        _, stderr = logger.communicate(timeout=120)
    assert logger.returncode == code, stderr
    assert reason in stderr and reason in session_end(out)["reason"]
    assert json.loads((out / HEALTH_FILE).read_text())["frames"] == 40
    if code:
        assert "ruvifist-hil bench log: " in stderr and "adapter unplugged" in stderr




def test_duration_reached_is_a_normal_end_and_the_status_fits_an_80_column_terminal(processes, tmp_path,
                                                                                    emulator_thread):
    """The logger's stderr is an 80-column pseudo-terminal (no COLUMNS): the live view must
    not wrap; --duration ends the session with exit 0."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    out = tmp_path / "session"
    try:
        logger = start_logger(processes, emulator_thread.port, out, "--duration", "3.5", quiet=False,
                              stderr=slave, env=env)
    finally:
        os.close(slave)
    chunks = []

    def read_terminal():
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:   # EIO: the logger closed the terminal
                return
            if not data:
                return
            chunks.append(data)

    reader = threading.Thread(target=read_terminal, daemon=True)
    reader.start()
    try:
        assert logger.wait(timeout=120) == 0
        reader.join(timeout=30)
    finally:
        os.close(master)
    lines = b"".join(chunks).decode().replace("\r\n", "\n").split("\n")
    status = [line for line in lines if "n3" in line]
    assert len(status) >= 2, lines
    view = [line for line in lines if not line.startswith("stopped: ")]   # the end line is a path
    assert all(len(line) < 80 for line in view), [line for line in view if len(line) >= 80]
    assert any(line.startswith("n2 ") and "deg" in line for line in lines), lines   # readings arrived
    # the live view, redrawn in place: per node its rate and reading, Fd and tension in kg
    assert "\x1b[7F\x1b[J" in b"".join(chunks).decode()
    assert any(line.startswith("n4   tension") and " kg " in line for line in lines), lines
    assert any("frames/s" in line for line in lines) and any(line.startswith("step: ") for line in lines)
    assert any(line.startswith("stopped: --duration reached") for line in lines), lines
    assert session_end(out)["reason"].startswith("--duration reached")
