"""``ruvifist-hil run``: a mission offline (plant + controller in one process), with outputs."""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from ruvifist_hil import signals

from ruvifist_hil.mission import plans as missions
from ruvifist_hil.commands.options import simulated_seconds


def _triple(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected N,E,D in m/s (three finite numbers), got {text!r}")
    return values  # type: ignore[return-value]


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    try:
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name}: {value!r} is not a number") from None


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "run", help="run a mission offline: plant + control in lockstep, CSV/plots/metrics",
        description="Run a mission file (.plan or QGC WPL 110) against the simulated vehicle in "
                    "one process and write run.csv, PNG plots and metrics.json into --out.")
    p.add_argument("--mission", required=True, type=missions.resolve,
                   help=f"QGC .plan or QGC WPL 110 file, or a packaged mission: {', '.join(missions.NAMES)}")
    p.add_argument("--out", required=True, help="output folder (created)")
    p.add_argument("--vehicle", help="vehicle YAML (default: the shipped RUVIFIST)")
    p.add_argument("--current", type=_triple, default=(0.0, 0.0, 0.0), metavar="N,E,D",
                   help="constant ocean current in NED, m/s (default 0,0,0)")
    p.add_argument("--allocation", choices=("bounded", "pinv"), default="bounded",
                   help="thrust allocation (default: bounded)")
    p.add_argument("--param", type=_param, action="append", default=[], metavar="NAME=VALUE",
                   help="controller parameter override (SI units; name or MAVLink id, e.g. "
                        "los_lookahead_m=0.05 or YAW_KP=60), repeatable")
    p.add_argument("--t-max", type=simulated_seconds, default=None, metavar="S",
                   help="give up after this simulated time (default: from the mission and the transit to "
                        "its first waypoint, at most 3600 s; see docs/hil.md)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    # imported here, not at registration: the numba kernels load only when a run starts
    import sim

    from ruvifist_hil.control.controller import PARAM_IDS, PARAM_NAMES
    from ruvifist_hil.mission.geo import DEFAULT_HOME
    from ruvifist_hil.mission.files import MissionFileError, load_plan
    from ruvifist_hil.mission.items import MissionItemError
    from ruvifist_hil.mission import sanity
    from ruvifist_hil.offline import run_offline, write_outputs

    from ruvifist_hil.commands.outputs import writable_dir

    why = writable_dir(Path(args.out))
    if why:
        print(f"ruvifist-hil run: --out: {why}", file=sys.stderr)
        return 2
    from ruvifist_hil.mavlink.param import PARAMS as VEHICLE_PARAMS

    for name, _ in args.param:
        if name not in PARAM_NAMES and name not in PARAM_IDS.values():
            if name in {p.name for p in VEHICLE_PARAMS}:  # the sim's, which the offline run has not
                hint = ("; cap the speed with a DO_CHANGE_SPEED item (param2 m/s) at the mission's start"
                        if name == "WP_SPEED" else "")
                print(f"ruvifist-hil run: {name} is a parameter of the vehicle (ruvifist-hil sim), not of the "
                      f"controller: the offline run does not use it{hint}", file=sys.stderr)
                return 2
            print(f"ruvifist-hil run: unknown controller parameter {name!r} (known: "
                  f"{', '.join(PARAM_NAMES)})", file=sys.stderr)
            return 2
    stop = []
    signals.on_stop(lambda: stop.append(True))  # Ctrl-C, SIGTERM, SIGHUP: what was flown is written
    try:
        plan = load_plan(args.mission)
        items, home = plan.mission, plan.home
        # the vehicle's own upload check (default MIS_MAX_DIST_M): refused there, not flown here
        if (refused := sanity.plan_refusal(items, plan.rally, home or DEFAULT_HOME)) is not None:
            print(f"ruvifist-hil run: {args.mission}: {refused}", file=sys.stderr)
            return 2
        if plan.fence or plan.rally:  # checked above as the vehicle would, but nothing offline uses them
            print(f"{args.mission}: its geofence ({len(plan.fence)} items) and rally points ({len(plan.rally)}) "
                  "are not used offline: the fence is enforced by the sim (ruvifist-hil demo / sim)", flush=True)
        vehicle = sim.load_vehicle(args.vehicle)
        print(f"{args.mission}: flying {len(items)} items offline...", flush=True)
        result = run_offline(items, home or DEFAULT_HOME, vehicle=vehicle,
                             current_ned=args.current, params=dict(args.param),
                             allocation=args.allocation, t_max_s=args.t_max, should_stop=lambda: bool(stop))
    except (MissionFileError, MissionItemError, sim.VehicleConfigError, sim.SimulationDiverged, ValueError,
            KeyError) as exc:
        print(f"ruvifist-hil run: {exc}", file=sys.stderr)
        return 2
    out = write_outputs(result, args.out, title=str(args.mission), plots=not args.no_plots)
    m = result.metrics
    state = "completed" if m["completed"] else "NOT completed"
    print(f"{args.mission}: {state} in {m['duration_s']:.1f} s simulated "
          f"({m['wall_s']:.3f} s wall, {m['real_time_factor']:.0f}x real time): {m['stop_reason']}")
    print(f"  cross-track max {m['max_cross_track_m']:.3f} m, rms {m['rms_cross_track_m']:.3f} m;"
          f" depth error max {m['max_depth_error_m']:.4f} m; energy {m['energy_wh']:.2f} Wh")
    plots = "" if args.no_plots else "xy.png, xy_time.png, errors.png, forces.png, motors.png, "
    print(f"  outputs in {out}/ (run.csv, {plots}metrics.json)")
    return 0 if m["completed"] else 1
