"""``ruvifist-hil sim``: run the plant as a MAVLink vehicle (see docs/mavlink.md)."""
from __future__ import annotations

import argparse
import logging
import signal
import sys
from pathlib import Path

from ruvifist_hil.cpu import add_cpu_option, apply_cpu_option

DESCRIPTION = """\
Run the RUVIFIST plant as a MAVLink vehicle (system 1, component 1, MAV_TYPE_SUBMARINE).
Ground stations (QGC, MAVProxy, pymavlink scripts) upload missions, read and set parameters,
arm, switch modes (custom modes 3 AUTO, 16 HOLD, 19 MANUAL, numbered as ArduSub's) and
watch telemetry; the controller process talks HIL over --controller.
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
                   help="where mission.json and params.json persist (default ./sim_state)")
    p.add_argument("--tlog", type=Path, metavar="FILE", help="record all MAVLink traffic to a .tlog")
    p.add_argument("--signing-key", type=Path, metavar="FILE",
                   help="MAVLink 2 signing key file (32 raw bytes, 64 hex digits or a passphrase); "
                        "writes must then be signed")
    p.add_argument("--lockstep", action="store_true",
                   help="integrate a step only when the controller's command for it has arrived")
    p.add_argument("--dt", type=float, default=0.01, metavar="S", help="physics step, s (default 0.01)")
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
    if not apply_cpu_option(args, "sim"):
        return 2

    from sim.server import SimServer, print_ready

    from .outputs import writable_dir

    checks = [("--state-dir", writable_dir(Path(args.state_dir)))] if args.state_dir is not None else []
    if args.tlog is not None:
        checks.append(("--tlog", f"{args.tlog} is a directory; give a file name" if args.tlog.is_dir()
                       else writable_dir(args.tlog.parent)))
    for option, why in checks:
        if why:
            print(f"ruvifist-hil sim: {option}: {why}", file=sys.stderr)
            return 2
    try:
        server = SimServer(gcs, controller, state_dir=args.state_dir, tlog=args.tlog,
                           signing_key=key, lockstep=args.lockstep, dt=args.dt)
    except OSError as exc:
        print(f"ruvifist-hil sim: cannot open link: {exc}", file=sys.stderr)
        return 1

    def _stop(signum, frame):
        server.stop()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    if not args.quiet:
        print_ready(server)
    server.run()
    return 0
