"""MAVProxy (a real ground station, as a subprocess) against the sim: wp load / wp save of a
QGC WPL 110 file, param set, mode and arm. One MAVProxy session: its start-up is slow."""
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")

WPL = """QGC WPL 110
0\t1\t3\t16\t0.000000\t0.500000\t0.000000\t0.000000\t43.768000\t11.253100\t-1.000000\t1
1\t0\t3\t16\t0.000000\t0.750000\t0.000000\t0.000000\t43.768100\t11.253200\t-1.500000\t1
2\t0\t2\t178\t1.000000\t0.400000\t-1.000000\t0.000000\t0.000000\t0.000000\t0.000000\t1
3\t0\t3\t19\t5.000000\t0.000000\t0.000000\t0.000000\t43.768200\t11.253300\t-2.000000\t1
"""


class MavProxy:
    def __init__(self, port: int, workdir: Path) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [sys.executable, str(MAVPROXY), f"--master=udpout:127.0.0.1:{port}", "--nowait",
             f"--state-basedir={workdir}", "--default-modules=wp,param,mode,arm"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=workdir,
            env=env, start_new_session=True, text=True)
        self.lines: queue.Queue[str] = queue.Queue()
        self.log: list[str] = []
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def send(self, cmd: str) -> None:
        self.proc.stdin.write(cmd + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout: float = 30.0) -> str:
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                break
            self.log.append(line)
            if rx.search(line):
                return line
        raise AssertionError(f"MAVProxy did not print {pattern!r}; output:\n" + "\n".join(self.log[-40:]))

    def close(self) -> None:
        try:
            if self.proc.poll() is None:
                try:
                    self.send("exit")
                except (BrokenPipeError, OSError):
                    pass
                try:
                    self.proc.wait(2)
                except subprocess.TimeoutExpired:
                    pass
        finally:
            if self.proc.poll() is None:
                try:
                    os.killpg(self.proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                self.proc.wait(10)
            self.proc.stdout.close()
            if self.proc.stdin:
                try:
                    self.proc.stdin.close()
                except OSError:
                    pass


@pytest.fixture
def mavproxy(tmp_path):
    procs = []

    def start(port):
        p = MavProxy(port, tmp_path)
        procs.append(p)
        return p

    try:
        yield start
    finally:
        for p in procs:
            p.close()


@pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy is a test extra: pip install -e '.[test]'")
def test_mavproxy_wp_load_wp_save_param_set_mode_and_arm(sim, mavproxy, tmp_path):
    src = tmp_path / "mission.txt"
    src.write_text(WPL)
    mp = mavproxy(sim.port(0))
    mp.expect(r"Received \d+ parameters", timeout=60)
    mp.send(f"wp load {src}")
    mp.expect(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED")
    items = sim.server.autopilot.mission.items
    assert [(i.command, i.frame) for i in items] == [(16, 3), (16, 3), (178, 2), (19, 3)]
    assert items[3].z == -2.0 and items[1].param2 == 0.75
    out = tmp_path / "saved.txt"
    mp.send(f"wp save {out}")
    mp.expect(r"Saved 4 waypoints")
    saved = [line.split("\t") for line in out.read_text().splitlines()[1:]]
    assert [row[3] for row in saved] == ["16", "16", "178", "19"]
    assert [float(row[8]) for row in saved] == pytest.approx([43.768, 43.7681, 0.0, 43.7682], abs=2e-7)
    assert [float(row[10]) for row in saved] == [-1.0, -1.5, 0.0, -2.0]
    mp.send("param set WP_SPEED 0.8")
    deadline = time.monotonic() + 30
    while sim.server.autopilot.params["WP_SPEED"] != pytest.approx(0.8) and time.monotonic() < deadline:
        mp.send("param fetch WP_SPEED")
        mp.expect(r"WP_SPEED", timeout=10)
    assert sim.server.autopilot.params["WP_SPEED"] == pytest.approx(0.8)
    # MAVProxy names a submarine's modes the ArduSub way; ours are numbered to match
    mp.send("mode MANUAL")
    mp.expect(r"DO_SET_MODE: ACCEPTED")
    mp.send("arm throttle")
    mp.expect(r"COMPONENT_ARM_DISARM: ACCEPTED")
    mp.send("mode AUTO")
    mp.expect(r"Mode AUTO")
    state = sim.server.autopilot.state
    assert state.armed and state.mode.name == "AUTO"
