"""The full HIL demo: sim and controller as separate processes, a ground station driving them.

:func:`run_demo` starts ``ruvifist-hil sim`` (lockstep unless ``realtime``) and
``ruvifist-hil control`` on loopback (ephemeral ports), then acts as a ground station over UDP
(HEARTBEAT at 1 Hz, as QGC and MAVProxy do): uploads the mission with the mission protocol,
starts it, arms, shows progress (waypoint, cross-track error, depth), waits for the last
MISSION_ITEM_REACHED or the end of its time budget (simulated time, ``t_max_s``), disarms and
shuts both processes down - also on Ctrl-C, SIGTERM, SIGHUP or an error, and if the demo itself
is killed (the children get SIGTERM from the kernel): no orphan process. The sim records the
``.tlog``; the controller writes the CSV, the plots and ``metrics.json`` of what it flew.
"""
from __future__ import annotations

import json
import math
import os
import select
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink import mavutil

from ruvifist_hil import signals
from ruvifist_hil.mission import budget as mission_budget
from ruvifist_hil.cpu import usable_cpus
from ruvifist_hil.control.guidance.path import path_from_mission
from ruvifist_hil.mavlink.client import MissionClient
from ruvifist_hil.mission.files import load_plan
from ruvifist_hil.waiting import WaitNotice

START_TIMEOUT_S = 120.0  # first start compiles the numba kernels (a minute on a slow machine)
ACK_TIMEOUT_S = 5.0
HEARTBEAT_S = 1.0  # a ground station's HEARTBEAT period (MAVLink heartbeat microservice)
#: The simulated clock has not moved for this long (wall s) during the mission: something is wrong.
STALL_S = 30.0
#: How long the controller may take to write its record (CSV, plots) after SIGTERM, s.
CONTROLLER_STOP_S = 60.0
#: The controller's own --t-max is the demo's plus this: the demo ends the run, with its reason.
CONTROLLER_SLACK_S = 60.0


class DemoError(RuntimeError):
    """The demo could not run; the message says which step failed (exit 1)."""


class DemoInputError(DemoError):
    """The mission cannot be flown as given (exit 2, like every command's bad input)."""


@dataclass
class DemoResult:
    completed: bool
    reached: list[int] = field(default_factory=list)
    metrics: dict = field(default_factory=dict)
    out_dir: Path | None = None
    reason: str = ""  # why the mission ended, in words


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "ruvifist_hil.cli", *args]


def _spawn(cmd: list[str], **kw) -> subprocess.Popen:
    """A child in its own session (Ctrl-C at the terminal reaches the demo, which stops it) that
    also ends if the demo dies, even by SIGKILL (:func:`~ruvifist_hil.signals.die_with_parent`;
    not a ``preexec_fn``: Python code between fork and exec can run a signal handler meant for
    the demo in the child, and the demo then misses its own SIGTERM)."""
    env = dict(os.environ, **{signals.PARENT_ENV: str(os.getpid())})
    return subprocess.Popen(cmd, start_new_session=True, env=env, **kw)


def _read_line(proc: subprocess.Popen, timeout_s: float, notice: WaitNotice) -> str:
    start = time.monotonic()
    while time.monotonic() - start < timeout_s:
        if proc.poll() is not None:
            raise DemoError(f"the sim exited with code {proc.returncode} before it was ready")
        ready, _, _ = select.select([proc.stdout], [], [], 0.2)
        if ready:
            line = proc.stdout.readline()
            if line:
                return line
            proc.wait(10.0)  # end of file: the sim is exiting
            raise DemoError(f"the sim exited with code {proc.returncode} before it was ready")
        notice.check(time.monotonic(), "waiting for the sim to start (its first start compiles the "
                                       "plant's kernels, up to a minute)")
    raise DemoError(f"the sim did not report ready within {timeout_s:.0f} s")


def _stop(proc: subprocess.Popen | None, timeout_s: float = 10.0) -> None:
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


