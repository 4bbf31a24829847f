"""The HIL launch sequence: ``ruvifist-hil sim`` and ``ruvifist-hil control`` as processes on
loopback (ephemeral ports), a :class:`~ruvifist_hil.mavlink.client.GroundStation` flying a plan.

One sequence for the demo, the tests' rig and the benchmarks, in :class:`HilLaunch`'s steps:
:meth:`~HilLaunch.start_sim` (lockstep unless ``realtime``; its ready line names the ports),
:meth:`~HilLaunch.connect` (a ground station on the first ``--gcs`` link, the vehicle learnt
from its HEARTBEAT), :meth:`~HilLaunch.start_controller`, and :meth:`~HilLaunch.fly`: the plan's
home as the vehicle's frame origin, mission, fence and rally uploaded, the controller awaited
(the sim reports it), MISSION_START (AUTO), arm. The retries are the ground station's one policy
(:class:`~ruvifist_hil.mavlink.client.Retry`) and the mission protocol's own.

Every child runs in a session of its own (Ctrl-C at the terminal reaches the parent, which stops
it) and also ends if the parent dies, even by SIGKILL (:func:`~ruvifist_hil.signals.die_with_parent`);
:meth:`~HilLaunch.close` ends them (SIGTERM, then SIGKILL), controllers first: they write their
record on SIGTERM.
"""
from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

from ruvifist_hil import signals
from ruvifist_hil.cpu import usable_cpus
from ruvifist_hil.mavlink.client import GroundStation
from ruvifist_hil.waiting import WaitNotice

#: the first start compiles the numba kernels (a minute on a slow machine)
START_TIMEOUT_S = 120.0
#: how long a controller may take to write its record (CSV, plots) after SIGTERM, s
CONTROLLER_STOP_S = 60.0
LOOPBACK = "udpin:127.0.0.1:0"


class LaunchError(RuntimeError):
    """A step of the launch failed; the message says which."""


def cli(*args: str) -> list[str]:
    """``ruvifist-hil ARGS`` with this interpreter."""
    return [sys.executable, "-m", "ruvifist_hil.cli", *args]


def spawn(cmd: list[str], **kw) -> subprocess.Popen:
    """A child in its own session that ends with this process (not a ``preexec_fn``: Python code
    between fork and exec can run a signal handler meant for the parent in the child, and the
    parent then misses its own SIGTERM)."""
    env = dict(kw.pop("env", None) or os.environ, **{signals.PARENT_ENV: str(os.getpid())})
    return subprocess.Popen(cmd, start_new_session=True, env=env, **kw)


def stop(proc: subprocess.Popen | None, timeout_s: float = 10.0) -> None:
    """SIGTERM the process group, then SIGKILL if it does not go."""
    if proc is None or proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout_s)
    except (ProcessLookupError, subprocess.TimeoutExpired):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()


def read_line(proc: subprocess.Popen, timeout_s: float, notice: WaitNotice) -> str:
    """The sim's first stdout line (its ready line), saying the wait while it compiles."""
    start = time.monotonic()
    while time.monotonic() - start < timeout_s:
        if proc.poll() is not None:
            raise LaunchError(f"the sim exited with code {proc.returncode} before it was ready")
        ready, _, _ = select.select([proc.stdout], [], [], 0.2)
        if ready:
            line = proc.stdout.readline()
            if line:
                return line
            proc.wait(10.0)  # end of file: the sim is exiting
            raise LaunchError(f"the sim exited with code {proc.returncode} before it was ready")
        notice.check(time.monotonic(), "waiting for the sim to start (its first start compiles the "
                                       "plant's kernels, up to a minute)")
    raise LaunchError(f"the sim did not report ready within {timeout_s:.0f} s")


