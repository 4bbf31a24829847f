"""Values shared by every service: who a message came from, where an answer goes.

Services are sans-IO: ``handle(msg, peer, now) -> list[Out]`` and ``poll(now) -> list[Out]``.
An :class:`Out` names a message and its destination (one peer, or a broadcast to every peer of
the links in a :class:`Scope`). The link layer packs, signs and sends; services never touch a
socket or a clock.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Hashable, NamedTuple

from pymavlink.dialects.v20 import common as mavlink

SYSTEM_ID = 1
COMPONENT_ID = mavlink.MAV_COMP_ID_AUTOPILOT1


class Role(enum.Enum):
    """What a link is for: ground stations, or the controller process (HIL)."""

    GCS = "gcs"
    CONTROLLER = "controller"


class Scope(enum.Enum):
    """Which links a broadcast goes to."""

    ALL = "all"
    GCS = "gcs"
    CONTROLLER = "controller"

    def includes(self, role: Role) -> bool:
        return self is Scope.ALL or self.value == role.value


@dataclass(frozen=True)
class Peer:
    """One remote end: a link (by index and role) and the transport's peer key on it."""

    link: int
    key: Hashable
    role: Role = Role.GCS
    sysid: int = 255
    compid: int = 0

    @property
    def where(self) -> str:
        """A short description for STATUSTEXT / logs, e.g. ``GCS 255/190 on link 0``."""
        return f"{self.role.value} {self.sysid}/{self.compid} on link {self.link}"

    def same_endpoint(self, other: "Peer | None") -> bool:
        return other is not None and (self.link, self.key, self.sysid, self.compid) == (
            other.link, other.key, other.sysid, other.compid)


class Out(NamedTuple):
    """A message to send: to ``peer`` if given, else broadcast to the links in ``scope``.

    A NamedTuple rather than a dataclass: one is built per message sent, on the hot path."""

    msg: mavlink.MAVLink_message
    peer: Peer | None = None
    scope: Scope = Scope.ALL


STATUSTEXT_LEN = 50


def statustext(text: str, severity: int = mavlink.MAV_SEVERITY_INFO, peer: Peer | None = None,
               scope: Scope = Scope.ALL, chunk_id: int = 0) -> list[Out]:
    """STATUSTEXT message(s) for ``text``, split into 50-character chunks (MAVLink 2 id/chunk_seq).

    Parameters
    ----------
    text : str
        Words a lab engineer understands.
    severity : int
        MAV_SEVERITY_*.
    chunk_id : int
        Non-zero id tying chunks of a long text together (required when it needs several).
    """
    raw = text.encode("utf-8", "replace")
    if len(raw) <= STATUSTEXT_LEN:
        return [Out(mavlink.MAVLink_statustext_message(severity, raw, 0, 0), peer, scope)]
    chunks = [raw[i:i + STATUSTEXT_LEN] for i in range(0, len(raw), STATUSTEXT_LEN)]
    cid = chunk_id or (hash(text) & 0xFFFF) or 1
    return [Out(mavlink.MAVLink_statustext_message(severity, c, cid, i), peer, scope)
            for i, c in enumerate(chunks)]


def addressed_to_us(msg: mavlink.MAVLink_message, system_id: int = SYSTEM_ID,
                    component_id: int = COMPONENT_ID) -> bool:
    """True if the message has no target, or targets this system (0 = broadcast) and component."""
    ts = getattr(msg, "target_system", None)
    if ts is None:
        ts = getattr(msg, "target", None) if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_MANUAL_CONTROL else None
    return targets_us(ts, getattr(msg, "target_component", None), system_id, component_id)


def targets_us(target_system: int | None, target_component: int | None, system_id: int = SYSTEM_ID,
               component_id: int = COMPONENT_ID) -> bool:
    """True if these target ids (None: the message has no such field) include this system
    (0 = broadcast) and component."""
    if target_system is not None and target_system not in (0, system_id):
        return False
    return target_component is None or target_component in (0, component_id)
