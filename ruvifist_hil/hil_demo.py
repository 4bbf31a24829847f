"""The full HIL demo: sim and controller as separate processes, a ground station driving them.

:func:`run_demo` starts ``ruvifist-hil sim`` (lockstep unless ``realtime``) and
``ruvifist-hil control`` on loopback (ephemeral ports), then acts as a ground station over UDP:
uploads the mission with the mission protocol, starts it, arms, shows progress (waypoint,
cross-track error, depth), waits for the last MISSION_ITEM_REACHED, disarms and shuts both
processes down (also on Ctrl-C or an error: no orphan process). The sim records the ``.tlog``;
the controller writes the CSV, the plots and ``metrics.json`` of what it flew.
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

from .guidance.path import path_from_mission
from .mavlink.client import MissionClient
from .cpu import usable_cpus
from .mission_files import load_mission_with_home

START_TIMEOUT_S = 60.0  # first start compiles the numba kernels
ACK_TIMEOUT_S = 5.0


class DemoError(RuntimeError):
    """The demo could not run; the message says which step failed."""


@dataclass
class DemoResult:
    completed: bool
    reached: list[int] = field(default_factory=list)
    metrics: dict = field(default_factory=dict)
    out_dir: Path | None = None


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "ruvifist_hil.cli", *args]


def _read_line(proc: subprocess.Popen, timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise DemoError(f"the sim exited with code {proc.returncode} before it was ready")
        ready, _, _ = select.select([proc.stdout], [], [], 0.2)
        if ready:
            return proc.stdout.readline()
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


def _watch_for_controller(gcs) -> list:
    """A list that gets an entry when the sim's STATUSTEXT "Controller ... connected" (sent at
    the controller's first actuator command) arrives, whichever recv_match reads it."""
    seen: list = []

    def hook(_, m) -> None:
        if m.get_type() == "STATUSTEXT" and m.text.startswith("Controller ") and " connected" in m.text:
            seen.append(m.text)

    gcs.message_hooks.append(hook)
    return seen


def _wait_for_controller(gcs, seen: list, sim_proc, ctl_proc, progress) -> None:
    """Until the controller is connected (see _watch_for_controller).

    Not an error when that is not reported within START_TIMEOUT_S (a lost datagram): a lockstep
    sim holds physics until the controller answers, only the wall time then includes the wait."""
    deadline = time.monotonic() + START_TIMEOUT_S
    while not seen and time.monotonic() < deadline:
        gcs.recv_match(blocking=True, timeout=0.5)
        if ctl_proc.poll() is not None or sim_proc.poll() is not None:
            raise DemoError("the sim or the controller exited before the mission started")
    if not seen and progress is not None:
        progress("the sim did not report the controller; starting anyway")


def _command(gcs, command: int, *params: float) -> int:
    p = list(params) + [0.0] * (7 - len(params))
    for attempt in range(3):
        gcs.mav.command_long_send(1, 1, command, attempt, *p)
        deadline = time.monotonic() + ACK_TIMEOUT_S / 3
        while time.monotonic() < deadline:
            ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
            if ack is not None and ack.command == command:
                return ack.result
    raise DemoError(f"no COMMAND_ACK for command {command}")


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


