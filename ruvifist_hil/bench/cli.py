"""``ruvifist-hil bench emulate | log | report | design``: thin commands over the library.

Errors read ``ruvifist-hil bench CMD: ...``; exit status 0 done, 1 the run failed, 2 bad input,
128 + N ended by signal N (SIGINT, SIGTERM and SIGHUP alike, after the outputs were written:
:mod:`ruvifist_hil.signals`).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import threading
from pathlib import Path

from ruvifist_hil import signals
from ruvifist_hil.commands.options import seconds

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class StopFlag:
    """Set by the first stop signal, polled by the emulator's and the logger's loops. Setting it
    takes no lock (``threading.Event.set`` does, one the interrupted main thread may hold)."""

    def __init__(self):
        self.reason: str | None = None

    def set(self) -> None:
        signum = signals.received()
        self.reason = f"interrupted by {signals.name(signum)}" if signum is not None else "stopped"

    def is_set(self) -> bool:
        return self.reason is not None


def _bitrate(text: str) -> int:
    """A classic CAN bit rate in bit/s (a typo such as -5 or 5000000 reached the driver)."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 5_000 <= value <= 1_000_000:
        raise argparse.ArgumentTypeError(f"expected a CAN bit rate in bit/s from 5000 to 1000000 "
                                         f"(e.g. 500000), got {text!r}")
    return value


