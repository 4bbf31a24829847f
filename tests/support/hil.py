"""The HIL rig of the end-to-end tests: sim and controller as real processes on loopback
(ephemeral ports), the project's ground station; every process is ended, also on failure."""
from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

import pytest

from ruvifist_hil.launch import START_TIMEOUT_S, HilLaunch, stop
from ruvifist_hil.mission.files import Plan, load_plan

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "ruvifist_hil" / "mission" / "plans"
START_S = START_TIMEOUT_S  # a fresh machine compiles the numba kernels at the first start
__all__ = ["kill", "Rig", "START_S", "MISSIONS", "rig"]


def kill(proc: subprocess.Popen, sig=signal.SIGTERM, timeout: float = 15.0) -> None:
    """``sig`` to the process group, SIGKILL if it has not gone after ``timeout`` s."""
    if proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, sig)
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        stop(proc, 0.0)
    except ProcessLookupError:
        pass


class Rig:
    """The demo's launch sequence (:class:`ruvifist_hil.launch.HilLaunch`): ``ruvifist-hil sim``
    + ``ruvifist-hil control`` + a ground station (:attr:`station`; :attr:`gcs` is its pymavlink
    connection), with the tests' names for its steps."""

    def __init__(self, tmp: Path, lockstep: bool = True) -> None:
        self.tmp = tmp
        self.lockstep = lockstep
        self.launch = HilLaunch(tmp / "state", realtime=not lockstep, pin=False)
        self.station = self.gcs = None

    def start(self) -> "Rig":
        self.launch.start_sim()
        self.gcs_port, self.ctl_port = self.launch.port("gcs"), self.launch.port("controller")
        self.controller = self.start_controller()
        self.station = self.launch.connect()
        self.gcs = self.station.conn
        return self

    def start_controller(self, record: Path | None = None, *extra: str, **kw) -> subprocess.Popen:
        kw.setdefault("text", True)
        return self.launch.start_controller(*extra, record=record, **kw)

    @property
    def procs(self) -> list[subprocess.Popen]:
        return self.launch.procs

    def kill_controller(self, sig=signal.SIGKILL) -> None:
        kill(self.controller, sig)

    # ------------------------------------------------------------------ ground station
    def command(self, command: int, *params: float) -> int:
        return self.station.command(command, *params)

    def wait(self, types, timeout: float, cond=None):
        """The next message of ``types`` from the vehicle meeting ``cond`` within ``timeout`` s, else None."""
        return self.station.find(types, timeout, cond)

    def set_param(self, name: str, value: float) -> float:
        return self.station.set_param(name, value)

    def fly(self, mission: Path | Plan) -> list:
        """The launch sequence's flight of a mission file or a Plan: origin, upload, the
        controller awaited, MISSION_START, arm. Returns the mission items."""
        plan = mission if isinstance(mission, Plan) else load_plan(mission)
        self.launch.fly(plan)
        return plan.mission

    def close(self) -> None:
        self.launch.close(controller_stop_s=15.0)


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