class HilLaunch:
    """The sim and controller processes of one HIL run and its ground station.

    Parameters
    ----------
    state_dir : Path
        The sim's ``--state-dir``.
    realtime : bool
        Real time instead of lockstep (the sim's ``--lockstep``, the controller's ``--realtime``).
    gcs_links : int
        Loopback ground-station links to open (the first is :attr:`gcs`'s).
    gcs_urls, sim_args
        Further ``--gcs`` links (after ours) and sim options (``--tlog FILE``, ...).
    pin : bool, optional
        A core each for the sim and the controller (``--cpu``); None: in lockstep with two
        usable cores or more (see :mod:`ruvifist_hil.cpu`).
    say : callable
        What the operator should read: waits, the vehicle's warnings (``sim: ...``).
    """

    def __init__(self, state_dir: Path, realtime: bool = False, gcs_links: int = 1, gcs_urls: tuple[str, ...] = (),
                 sim_args: tuple[str, ...] = (), pin: bool | None = None,
                 say: Callable[[str], None] = lambda text: None) -> None:
        self.state_dir = Path(state_dir)
        self.realtime = realtime
        self.gcs_links = gcs_links
        self.gcs_urls = tuple(gcs_urls)
        self.sim_args = tuple(sim_args)
        cpus = usable_cpus()
        self.cpus = cpus[:2] if (pin if pin is not None else not realtime) and len(cpus) >= 2 else None
        self.say = say
        self.sim: subprocess.Popen | None = None
        self.controller: subprocess.Popen | None = None
        self.procs: list[subprocess.Popen] = []
        self.links: list[dict] = []
        self.gcs: GroundStation | None = None

    # ---------------------------------------------------------------- processes
    def start_sim(self) -> "HilLaunch":
        """Start the sim and wait for its ready line (:attr:`links`: role and address of each)."""
        cmd = cli("sim", *sum((["--gcs", LOOPBACK] for _ in range(self.gcs_links)), []),
                  *sum((["--gcs", url] for url in self.gcs_urls), []), "--controller", LOOPBACK,
                  "--state-dir", str(self.state_dir), *self.sim_args)
        if not self.realtime:
            cmd.append("--lockstep")
        if self.cpus:
            cmd += ["--cpu", str(self.cpus[0])]
        self.sim = self._spawn(cmd, stdout=subprocess.PIPE, text=True)
        line = read_line(self.sim, START_TIMEOUT_S, WaitNotice(self.say))
        try:
            self.links = json.loads(line)["links"]
            self.port("gcs"), self.port("controller")
        except (ValueError, KeyError, StopIteration, TypeError, IndexError):
            raise LaunchError(f"unexpected ready line from the sim: {line!r}") from None
        return self

    def port(self, role: str, index: int = 0) -> int:
        """The loopback port of the ``index``-th link of ``role`` ("gcs", "controller")."""
        return [link["address"][1] for link in self.links if link["role"] == role][index]

    @property
    def controller_url(self) -> str:
        """Where a controller connects to the sim."""
        return f"udpout:127.0.0.1:{self.port('controller')}"

    def start_controller(self, *args: str, record: Path | None = None, t_max_s: float | None = None,
                         command: list[str] | None = None, **popen_kw) -> subprocess.Popen:
        """``ruvifist-hil control`` on the sim's controller link (:attr:`controller`);
        ``command``: another controller program instead (it connects to :attr:`controller_url`)."""
        if command is not None:
            self.controller = self._spawn(command, **popen_kw)
            return self.controller
        cmd = cli("control", "--connect", self.controller_url, *args)
        if record is not None:
            cmd += ["--record", str(record)]
        if t_max_s is not None:
            cmd += ["--t-max", f"{t_max_s:g}"]
        if self.realtime:
            cmd.append("--realtime")
        if self.cpus:
            cmd += ["--cpu", str(self.cpus[1])]
        self.controller = self._spawn(cmd, **popen_kw)
        return self.controller

    def _spawn(self, cmd: list[str], **kw) -> subprocess.Popen:
        proc = spawn(cmd, **kw)
        self.procs.append(proc)  # before anything can fail: close() ends it
        return proc

    def check_alive(self, when: str) -> None:
        """Raise if the sim or the controller has exited (``when``: "during the mission", ...)."""
        if self.sim.poll() is not None or (self.controller is not None and self.controller.poll() is not None):
            raise LaunchError(f"the sim or the controller exited {when}")

    # ---------------------------------------------------------------- the ground station
    def connect(self, link: int = 0, target_system: int | None = None, **kw) -> GroundStation:
        """A ground station on our ``link``-th ``--gcs`` link, once the vehicle's HEARTBEAT is
        heard (:attr:`gcs` for the first)."""
        gcs = GroundStation(f"udpout:127.0.0.1:{self.port('gcs', link)}", target_system, say=self.say,
                            name="sim", **kw)
        try:
            gcs.wait_heartbeat(START_TIMEOUT_S, WaitNotice(self.say))
        except BaseException:
            gcs.close()
            raise
        if self.gcs is None:
            self.gcs = gcs
        return gcs

    def wait_for_controller(self, timeout_s: float = START_TIMEOUT_S) -> None:
        """Until the sim reports the controller (STATUSTEXT at its first actuator command).

        Not an error when that is not reported in time (a lost datagram): a lockstep sim holds
        physics until the controller answers, only the wall time then includes the wait."""
        notice = WaitNotice(self.say)
        start = time.monotonic()
        while not self.gcs.controller_seen and time.monotonic() - start < timeout_s:
            self.gcs.recv()
            self.check_alive("before the mission started")
            notice.check(time.monotonic(), "waiting for the controller to connect to the sim (it loads "
                                           "its kernels first)")
        if not self.gcs.controller_seen:
            self.say("the sim did not report the controller; starting anyway")

    def fly(self, plan) -> None:
        """Set ``plan``'s home (a :class:`~ruvifist_hil.mission.files.Plan`) as the frame origin,
        upload its mission, fence and rally points (as QGC sends them), wait for the controller,
        start the mission and arm: a lockstep sim holds physics until the controller answers a
        state with a command computed for the armed, active mission, so every run starts alike.
        Raises :class:`~ruvifist_hil.mavlink.client.GroundStationError` saying which step failed."""
        from pymavlink.dialects.v20 import common as mavlink

        gcs = self.gcs
        if plan.home is not None:  # to the degE7 (a float32 HOME_LAT PARAM_SET would move it)
            gcs.set_origin(plan.home.lat_deg, plan.home.lon_deg, plan.home.alt_m)
        gcs.upload(plan.mission)
        for kind, points, mission_type in (("geofence", plan.fence, mavlink.MAV_MISSION_TYPE_FENCE),
                                           ("rally points", plan.rally, mavlink.MAV_MISSION_TYPE_RALLY)):
            if points:
                gcs.upload(points, mission_type, what=f"{kind} upload")
                self.say(f"{kind} uploaded: {len(points)} item{'s' if len(points) != 1 else ''}")
        # the controller is a process of its own that may still be loading (numba kernels): the
        # mission's wall time starts when it answers
        self.wait_for_controller()
        gcs.start_mission()
        gcs.arm()  # (refused e.g. outside the plan's fence, in the vehicle's words)

    def close(self, controller_stop_s: float = CONTROLLER_STOP_S) -> None:
        """End every process (controllers first: SIGTERM makes them write their record), then
        close the ground station. Safe to call twice."""
        try:
            for proc in reversed(self.procs):
                if proc is not self.sim:
                    stop(proc, controller_stop_s)
        finally:  # a second Ctrl-C while a controller stops must not orphan the sim
            stop(self.sim)
            if self.gcs is not None:
                self.gcs.close()