def _speed(text: str) -> float:
    """--speed: simulated s per wall s, >= 0 (-2 ended in a traceback after the emulator started)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"expected simulated seconds per wall second >= 0 "
                                         f"(0: as fast as possible), got {text!r}")
    return value


def _host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit():
        raise argparse.ArgumentTypeError(f"expected HOST:PORT (e.g. 127.0.0.1:0), got {text!r}")
    return host or "127.0.0.1", int(port)


def register(subparsers) -> None:
    bench = subparsers.add_parser("bench", help="CAN pulley bench: emulate nodes, log, report",
                                  description="CAN pulley bench (thesis ch. 6-9).")
    sub = bench.add_subparsers(dest="bench_command", metavar="BENCH_COMMAND")
    bench.set_defaults(func=lambda args: (bench.print_help(), EXIT_BAD_INPUT)[1])

    em = sub.add_parser("emulate", help="play the bench nodes (encoders, load cells) on a CAN bus")
    where = em.add_mutually_exclusive_group(required=True)
    where.add_argument("--interface", help="python-can interface (socketcan, pcan, slcan, virtual, ...)")
    where.add_argument("--serve-socketcand", type=_host_port, metavar="HOST:PORT",
                       help="serve the nodes over the socketcand protocol (port 0: any free port)")
    where.add_argument("--serve-slcan", type=_host_port, metavar="HOST:PORT",
                       help="serve the nodes as an SLCAN adapter on TCP (python-can slcan, socket://HOST:PORT)")
    em.add_argument("--channel", default="can0", help="CAN channel (default can0)")
    em.add_argument("--bitrate", type=_bitrate, default=None, help="bit/s, e.g. 500000 (what the nodes use)")
    em.add_argument("--host", help="with --interface socketcand: the socketcand server host")
    em.add_argument("--port", type=int, help="with --interface socketcand: the socketcand server port")
    em.add_argument("--script", default="thesis_ch7",
                    help="test script YAML, or a packaged one: thesis_ch7, thesis_ch9, faults_demo")
    em.add_argument("--speed", type=_speed, default=1.0, help="simulated s per wall s; 0 = as fast as possible")
    em.add_argument("--wait-clients", type=int, default=1,
                    help="with --serve-socketcand: start once this many clients connected")
    em.add_argument("--truth", type=Path, help="write what was sent and injected as JSON here")
    em.add_argument("--protocol", choices=("bench", "canopen"), default="bench",
                    help="the bench's own protocol (bench.dbc), or CANopen: CiA 406 encoders and CiA 404 "
                         "load cells per the EDS files in firmware_protocol/canopen (they wait for NMT start)")
    em.set_defaults(func=cmd_emulate)

    lg = sub.add_parser("log", help="record a bench session from any python-can interface")
    lg.add_argument("--interface", required=True)
    lg.add_argument("--channel", required=True)
    lg.add_argument("--bitrate", type=_bitrate, default=None, help="bit/s, e.g. 500000 (what the nodes use)")
    lg.add_argument("--host", help="socketcand server host")
    lg.add_argument("--port", type=int, help="socketcand server port")
    lg.add_argument("--duration", type=seconds, default=None, help="stop after this many seconds")
    lg.add_argument("--out", type=Path, required=True, help="session directory")
    lg.add_argument("--rig", type=Path, default=None, help="rig geometry YAML (default: packaged rig.yaml)")
    lg.add_argument("--convert", default="", help="also write the raw log as e.g. blf,asc,mf4 at the end")
    lg.add_argument("--silence-timeout", type=seconds, default=2.0,
                    help="stop with an explanation when no frame arrives for this long (s)")
    lg.add_argument("--quiet", action="store_true", help="no live status line")
    lg.add_argument("--protocol", choices=("bench", "canopen"), default="bench",
                    help="the nodes speak the bench protocol (bench.dbc) or CANopen (CiA 406 encoders, "
                         "CiA 404 load cells; the logger sends NMT start and supervises their heartbeats)")
    lg.add_argument("--eds", action="append", default=[], metavar="NODE=FILE",
                    help="with --protocol canopen: the vendor's EDS file of a node (default: "
                         "firmware_protocol/canopen's); repeatable")
    lg.add_argument("--tare", type=int, action="append", default=[], metavar="NODE",
                    help="tare this load cell (3 or 4) at the start; repeatable")
    lg.add_argument("--zero", type=int, action="append", default=[], metavar="NODE",
                    help="zero this encoder (1 or 2) at the start; repeatable")
    lg.add_argument("--rate", action="append", default=[], metavar="NODE=HZ",
                    help="set a node's publish rate at the start, e.g. 3=200; repeatable")
    lg.add_argument("--marks", action="store_true",
                    help="read operator marks from stdin: Enter marks a held load step, 'p' + Enter a "
                         "preload reading (no load); the report then uses them (report --steps marks)")
    lg.set_defaults(func=cmd_log)

    rp = sub.add_parser("report", help="tables 7.1-7.4/9.1, modulus chain and fig. 7.4 from a session")
    rp.add_argument("source", nargs="?", type=Path, help="session directory or a python-can log file")
    rp.add_argument("--thesis", action="store_true", help="report on the thesis's own tables instead")
    rp.add_argument("--out", type=Path, default=None, help="where to write report.json/txt/png")
    rp.add_argument("--rig", type=Path, default=None)
    rp.add_argument("--rest-force-kg", type=float, default=1.0, help="below this Fd counts as no load")
    rp.add_argument("--min-plateau-s", type=float, default=0.6, help="shortest load step")
    rp.add_argument("--steps", choices=("plateaus", "marks"), default="plateaus",
                    help="load steps found as force plateaus, or taken from the operator's marks")
    rp.add_argument("--no-plot", action="store_true")
    rp.add_argument("--json", action="store_true", help="print report.json to stdout")
    rp.set_defaults(func=cmd_report)

    ds = sub.add_parser("design", help="chapter 6 and 8 numbers, and the thesis's printed values checked")
    ds.add_argument("--rig", type=Path, default=None)
    ds.add_argument("--json", action="store_true")
    ds.set_defaults(func=cmd_design)


def _error(command: str, message: str) -> int:
    print(f"ruvifist-hil bench {command}: {message}", file=sys.stderr)
    return EXIT_BAD_INPUT


def _tell(text: str) -> None:
    """The end-of-run line on stderr; a terminal that went away (SIGHUP) changes nothing."""
    try:
        print(text, file=sys.stderr, flush=True)
    except OSError:
        pass


def cmd_emulate(args) -> int:
    from ruvifist_hil.bench.script import ScriptError, load_script

    try:
        script = load_script(args.script)
    except ScriptError as exc:
        return _error("emulate", str(exc))
    from ruvifist_hil.bench.emulator import CANOPEN_UNPLAYABLE
    unplayable = {f.kind for f in script.faults} & (CANOPEN_UNPLAYABLE if args.protocol == "canopen" else {"nmt_stop"})
    if unplayable:
        return _error("emulate", f"script {args.script}: the {args.protocol} protocol cannot play "
                      f"{', '.join(sorted(unplayable))}" + (" (CANopen PDOs carry no counter or checksum)"
                                                            if args.protocol == "canopen" else
                                                            " (nmt_stop is for --protocol canopen)"))
    if args.truth:  # checked before playing, not after
        from ruvifist_hil.commands.outputs import writable_dir

        why = writable_dir(args.truth.parent)
        if why:
            return _error("emulate", f"--truth: {why}")
    stop = StopFlag()
    signals.on_stop(stop.set)   # Ctrl-C, SIGTERM, SIGHUP: the nodes stop, the bus closes, --truth is written
    try:
        return _emulate(args, script, stop)
    finally:
        signals.on_stop(None)


def _emulate(args, script, stop: StopFlag) -> int:
    import time

    import can

    from ruvifist_hil.bench.emulator import BenchEmulator, EmulationSummary
    from ruvifist_hil.bench.logger import LoggerError, open_bus

    if args.serve_socketcand or args.serve_slcan:
        from ruvifist_hil.bench.slcan_server import SlcanServer
        from ruvifist_hil.bench.socketcand_server import SocketcandServer
        kind, server_class = ("socketcand", SocketcandServer) if args.serve_socketcand else ("slcan", SlcanServer)
        host, port = args.serve_socketcand or args.serve_slcan
        try:
            bus = server_class(host, port, args.channel)
        except OSError as exc:
            return _error("emulate", f"cannot listen on {host}:{port}: {exc.strerror}")
        print(f"{kind} server listening on {bus.host}:{bus.port} channel {args.channel}", flush=True)
        deadline = time.monotonic() + 120
        while not stop.is_set() and not bus.wait_for_clients(args.wait_clients, timeout_s=0.1):
            if time.monotonic() > deadline:
                bus.shutdown()
                return _error("emulate", f"no client connected to {bus.host}:{bus.port} within 120 s")
    else:
        options = {}
        if args.interface == "socketcand":
            if args.host is None or args.port is None:
                return _error("emulate", "the socketcand interface needs --host and --port of the socketcand server")
            options = {"host": args.host, "port": args.port}
        try:
            bus = open_bus(args.interface, args.channel, args.bitrate, **options)
        except LoggerError as exc:
            return _error("emulate", str(exc))
    summary, failed = EmulationSummary(), None
    try:
        if not stop.is_set():   # not stopped while waiting for clients
            print(f"playing '{script.name}' ({script.duration_s:.1f} s simulated) at speed {args.speed:g}",
                  file=sys.stderr, flush=True)
            emulator = BenchEmulator(bus, script, speed=args.speed, protocol=args.protocol)
            try:
                summary = emulator.run(stop)
            except KeyboardInterrupt:   # a second signal: stop now, the truth is written all the same
                summary = emulator.summary
            except (can.CanError, OSError) as exc:   # the bus failed, or its server closed the connection
                summary, failed = emulator.summary, getattr(exc, "strerror", None) or str(exc)
    finally:
        bus.shutdown()
    if args.truth:
        args.truth.write_text(json.dumps(summary.as_dict(), indent=2))
    if failed:
        _tell(f"ruvifist-hil bench emulate: the bus failed after {summary.frames_sent} frames: {failed}")
        return EXIT_FAILED
    _tell(f"sent {summary.frames_sent} frames" + (f" ({stop.reason})" if stop.is_set() else ""))
    return EXIT_OK


def cmd_log(args) -> int:
    from ruvifist_hil.bench.geometry import RigConfigError
    from ruvifist_hil.bench.logger import BenchLogger, LoggerError, open_bus

    options = {}
    if args.interface == "socketcand":
        if args.host is None or args.port is None:
            return _error("log", "the socketcand interface needs --host and --port of the socketcand server")
        options = {"host": args.host, "port": args.port}
    convert = tuple(c.strip().lstrip(".") for c in args.convert.split(",") if c.strip())
    eds = {}
    for item in args.eds:
        node, sep, path = item.partition("=")
        if not sep or not node.isdigit():
            return _error("log", f"--eds expects NODE=FILE (e.g. 3=loadcell.eds), got {item!r}")
        eds[int(node)] = Path(path)
    if eds and args.protocol != "canopen":
        return _error("log", "--eds is for --protocol canopen")
    if args.protocol == "canopen" and (args.tare or args.zero or args.rate):
        return _error("log", "--tare, --zero and --rate are bench-protocol commands; a CANopen sensor is "
                      "set up with its vendor's tool (SDO)")
    try:
        bus = open_bus(args.interface, args.channel, args.bitrate, **options)
    except LoggerError as exc:
        return _error("log", str(exc))
    try:
        logger = BenchLogger(bus, args.out, rig_path=args.rig, silence_timeout_s=args.silence_timeout,
                             status_stream=None if args.quiet else sys.stderr, convert=convert,
                             protocol=args.protocol, eds=eds or None)
    except (LoggerError, RigConfigError) as exc:
        bus.shutdown()
        return _error("log", str(exc))
    stop = StopFlag()
    signals.on_stop(stop.set)   # Ctrl-C, SIGTERM, SIGHUP: the session ends as at a normal end
    try:
        try:
            _startup_commands(logger, args, stop)
        except ValueError as exc:
            logger.stop("start-up command failed")
            return _error("log", str(exc))
        if args.marks:
            def read_marks():
                for line in sys.stdin:
                    text = line.strip()
                    logger.mark("preload" if text.lower() in ("p", "preload", "rest") else (text or "step"))
            threading.Thread(target=read_marks, name="operator-marks", daemon=True).start()
        result = logger.run(duration_s=args.duration, stop=stop)
    finally:
        logger.stop()
        bus.shutdown()
        signals.on_stop(None)
    if not result.ok:
        _tell(f"ruvifist-hil bench log: {result.reason}; {result.frames} frames recorded in {args.out}")
        _tell_session(args.out)
        return EXIT_FAILED
    _tell(f"stopped: {result.reason}; {result.frames} frames in {args.out}")
    _tell_session(args.out)
    return EXIT_OK


def _tell_session(out: Path) -> None:
    """The session's dropouts, faults and nodes that did not finish, in words (the report's
    Session section, from the health.json just written); nothing for a clean session."""
    from ruvifist_hil.bench.logger import HEALTH_FILE
    from ruvifist_hil.bench.report import session_summary

    try:
        health = json.loads((out / HEALTH_FILE).read_text())
    except (OSError, ValueError):
        return
    for line in session_summary(health)["nodes"]:
        _tell(f"  {line}")


def _startup_commands(logger, args, stop: StopFlag) -> None:
    """Run --tare/--zero/--rate once each node has been heard from (none once stopped)."""
    import time

    from ruvifist_hil.bench.host_commands import Command, CommandError, Result, result_name

    todo = [(n, Command.TARE, 0.0) for n in args.tare] + [(n, Command.ZERO_ENCODER, 0.0) for n in args.zero]
    for item in args.rate:
        node, sep, hz = item.partition("=")
        try:
            todo.append((int(node), Command.SET_PUBLISH_RATE, float(hz)))
        except ValueError:
            raise ValueError(f"--rate expects NODE=HZ (e.g. 3=200), got {item!r}") from None
    if not todo:
        return
    logger.start()
    for node, command, hz in todo:
        deadline = time.monotonic() + 5.0
        while logger.monitor.nodes.get(node) is not None and logger.monitor.nodes[node].frames == 0:
            if stop.is_set():
                return
            if time.monotonic() > deadline:
                raise ValueError(f"node {node} sent nothing for 5 s, so it cannot be commanded")
            time.sleep(0.05)
        try:
            result = logger.command(node, command, hz)
        except (CommandError, ValueError) as exc:
            raise ValueError(str(exc)) from None
        print(f"node {node}: {command.name} -> {result_name(result)}", file=sys.stderr)
        if result != Result.ACCEPTED:
            raise ValueError(f"node {node} refused {command.name}: {result_name(result)}")


def cmd_report(args) -> int:
    from ruvifist_hil.bench import report, sessions
    from ruvifist_hil.bench.geometry import RigConfigError, load_rig
    from ruvifist_hil.bench.results import from_printed
    from ruvifist_hil.bench.thesis_data import TESTS

    series = None   # the session's samples, for the per-test plots against time
    try:
        if args.thesis:
            rig = load_rig(args.rig)
            tests, source, out = [from_printed(t, rig) for t in TESTS], "thesis tables 7.1-7.4, 9.1", args.out or Path("out/bench_thesis_report")
        elif args.source is None:
            return _error("report", "give a session directory or a CAN log file, or --thesis")
        elif args.source.is_dir():
            rig_path = args.rig or (args.source / "rig.yaml" if (args.source / "rig.yaml").exists() else None)
            rig = load_rig(rig_path)
            if args.steps == "marks":
                marks = sessions.read_marks(args.source / sessions.EVENTS_FILE)
                if not marks:
                    return _error("report", f"{args.source} has no operator marks (log with --marks)")
                series = sessions.read_samples(args.source / sessions.SAMPLES_FILE, sessions.REPORT_SERIES)
                tests = sessions.tests_from_marks(series, marks)
            else:
                tests = sessions.tests_from_session(args.source, rest_force_n=args.rest_force_kg * rig.g_m_s2,
                                                    g_m_s2=rig.g_m_s2,
                                                    min_plateau_s=args.min_plateau_s)
                if tests and not args.no_plot:
                    series = sessions.read_samples(args.source / sessions.SAMPLES_FILE, sessions.REPORT_SERIES)
            source, out = str(args.source), args.out or args.source
        elif args.source.exists():
            rig = load_rig(args.rig)
            series = sessions.series_from_raw_log(args.source)
            tests = sessions.tests_from_series(series,
                                               rest_force_n=args.rest_force_kg * rig.g_m_s2, g_m_s2=rig.g_m_s2,
                                               min_plateau_s=args.min_plateau_s)
            source, out = str(args.source), args.out or args.source.parent
        else:
            return _error("report", f"{args.source} does not exist")
    except (sessions.SessionError, RigConfigError) as exc:
        return _error("report", str(exc))
    if not tests:
        return _error("report", "no test found: the log needs a rest period, load steps held for "
                      f"{args.min_plateau_s:g} s or more, and the load removed again")
    health = None
    if args.source is not None and args.source.is_dir():
        try:
            health = json.loads((args.source / "health.json").read_text())
        except (OSError, ValueError):  # no health.json (a copied log), or one being rewritten
            health = None
    try:
        data = report.write_report(tests, rig, out, source, plot=not args.no_plot, series=series,
                                   health=health, compare_thesis=not args.thesis)
    except OSError as exc:
        return _error("report", f"cannot write the report to {out}: {exc.strerror or exc}")
    print(json.dumps(data, indent=2) if args.json else report.format_report(data), end="" if not args.json else "\n")
    if not args.json:
        print(f"written: {out / report.REPORT_JSON}, {out / report.REPORT_TEXT}"
              + "".join(f", {out / name}" for name in data["figures"]))
    return EXIT_OK


def cmd_design(args) -> int:
    from ruvifist_hil.bench import report
    from ruvifist_hil.bench.geometry import RigConfigError, load_rig

    try:
        rig = load_rig(args.rig)
    except RigConfigError as exc:
        return _error("design", str(exc))
    data = report.design_report(rig)
    print(json.dumps(data, indent=2) if args.json else report.format_design(data), end="" if not args.json else "\n")
    return EXIT_OK
