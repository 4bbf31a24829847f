"""Where the DBC lives, and the bench nodes it describes.

Frame ids follow the CANopen layout ``base + node id``; the DBC names every frame
``<Kind>_<node id>`` so that the node can be read from the name as well as from the id.
"""
from __future__ import annotations

import enum
import functools
from dataclasses import dataclass
from pathlib import Path

import cantools

#: the protocol's single source of truth
DBC_PATH: Path = Path(__file__).with_name("bench.dbc")

#: frame id bases (CANopen style: TPDO1, heartbeat, RSDO, TSDO)
DATA_BASE_ID = 0x180
HEARTBEAT_BASE_ID = 0x700
COMMAND_BASE_ID = 0x600
ACK_BASE_ID = 0x580


class NodeKind(enum.Enum):
    """What a bench node measures."""

    ENCODER = "encoder"
    LOAD_CELL = "load_cell"


@dataclass(frozen=True)
class Node:
    """One firmware node on the bench.

    Attributes
    ----------
    node_id : int
        CANopen-style node id (1..127), added to every frame-id base.
    kind : NodeKind
        Encoder (joint angle) or load cell (force).
    role : str
        What it measures on the rig, used as the ``node`` column of decoded CSV.
    """

    node_id: int
    kind: NodeKind
    role: str


#: the bench as built: two joint encoders, the disturbance load cell (Fd), the rope-tension cell
NODES: dict[int, Node] = {
    1: Node(1, NodeKind.ENCODER, "held_joint"),
    2: Node(2, NodeKind.ENCODER, "free_joint"),
    3: Node(3, NodeKind.LOAD_CELL, "disturbance"),
    4: Node(4, NodeKind.LOAD_CELL, "rope_tension"),
}


def data_frame_name(node_id: int) -> str:
    """Name of the periodic data frame of ``node_id`` (``EncoderData_1``, ``LoadCellData_3``)."""
    node = _node(node_id)
    return ("EncoderData_" if node.kind is NodeKind.ENCODER else "LoadCellData_") + str(node_id)


def heartbeat_frame_name(node_id: int) -> str:
    """Name of the heartbeat frame of ``node_id``."""
    return f"Heartbeat_{_node(node_id).node_id}"


def command_frame_name(node_id: int) -> str:
    """Name of the host-to-node command frame of ``node_id``."""
    return f"Command_{_node(node_id).node_id}"


def ack_frame_name(node_id: int) -> str:
    """Name of the node's acknowledgement of a command."""
    return f"CommandAck_{_node(node_id).node_id}"


def _node(node_id: int) -> Node:
    try:
        return NODES[node_id]
    except KeyError:
        raise ValueError(
            f"there is no bench node with id {node_id!r}; the bench has nodes "
            + ", ".join(f"{n.node_id} ({n.role})" for n in NODES.values())
        ) from None


def cycle_time_s(frame_name: str) -> float | None:
    """Nominal period of a periodic frame, from the DBC's ``GenMsgCycleTime`` (ms), in s."""
    ms = load_database().get_message_by_name(frame_name).cycle_time
    return ms / 1000.0 if ms else None


@functools.cache
def load_database() -> cantools.database.can.Database:
    """Load ``bench.dbc`` once (strict: overlapping signals or bad ranges are errors)."""
    return cantools.database.load_file(DBC_PATH, strict=True)
