"""``ruvifist-hil control``: the controller process (the control code under test)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ruvifist_hil import signals
from ruvifist_hil.commands.options import simulated_seconds
from ruvifist_hil.cpu import add_cpu_option, apply_cpu_option

DESCRIPTION = """\
Run the RUVIFIST controller (LOS guidance + PID + thrust allocation + T200 PWM) against a
vehicle over MAVLink: waits for the vehicle's heartbeat, downloads its mission, follows arming,
mode and mission state, and answers every state (ODOMETRY) with HIL_ACTUATOR_CONTROLS.
The vehicle is a pymavlink connection string: the sim's controller link on loopback
(udpout:127.0.0.1:PORT) or the real vehicle (serial /dev/ttyUSB0,57600, tcp:HOST:PORT)."""


def register(subparsers) -> None:
    p = subparsers.add_parser("control", help="run the controller process against a vehicle",
                              description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--connect", required=True, metavar="URL", help="the vehicle's link")
    p.add_argument("--realtime", action="store_true", help="do not ask the sim for lockstep")
    add_cpu_option(p)
    p.add_argument("--vehicle", type=Path, default=None, help="vehicle YAML (TCM, T200 table, voltage)")
    p.add_argument("--allocation", choices=("bounded", "pinv"), default="bounded")
    p.add_argument("--target-system", type=_system_id, default=None, metavar="N",
                   help="the vehicle's MAVLink system id (its MAV_SYS_ID): fly only that vehicle; "
                        "default: the first autopilot whose HEARTBEAT arrives")
    p.add_argument("--hil-state", choices=("odometry", "all"), default="odometry",
                   help="HIL state messages wanted from the vehicle: ODOMETRY only (default; this "
                        "controller reads nothing else), or also HIL_STATE_QUATERNION and HIL_SENSOR")
    p.add_argument("--record", type=Path, metavar="DIR",
                   help="record what the controller saw and did (streamed to DIR/record.f64 while flying) "
                        "and write the CSV, plots and metrics.json there on exit")
    p.add_argument("--t-max", type=simulated_seconds, default=None, metavar="S",
                   help="stop (exit 1, with the waypoint and the distance left) when a mission has not "
                        "completed after this many simulated s; default with --record: from the mission "
                        "and where the vehicle starts it (see docs/hil.md)")
    p.set_defaults(func=main)


def _system_id(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 1 <= value <= 255:
        raise argparse.ArgumentTypeError(f"a MAVLink system id is a whole number from 1 to 255, not {text!r}")
    return value


def main(args) -> int:
    from ruvifist_hil.mavlink.url import LinkUrlError

    import sim
    from ruvifist_hil.companion.node import CompanionNode
    from ruvifist_hil.companion.process import CompanionProcess

    if not apply_cpu_option(args, "control"):
        return 2
    if args.record is not None:  # before the flight, not after it
        from ruvifist_hil.commands.outputs import writable_dir

        why = writable_dir(args.record)
        if why:
            print(f"ruvifist-hil control: --record: {why}", file=sys.stderr)
            return 2
    try:
        vehicle = sim.load_vehicle(args.vehicle)
    except sim.VehicleConfigError as exc:
        print(f"ruvifist-hil control: {exc}", file=sys.stderr)
        return 2
    record = False
    if args.record is not None:
        from ruvifist_hil.companion.record import STREAM_FILE, StreamRecord

        args.record.mkdir(parents=True, exist_ok=True)
        record = lambda: StreamRecord(args.record / STREAM_FILE)  # noqa: E731 (one per mission)
    t_max = args.t_max if args.t_max is not None else ("auto" if args.record is not None else None)
    node = CompanionNode(vehicle, lockstep=not args.realtime, allocation=args.allocation,
                          record=record, hil_state=args.hil_state, t_max_s=t_max,
                          target_system=args.target_system,
                          on_event=lambda text: print(f"controller: {text}", file=sys.stderr, flush=True))
    try:
        proc = CompanionProcess(args.connect, node)
    except (LinkUrlError, OSError) as exc:  # a wrong string is bad input; a busy port a failed run
        print(f"ruvifist-hil control: cannot open {args.connect}: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, LinkUrlError) else 1
    signals.on_stop(proc.stop)  # Ctrl-C, SIGTERM, SIGHUP: the loop ends, the record is written
    try:
        proc.run(should_stop=lambda: node.finished is not None)  # closes the link when it returns
    except KeyboardInterrupt:  # a second signal: write the record all the same
        pass
    if args.record is not None:
        from ruvifist_hil.companion.record import write_record

        try:
            if write_record(node, args.record) is None:
                print("controller: no mission steps flown, nothing recorded", file=sys.stderr)
        except OSError as exc:
            print(f"ruvifist-hil control: the record could not be written to {args.record}: "
                  f"{exc.strerror or exc}", file=sys.stderr)
            return 1
    return 1 if node.finished is not None else 0
