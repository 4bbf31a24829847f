"""Say what a command is waiting for, instead of waiting in silence.

A command that waits on something outside it (a vehicle's first HEARTBEAT, a TCP server that
does not accept, a child process compiling its kernels) says so after ``FIRST_S`` and then every
``REPEAT_S``, with what to check: the operator learns in seconds that a port or a process is
wrong, not after minutes of a blank terminal.
"""
from __future__ import annotations

import math
from typing import Callable

FIRST_S = 2.0
REPEAT_S = 10.0


class WaitNotice:
    """``check(now, what)`` once per loop: ``what`` is the text of the wait (None when nothing is
    awaited, which re-arms the notice); ``say(text)`` is called after ``first_s`` of one wait,
    then every ``repeat_s``."""

    def __init__(self, say: Callable[[str], None], first_s: float = FIRST_S, repeat_s: float = REPEAT_S) -> None:
        self.say = say
        self.first_s = first_s
        self.repeat_s = repeat_s
        self._since: float | None = None
        self._next = math.inf

    def check(self, now: float, what: str | None) -> None:
        if what is None:
            self._since, self._next = None, math.inf
            return
        if self._since is None:
            self._since, self._next = now, now + self.first_s
        if now >= self._next:
            self._next = now + self.repeat_s
            self.say(f"{what} (waiting {now - self._since:.0f} s)")


__all__ = ["WaitNotice", "FIRST_S", "REPEAT_S"]
