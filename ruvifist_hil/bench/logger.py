"""The crash-safe bench logger: raw frames, decoded samples, events, node health.

Composition of python-can parts: ``can.Notifier(bus, [SessionRecorder])``, where the recorder
hands each frame to python-can's own ``CanutilsLogWriter`` (candump ``.log``) and decodes it
with :mod:`firmware_protocol`. Crash safety: all files are written in whole lines, handed to the
writer thread (:mod:`~ruvifist_hil.bench.disk_writer`, so receiving never waits on the disk)
at least every ``flush_interval_s`` (default 50 ms) and every 4096 frames, and written and
flushed at once; a kill -9 loses about that much and leaves every file readable. BLF/MF4 (which
lose whole blocks, or everything, on a kill) are only written by converting the primary log when
the session ends.

A session ends normally (``LoggerResult.ok``) when its source ends it: every node reports
STOPPED (the emulator's end of script), the socketcand server closes the connection
(:mod:`~ruvifist_hil.bench.socketcand_client`), ``duration_s`` passes, or the caller stops it.
It fails, with a reason in lab terms, when the transport does: the adapter reports an error,
or nothing arrives for ``silence_timeout_s`` (wall clock: an unplugged adapter, a wrong bitrate,
unpowered nodes, a transport that died with its connection open), or the disk fails.
"""
from __future__ import annotations

import errno
import json
import logging
import os
import shutil
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import can

from firmware_protocol import codec, e2e
from firmware_protocol.database import (
    ACK_BASE_ID, COMMAND_BASE_ID, DATA_BASE_ID, HEARTBEAT_BASE_ID, NODES, NodeKind, load_database,
)
from firmware_protocol.unpack import can_leave_range, compile_unpacker
from ruvifist_hil.bench.disk_writer import DiskWriter, LineBuffer
from ruvifist_hil.bench.health import NODE_STOPPED, HealthEvent, HealthMonitor
from ruvifist_hil.bench.sessions import EVENTS_FILE, SAMPLE_COLUMNS, SAMPLES_FILE
from ruvifist_hil.bench.socketcand_client import ConnectionClosed
from ruvifist_hil.bench.status import (
    LIVE_VIEW_WIDTH, LiveStep, NodeLive, NodeStatus, format_live_view, format_status, redraw, terminal_width,
)

RAW_LOG = "raw.log"
HEALTH_FILE = "health.json"
RIG_FILE = "rig.yaml"
FILE_BUFFER_BYTES = 1 << 20
FLUSH_EVERY_FRAMES = 4096
#: the receive lag is sampled on every LAG_SAMPLE_EVERY-th frame (a power of 2), in 1 ms bins
LAG_SAMPLE_EVERY = 16
LAG_BINS = 10_000     # the last bin holds lags of 10 s and more
CONVERTIBLE = ("asc", "blf", "csv", "mf4", "trc")
#: the bench's own protocol (bench.dbc), or CANopen sensors (CiA 406 / 404, EDS files)
PROTOCOLS = ("bench", "canopen")
MAX_UNKNOWN_IDS = 256
SET_PUBLISH_RATE = 3      # bench.dbc CommandCodeTable
#: the data-frame signals written to samples.csv, in the order the recorder unpacks them
SAMPLE_SIGNALS = {NodeKind.ENCODER: ("Angle", "AngularRate"), NodeKind.LOAD_CELL: ("Force", "RawAdc", "TareState")}
END_OF_SCRIPT = "the bench emulator ended its script (every node reported STOPPED)"
DURATION_REACHED = "--duration reached"


class LoggerError(RuntimeError):
    """The logger cannot start or had to stop; the message says why in lab terms."""


@dataclass
class LoggerResult:
    reason: str
    ok: bool
    frames: int
    health: dict
    unknown_ids: dict = field(default_factory=dict)
    error_frames: int = 0


