"""The bench-node emulator: a scripted test played by all four nodes on any python-can bus.

Simulated time drives everything: the rig model moves with the scripted load, each node
publishes at its own rate, faults fire at their scripted times. Frame timestamps are the
simulated times (offset to the epoch), so a receiver that keeps them (``preserve_timestamps``
on the virtual bus, socketcand's own timestamps) sees the same session at any ``speed``.
``speed=1`` paces frames in real time, ``speed=0`` sends as fast as the bus takes them.
The run ends, at the end of the script or when stopped, as a CANopen node stops: each node
sends one heartbeat in state STOPPED, which tells the logger the session ended normally.
"""
from __future__ import annotations

import bisect
import heapq
import random
import threading
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field, replace

import can

from firmware_protocol.database import COMMAND_BASE_ID, NODES, NodeKind
from ruvifist_hil.bench.nodes import NODE_STOPPED, EmulatedNode, EncoderNode, LoadCellNode
from ruvifist_hil.bench.rig_model import RigModel
from ruvifist_hil.bench.script import Script

HELD_JOINT, FREE_JOINT, DISTURBANCE, TENSION = 1, 2, 3, 4
HEARTBEAT_PERIOD_S = 0.1
WRONG_DLC_LENGTH = 6
STOP_POLL_S = 0.05
#: faults of the bench protocol's counter and checksum, which CANopen PDOs do not have
CANOPEN_UNPLAYABLE = {"counter_gap", "bad_checksum", "wrong_dlc"}
#: CANopen mode: how long the nodes wait, pre-operational, for the NMT master's start
NMT_WAIT_S = 30.0


@dataclass
class EmulationSummary:
    """What the emulator did: ground truth for the logger's counters."""

    duration_s: float = 0.0
    frames_sent: int = 0
    frames_by_node: Counter = field(default_factory=Counter)
    injected: dict[int, Counter] = field(default_factory=lambda: defaultdict(Counter))
    acks_sent: int = 0

    def as_dict(self) -> dict:
        return {"duration_s": self.duration_s, "frames_sent": self.frames_sent,
                "frames_by_node": {str(k): v for k, v in self.frames_by_node.items()},
                "injected": {str(k): dict(v) for k, v in self.injected.items()},
                "acks_sent": self.acks_sent}


class _LoadProfile:
    def __init__(self, script: Script):
        points = script.profile()
        self.t = [p[0] for p in points]
        self.f = [p[1] for p in points]
        self.retensions = [(p[0], p[2]) for p in points if p[2] is not None]

    def force_n(self, t_s: float) -> float:
        i = bisect.bisect_right(self.t, t_s)
        if i <= 0:
            return self.f[0]
        if i >= len(self.t):
            return self.f[-1]
        t0, t1, f0, f1 = self.t[i - 1], self.t[i], self.f[i - 1], self.f[i]
        return f0 if t1 <= t0 else f0 + (f1 - f0) * (t_s - t0) / (t1 - t0)


