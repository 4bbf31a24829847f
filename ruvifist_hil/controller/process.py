"""The controller process's loop: one MAVLink link (a connection string), the sans-IO node.

The same code runs against the simulator on loopback (``udpout:127.0.0.1:PORT``) and against
the vehicle over a serial port or TCP: only the connection string changes.
"""
from __future__ import annotations

import select
import time
from typing import Callable

from ..mavlink.link import Link
from ..mavlink.message import Role
from ..mavlink.url import parse_url
from .node import ControllerNode

SYSTEM_ID = 1
COMPONENT_ID = 191  # MAV_COMP_ID_ONBOARD_COMPUTER: a companion computer of vehicle 1


def _identity(mav) -> None:
    mav.srcSystem = SYSTEM_ID
    mav.srcComponent = COMPONENT_ID


class ControllerProcess:
    """A :class:`ControllerNode` on a link.

    Parameters
    ----------
    url : str
        pymavlink-style connection string of the vehicle (``udpout:``, ``udpin:``, ``tcp:``,
        ``tcpin:``, serial ``/dev/ttyUSB0,57600``).
    node : ControllerNode
    clock : callable
        Monotonic clock, s.
    """

    def __init__(self, url: str, node: ControllerNode, clock: Callable[[], float] = time.monotonic) -> None:
        self.node = node
        self.clock = clock
        self.link = Link.open(parse_url(url), 0, Role.CONTROLLER, configure_codec=_identity)
        self.running = False

    def send(self, msgs) -> None:
        for m in msgs:
            self.link.send(m)

    def run_once(self, max_wait_s: float = 0.05) -> None:
        now = self.clock()
        self.send(self.node.poll(now))
        wait = max(0.0, min(max_wait_s, self.node.next_deadline() - self.clock()))
        fds = self.link.filenos()
        if fds:
            ready, _, _ = select.select(fds, [], [], wait)
        else:  # a TCP link that is reconnecting
            time.sleep(wait)
            ready = []
        if ready:
            node, send = self.node, self.send
            for _, msg in self.link.receive():
                send(node.handle(msg, self.clock()))

    def run(self, should_stop: Callable[[], bool] = lambda: False) -> None:
        self.running = True
        try:
            while self.running and not should_stop():
                self.run_once()
        finally:
            self.close()

    def stop(self) -> None:
        self.running = False

    def close(self) -> None:
        self.link.close()
