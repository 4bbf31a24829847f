"""Emulated firmware nodes: what each bench node puts on the bus and how it answers commands.

Each node builds its frames with :mod:`firmware_protocol` (so quantisation is the protocol's)
and adds sensor noise and ADC quantisation of its own. Nodes are sans-IO: ``data_frame(t)``
and ``heartbeat(t)`` return (frame id, payload) pairs; ``command(payload)`` returns the ack.
"""
from __future__ import annotations

import math
import random

from firmware_protocol import codec
from firmware_protocol.database import (
    ACK_BASE_ID, DATA_BASE_ID, HEARTBEAT_BASE_ID, NODES, NodeKind, ack_frame_name,
    data_frame_name, heartbeat_frame_name, load_database,
)

FIRMWARE_VERSION = (1, 2)
NODE_OPERATIONAL, NODE_STOPPED = 5, 4   # heartbeat NodeState (bench.dbc NodeStateTable)
TARE, ZERO_ENCODER, SET_PUBLISH_RATE = 1, 2, 3
ACCEPTED, NOT_SUPPORTED, NOT_STABLE, ARGUMENT_OUT_OF_RANGE = 0, 1, 2, 3
#: load-cell ADC sensitivity and the unloaded cell's offset
ADC_N_PER_COUNT = 0.0005
ADC_ZERO_OFFSET_COUNTS = 12_345


class EmulatedNode:
    """Common part: counter, publish rate, heartbeat, the fault hooks."""

    def __init__(self, node_id: int, rng: random.Random):
        self.node_id = node_id
        self.node = NODES[node_id]
        self.rng = rng
        self.counter = 0
        cycle_ms = load_database().get_message_by_name(data_frame_name(node_id)).cycle_time
        self.publish_rate_hz = 1000.0 / cycle_ms
        self.data_id = DATA_BASE_ID + node_id
        self.data_name = data_frame_name(node_id)

    def next_counter(self) -> int:
        c = self.counter
        self.counter = (self.counter + 1) % 16
        return c

    def heartbeat(self, t_s: float, state: int = NODE_OPERATIONAL) -> tuple[int, bytes]:
        return HEARTBEAT_BASE_ID + self.node_id, codec.encode(heartbeat_frame_name(self.node_id), {
            "NodeState": state, "FaultBits": 0, "FirmwareMajor": FIRMWARE_VERSION[0],
            "FirmwareMinor": FIRMWARE_VERSION[1], "Uptime": min(t_s, 4294967.295)})

    def values(self, t_s: float) -> dict[str, float]:
        raise NotImplementedError

    def out_of_range_values(self, t_s: float) -> dict[str, float]:
        raise NotImplementedError

    def data_frame(self, t_s: float, *, out_of_range: bool = False, corrupt_checksum: bool = False,
                   truncate_to: int | None = None) -> tuple[int, bytes]:
        counter = self.next_counter()
        if out_of_range or corrupt_checksum:
            values = self.out_of_range_values(t_s) if out_of_range else self.values(t_s)
            data = codec.encode_unchecked(self.data_name, values, counter=counter,
                                          corrupt_checksum=corrupt_checksum)
        else:
            data = codec.encode(self.data_name, self.values(t_s), counter=counter)
        return self.data_id, data[:truncate_to] if truncate_to is not None else data

    def command(self, payload: bytes) -> tuple[int, bytes]:
        """Handle a host command frame; return the acknowledgement frame."""
        frame = codec.decode(0x600 + self.node_id, payload)
        code, seq = int(frame.signals["CommandCode"]), int(frame.signals["Sequence"])
        rate = frame.signals["PublishRate"]
        if code == SET_PUBLISH_RATE:
            if not 0 <= rate <= 1000:
                result = ARGUMENT_OUT_OF_RANGE
            else:
                self.publish_rate_hz = float(rate)
                result = ACCEPTED
        else:
            result = self.special_command(code)
        return ACK_BASE_ID + self.node_id, codec.encode(ack_frame_name(self.node_id), {
            "CommandCode": code, "Sequence": seq, "Result": result,
            "PublishRate": round(self.publish_rate_hz)})

    def special_command(self, code: int) -> int:
        return NOT_SUPPORTED


class EncoderNode(EmulatedNode):
    """A joint encoder: angle (noise, then the protocol's 0.0001 deg), rate by differencing."""

    def __init__(self, node_id: int, rng: random.Random, read_angle_rad, noise_deg: float):
        super().__init__(node_id, rng)
        assert self.node.kind is NodeKind.ENCODER
        self.read_angle_rad = read_angle_rad
        self.noise_deg = noise_deg
        self.zero_offset_deg = 0.0
        self.zero_set = 0
        self._last: tuple[float, float] | None = None

    def values(self, t_s: float) -> dict[str, float]:
        angle = math.degrees(self.read_angle_rad()) + self.rng.gauss(0.0, self.noise_deg) - self.zero_offset_deg
        rate = 0.0
        if self._last is not None and t_s > self._last[0]:
            rate = max(-300.0, min(300.0, (angle - self._last[1]) / (t_s - self._last[0])))
        self._last = (t_s, angle)
        return {"ZeroSet": self.zero_set, "Angle": max(-360.0, min(360.0, angle)), "AngularRate": rate}

    def out_of_range_values(self, t_s: float) -> dict[str, float]:
        return {"ZeroSet": self.zero_set, "Angle": 400.0, "AngularRate": 0.0}

    def special_command(self, code: int) -> int:
        if code != ZERO_ENCODER:
            return NOT_SUPPORTED
        self.zero_offset_deg += self.values(0.0)["Angle"]
        self.zero_set = 1
        self._last = None
        return ACCEPTED


class LoadCellNode(EmulatedNode):
    """A load cell: 24-bit ADC with an offset, tare, 0.001 N in the frame."""

    def __init__(self, node_id: int, rng: random.Random, read_force_n, noise_n: float):
        super().__init__(node_id, rng)
        assert self.node.kind is NodeKind.LOAD_CELL
        self.read_force_n = read_force_n
        self.noise_n = noise_n
        self.tare_counts = ADC_ZERO_OFFSET_COUNTS   # tared at power-up, as the lab does
        self.tare_state = 1
        self._recent: list[float] = []

    def raw_counts(self) -> int:
        force = self.read_force_n() + self.rng.gauss(0.0, self.noise_n)
        counts = round(force / ADC_N_PER_COUNT) + ADC_ZERO_OFFSET_COUNTS
        return max(-8388608, min(8388607, counts))

    def values(self, t_s: float) -> dict[str, float]:
        raw = self.raw_counts()
        self._recent = (self._recent + [raw])[-20:]
        force = max(-2000.0, min(2000.0, (raw - self.tare_counts) * ADC_N_PER_COUNT))
        return {"TareState": self.tare_state, "Overload": int(abs(force) >= 2000.0), "Force": force, "RawAdc": raw}

    def out_of_range_values(self, t_s: float) -> dict[str, float]:
        return {"TareState": self.tare_state, "Overload": 1, "Force": 2500.0, "RawAdc": self.raw_counts()}

    def special_command(self, code: int) -> int:
        if code != TARE:
            return NOT_SUPPORTED
        if len(self._recent) < 5 or (max(self._recent) - min(self._recent)) * ADC_N_PER_COUNT > 1.0:
            return NOT_STABLE   # tare only a steady signal (cf. CiA 461 practice)
        self.tare_counts = round(sum(self._recent) / len(self._recent))
        return ACCEPTED
