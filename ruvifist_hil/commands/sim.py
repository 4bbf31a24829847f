"""``ruvifist-hil sim``: run the plant as a MAVLink vehicle (see docs/mavlink.md)."""
from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from ruvifist_hil import signals
from ruvifist_hil.cpu import add_cpu_option, apply_cpu_option
from ruvifist_hil.mavlink.transport import UDP_PEER_TIMEOUT_S

DESCRIPTION = """\
Run the RUVIFIST plant as a MAVLink vehicle (system 1, component 1, MAV_TYPE_SUBMARINE).
Ground stations (QGC, MAVProxy, pymavlink scripts) upload missions, fences and rally points,
read and set parameters, arm, switch modes (ArduSub's numbers and meaning: 2 ALT_HOLD, 3 AUTO,
4 GUIDED, 9 SURFACE, 16 POSHOLD, 19 MANUAL) and watch telemetry; the controller process talks
HIL over --controller. The vehicle starts afloat at its draft (sim/surface.py).
Links are pymavlink connection strings: udpin:HOST:PORT, udpout:HOST:PORT, tcpin:HOST:PORT,
tcp:HOST:PORT, or a serial device /dev/ttyUSB0,57600."""


def register(subparsers) -> None:
    p = subparsers.add_parser("sim", help="run the simulated vehicle (MAVLink autopilot face)",
                              description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--gcs", action="append", metavar="URL",
                   help="ground-station link (repeatable; default udpout:127.0.0.1:14550)")
    p.add_argument("--controller", action="append", default=[], metavar="URL",
                   help="link to the controller process (HIL_STATE_QUATERNION, HIL_SENSOR, ODOMETRY "
                        "out at the physics rate; HIL_ACTUATOR_CONTROLS in); repeatable")
    p.add_argument("--state-dir", type=Path, default=Path("sim_state"), metavar="DIR",
                   help="where mission.json, params.json, fence.json and rally.json persist (default "
                        "./sim_state); one sim per directory (locked: a second one exits 1)")
    p.add_argument("--tlog", type=Path, metavar="FILE",
                   help="record the MAVLink traffic of one link, both directions, to a .tlog (see --tlog-links)")
    p.add_argument("--tlog-links", choices=("gcs", "each", "hil"), metavar="{gcs,each,hil}",
                   help="what --tlog records: gcs (default) the first --gcs link, as one ground station "
                        "would have recorded it (no HIL traffic); each: every link in its own file, FILE's "
                        "stem + .INDEX-ROLE.tlog (sim.0-gcs.tlog, sim.1-controller.tlog); hil: the first "
                        "--controller link (the HIL traffic only)")
    p.add_argument("--tlog-clock", choices=("wall", "sim"), metavar="{wall,sim}",
                   help="the .tlog's timestamps: wall (default) the wall clock; sim: the wall clock at the "
                        "start + the simulated time, so a --lockstep run replays at the simulated pace")
    p.add_argument("--signing-key", type=Path, metavar="FILE",
                   help="MAVLink 2 signing key file (32 raw bytes, 64 hex digits or a passphrase); "
                        "writes must then be signed")
    p.add_argument("--lockstep", action="store_true",
                   help="integrate a step only when the controller's command for it has arrived")
    p.add_argument("--dt", type=float, default=0.01, metavar="S", help="physics step, s (default 0.01)")
    p.add_argument("--vehicle", type=Path, default=None, metavar="FILE",
                   help="vehicle YAML (default: the shipped RUVIFIST, sim/vehicle.yaml): rigid body, "
                        "thrusters, hull, water and sea floor")
    p.add_argument("--udp-peer-timeout", type=float, default=UDP_PEER_TIMEOUT_S, metavar="S",
                   help="a UDP ground station silent this long stops receiving telemetry, unless it "
                        f"is the link's only one (default {UDP_PEER_TIMEOUT_S:g} s; logged when it happens)")
    add_cpu_option(p)
    p.add_argument("--quiet", action="store_true", help="no ready line on stdout")
    p.add_argument("-v", "--verbose", action="store_true")
    p.set_defaults(func=main)


def main(args) -> int:
    from ruvifist_hil.mavlink.signing import SigningKeyError, load_key
    from ruvifist_hil.mavlink.url import LinkUrlError, parse_url

    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        gcs = [parse_url(u) for u in (args.gcs or ["udpout:127.0.0.1:14550"])]
        controller = [parse_url(u) for u in args.controller]
        key = load_key(args.signing_key) if args.signing_key else None
    except (LinkUrlError, SigningKeyError) as exc:
        print(f"ruvifist-hil sim: {exc}", file=sys.stderr)
        return 2
    if not 0.0 < args.dt <= 0.1:
        print(f"ruvifist-hil sim: --dt {args.dt} s must be in (0, 0.1]", file=sys.stderr)
        return 2
    if not args.udp_peer_timeout > 0.0:  # (also NaN)
        print(f"ruvifist-hil sim: --udp-peer-timeout {args.udp_peer_timeout} s must be above 0", file=sys.stderr)
        return 2
    if not apply_cpu_option(args, "sim"):
        return 2

    import sim
    from ruvifist_hil.simulator.server import SimServer, print_ready

    try:
        plant = sim.Plant(sim.load_vehicle(args.vehicle), dt=args.dt)
    except sim.VehicleConfigError as exc:
        print(f"ruvifist-hil sim: --vehicle: {exc}", file=sys.stderr)
        return 2

    from ruvifist_hil.commands.outputs import writable_dir

    checks = [("--state-dir", writable_dir(Path(args.state_dir)))] if args.state_dir is not None else []
    if args.tlog is not None:
        checks.append(("--tlog", f"{args.tlog} is a directory; give a file name" if args.tlog.is_dir()
                       else writable_dir(args.tlog.parent)))
        from ruvifist_hil.mavlink.message import Role
        from ruvifist_hil.mavlink.tlog import tlog_paths
        try:
            tlog_paths(args.tlog, args.tlog_links or "gcs", [Role.GCS] * len(gcs) + [Role.CONTROLLER] * len(controller))
        except ValueError as exc:
            checks.append(("--tlog-links", str(exc)))
    elif args.tlog_links or args.tlog_clock:
        checks.append(("--tlog-links" if args.tlog_links else "--tlog-clock", "needs --tlog FILE"))
    for option, why in checks:
        if why:
            print(f"ruvifist-hil sim: {option}: {why}", file=sys.stderr)
            return 2
    from ruvifist_hil.simulator.server import StateDirInUse, lock_state_dir

    try:  # held until the process ends (the file object lives as long as main)
        state_lock = lock_state_dir(args.state_dir) if args.state_dir is not None else None
    except StateDirInUse as exc:
        print(f"ruvifist-hil sim: --state-dir: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"ruvifist-hil sim: --state-dir: cannot lock {args.state_dir}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    try:
        server = SimServer(gcs, controller, state_dir=args.state_dir, tlog=args.tlog,
                           tlog_links=args.tlog_links or "gcs", tlog_clock=args.tlog_clock or "wall",
                           signing_key=key, lockstep=args.lockstep, plant=plant,
                           udp_peer_timeout_s=args.udp_peer_timeout)
    except OSError as exc:
        print(f"ruvifist-hil sim: cannot open link: {exc}", file=sys.stderr)
        return 1

    signals.on_stop(server.stop)  # Ctrl-C, SIGTERM, SIGHUP: the loop ends, links and .tlog closed
    if not args.quiet:
        print_ready(server)
    try:
        server.run()
    finally:
        if state_lock is not None:
            state_lock.close()
    return 0