class SessionRecorder(can.Listener):
    """Writes every frame raw, decodes it into samples and health events (one listener)."""

    def __init__(self, out_dir: Path, monitor: HealthMonitor, flush_interval_s: float = 0.05,
                 canopen_nodes: dict | None = None):
        self.out_dir = out_dir
        self.monitor = monitor
        self.canopen_nodes = canopen_nodes   # CANopen mode: nodes from their EDS (canopen_nodes.py)
        self.flush_interval_s = flush_interval_s
        self.lock = threading.Lock()
        self._files = []
        self._raw_file = self._open(out_dir / RAW_LOG)
        self._files.append(self._raw_file)
        self._samples_file = self._open(out_dir / SAMPLES_FILE)
        self._files.append(self._samples_file)
        self._events_file = self._open(out_dir / EVENTS_FILE)
        self._files.append(self._events_file)
        # whole lines are built in memory and handed to the writer thread at each flush
        self._raw, self._samples, self._events = LineBuffer(), LineBuffer(), LineBuffer()
        self.raw_writer = can.CanutilsLogWriter(self._raw)
        self._samples.write(",".join(SAMPLE_COLUMNS) + "\n")
        self.disk = DiskWriter(self.write_failed)
        self.frames = 0
        self.error_frames = 0
        self.unknown_ids: dict[str, int] = {}
        self.latest: dict[tuple[int, str], float] = {}
        self.ack_callback = None
        self.fatal: str | None = None      # why the session failed
        self.ended: str | None = None      # why its source ended it normally
        self.stop_requested = threading.Event()
        self._routes = self._build_routes()
        self.last_frame_wall_s = time.monotonic()
        self.last_frame_t_s: float | None = None
        self.first_frame_wall_s: float | None = None   # time.monotonic() of the first frame
        self.lag_s: float | None = None       # wall clock minus the frame being recorded (sampled)
        self.max_lag_s: float | None = None
        self.lag_samples = self.lag_samples_over_100ms = 0
        self.lag_histogram = [0] * (LAG_BINS + 1)   # sampled lags, 1 ms bins
        self._since_flush = 0
        self._last_flush_wall_s = time.monotonic()
        self.flush()

    # -- writing ------------------------------------------------------------------------
    @staticmethod
    def _open(path: Path):
        """A session file: whole lines buffered in 1 MiB, flushed by :meth:`flush`."""
        return open(path, "w", buffering=FILE_BUFFER_BYTES, newline="")

    def event(self, t_s: float | None, kind: str, **detail) -> None:
        self._events.write(json.dumps({"t": t_s, "type": kind, **detail}) + "\n")

    def _health_events(self, events: list[HealthEvent]) -> None:
        for e in events:
            self.event(e.t_s, e.kind, node=e.node_id, **e.detail)

    def hand_over(self) -> None:
        """Give the lines built since the last hand-over to the writer thread (no disk I/O
        here: called on the receive thread, under ``lock``)."""
        self.disk.submit([(self._raw_file, self._raw.take()), (self._samples_file, self._samples.take()),
                          (self._events_file, self._events.take())])
        self._since_flush = 0
        self._last_flush_wall_s = time.monotonic()

    def flush(self) -> None:
        """Hand the lines over and wait until they are with the OS (survives a process kill;
        not a power cut). For marks, tests and the end of the session; receiving uses
        :meth:`hand_over`."""
        self.hand_over()
        self.disk.wait()

    def flush_if_due(self) -> None:
        with self.lock:
            if self._since_flush and time.monotonic() - self._last_flush_wall_s >= self.flush_interval_s:
                self.hand_over()

    def _sample_lag(self, t: float) -> None:
        """The receive lag of one frame: how far it is behind the wall clock (meaningful when
        frames carry wall-clock stamps: socketcand's, SLCAN's arrival times)."""
        self.lag_s = lag = time.time() - t
        if self.max_lag_s is None or lag > self.max_lag_s:
            self.max_lag_s = lag
        self.lag_samples += 1
        if lag > 0.1:
            self.lag_samples_over_100ms += 1
        self.lag_histogram[min(max(int(lag * 1000.0), 0), LAG_BINS)] += 1

    # -- python-can Listener -------------------------------------------------------------
    def on_message_received(self, msg: can.Message) -> None:
        """The hot path (every frame): raw line, then one dict lookup routes the frame to its
        handler; whole lines are handed to the writer thread every ``flush_interval_s`` and
        every 4096 frames."""
        if self.fatal:
            return
        try:
            with self.lock:
                now = time.monotonic()
                self.frames += 1
                self.raw_writer.on_message_received(msg)
                if msg.is_error_frame:   # error frames do not count as a live bus for the watchdog
                    self._error_frame(msg.timestamp)
                else:
                    self.last_frame_wall_s = now
                    if self.first_frame_wall_s is None:
                        self.first_frame_wall_s = now
                    t = self.last_frame_t_s = msg.timestamp
                    if not self.frames & (LAG_SAMPLE_EVERY - 1):
                        self._sample_lag(t)
                    route = None if msg.is_extended_id else self._routes.get(msg.arbitration_id)
                    if route is None:
                        self._unknown(msg.arbitration_id, msg.is_extended_id, t)
                    else:
                        route(t, msg.data)
                self._since_flush += 1
                if self._since_flush >= FLUSH_EVERY_FRAMES or now - self._last_flush_wall_s >= self.flush_interval_s:
                    self.hand_over()
        except OSError as exc:
            self.write_failed(exc)
        except Exception as exc:  # a bug here must not be reported as a transport failure
            self._fail(f"internal error while recording a frame ({msg!r}): {exc!r}")

    def write_failed(self, exc: OSError) -> None:
        """The session files could not be written: the session fails, also when it had already
        ended (the last lines are written at close) - the files are incomplete either way."""
        self._fail(f"cannot write the session files in {self.out_dir}: {exc.strerror or exc}"
                   + (" (disk full)" if getattr(exc, "errno", None) == errno.ENOSPC else ""), after_end=True)

    def on_error(self, exc: Exception) -> None:
        if isinstance(exc, ConnectionClosed):
            self._end(str(exc))
        else:
            self._fail(f"the CAN interface reported an error and stopped delivering frames: {exc} "
                       "(adapter unplugged, bus-off, or the transport closed)")

    def _fail(self, reason: str, after_end: bool = False) -> None:
        if self.fatal is None and (self.ended is None or after_end):   # the first reason stands
            self.fatal = reason
        self.stop_requested.set()

    def _end(self, reason: str) -> None:
        if self.fatal is None and self.ended is None:
            self.ended = reason
        self.stop_requested.set()

    def _error_frame(self, t: float) -> None:
        self.error_frames += 1
        if self.error_frames in (1, 10, 100, 1000):
            self.event(t, "error_frames", count=self.error_frames,
                       hint="error frames on the bus: check the bitrate and the termination")

    def _build_routes(self) -> dict:
        """frame id -> handler(t, data) for every frame of the protocol a node sends."""
        if self.canopen_nodes is not None:
            return self._canopen_routes()
        routes = {}
        for nid, node in NODES.items():
            routes[DATA_BASE_ID + nid] = self._data_handler(nid, node.kind is NodeKind.ENCODER)
            routes[HEARTBEAT_BASE_ID + nid] = self._other_handler(nid, HEARTBEAT_BASE_ID + nid)
            routes[ACK_BASE_ID + nid] = self._other_handler(nid, ACK_BASE_ID + nid)
            routes[COMMAND_BASE_ID + nid] = self._other_handler(nid, COMMAND_BASE_ID + nid)
        return routes

    def _data_handler(self, nid: int, encoder: bool):
        """A node's data frame: CRC, counter, DBC-compiled unpack, health, samples.

        The per-frame budget is a few microseconds (docs/can_bench.md, Benchmark): only the
        signals written or range-checked are unpacked, only those whose bit width can leave the
        DBC range are checked, and each sample line's constant part is made once.
        """
        fid = DATA_BASE_ID + nid
        message = load_database().get_message_by_frame_id(fid)
        wanted = list(SAMPLE_SIGNALS[NodeKind.ENCODER if encoder else NodeKind.LOAD_CELL])
        checked = [sig.name for sig in message.signals if can_leave_range(sig)]
        names = wanted + [n for n in checked if n not in wanted]
        unpack = compile_unpacker(message, names)
        length = message.length
        ranges = tuple((names.index(n), message.get_signal_by_name(n).minimum,
                        message.get_signal_by_name(n).maximum, n) for n in checked)
        crc_table, data_id = e2e.CRC8_TABLE, fid & 0xFF
        observe, events_of = self.monitor.observe_data, self._health_events
        latest, write = self.latest, self._samples.write
        if encoder:
            p_angle, p_rate = f",{nid},joint_angle,", f",{nid},angular_rate,"
            key_angle, key_rate = (nid, "joint_angle"), (nid, "angular_rate")
        else:
            p_force, p_raw, p_tare = f",{nid},force,", f",{nid},raw_adc,", f",{nid},tare_state,"
            key_force = (nid, "force")

        def handle(t: float, data) -> None:
            if len(data) != length:
                events_of(observe(nid, t, None, False, wrong_dlc=True))
                return
            crc = 0xFF   # e2e.checksum inlined: CRC-8/AUTOSAR over bytes 1.. plus the data id
            for byte in data[1:]:
                crc = crc_table[crc ^ byte]
            checksum_ok = data[0] == crc_table[crc ^ data_id] ^ 0xFF
            v = unpack(data)
            out = ()
            for i, lo, hi, name in ranges:
                if not lo <= v[i] <= hi:
                    out += (name,)
            events = observe(nid, t, data[1] & 0x0F, checksum_ok, out)
            if events:
                events_of(events)
            if checksum_ok and not out:
                # values at the protocol's resolution (0.0001 deg, 0.01 deg/s, 0.001 N): exact;
                # RawAdc and TareState decode as int (scale 1, offset 0)
                ts = f"{t:.6f}"
                if encoder:
                    angle, rate = v[0], v[1]
                    write(f"{ts}{p_angle}{angle:.4f},deg\n{ts}{p_rate}{rate:.2f},deg/s\n")
                    latest[key_angle] = angle
                    latest[key_rate] = rate
                else:
                    force = v[0]
                    write(f"{ts}{p_force}{force:.3f},N\n{ts}{p_raw}{v[1]},count\n{ts}{p_tare}{v[2]},\n")
                    latest[key_force] = force
        return handle

    def _other_handler(self, nid: int, fid: int):
        """Heartbeats (DBC-compiled unpack: a tenth of the traffic), acks and commands (from
        another host; rare, decoded by cantools through the codec)."""
        base = fid - nid
        if base == HEARTBEAT_BASE_ID:
            message = load_database().get_message_by_frame_id(fid)
            unpack, length = compile_unpacker(message, ["NodeState", "FaultBits"]), message.length
            observe, events_of, monitor = self.monitor.observe_heartbeat, self._health_events, self.monitor

            def heartbeat(t: float, data) -> None:
                if len(data) != length:
                    self.event(t, "wrong_dlc", node=nid, frame_id=fid, dlc=len(data))
                    return
                state, faults = unpack(data)
                events = observe(nid, t, state, faults)
                if events:
                    events_of(events)
                if state == NODE_STOPPED and monitor.all_stopped():
                    self._end(END_OF_SCRIPT)
            return heartbeat

        def handle(t: float, data) -> None:
            data = bytes(data)
            try:
                frame = codec.decode(fid, data)
            except codec.FrameLengthError:
                self.event(t, "wrong_dlc", node=nid, frame_id=fid, dlc=len(data))
                return
            s = frame.signals
            if base == ACK_BASE_ID:
                self._health_events(self.monitor.observe_other(nid, t))
                self.event(t, "command_ack", node=nid, **dict(s))
                if int(s["CommandCode"]) == SET_PUBLISH_RATE and int(s["Result"]) == 0:   # ACCEPTED
                    self.monitor.set_data_rate(nid, float(s["PublishRate"]))
                if self.ack_callback is not None:
                    self.ack_callback(nid, s)
        return handle

    def _canopen_routes(self) -> dict:
        """CANopen mode: each node's TPDO1 (decoded by canopen per its EDS), heartbeat, EMCY."""
        from ruvifist_hil.bench.canopen_nodes import EMCY_BASE_ID, HEARTBEAT_BASE_ID as HB

        routes = {}
        for nid, node in self.canopen_nodes.items():
            routes[node.cob_id] = self._canopen_pdo_handler(nid, node)
            routes[HB + nid] = self._canopen_heartbeat_handler(nid)
            routes[EMCY_BASE_ID + nid] = self._canopen_emcy_handler(nid)
        return routes

    def _canopen_pdo_handler(self, nid: int, node):
        observe, events_of, write, latest = self.monitor.observe_data, self._health_events, self._samples.write, self.latest
        encoder = node.kind is NodeKind.ENCODER
        key = (nid, "joint_angle" if encoder else "force")

        def handle(t: float, data) -> None:
            if len(data) != node.length:
                events_of(observe(nid, t, None, False, wrong_dlc=True))
                return
            value, in_range, status = node.decode(data, t)
            events = observe(nid, t, None, True, () if in_range else ("AI input PV",))
            if events:
                events_of(events)
            if in_range:
                ts = f"{t:.6f}"
                if encoder:
                    write(f"{ts},{nid},joint_angle,{value:.4f},deg\n")
                else:
                    write(f"{ts},{nid},force,{value:.3f},N\n{ts},{nid},ai_status,{status},\n")
                latest[key] = value
        return handle

    def _canopen_heartbeat_handler(self, nid: int):
        def handle(t: float, data) -> None:
            if len(data) != 1:
                self.event(t, "wrong_dlc", node=nid, frame_id=0x700 + nid, dlc=len(data))
                return
            state = data[0] & 0x7F   # CiA 301: 0 boot-up, 4 stopped, 5 operational, 127 pre-operational
            if state == 0:
                self.event(t, "boot_up", node=nid)
            self._health_events(self.monitor.observe_heartbeat(nid, t, state, 0))
        return handle

    def _canopen_emcy_handler(self, nid: int):
        def handle(t: float, data) -> None:
            code = int.from_bytes(bytes(data[:2]), "little") if len(data) >= 2 else None
            self._health_events(self.monitor.observe_other(nid, t))
            self.event(t, "emcy", node=nid, error_code=None if code is None else f"0x{code:04X}",
                       error_register=data[2] if len(data) > 2 else None)
        return handle

    def _unknown(self, fid: int, extended: bool, t: float) -> None:
        # candump notation: 3 hex digits for an 11-bit id, 8 for a 29-bit one, so the extended
        # id 0x00000183 is not counted as (or mistaken for) node 3's standard data id 0x183
        key = f"0x{fid:08X}" if extended else f"0x{fid:03X}"
        if key in self.unknown_ids or len(self.unknown_ids) < MAX_UNKNOWN_IDS:
            first = key not in self.unknown_ids
            self.unknown_ids[key] = self.unknown_ids.get(key, 0) + 1
            if first:
                self.event(t, "unknown_frame", frame_id=key)

    def receive_stats(self) -> dict:
        """For health.json: frames, the receive rate from the first to the latest frame, the
        receive lag (every 16th frame: latest, max, p50, p99, share over 100 ms) and the writer
        thread's backlog."""
        span = (self.last_frame_wall_s - self.first_frame_wall_s) if self.first_frame_wall_s is not None else 0.0
        return {"frames": self.frames, "first_frame_monotonic_s": self.first_frame_wall_s,
                "last_frame_monotonic_s": self.last_frame_wall_s if self.first_frame_wall_s is not None else None,
                "frames_per_s": (self.frames - 1) / span if span > 0 else None,
                "lag_s": self.lag_s, "max_lag_s": self.max_lag_s,
                "lag_p50_s": lag_percentile(self.lag_histogram, 50), "lag_p99_s": lag_percentile(self.lag_histogram, 99),
                "lag_sample_every": LAG_SAMPLE_EVERY, "lag_samples": self.lag_samples,
                "lag_samples_over_100ms": self.lag_samples_over_100ms,
                "disk_max_write_s": self.disk.max_write_s, "disk_pending_peak": self.disk.pending_peak}

    def close(self) -> None:
        """Hand over the last lines, let the writer thread write them, close the files."""
        with self.lock:
            try:
                self.raw_writer.stop()       # python-can's writer: closes its (in-memory) file
                self.hand_over()
            except (OSError, ValueError):   # ValueError: closed before
                pass
            self.disk.close()
            for f in self._files:
                try:
                    f.close()
                except OSError:
                    pass


