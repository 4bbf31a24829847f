"""SIGINT (Ctrl-C), SIGTERM (a service manager) and SIGHUP (a closed terminal) end `bench emulate`
and `bench log` the same way: outputs written as at a normal end, nothing left running, exit
status 128 + N. Each command runs as a real process in its own session; the signal goes to its
process group, as a terminal sends it."""
from __future__ import annotations

import json
import os
import pty
import re
import select
import signal
import socket
import subprocess
import threading
import time

import can
import pytest

from firmware_protocol import decode
from ruvifist_hil.bench.logger import EVENTS_FILE, HEALTH_FILE, RAW_LOG
from ruvifist_hil.bench.script import load_script

SIGNALS = [pytest.param(s, id=s.name) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)]
FRAME = re.compile(rb"< frame ([0-9A-F]+) (\d+)\.(\d+) ([0-9A-F]*) >")


class SocketcandClient:
    """A bare socketcand client (not the code under test): handshake, then every frame the
    server sends, until it closes the connection."""

    def __init__(self, port: int):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=60)
        self.data = b""
        self.closed = threading.Event()
        self._expect(b"< hi >")
        self.sock.sendall(b"< open can0 >")
        self._expect(b"< ok >")
        self.sock.sendall(b"< rawmode >")
        self._expect(b"< ok >")
        threading.Thread(target=self._read, daemon=True).start()

    def _expect(self, reply: bytes) -> None:
        while reply not in self.data:
            chunk = self.sock.recv(4096)
            assert chunk, f"server closed during the handshake, waiting for {reply!r}"
            self.data += chunk
        self.data = self.data.split(reply, 1)[1]

    def _read(self) -> None:
        try:
            while chunk := self.sock.recv(65536):
                self.data += chunk
        except OSError:
            pass
        self.closed.set()

    def frames(self) -> list[tuple[int, bytes]]:
        return [(int(fid, 16), bytes.fromhex(data.decode())) for fid, _, _, data in FRAME.findall(self.data)]

    def close(self) -> None:
        self.sock.close()


def wait_until(condition, proc, what: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert proc.poll() is None, f"{what}: the process exited with {proc.returncode}"
        assert time.monotonic() < deadline, f"{what}: not within {timeout} s"
        time.sleep(0.02)


def assert_ended_cleanly(processes, proc, signum, timeout: float = 60.0) -> None:
    assert proc.wait(timeout=timeout) == 128 + signum
    deadline = time.monotonic() + 10   # the command's own children: gone with it, at the latest now
    while processes.leftovers(proc) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert processes.leftovers(proc) == [], "processes the command started are still running"


@pytest.mark.parametrize("signum", SIGNALS)
def test_emulate_writes_the_truth_of_what_it_sent_and_closes_the_bus_on(processes, tmp_path, signum):
    truth_path = tmp_path / "truth.json"
    emulator = processes.bench("emulate", "--serve-socketcand", "127.0.0.1:0", "--script", "thesis_ch7",
                               "--speed", "1", "--truth", str(truth_path),
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    line = processes.lines(emulator.stdout).wait_for("socketcand server listening on")
    stderr = processes.lines(emulator.stderr)
    client = SocketcandClient(int(line.split()[4].rsplit(":", 1)[1]))
    try:
        stderr.wait_for("playing '")
        wait_until(lambda: len(client.frames()) >= 300, emulator, "300 frames")   # ~0.7 s into the script
        os.killpg(emulator.pid, signum)
        assert_ended_cleanly(processes, emulator, signum)
        assert client.closed.wait(30), "the emulator did not close the connection"
    finally:
        client.close()
    truth = json.loads(truth_path.read_text())
    frames = client.frames()
    assert truth["frames_sent"] == len(frames)           # what was sent so far, every frame of it
    assert 0 < truth["duration_s"] < load_script("thesis_ch7").duration_s
    assert sum(truth["frames_by_node"].values()) == len(frames)
    last = frames[-4:]                                   # each node stopped, the CANopen way
    assert sorted(fid for fid, _ in last) == [0x701, 0x702, 0x703, 0x704]
    assert all(decode(fid, data).signals["NodeState"] == 4 for fid, data in last)
    assert f"sent {len(frames)} frames" in stderr.text()




def _lines(path) -> int:
    try:
        with open(path, "rb") as f:
            return sum(1 for _ in f)
    except FileNotFoundError:
        return 0


@pytest.mark.parametrize("signum", SIGNALS)
def test_log_converts_closes_the_session_and_ends_its_threads_on(processes, tmp_path, emulator_thread, signum):
    out = tmp_path / "session"
    logger = processes.bench("log", "--interface", "socketcand", "--channel", "can0", "--host", "127.0.0.1",
                             "--port", str(emulator_thread.port), "--out", str(out), "--convert", "blf",
                             "--quiet", stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    stderr = processes.lines(logger.stderr)
    wait_until(lambda: _lines(out / RAW_LOG) >= 300, logger, "300 frames on disk")
    os.killpg(logger.pid, signum)
    assert_ended_cleanly(processes, logger, signum)

    reason = f"interrupted by {signum.name}"
    assert f"stopped: {reason};" in stderr.text()
    events = [json.loads(line) for line in (out / EVENTS_FILE).read_text().splitlines()]
    assert events[-1]["type"] == "session_end" and events[-1]["reason"] == reason
    with can.LogReader(out / RAW_LOG) as reader:
        raw = [(m.arbitration_id, bytes(m.data)) for m in reader]
    assert len(raw) >= 300 and events[-1]["frames"] == len(raw)
    with can.LogReader(out / "raw.blf") as reader:        # the conversion ran, and is complete
        assert [(m.arbitration_id, bytes(m.data)) for m in reader] == raw
    health = json.loads((out / HEALTH_FILE).read_text())
    assert health["running"] is False and health["reason"] == reason and health["frames"] == len(raw)


def test_log_whose_terminal_closed_still_closes_the_session_on_sighup(processes, tmp_path, emulator_thread):
    """What closing the terminal window does: the status line's terminal is gone (writes fail),
    then SIGHUP: the session is closed all the same and the exit status says SIGHUP."""
    master, slave = pty.openpty()
    out = tmp_path / "session"
    try:
        logger = processes.bench("log", "--interface", "socketcand", "--channel", "can0", "--host", "127.0.0.1",
                                 "--port", str(emulator_thread.port), "--out", str(out),
                                 stdout=subprocess.DEVNULL, stderr=slave)
    finally:
        os.close(slave)
    try:
        terminal = b""
        deadline = time.monotonic() + 60
        while b"n3" not in terminal:                  # a status line was written to the terminal
            assert logger.poll() is None and time.monotonic() < deadline, terminal
            if select.select([master], [], [], 0.5)[0]:
                terminal += os.read(master, 4096)
    finally:
        os.close(master)                              # the terminal goes away
    wait_until(lambda: _lines(out / RAW_LOG) >= 300, logger, "300 frames on disk")
    os.killpg(logger.pid, signal.SIGHUP)
    assert_ended_cleanly(processes, logger, signal.SIGHUP)
    events = [json.loads(line) for line in (out / EVENTS_FILE).read_text().splitlines()]
    assert events[-1]["type"] == "session_end" and events[-1]["reason"] == "interrupted by SIGHUP"
    assert json.loads((out / HEALTH_FILE).read_text())["running"] is False
