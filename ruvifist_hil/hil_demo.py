"""The full HIL demo: sim and controller as separate processes, a ground station driving them.

:func:`run_demo` launches ``ruvifist-hil sim`` (lockstep unless ``realtime``) and
``ruvifist-hil control`` on loopback and flies the plan with the one HIL launch sequence
(:class:`ruvifist_hil.launch.HilLaunch`: origin, mission, fence and rally uploaded, MISSION_START,
arm, from a ground station sending HEARTBEAT at 1 Hz as QGC and MAVProxy do), then shows progress (waypoint, cross-track error, depth), waits for the last
MISSION_ITEM_REACHED or the end of its time budget (simulated time, ``t_max_s``), disarms and
shuts both processes down - also on Ctrl-C, SIGTERM, SIGHUP or an error, and if the demo itself
is killed (the children get SIGTERM from the kernel): no orphan process. The sim records the
``.tlog``; the controller writes the CSV, the plots and ``metrics.json`` of what it flew.
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink import mavutil

from ruvifist_hil.control.guidance.path import path_from_mission
from ruvifist_hil.launch import HilLaunch, LaunchError
from ruvifist_hil.mavlink.client import GroundStationError, NotHeard
from ruvifist_hil.mission import budget as mission_budget
from ruvifist_hil.mission.files import load_plan

#: The simulated clock has not moved for this long (wall s) during the mission: something is wrong.
STALL_S = 30.0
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
    run = HilLaunch(state_dir, realtime=realtime, gcs_urls=gcs_urls, say=say,
                    sim_args=("--tlog", str(out_dir / "demo.tlog"), *extra_sim_args))
    reason, wall, reached, complete = "", 0.0, [], False
    budget, wall0, t0, gcs = t_max_s, None, None, None
    try:
        run.start_sim()
        gcs = run.connect()
        start = gcs.position if gcs.position is not None else (0.0, 0.0, 0.0)
        budget = mission_budget.default_t_max(path, start) if t_max_s is None else float(t_max_s)
        if t_max_s is None and (note := mission_budget.capped_note(path, start, budget)):
            say(f"warning: {note}")
        run.start_controller(record=out_dir, t_max_s=budget + CONTROLLER_SLACK_S)
        run.fly(plan)
        wall0 = time.monotonic()
        t0, moved_at, t_seen = gcs.t_sim, wall0, gcs.t_sim
        last_seq = int(path.seq[-1])  # the last item to fly to (trailing DO_* items are not 'reached')
        seq = 0
        while True:
            m = gcs.recv(["MISSION_ITEM_REACHED", "MISSION_CURRENT", "LOCAL_POSITION_NED"])
            run.check_alive("during the mission")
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
        except NotHeard:  # the flight is over either way: say it, keep the result
            say("warning: the sim did not acknowledge the disarm")
        if complete:
            reason = f"all {len(path)} waypoints reached"
    except (LaunchError, GroundStationError) as exc:  # which step failed, in words
        raise DemoError(str(exc)) from None
    except KeyboardInterrupt:  # Ctrl-C, SIGTERM, SIGHUP: the metrics still say what was flown
        if wall0 is not None:
            wall = time.monotonic() - wall0
            reason = f"interrupted after {gcs.t_sim - t0:.1f} s simulated"
            run.close()
            _write_metrics(out_dir, complete, realtime, budget, reason, reached, wall)
        raise
    finally:
        run.close()
    metrics = _write_metrics(out_dir, complete, realtime, budget, reason, reached, wall)
    return DemoResult(metrics["completed"], reached, metrics, out_dir, reason)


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