class GroundStation:
    """The demo's ground-station side of a pymavlink connection: a HEARTBEAT every second
    whatever it is waiting for (the vehicle keeps sending telemetry only to peers it hears),
    the sim's STATUSTEXT warnings passed on, the last position and controller report kept."""

    def __init__(self, url: str, say) -> None:
        os.environ["MAVLINK20"] = "1"  # MAVLink 2 from the first frame: one sequence in the .tlog
        self.conn = mavutil.mavlink_connection(url, source_system=255, source_component=190, dialect="common")
        self.url = url
        self.say = say
        self.controller_seen = False
        self.position: tuple[float, float, float] | None = None
        self.t_sim = 0.0
        self.last_warning = ""  # the vehicle's words when it refuses something
        self._chunks: dict[int, str] = {}  # STATUSTEXT id -> the chunks so far
        self._next_beat = 0.0
        self.conn.message_hooks.append(self._hook)  # whichever recv_match reads the message
        self.beat()

    def beat(self) -> None:
        now = time.monotonic()
        if now >= self._next_beat:
            self._next_beat = now + HEARTBEAT_S
            self.conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                                         0, 0, mavutil.mavlink.MAV_STATE_ACTIVE)

    def _hook(self, _, m) -> None:
        self.beat()
        kind = m.get_type()
        if kind == "LOCAL_POSITION_NED":
            self.position, self.t_sim = (m.x, m.y, m.z), m.time_boot_ms / 1000.0
        elif kind == "STATUSTEXT":
            head = self._chunks.get(m.id, "") + m.text if getattr(m, "id", 0) else m.text
            if head.startswith("Controller ") and " connected" in head:  # (the first chunk says it)
                self.controller_seen = True
            text = self._whole_text(m)
            if text is None:
                return  # more chunks to come
            if not text.startswith("Controller ") and m.severity <= mavutil.mavlink.MAV_SEVERITY_WARNING:
                self.last_warning = text
                self.say(f"sim: {text}")

    def _whole_text(self, m) -> str | None:
        """A STATUSTEXT's whole text: MAVLink 2 splits a long one into 50-character chunks of one
        ``id`` (``chunk_seq`` 0, 1, ...); the last is shorter than 50. None until it is complete."""
        if not getattr(m, "id", 0):
            return m.text
        text = self._chunks.pop(m.id, "") + m.text
        if len(m.text) >= 50:
            self._chunks[m.id] = text
            return None
        return text

    def refused(self, what: str, result: int, enum: str) -> "DemoError":
        """The error for a refusal: the result's name and what the vehicle said."""
        entry = mavutil.mavlink.enums[enum].get(result)
        name = entry.name if entry is not None else str(result)
        words = f": {self.last_warning}" if self.last_warning else ""
        return DemoError(f"{what} refused by the vehicle ({name}){words}")

    def recv(self, types=None, timeout_s: float = 0.5):
        self.beat()
        return self.conn.recv_match(type=types, blocking=True, timeout=min(timeout_s, HEARTBEAT_S))

    def wait_heartbeat(self, timeout_s: float, notice: WaitNotice):
        start = time.monotonic()
        while time.monotonic() - start < timeout_s:
            m = self.recv("HEARTBEAT")
            if m is not None and m.get_srcSystem() == 1:
                return m
            notice.check(time.monotonic(), f"waiting for the sim's HEARTBEAT on {self.url}")
        return None

    def command(self, command: int, *params: float) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(3):
            self.conn.mav.command_long_send(1, 1, command, attempt, *p)
            deadline = time.monotonic() + ACK_TIMEOUT_S / 3
            while time.monotonic() < deadline:
                ack = self.recv("COMMAND_ACK", 0.2)
                if ack is not None and ack.command == command:
                    return ack.result
        raise DemoError(f"no COMMAND_ACK for command {command}")

    def close(self) -> None:
        self.conn.close()