def lag_percentile(histogram: list[int], q: float) -> float | None:
    """The ``q``-th percentile of the sampled lags (1 ms bins: the bin's upper edge, in s)."""
    total = sum(histogram)
    if not total:
        return None
    rank, seen = q / 100.0 * total, 0
    for ms, n in enumerate(histogram):
        seen += n
        if seen >= rank:
            return (ms + 1) / 1000.0
    return (len(histogram)) / 1000.0


#: what each node's row in the live view says it measures
VIEW_LABELS = {"held_joint": "held joint", "free_joint": "free joint", "disturbance": "Fd",
               "rope_tension": "tension"}


def _is_terminal(stream) -> bool:
    """A terminal that understands cursor movement (not a pipe, a file or TERM=dumb)."""
    try:
        return stream.isatty() and os.environ.get("TERM", "") != "dumb"
    except (AttributeError, ValueError, OSError):
        return False


def _write_json_atomically(path: Path, data: dict) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=2))
    os.replace(tmp, path)


class BenchLogger:
    """Record a bench session from ``bus`` into ``out_dir``.

    Parameters
    ----------
    bus : can.BusABC
        Any python-can bus (injected: tests pass a virtual bus).
    out_dir : path
        Created if missing; holds raw.log, samples.csv, events.jsonl, health.json, rig.yaml.
    rig_path : path, optional
        Rig YAML copied into the session for the report.
    silence_timeout_s : float
        Stop with an explanation when no frame arrived for this long (wall clock).
    """

    def __init__(self, bus: can.BusABC, out_dir: str | Path, rig_path: str | Path | None = None,
                 silence_timeout_s: float = 2.0, flush_interval_s: float = 0.05,
                 heartbeat_timeout_s: float = 0.35, status_stream=None, convert: tuple[str, ...] = (),
                 protocol: str = "bench", eds: dict | None = None):
        bad = [c for c in convert if c not in CONVERTIBLE]
        if bad:
            raise LoggerError(f"cannot convert to {', '.join(bad)}; choose from {', '.join(CONVERTIBLE)}")
        if "mf4" in convert:
            try:
                import asammdf  # noqa: F401  (python-can's MF4 writer needs it)
            except ImportError:
                raise LoggerError("MF4 output needs the asammdf package (pip install asammdf); "
                                  "the raw .log can be converted later") from None
        self.bus = bus
        self.out_dir = Path(out_dir)
        earlier = self.out_dir / RAW_LOG
        if earlier.exists() and earlier.stat().st_size > 0:  # a second session must not truncate the first
            stamp = time.strftime("%Y-%m-%d %H:%M", time.localtime(earlier.stat().st_mtime))
            raise LoggerError(f"{self.out_dir} already holds a session ({RAW_LOG} of {stamp}, "
                              f"{earlier.stat().st_size} bytes): give each session its own --out")
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise LoggerError(f"cannot create the output directory {self.out_dir}: {exc.strerror}") from None
        from ruvifist_hil.bench.geometry import DEFAULT_RIG_PATH, load_rig
        rig_source = Path(rig_path) if rig_path else DEFAULT_RIG_PATH
        load_rig(rig_source)  # refuse a bad rig file before recording anything
        self.silence_timeout_s = silence_timeout_s
        self.status_stream = status_stream
        self.convert = convert
        if protocol not in PROTOCOLS:
            raise LoggerError(f"protocol must be one of {', '.join(PROTOCOLS)}, got {protocol!r}")
        self.protocol = protocol
        canopen_nodes = None
        if protocol == "canopen":
            try:
                from ruvifist_hil.bench.canopen_nodes import CanopenConfigError, load_nodes
                canopen_nodes = load_nodes(eds)
            except ImportError:
                raise LoggerError("CANopen needs the canopen package: pip install 'ruvifist-hil[canopen]'") from None
            except CanopenConfigError as exc:
                raise LoggerError(str(exc)) from None
            self.monitor = HealthMonitor(NODES, timeout_s=heartbeat_timeout_s, stopped_is_orderly=False,
                                         periods={n: (c.data_period_s, c.heartbeat_period_s)
                                                  for n, c in canopen_nodes.items()})
        else:
            self.monitor = HealthMonitor(NODES, timeout_s=heartbeat_timeout_s)
        try:
            shutil.copyfile(rig_source, self.out_dir / RIG_FILE)
            self.recorder = SessionRecorder(self.out_dir, self.monitor, flush_interval_s, canopen_nodes)
        except OSError as exc:
            raise LoggerError(f"cannot write the session files in {self.out_dir}: {exc.strerror or exc}"
                              + (" (disk full)" if exc.errno == errno.ENOSPC else "")) from None
        self.notifier: can.Notifier | None = None
        from ruvifist_hil.bench.host_commands import HostCommands
        self.commands = HostCommands(bus)
        self.recorder.ack_callback = self.commands.on_ack
        self.live_step = LiveStep()
        self._progress = "no load cell data yet"
        self._started_wall_s = time.monotonic()
        self._view_counts: dict[int, tuple[int, float]] = {}
        self._view_frames: tuple[int, float] | None = None
        self._view_lines = 0
        self._stopped = False
        # python-can's socketcand driver warns on every TCP segment boundary
        logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)

    def mark(self, label: str = "") -> None:
        """Record an operator mark at the time of the latest frame (a load step or a preload)."""
        if self._stopped:
            raise LoggerError("the session is closed: marks can only be made while logging")
        with self.recorder.lock:
            self.recorder.event(self.recorder.last_frame_t_s, "mark", label=label)
            self.recorder.flush()

    def command(self, node_id: int, command, publish_rate_hz: float = 0, timeout_s: float = 1.0):
        """Send a host command (tare, zero encoder, set publish rate) and wait for its ack.

        The command and its result are recorded in events.jsonl. Returns the
        :class:`~ruvifist_hil.bench.host_commands.Result`.
        """
        from ruvifist_hil.bench.host_commands import Command, CommandError

        command = Command(command)
        with self.recorder.lock:
            self.recorder.event(self.recorder.last_frame_t_s, "command_sent", node=node_id,
                                command=command.name, publish_rate_hz=publish_rate_hz)
        try:
            result = self.commands.send(node_id, command, publish_rate_hz, timeout_s)
        except CommandError as exc:
            with self.recorder.lock:
                self.recorder.event(self.recorder.last_frame_t_s, "command_failed", node=node_id,
                                    command=command.name, reason=str(exc))
            raise
        if command is Command.SET_PUBLISH_RATE and result == 0:
            self.monitor.nodes[node_id].expected_rate_hz = max(float(publish_rate_hz), 1.0)
        return result

    def start(self) -> None:
        with self.recorder.lock:
            self.recorder.event(time.time(), "session_start", channel=str(getattr(self.bus, "channel_info", "")))
        self.recorder.last_frame_wall_s = self._started_wall_s = time.monotonic()
        self.notifier = can.Notifier(self.bus, [self.recorder], timeout=0.05)
        if self.protocol == "canopen":   # CiA 301 NMT: start every node (they boot pre-operational)
            from ruvifist_hil.bench.canopen_nodes import NMT_ID, NMT_START
            self.bus.send(can.Message(arbitration_id=NMT_ID, data=[NMT_START, 0], is_extended_id=False))
            with self.recorder.lock:
                self.recorder.event(time.time(), "nmt_start", nodes="all",
                                    eds={str(n): str(c.eds) for n, c in self.recorder.canopen_nodes.items()})

    def run(self, duration_s: float | None = None, stop=None, until=None) -> LoggerResult:
        """Log until ``duration_s`` (wall clock), ``stop.is_set()``, ``until()`` is true, the
        source ends the session, or a failure. ``stop`` is a :class:`threading.Event` or any flag
        with ``is_set`` (polled every 50 ms); its ``reason``, if it has one, is the end reason."""
        if self.notifier is None:
            self.start()
        stop = stop or threading.Event()
        t_end = None if duration_s is None else time.monotonic() + duration_s
        reason, next_status, next_health = "stopped", time.monotonic() + 1.0, time.monotonic() + 1.0
        try:
            while True:
                if self.recorder.stop_requested.wait(0.05):
                    reason = self.recorder.fatal or self.recorder.ended or "stopped"
                    break
                now = time.monotonic()
                try:
                    self.recorder.flush_if_due()
                except OSError as exc:
                    self.recorder.write_failed(exc)
                    continue
                if stop.is_set() or (until is not None and until()):
                    reason = getattr(stop, "reason", None) or "stopped"
                    break
                if t_end is not None and now >= t_end:
                    reason = DURATION_REACHED
                    break
                if self.notifier.exception is not None:   # seen before the Notifier reported it
                    self.recorder.on_error(self.notifier.exception)
                    continue
                silent = now - self.recorder.last_frame_wall_s
                if silent > self.silence_timeout_s:
                    if self.recorder.error_frames:
                        self.recorder._fail(f"no valid CAN frame for {silent:.1f} s but {self.recorder.error_frames} "
                                            "error frames: wrong bitrate (check --bitrate against the nodes) or bad termination")
                    else:
                        self.recorder._fail(f"no CAN frame for {silent:.1f} s: adapter unplugged, wrong bitrate, "
                                            "nodes unpowered, or the transport (e.g. socketcand server) died")
                    continue
                fd = self.recorder.latest.get((3, "force"))
                if fd is not None and self.recorder.last_frame_t_s is not None:
                    self._progress = self.live_step.update(self.recorder.last_frame_t_s, fd)
                if now >= next_status:
                    next_status = now + 1.0
                    self._status()
                if now >= next_health:
                    next_health = now + 1.0
                    with self.recorder.lock:
                        health = self.monitor.summary()
                        receive = self.recorder.receive_stats()
                    try:
                        _write_json_atomically(self.out_dir / HEALTH_FILE, {"running": True, "receive": receive,
                                                                            "nodes": health})
                    except OSError as exc:
                        self.recorder.write_failed(exc)
        except KeyboardInterrupt:
            reason = "interrupted by the operator"
        return self.stop(reason)

    def _status(self) -> None:
        """Once a second: the live view on a terminal that fits it, else the status line."""
        if self.status_stream is None:
            return
        r = self.recorder
        width = terminal_width(self.status_stream)
        live = width > LIVE_VIEW_WIDTH and _is_terminal(self.status_stream)
        now = time.monotonic()
        with r.lock:
            nodes, rows = [], []
            for nid, h in self.monitor.nodes.items():
                encoder = NODES[nid].kind is NodeKind.ENCODER
                value = r.latest.get((nid, "joint_angle" if encoder else "force"))
                faults = h.counter_gaps + h.checksum_failures + h.out_of_range + h.wrong_dlc
                state = "LOST" if h.lost else ("BABBLING" if h.babbling else "ok")
                nodes.append(NodeStatus(nid, NODES[nid].role, state, value, "deg" if encoder else "N", faults))
                if live:
                    before = self._view_counts.get(nid)
                    rate = (h.data_frames - before[0]) / (now - before[1]) if before and now > before[1] else None
                    self._view_counts[nid] = (h.data_frames, now)
                    if state == "ok":
                        state = {None: "-" if not h.frames else "ok", NODE_STOPPED: "STOPPED"}.get(h.node_state, "ok")
                    drops = self.monitor.data_clock[nid].dropouts + self.monitor.heartbeat_clock[nid].dropouts
                    rows.append(NodeLive(nid, VIEW_LABELS.get(NODES[nid].role, NODES[nid].role), state, rate,
                                         value, "deg" if encoder else "N", faults, drops))
            frames, progress, lag = r.frames, self._progress, r.lag_s
        try:
            if live:
                rate = None
                if self._view_frames is not None and now > self._view_frames[1]:
                    rate = (frames - self._view_frames[0]) / (now - self._view_frames[1])
                self._view_frames = (frames, now)
                lines = format_live_view(now - self._started_wall_s, rate, lag, rows, progress)
                self.status_stream.write(redraw(self._view_lines, lines))
                self.status_stream.flush()
                self._view_lines = len(lines)
            else:
                print(format_status(frames, nodes, progress, width), file=self.status_stream, flush=True)
        except OSError:   # the terminal went away (SIGHUP): record on without a status line
            self.status_stream = None

    def stop(self, reason: str = "stopped") -> LoggerResult:
        """Stop receiving, flush and close every file, convert if asked. Idempotent."""
        r = self.recorder
        if not self._stopped:
            self._stopped = True
            if self.notifier is not None:
                self.notifier.stop(timeout=2.0)
            with r.lock:
                if r.last_frame_t_s is not None:   # losses still going on are dropouts to the end
                    self.recorder._health_events(self.monitor.close(r.last_frame_t_s))
                try:
                    r.event(time.time(), "session_end", reason=reason, frames=r.frames)
                except OSError:
                    pass
            r.close()
            try:
                _write_json_atomically(self.out_dir / HEALTH_FILE, {
                    "running": False, "reason": reason, "frames": r.frames, "error_frames": r.error_frames,
                    "unknown_ids": r.unknown_ids, "receive": r.receive_stats(), "nodes": self.monitor.summary()})
            except OSError:
                pass
            for fmt in self.convert:
                try:
                    convert_raw_log(self.out_dir / RAW_LOG, self.out_dir / f"raw.{fmt}")
                except (OSError, ValueError, ImportError) as exc:   # the primary log stays valid
                    reason = f"{reason}; conversion to {fmt} failed: {exc}"
        ok = r.fatal is None
        return LoggerResult(r.fatal or reason, ok, r.frames, self.monitor.summary(), dict(r.unknown_ids), r.error_frames)


