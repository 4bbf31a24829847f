"""MAVProxy (a real ground station, as a subprocess) against the sim: wp load / wp save of a
QGC WPL 110 file, param set, mode and arm; ArduSub's modes (AUTO starts the mission, guided),
RTL, reboot, and a connect without FTP timeouts or fence alarms. One MAVProxy session per test:
its start-up is slow."""
import os
import queue
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from tests.support.mavlink import ended_at_teardown, kill_group

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")

WPL = """QGC WPL 110
0\t1\t3\t16\t0.000000\t0.500000\t0.000000\t0.000000\t43.768000\t11.253100\t-1.000000\t1
1\t0\t3\t16\t0.000000\t0.750000\t0.000000\t0.000000\t43.768100\t11.253200\t-1.500000\t1
2\t0\t2\t178\t1.000000\t0.400000\t-1.000000\t0.000000\t0.000000\t0.000000\t0.000000\t1
3\t0\t3\t19\t5.000000\t0.000000\t0.000000\t0.000000\t43.768200\t11.253300\t-2.000000\t1
"""


class MavProxy:
    def __init__(self, port: int, workdir: Path, modules: str = "wp,param,mode,arm") -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [sys.executable, str(MAVPROXY), f"--master=udpout:127.0.0.1:{port}", "--nowait",
             f"--state-basedir={workdir}", f"--default-modules={modules}"],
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

    def drain(self) -> list[str]:
        """Everything printed so far (what expect() has read, and the rest)."""
        while True:
            try:
                self.log.append(self.lines.get_nowait())
            except queue.Empty:
                return self.log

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
            kill_group(self.proc)
            self.proc.stdout.close()
            if self.proc.stdin:
                try:
                    self.proc.stdin.close()
                except OSError:
                    pass


@pytest.fixture
def mavproxy(tmp_path):
    yield from ended_at_teardown(lambda port, **kw: MavProxy(port, tmp_path, **kw), MavProxy.close)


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


def _until(condition, what: str, mp: MavProxy, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} did not happen; MAVProxy printed:\n" + "\n".join(mp.drain()[-40:]))
        time.sleep(0.02)


@pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy is a test extra: pip install -e '.[test]'")
def test_mavproxy_mode_auto_starts_the_mission_guided_rtl_and_reboot(sim, mavproxy, tmp_path):
    """The operator's console, with MAVProxy's ftp and fence modules loaded as by default: the
    parameters arrive through the FTP fallback at once, nobody says "fence breach"; ``mode AUTO``
    starts the mission; ``guided LAT LON ALT`` flies there; RTL (``long NAV_RETURN_TO_LAUNCH``,
    ArduSub has no RTL mode) goes home; ``reboot`` reboots the vehicle, the session goes on."""
    from pymavlink.dialects.v20 import common as mavlink

    from ruvifist_hil.mission.geo import DEFAULT_HOME

    src = tmp_path / "mission.txt"
    src.write_text(WPL)
    ap = sim.server.autopilot
    mp = mavproxy(sim.port(0), modules="wp,param,mode,arm,ftp,fence,misc,cmdlong")
    mp.expect(r"Received \d+ parameters", timeout=60)
    mp.send(f"wp load {src}")
    mp.expect(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED")
    mp.send("mode AUTO")  # disarmed: ArduSub starts the mission all the same (thrusters neutral)
    _until(lambda: ap.mission.mission_state == mavlink.MISSION_STATE_ACTIVE, "mission start", mp)
    assert ap.state.mode.name == "AUTO" and ap.mission.current == 0
    # a target a mission could not have (5 km away; above the water) is refused in its words
    mp.send("guided 43.813 11.2531 -2")
    mp.expect(r"DO_REPOSITION refused: waypoint \d+ m from home, farther than MIS_MAX_DIST_M = 1000 m")
    mp.expect(r"DO_REPOSITION: DENIED")
    mp.send("guided 43.7681 11.2532 3")
    mp.expect(r"DO_REPOSITION refused: waypoint 3.00 m above the water surface")
    assert ap.state.mode.name == "AUTO" and ap.modes.target is None  # mode and mission kept
    mp.send("guided 43.7681 11.2532 -2")  # DO_REPOSITION with CHANGE_MODE (MAVProxy's default)
    _until(lambda: ap.state.mode.name == "GUIDED" and ap.modes.target is not None
           and abs(ap.modes.target[2] - 2.0) < 1e-6, "guided", mp)
    n, e, _ = DEFAULT_HOME.to_ned(43.7681, 11.2532, 0.0)
    assert ap.modes.target[:2] == pytest.approx((n, e), abs=0.02)  # (MAVProxy sends degE7)
    assert ap.mission.mission_state == mavlink.MISSION_STATE_PAUSED
    mp.send("long NAV_RETURN_TO_LAUNCH")
    _until(lambda: ap.modes.target is not None and ap.modes.target[:2] == pytest.approx((0.0, 0.0), abs=1e-6),
           "RTL", mp)
    mp.send("reboot")
    mp.expect(r"Rebooted")
    # every time_boot_ms is the simulated time since boot (POSITION_TARGET_LOCAL_NED too): once
    # MAVProxy has shown an ATTITUDE sent after the reboot, it would have said "Time has wrapped"
    rebooted_ms = int(sim.server.plant.t * 1000)
    _until(lambda: _attitude_ms(mp) > rebooted_ms, "an ATTITUDE after the reboot", mp)
    assert ap.state.mode.name == "POSHOLD" and ap.mission.mission_state == mavlink.MISSION_STATE_NOT_STARTED
    assert len(ap.mission.items) == 4
    mp.send("mode AUTO")  # the same session after the reboot
    _until(lambda: ap.mission.mission_state == mavlink.MISSION_STATE_ACTIVE, "mission start after reboot", mp)
    out = "\n".join(mp.drain())
    assert "timed out" not in out and "fence breach" not in out and "Time has wrapped" not in out, out


def _attitude_ms(mp: MavProxy) -> int:
    """time_boot_ms of the last ATTITUDE MAVProxy has processed (its ``status ATTITUDE``)."""
    mp.send("status ATTITUDE")
    line = mp.expect(r"ATTITUDE \{time_boot_ms : \d+", timeout=10)
    return int(re.search(r"time_boot_ms : (\d+)", line).group(1))