def _wait_for_controller(gcs: GroundStation, sim_proc, ctl_proc, notice: WaitNotice) -> None:
    """Until the sim reports the controller (STATUSTEXT at its first actuator command).

    Not an error when that is not reported within START_TIMEOUT_S (a lost datagram): a lockstep
    sim holds physics until the controller answers, only the wall time then includes the wait."""
    start = time.monotonic()
    while not gcs.controller_seen and time.monotonic() - start < START_TIMEOUT_S:
        gcs.recv()
        if ctl_proc.poll() is not None or sim_proc.poll() is not None:
            raise DemoError("the sim or the controller exited before the mission started")
        notice.check(time.monotonic(), "waiting for the controller to connect to the sim (it loads "
                                       "its kernels first)")
    if not gcs.controller_seen:
        gcs.say("the sim did not report the controller; starting anyway")


def _cross_track(path, seq: int, n: float, e: float) -> float:
    """Distance from the leg towards item ``seq`` (ground-station view, from telemetry)."""
    k = min(max(path.index_of_seq(seq), 1), len(path) - 1) if len(path) > 1 else 0
    if k == 0:
        return math.hypot(n - path.ned[0, 0], e - path.ned[0, 1])
    (n0, e0), (n1, e1) = path.ned[k - 1, :2], path.ned[k, :2]
    length = math.hypot(n1 - n0, e1 - e0)
    if length < 1e-9:
        return math.hypot(n - n1, e - e1)
    return abs((n - n0) * (e1 - e0) - (e - e0) * (n1 - n0)) / length


def _say(text: str) -> None:
    print(f"\n{text}" if sys.stdout.isatty() else text, file=sys.stderr, flush=True)


