"""Blocking ground-station mission client over a pymavlink ``mavutil`` connection.

A thin driver of the sans-IO transfers in :mod:`ruvifist_hil.mavlink.mission_client` (which hold
the protocol, its timeouts and retries): it sends what they say, reads with ``recv_match`` until
their next deadline and hands them what arrives. Used by the demo, the tests and the tools.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.mission_client import Download, Timeouts, Transfer, Upload
from ruvifist_hil.mission.items import MissionItem


class MissionTransferError(RuntimeError):
    """A transfer that failed; ``result`` is the MAV_MISSION_RESULT (or None on timeout)."""

    def __init__(self, message: str, result: int | None = None) -> None:
        super().__init__(message)
        self.result = result


@dataclass
class MissionClient:
    """Mission upload/download against ``target_system``/``target_component``.

    Parameters
    ----------
    conn : pymavlink mavfile
        An open connection (``mavutil.mavlink_connection(...)``).
    timeout_s, item_timeout_s, retries
        The spec's 1.5 s, 0.25 s and 5 retries by default. A blocking reader waits twice
        ``item_timeout_s`` for a downloaded item and four times for the vehicle's next request
        after an uploaded item (the vehicle re-requests a lost one itself).
    """

    conn: object
    target_system: int = 1
    target_component: int = 1
    timeout_s: float = 1.5
    item_timeout_s: float = 0.25
    retries: int = 5
    legacy: bool = False

    def _transfer(self, cls, mission_type: int, **kw) -> Transfer:
        return cls(target=(self.target_system, self.target_component), mission_type=mission_type,
                   timeouts=Timeouts(self.timeout_s, 2 * self.item_timeout_s, 4 * self.item_timeout_s, self.retries),
                   own_system=self.conn.mav.srcSystem, legacy=self.legacy, **kw)

    def _run(self, transfer: Transfer) -> Transfer:
        """Drive ``transfer`` to its end on the connection."""
        send = self.conn.mav.send
        for msg in transfer.start(time.monotonic()):
            send(msg)
        while not transfer.done:
            left = transfer.next_deadline() - time.monotonic()
            m = self.conn.recv_match(type=list(transfer.WANTS), blocking=True, timeout=left) if left > 0 else None
            out = transfer.handle(m, time.monotonic()) if m is not None else transfer.poll(time.monotonic())
            for msg in out:
                send(msg)
        return transfer

    def _item_msg(self, it: MissionItem):
        """The MISSION_ITEM_INT (``legacy``: MISSION_ITEM) this client uploads ``it`` as."""
        return self._transfer(Upload, it.mission_type)._item(it)

    def upload(self, items: list[MissionItem] | tuple[MissionItem, ...],
               mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> int:
        """Upload; returns the vehicle's MAV_MISSION_RESULT (raises only on silence)."""
        up = self._run(self._transfer(Upload, mission_type, items=items))
        if up.result is None:
            raise MissionTransferError(f"mission upload: {up.error}")
        return up.result

    def download(self, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION,
                 send_ack: bool = True) -> list[MissionItem]:
        """Download the vehicle's mission (raises MissionTransferError on NACK or silence)."""
        down = self._run(self._transfer(Download, mission_type, ack=send_ack))
        if down.error is not None:
            raise MissionTransferError(f"mission download: {down.error}", down.result)
        return down.items
