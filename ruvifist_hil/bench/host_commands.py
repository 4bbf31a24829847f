"""Host commands to the bench nodes (tare, zero encoder, set publish rate), acknowledged.

The logger's receive thread hands every ``CommandAck_n`` to :meth:`HostCommands.on_ack`; the
caller of :meth:`HostCommands.send` waits for the ack with the same node, command and sequence
number, or gets a :class:`CommandError` saying that the node did not answer.
"""
from __future__ import annotations

import enum
import itertools
import threading

import can

from firmware_protocol import codec
from firmware_protocol.database import COMMAND_BASE_ID, NODES, command_frame_name


class Command(enum.IntEnum):
    TARE = 1
    ZERO_ENCODER = 2
    SET_PUBLISH_RATE = 3


class Result(enum.IntEnum):
    ACCEPTED = 0
    NOT_SUPPORTED = 1
    NOT_STABLE = 2
    ARGUMENT_OUT_OF_RANGE = 3
    BUSY = 4


def result_name(result: Result | int) -> str:
    """ACCEPTED, BUSY, ... or "unknown result code N" for a code this host does not know."""
    return result.name if isinstance(result, Result) else f"unknown result code {result}"


class CommandError(RuntimeError):
    """A command could not be sent or was not acknowledged in time."""


class HostCommands:
    """Send commands on ``bus`` and match the acknowledgements."""

    def __init__(self, bus: can.BusABC):
        self.bus = bus
        self._sequence = itertools.count(1)
        self._acks: dict[tuple[int, int, int], Result] = {}
        self._cond = threading.Condition()

    def on_ack(self, node_id: int, signals: dict) -> None:
        """Called by the receiver for every CommandAck frame."""
        key = (node_id, int(signals["CommandCode"]), int(signals["Sequence"]))
        code = int(signals["Result"])
        with self._cond:  # a code this host does not know (newer firmware) stays a number
            self._acks[key] = Result(code) if code in Result._value2member_map_ else code
            if len(self._acks) > 256:
                self._acks.pop(next(iter(self._acks)))
            self._cond.notify_all()

    def send(self, node_id: int, command: Command, publish_rate_hz: float = 0,
             timeout_s: float = 1.0) -> Result | int:
        """Send one command and wait for its acknowledgement (a :class:`Result`, or the raw code
        if the node answered one this host does not know; see :func:`result_name`).

        Raises
        ------
        CommandError
            Unknown node, or no acknowledgement within ``timeout_s``.
        firmware_protocol.SignalRangeError
            ``publish_rate_hz`` outside 0..1000 Hz (nothing is sent).
        """
        if node_id not in NODES:
            raise CommandError(f"there is no bench node {node_id}; nodes are {sorted(NODES)}")
        sequence = next(self._sequence) % 256
        data = codec.encode(command_frame_name(node_id), {
            "CommandCode": int(command), "Sequence": sequence, "PublishRate": publish_rate_hz})
        self.bus.send(can.Message(arbitration_id=COMMAND_BASE_ID + node_id, data=data, is_extended_id=False))
        key = (node_id, int(command), sequence)
        with self._cond:
            if not self._cond.wait_for(lambda: key in self._acks, timeout_s):
                raise CommandError(f"node {node_id} ({NODES[node_id].role}) did not acknowledge "
                                   f"{command.name} within {timeout_s:g} s: is it powered and on the bus?")
            return self._acks.pop(key)