def run_demo(mission: Path, out_dir: Path, realtime: bool = False, gcs_urls: tuple[str, ...] = (),
             t_max_s: float | None = None, progress=None, say=_say,
             extra_sim_args: tuple[str, ...] = ()) -> DemoResult:
    """Run the HIL demo; see the module docstring. ``progress(text)`` receives the live line,
    ``say(text)`` what the operator should read (waits, warnings, the budget). ``t_max_s``:
    simulated time budget from the mission start (default :mod:`~.mission_budget`'s)."""
    plan = load_plan(mission)
    items, home = plan.mission, plan.home
    try:
        path = path_from_mission(items, home) if home is not None else path_from_mission(items)
    except ValueError as exc:  # MissionItemError included
        raise DemoInputError(f"{mission}: {exc}") from None
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    state_dir = out_dir / "sim_state"
    for f in ("mission.json", "params.json"):
        (state_dir / f).unlink(missing_ok=True)
    sim_cmd = _cli("sim", "--gcs", "udpin:127.0.0.1:0", "--controller", "udpin:127.0.0.1:0",
                   "--state-dir", str(state_dir), "--tlog", str(out_dir / "demo.tlog"), *extra_sim_args)
    for url in gcs_urls:
        sim_cmd += ["--gcs", url]
    if not realtime:
        sim_cmd.append("--lockstep")
    cpus = usable_cpus()
    pin = not realtime and len(cpus) >= 2  # lockstep: a core each (see ruvifist_hil.cpu)
    if pin:
        sim_cmd += ["--cpu", str(cpus[0])]
    notice = WaitNotice(say)
    sim_proc = ctl_proc = gcs = None
    reason, wall, reached, complete = "", 0.0, [], False
    budget, wall0, t0 = t_max_s, None, None
    try:
        sim_proc = _spawn(sim_cmd, stdout=subprocess.PIPE, text=True)
        line = _read_line(sim_proc, START_TIMEOUT_S, notice)
        try:
            links = json.loads(line)["links"]
            # the first link of each role is the demo's own (extra --gcs links follow it)
            ports = {role: next(l["address"][1] for l in links if l["role"] == role)
                     for role in ("gcs", "controller")}
        except (ValueError, KeyError, StopIteration, TypeError):
            raise DemoError(f"unexpected ready line from the sim: {line!r}") from None
        gcs = GroundStation(f"udpout:127.0.0.1:{ports['gcs']}", say)
        if gcs.wait_heartbeat(START_TIMEOUT_S, WaitNotice(say)) is None:
            raise DemoError("no HEARTBEAT from the sim")
        start = gcs.position if gcs.position is not None else (0.0, 0.0, 0.0)
        budget = mission_budget.default_t_max(path, start) if t_max_s is None else float(t_max_s)
        if t_max_s is None and (note := mission_budget.capped_note(path, start, budget)):
            say(f"warning: {note}")
        ctl_cmd = _cli("control", "--connect", f"udpout:127.0.0.1:{ports['controller']}",
                       "--record", str(out_dir), "--t-max", f"{budget + CONTROLLER_SLACK_S:g}")
        if realtime:
            ctl_cmd.append("--realtime")
        if pin:
            ctl_cmd += ["--cpu", str(cpus[1])]
        ctl_proc = _spawn(ctl_cmd)
        if home is not None:  # the plan's home becomes the vehicle's frame origin, to the degE7
            # (SET_GPS_GLOBAL_ORIGIN: a float32 HOME_LAT PARAM_SET would move it by up to 0.2 m)
            origin = (round(home.lat_deg * 1e7), round(home.lon_deg * 1e7), round(home.alt_m * 1000))
            for _ in range(3):
                gcs.conn.mav.set_gps_global_origin_send(1, *origin, 0)
                gcs.conn.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                               mavutil.mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 0, 0, 0, 0, 0, 0)
                m = gcs.conn.recv_match(type="GPS_GLOBAL_ORIGIN", blocking=True, timeout=ACK_TIMEOUT_S,
                                        condition=f"GPS_GLOBAL_ORIGIN.latitude=={origin[0]}")
                if m is not None and (m.latitude, m.longitude, m.altitude) == origin:
                    break
            else:
                raise DemoError("the sim did not take the plan's home as its frame origin (SET_GPS_GLOBAL_ORIGIN)")
        client = MissionClient(gcs.conn)
        result = client.upload(items)
        if result != mavutil.mavlink.MAV_MISSION_ACCEPTED:
            raise gcs.refused("mission upload", result, "MAV_MISSION_RESULT")
        for kind, points, mission_type in (("geofence", plan.fence, mavutil.mavlink.MAV_MISSION_TYPE_FENCE),
                                           ("rally points", plan.rally, mavutil.mavlink.MAV_MISSION_TYPE_RALLY)):
            if points:  # the plan's fence and rally points go up too, as QGC sends them
                result = client.upload(points, mission_type)
                if result != mavutil.mavlink.MAV_MISSION_ACCEPTED:
                    raise gcs.refused(f"{kind} upload", result, "MAV_MISSION_RESULT")
                say(f"{kind} uploaded: {len(points)} item{'s' if len(points) != 1 else ''}")
        # The controller is a process of its own that may still be loading (numba kernels): wait
        # for the sim to report it, so the wall time measured below is the mission's.
        _wait_for_controller(gcs, sim_proc, ctl_proc, WaitNotice(say))
        # Start, then arm: a lockstep sim holds physics until the controller answers a state
        # with a command computed for the armed, active mission, so every run starts alike.
        if (result := gcs.command(mavutil.mavlink.MAV_CMD_MISSION_START, 0, 0)) != mavutil.mavlink.MAV_RESULT_ACCEPTED:
            raise gcs.refused("MISSION_START", result, "MAV_RESULT")
        if (result := gcs.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)) != mavutil.mavlink.MAV_RESULT_ACCEPTED:
            raise gcs.refused("arming", result, "MAV_RESULT")  # e.g. outside the plan's fence
        wall0 = time.monotonic()
        t0, moved_at, t_seen = gcs.t_sim, wall0, gcs.t_sim
        last_seq = int(path.seq[-1])  # the last item to fly to (trailing DO_* items are not 'reached')
        seq = 0
        while True:
            m = gcs.recv(["MISSION_ITEM_REACHED", "MISSION_CURRENT", "LOCAL_POSITION_NED"])
            if ctl_proc.poll() is not None or sim_proc.poll() is not None:
                raise DemoError("the sim or the controller exited during the mission")
            now = time.monotonic()
            if gcs.t_sim != t_seen:
                t_seen, moved_at = gcs.t_sim, now
            elif now - moved_at > STALL_S:
                raise DemoError(f"the simulated clock has not moved for {STALL_S:.0f} s (at t = {t_seen:.1f} s): "
                                "see the sim's messages above")
            if gcs.t_sim - t0 > budget:
                k = path.index_of_seq(seq)
                reason = mission_budget.out_of_time(path, budget, k, gcs.position or start)
                break
            if m is None:
                continue
            kind = m.get_type()
            if kind == "MISSION_ITEM_REACHED":
                if m.seq not in reached:
                    reached.append(m.seq)
                if m.seq == last_seq:
                    complete = True
                    break
            elif kind == "MISSION_CURRENT":
                seq = m.seq
                if m.mission_state == mavutil.mavlink.MISSION_STATE_COMPLETE and reached:
                    complete = True  # (also if the last MISSION_ITEM_REACHED datagram was lost)
                    break
            elif kind == "LOCAL_POSITION_NED" and progress is not None:
                k = min(path.index_of_seq(seq), len(path) - 1)
                xte = _cross_track(path, seq, m.x, m.y)
                progress(f"t {gcs.t_sim - t0:7.1f} s  waypoint {k + 1:3d} of {len(path)}  "
                         f"cross-track {xte:5.2f} m  depth {m.z:5.2f} m")
        wall = time.monotonic() - wall0
        try:
            gcs.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        except DemoError:  # the flight is over either way: say it, keep the result
            say("warning: the sim did not acknowledge the disarm")
        if complete:
            reason = f"all {len(path)} waypoints reached"
    except KeyboardInterrupt:  # Ctrl-C, SIGTERM, SIGHUP: the metrics still say what was flown
        if wall0 is not None:
            wall = time.monotonic() - wall0
            reason = f"interrupted after {gcs.t_sim - t0:.1f} s simulated"
            _stop_and_close(ctl_proc, sim_proc, gcs)
            _write_metrics(out_dir, complete, realtime, budget, reason, reached, wall)
        raise
    finally:
        _stop_and_close(ctl_proc, sim_proc, gcs)
    metrics = _write_metrics(out_dir, complete, realtime, budget, reason, reached, wall)
    return DemoResult(metrics["completed"], reached, metrics, out_dir, reason)


def _stop_and_close(ctl_proc, sim_proc, gcs) -> None:
    try:
        _stop(ctl_proc, CONTROLLER_STOP_S)  # SIGTERM: the controller writes its record
    finally:  # a second Ctrl-C while the controller stops must not orphan the sim
        _stop(sim_proc)
        if gcs is not None:
            gcs.close()


def _write_metrics(out_dir: Path, complete: bool, realtime: bool, budget, reason: str, reached, wall: float) -> dict:
    """The controller's metrics.json of what it flew, completed with what the demo saw."""
    metrics_path = out_dir / "metrics.json"
    metrics = json.loads(metrics_path.read_text()) if metrics_path.exists() else {}
    metrics.update({"completed": complete and metrics.get("completed", False),
                    "mode": "realtime" if realtime else "lockstep", "t_max_s": budget,
                    "stop_reason": reason, "waypoints_reported": reached, "hil_wall_s": wall})
    if "steps" in metrics:
        metrics["steps_per_s"] = metrics["steps"] / wall if wall > 0 else math.inf
    metrics_path.write_text(json.dumps(metrics, indent=2))
    return metrics