class BenchEmulator:
    """Plays a :class:`Script` on a bus.

    Parameters
    ----------
    bus
        Anything with python-can's ``send(msg)`` and ``recv(timeout)`` (a ``can.BusABC`` or
        :class:`~ruvifist_hil.bench.socketcand_server.SocketcandServer`).
    script : Script
    speed : float
        Simulated seconds per wall-clock second; 0 for as fast as possible.
    """

    def __init__(self, bus, script: Script, speed: float = 1.0, t0_epoch_s: float | None = None,
                 protocol: str = "bench"):
        if speed < 0:
            raise ValueError(f"speed must be >= 0 (0 = as fast as possible), got {speed}")
        if protocol not in ("bench", "canopen"):
            raise ValueError(f"protocol must be bench or canopen, got {protocol!r}")
        #: CANopen mode: the nodes are a CiA 406 encoder / CiA 404 load cell each, per the EDS
        #: files in firmware_protocol/canopen; they boot pre-operational, send TPDO1 only once
        #: an NMT start reached them, and heartbeats of one byte (CiA 301)
        self.canopen = None
        unplayable = {f.kind for f in script.faults} & (CANOPEN_UNPLAYABLE if protocol == "canopen" else {"nmt_stop"})
        if unplayable:
            raise ValueError(f"the {protocol} protocol cannot play the fault(s) {', '.join(sorted(unplayable))}"
                             + (" (CANopen PDOs carry no counter or checksum)" if protocol == "canopen"
                                else " (nmt_stop is for --protocol canopen)"))
        if protocol == "canopen":
            from ruvifist_hil.bench.canopen_nodes import PRE_OPERATIONAL, load_nodes
            self.canopen = load_nodes()
            self.nmt_state = dict.fromkeys(self.canopen, PRE_OPERATIONAL)
        self.bus = bus
        self.script = script
        self.speed = speed
        self.t0_epoch_s = time.time() if t0_epoch_s is None else t0_epoch_s
        self.rng = random.Random(script.seed)
        self.rig = RigModel(script.params, 0.0)
        self.profile = _LoadProfile(script)
        self._retension_index = 0
        self.fd_n = 0.0
        self.nodes: dict[int, EmulatedNode] = {}
        for node_id, node in NODES.items():
            if node.kind is NodeKind.ENCODER:
                read = (lambda: self.rig.opening_rad) if node_id == FREE_JOINT else (lambda: self.rig.params.rest_opening_rad)
                self.nodes[node_id] = EncoderNode(node_id, self.rng, read, script.angle_noise_deg)
            else:
                read = (lambda: self.fd_n) if node_id == DISTURBANCE else (lambda: self.rig.rope_tension_n)
                self.nodes[node_id] = LoadCellNode(node_id, self.rng, read, script.force_noise_n)
        self.summary = EmulationSummary()
        self._pending = {n: Counter() for n in self.nodes}

    # -- simulation ---------------------------------------------------------------------
    def _advance_rig(self, t_s: float) -> None:
        while (self._retension_index < len(self.profile.retensions)
               and self.profile.retensions[self._retension_index][0] <= t_s):
            self.rig.apply(0.0)
            self.rig.retension(self.profile.retensions[self._retension_index][1])
            slip = self.script.tests[self._retension_index].slip_loss_per_n
            self.rig.params = replace(self.script.params, slip_loss_per_n=slip) if slip is not None else self.script.params
            self._retension_index += 1
        self.fd_n = self.profile.force_n(t_s)
        self.rig.apply(self.fd_n)

    def _active(self, node_id: int, kind: str, t_s: float):
        for f in self.script.faults:
            if f.node_id == node_id and f.kind == kind and f.at_s <= t_s < f.at_s + f.duration_s:
                return f
        return None

    def _send(self, frame_id: int, data: bytes, t_s: float, node_id: int) -> None:
        msg = can.Message(arbitration_id=frame_id, data=data, is_extended_id=False,
                          timestamp=self.t0_epoch_s + t_s)
        self.bus.send(msg)
        self.summary.frames_sent += 1
        self.summary.frames_by_node[node_id] += 1

    def _data(self, node: EmulatedNode, t_s: float) -> None:
        nid = node.node_id
        injected, pending = self.summary.injected[nid], self._pending[nid]
        for f in self.script.faults:   # arm one-shot faults whose time has come
            key = ("armed", id(f))
            if f.node_id == nid and f.at_s <= t_s and not pending[key] and f.kind not in ("dropout", "babbling", "nmt_stop"):
                pending[key] = 1
                pending[f.kind] += f.frames
        if self._dropped(nid, "data", t_s):
            node.next_counter()          # the node runs on; its frames just do not arrive
            injected["dropped_data_frames"] += 1
            return
        if pending["counter_gap"]:
            skip = pending.pop("counter_gap")
            node.counter = (node.counter + skip) % 16
            injected["counter_gaps"] += 1
            injected["missing_frames"] += skip
        kwargs = {}
        for kind, arg, value in (("bad_checksum", "corrupt_checksum", True),
                                 ("out_of_range", "out_of_range", True),
                                 ("wrong_dlc", "truncate_to", WRONG_DLC_LENGTH)):
            if pending[kind]:
                pending[kind] -= 1
                injected[kind] += 1
                kwargs[arg] = value
                break
        if self.canopen is not None:
            self._canopen_data(node, t_s, bool(kwargs.get("out_of_range")))
            return
        frame_id, data = node.data_frame(t_s, **kwargs)
        self._send(frame_id, data, t_s, nid)

    def _canopen_data(self, node: EmulatedNode, t_s: float, overload: bool) -> None:
        from ruvifist_hil.bench.canopen_nodes import OPERATIONAL
        nid = node.node_id
        if self._canopen_state(nid, t_s) != OPERATIONAL:   # pre-operational or stopped: no PDOs
            self.summary.injected[nid]["dropped_data_frames"] += self._injected_stop(nid, t_s)
            return
        values = node.values(t_s)   # the same readings, in the same order, as the bench protocol's
        co = self.canopen[nid]
        if node.node.kind is NodeKind.ENCODER:
            data = co.encode(values["Angle"])
        else:
            data = co.encode(2500.0 if overload else values["Force"], 0x02 if overload else 0)
        self._send(co.cob_id, data, t_s, nid)

    def _injected_stop(self, nid: int, t_s: float) -> int:
        """1 if node ``nid`` is STOPPED by a scripted nmt_stop now (a frame it did not send)."""
        return int(self._active(nid, "nmt_stop", t_s) is not None)

    def _dropped(self, node_id: int, stream: str, t_s: float) -> bool:
        f = self._active(node_id, "dropout", t_s)
        return f is not None and f.stream in ("all", stream)

    def _heartbeat(self, node: EmulatedNode, t_s: float) -> None:
        if self._dropped(node.node_id, "heartbeat", t_s):
            self.summary.injected[node.node_id]["dropped_heartbeats"] += 1
        elif self.canopen is not None:
            self._send(0x700 + node.node_id, bytes([self._canopen_state(node.node_id, t_s)]), t_s, node.node_id)
        else:
            self._send(*node.heartbeat(t_s), t_s, node.node_id)

    def _canopen_state(self, nid: int, t_s: float) -> int:
        """The NMT state, with a scripted nmt_stop (the node stops by itself for a while)."""
        from ruvifist_hil.bench.canopen_nodes import OPERATIONAL, STOPPED
        stop = self._active(nid, "nmt_stop", t_s)
        if stop is not None and self.nmt_state[nid] == OPERATIONAL:
            self.nmt_state[nid] = STOPPED
            self._stopped_by_fault = getattr(self, "_stopped_by_fault", set()) | {nid}
        elif stop is None and nid in getattr(self, "_stopped_by_fault", set()):
            self.nmt_state[nid] = OPERATIONAL
            self._stopped_by_fault.discard(nid)
        return self.nmt_state[nid]

    def _await_nmt_start(self, stop, timeout_s: float = NMT_WAIT_S) -> None:
        """The script's clock starts once the NMT master started every node (or after
        ``timeout_s`` of wall time: then the nodes stay pre-operational until it does)."""
        from ruvifist_hil.bench.canopen_nodes import OPERATIONAL
        deadline = time.monotonic() + timeout_s
        while not stop.is_set() and time.monotonic() < deadline:
            self._serve_commands(0.0)
            if all(state == OPERATIONAL for state in self.nmt_state.values()):
                return
            time.sleep(0.01)

    def _nmt(self, data: bytes) -> None:
        """A CiA 301 NMT command from the host: start, stop, pre-operational (node id 0: all)."""
        from ruvifist_hil.bench.canopen_nodes import (
            NMT_PRE_OPERATIONAL, NMT_START, NMT_STOP, OPERATIONAL, PRE_OPERATIONAL, STOPPED,
        )
        if len(data) != 2:
            return
        new = {NMT_START: OPERATIONAL, NMT_STOP: STOPPED, NMT_PRE_OPERATIONAL: PRE_OPERATIONAL}.get(data[0])
        if new is None:
            return
        for nid in self.nmt_state:
            if data[1] in (0, nid):
                self.nmt_state[nid] = new

    def _serve_commands(self, t_s: float) -> None:
        while True:
            msg = self.bus.recv(0.0)
            if msg is None:
                return
            if self.canopen is not None:
                if msg.arbitration_id == 0 and not msg.is_extended_id:
                    self._nmt(bytes(msg.data))
                continue
            node = self.nodes.get(msg.arbitration_id - COMMAND_BASE_ID)
            if node is None or msg.is_extended_id:
                continue
            try:
                frame_id, data = node.command(bytes(msg.data))
            except ValueError:
                continue  # malformed command: a real node ignores it
            self._send(frame_id, data, t_s, node.node_id)
            self.summary.acks_sent += 1

    def _stop_nodes(self, t_s: float) -> None:
        if self.canopen is not None:   # CANopen sensors just go quiet (the host decides the end)
            return
        for nid, node in self.nodes.items():
            self._send(*node.heartbeat(t_s, NODE_STOPPED), t_s, nid)

    @staticmethod
    def _sleep(delay_s: float, stop) -> bool:
        """Sleep unless ``stop`` gets set (polled: a signal handler sets it, and must not wait
        for a lock the interrupted thread holds). True if stopped."""
        end = time.monotonic() + delay_s
        while not stop.is_set():
            left = end - time.monotonic()
            if left <= 0:
                return False
            time.sleep(min(left, STOP_POLL_S))
        return True

    def run(self, stop=None) -> EmulationSummary:
        """Play the whole script, or until ``stop.is_set()`` (a :class:`threading.Event`, or
        any flag with ``is_set``); then stop the nodes; return the ground truth."""
        stop = stop or threading.Event()
        end_s = self.script.duration_s
        for f in self.script.faults:
            if f.kind == "dropout":   # "dropouts" are whole-node losses (the logger's timeouts)
                self.summary.injected[f.node_id]["dropouts" if f.stream == "all" else f"{f.stream}_dropouts"] += 1
            elif f.kind == "babbling":
                self.summary.injected[f.node_id]["babbling"] += 1
        queue: list[tuple[float, int, str, int]] = []
        seq = 0
        if self.canopen is not None:   # CiA 301 boot-up message: each node enters pre-operational
            for nid in self.nodes:
                self._send(0x700 + nid, b"\x00", 0.0, nid)
            self._await_nmt_start(stop)
        for nid, node in self.nodes.items():
            heapq.heappush(queue, (0.001 * nid, seq, "data", nid)); seq += 1
            heapq.heappush(queue, (0.0005 * nid, seq, "heartbeat", nid)); seq += 1
        wall0 = time.monotonic()
        while queue and not stop.is_set():
            t_s, _, what, nid = heapq.heappop(queue)
            if t_s > end_s:
                break
            if self.speed > 0:
                delay = wall0 + t_s / self.speed - time.monotonic()
                if delay > 0 and self._sleep(delay, stop):
                    break
            self._advance_rig(t_s)
            node = self.nodes[nid]
            if what == "data":
                if node.publish_rate_hz > 0:
                    self._data(node, t_s)
                babble = self._active(nid, "babbling", t_s)
                rate = babble.rate_hz if babble else (node.publish_rate_hz or 10.0)
                heapq.heappush(queue, (t_s + 1.0 / rate, seq, "data", nid))
            else:
                self._heartbeat(node, t_s)
                self._serve_commands(t_s)
                heapq.heappush(queue, (t_s + HEARTBEAT_PERIOD_S, seq, "heartbeat", nid))
            seq += 1
        self.summary.duration_s = min(end_s, t_s if queue else end_s)
        self._stop_nodes(self.summary.duration_s)
        return self.summary
