"""The HIL rig of the end-to-end tests: sim and controller as real processes on loopback
(ephemeral ports), a pymavlink ground station; every process is ended, also on failure."""
from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "ruvifist_hil" / "mission" / "plans"
START_S = 120.0  # a fresh machine compiles the numba kernels at the first start


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "ruvifist_hil.cli", *args]


def kill(proc: subprocess.Popen, sig=signal.SIGTERM, timeout: float = 15.0) -> None:
    if proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, sig)
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    except ProcessLookupError:
        pass


class Rig:
    """``ruvifist-hil sim`` + ``ruvifist-hil control`` + a ground-station connection."""

    def __init__(self, tmp: Path, lockstep: bool = True) -> None:
        self.tmp = tmp
        self.lockstep = lockstep
        self.procs: list[subprocess.Popen] = []
        self.gcs = None

    def start(self) -> "Rig":
        cmd = cli("sim", "--gcs", "udpin:127.0.0.1:0", "--controller", "udpin:127.0.0.1:0",
                  "--state-dir", str(self.tmp / "state"))
        if self.lockstep:
            cmd.append("--lockstep")
        self.sim = self._start(cmd, stdout=subprocess.PIPE)
        line = self._ready_line(self.sim)
        links = json.loads(line)["links"]
        self.gcs_port = next(l["address"][1] for l in links if l["role"] == "gcs")
        self.ctl_port = next(l["address"][1] for l in links if l["role"] == "controller")
        self.controller = self.start_controller()
        self.gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{self.gcs_port}", source_system=255,
                                              source_component=190)
        self.gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert self.gcs.wait_heartbeat(timeout=START_S) is not None
        return self

    def _start(self, cmd, **kw) -> subprocess.Popen:
        proc = subprocess.Popen(cmd, start_new_session=True, text=True, **kw)
        self.procs.append(proc)
        return proc

    @staticmethod
    def _ready_line(proc) -> str:
        deadline = time.monotonic() + START_S
        while time.monotonic() < deadline:
            assert proc.poll() is None, "the sim exited at start"
            if select.select([proc.stdout], [], [], 0.5)[0]:
                return proc.stdout.readline()
        raise AssertionError("the sim did not report ready")

    def start_controller(self, record: Path | None = None, *extra: str, **kw) -> subprocess.Popen:
        cmd = cli("control", "--connect", f"udpout:127.0.0.1:{self.ctl_port}", *extra)
        if record is not None:
            cmd += ["--record", str(record)]
        if not self.lockstep:
            cmd.append("--realtime")
        return self._start(cmd, **kw)

    def kill_controller(self, sig=signal.SIGKILL) -> None:
        kill(self.controller, sig)

    # ------------------------------------------------------------------ ground station
    def command(self, command: int, *params: float) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(5):
            self.gcs.mav.command_long_send(1, 1, command, attempt, *p)
            ack = self.wait("COMMAND_ACK", 2.0, lambda m: m.command == command)
            if ack is not None:
                return ack.result
        raise AssertionError(f"no COMMAND_ACK for {command}")

    def wait(self, types, timeout: float, cond=lambda m: True):
        """The next message of ``types`` meeting ``cond`` within ``timeout`` s, else None."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.gcs.recv_match(type=types, blocking=True, timeout=min(0.5, deadline - time.monotonic()))
            if m is not None and cond(m):
                return m
        return None

    def set_param(self, name: str, value: float) -> float:
        for _ in range(5):
            self.gcs.mav.param_set_send(1, 1, name.encode(), value, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            m = self.wait("PARAM_VALUE", 2.0, lambda m: m.param_id == name)
            if m is not None:
                return m.param_value
        raise AssertionError(f"no PARAM_VALUE for {name}")

    def fly(self, mission: Path) -> list:
        """Upload ``mission``, start it, arm. Returns its items."""
        from ruvifist_hil.mavlink.client import MissionClient
        from ruvifist_hil.mission.files import load_mission_with_home

        items, home = load_mission_with_home(mission)
        if home is not None:
            for name, v in (("HOME_LAT", home.lat_deg), ("HOME_LON", home.lon_deg), ("HOME_ALT", home.alt_m)):
                self.set_param(name, v)
        assert MissionClient(self.gcs).upload(items) == mavutil.mavlink.MAV_MISSION_ACCEPTED
        assert self.command(mavutil.mavlink.MAV_CMD_MISSION_START, 0, 0) == 0
        assert self.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        return items

    def close(self) -> None:
        for proc in reversed(self.procs):
            kill(proc)
        if self.gcs is not None:
            self.gcs.close()


@pytest.fixture
def rig(tmp_path):
    rigs = []

    def factory(**kw) -> Rig:
        r = Rig(tmp_path / f"rig{len(rigs)}", **kw)
        rigs.append(r)  # before start: a failed start is cleaned up too
        return r.start()

    try:
        yield factory
    finally:
        for r in rigs:
            r.close()