def run_demo(mission: Path, out_dir: Path, realtime: bool = False, gcs_urls: tuple[str, ...] = (),
             timeout_s: float | None = None, progress=None, extra_sim_args: tuple[str, ...] = ()) -> DemoResult:
    """Run the HIL demo; see the module docstring. ``progress(text)`` receives the live line."""
    items, home = load_mission_with_home(mission)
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
    sim_proc = ctl_proc = gcs = None
    try:
        sim_proc = subprocess.Popen(sim_cmd, stdout=subprocess.PIPE, text=True, start_new_session=True)
        line = _read_line(sim_proc, START_TIMEOUT_S)
        try:
            links = json.loads(line)["links"]
            # the first link of each role is the demo's own (extra --gcs links follow it)
            ports = {role: next(l["address"][1] for l in links if l["role"] == role)
                     for role in ("gcs", "controller")}
        except (ValueError, KeyError, StopIteration, TypeError):
            raise DemoError(f"unexpected ready line from the sim: {line!r}") from None
        ctl_cmd = _cli("control", "--connect", f"udpout:127.0.0.1:{ports['controller']}",
                       "--record", str(out_dir))
        if realtime:
            ctl_cmd.append("--realtime")
        if pin:
            ctl_cmd += ["--cpu", str(cpus[1])]
        ctl_proc = subprocess.Popen(ctl_cmd, start_new_session=True)
        gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{ports['gcs']}", source_system=255,
                                         source_component=190, dialect="common")
        controller_seen = _watch_for_controller(gcs)
        gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        if gcs.wait_heartbeat(timeout=START_TIMEOUT_S) is None:
            raise DemoError("no HEARTBEAT from the sim")
        if home is not None:  # the plan's home becomes the vehicle's home
            for name, value in (("HOME_LAT", home.lat_deg), ("HOME_LON", home.lon_deg), ("HOME_ALT", home.alt_m)):
                gcs.mav.param_set_send(1, 1, name.encode(), value, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
                gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=ACK_TIMEOUT_S)
        result = MissionClient(gcs).upload(items)
        if result != mavutil.mavlink.MAV_MISSION_ACCEPTED:
            raise DemoError(f"mission upload refused: MAV_MISSION_RESULT {result}")
        try:
            path = path_from_mission(items, home) if home is not None else path_from_mission(items)
        except ValueError as exc:  # MissionItemError included
            raise DemoError(f"{mission}: {exc}") from None
        # The controller is a process of its own that may still be loading (numba kernels): wait
        # for the sim to report it, so the wall time measured below is the mission's.
        _wait_for_controller(gcs, controller_seen, sim_proc, ctl_proc, progress)
        # Start, then arm: a lockstep sim holds physics until the controller answers a state
        # with a command computed for the armed, active mission, so every run starts alike.
        if _command(gcs, mavutil.mavlink.MAV_CMD_MISSION_START, 0, 0) != mavutil.mavlink.MAV_RESULT_ACCEPTED:
            raise DemoError("MISSION_START refused")
        if _command(gcs, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) != mavutil.mavlink.MAV_RESULT_ACCEPTED:
            raise DemoError("arming refused")
        wall0 = time.monotonic()
        last_seq = path.seq[-1]  # the last item to fly to (trailing DO_* items are not 'reached')
        reached: list[int] = []
        complete = False
        seq, pos, t_boot = 0, (0.0, 0.0, 0.0), 0.0
        budget = timeout_s if timeout_s is not None else (600.0 if realtime else 300.0)
        while time.monotonic() - wall0 < budget:
            m = gcs.recv_match(type=["MISSION_ITEM_REACHED", "MISSION_CURRENT", "LOCAL_POSITION_NED"],
                               blocking=True, timeout=0.5)
            if ctl_proc.poll() is not None or sim_proc.poll() is not None:
                raise DemoError("the sim or the controller exited during the mission")
            if m is None:
                continue
            kind = m.get_type()
            if kind == "MISSION_ITEM_REACHED":
                if m.seq not in reached:
                    reached.append(m.seq)
                if m.seq == last_seq:
                    break
            elif kind == "MISSION_CURRENT":
                seq = m.seq
                if m.mission_state == mavutil.mavlink.MISSION_STATE_COMPLETE and reached:
                    complete = True  # (also if the last MISSION_ITEM_REACHED datagram was lost)
                    break
            elif kind == "LOCAL_POSITION_NED":
                pos, t_boot = (m.x, m.y, m.z), m.time_boot_ms / 1000.0
                if progress is not None:
                    xte = _cross_track(path, seq, pos[0], pos[1])
                    progress(f"t {t_boot:7.1f} s  waypoint {seq:3d}/{last_seq}  "
                             f"cross-track {xte:5.2f} m  depth {pos[2]:5.2f} m")
        wall = time.monotonic() - wall0
        _command(gcs, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        completed = complete or last_seq in reached
    finally:
        try:
            _stop(ctl_proc)  # SIGTERM: the controller writes its record
        finally:  # a second Ctrl-C while the controller stops must not orphan the sim
            _stop(sim_proc)
            if gcs is not None:
                gcs.close()
    metrics_path = out_dir / "metrics.json"
    metrics = json.loads(metrics_path.read_text()) if metrics_path.exists() else {}
    metrics.update({"completed": completed and metrics.get("completed", False),
                    "mode": "realtime" if realtime else "lockstep",
                    "waypoints_reported": reached, "hil_wall_s": wall})
    if "steps" in metrics:
        metrics["steps_per_s"] = metrics["steps"] / wall if wall > 0 else math.inf
    metrics_path.write_text(json.dumps(metrics, indent=2))
    return DemoResult(completed, reached, metrics, out_dir)