def convert_raw_log(source: Path, target: Path) -> int:
    """Convert the primary candump log to another python-can format (by suffix)."""
    n = 0
    with can.LogReader(source) as reader, can.Logger(target) as writer:
        for msg in reader:
            writer.on_message_received(msg)
            n += 1
    return n


def open_bus(interface: str, channel: str, bitrate: int | None = None, **options) -> can.BusABC:
    """Open a python-can bus with an error message a lab engineer can act on."""
    kwargs = dict(options)
    if bitrate:
        kwargs["bitrate"] = bitrate
    if interface == "virtual":
        kwargs.setdefault("preserve_timestamps", True)
    if interface == "slcan" and str(channel).startswith(("socket://", "rfc2217://")):
        kwargs.setdefault("sleep_after_open", 0)   # a TCP "adapter" needs no reset delay
    try:
        if interface == "socketcand":   # python-can's driver, told when the server closes the connection
            from ruvifist_hil.bench.socketcand_client import SocketcandBus
            return SocketcandBus(channel=channel, **kwargs)
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanInterfaceNotImplementedError, ImportError) as exc:
        raise LoggerError(f"CAN interface '{interface}' is not available here: {exc}") from None
    except (can.CanError, OSError, ValueError, TimeoutError) as exc:   # CanError: a failed handshake
        raise LoggerError(f"cannot open CAN interface '{interface}' channel '{channel}': {exc}") from None
