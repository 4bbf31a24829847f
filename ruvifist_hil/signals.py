"""SIGTERM and SIGHUP end a command exactly as Ctrl-C does.

A service manager stops a run with SIGTERM, a closed terminal or SSH session sends SIGHUP, an
operator types Ctrl-C (SIGINT). Python only turns the last into ``KeyboardInterrupt``; the
others kill the process where it stands, leaving child processes running and outputs unwritten.
:func:`install` routes all three to the same place:

* a command that owns a loop registers its graceful stop with :func:`on_stop` (``server.stop``):
  the first signal calls it, the loop ends at its next iteration and the command writes its
  outputs as at a normal end;
* otherwise, and for a second signal while the first is being handled, :class:`Interrupted`
  (a ``KeyboardInterrupt``) is raised, so the ``finally`` blocks that already handle Ctrl-C run.

The command's exit status is then ``128 + N`` (130 Ctrl-C, 143 SIGTERM, 129 SIGHUP), the shell's
convention for "ended by signal N", whatever the command itself returned (:func:`exit_status`).
"""
from __future__ import annotations

import os
import signal
import threading
from typing import Callable

#: The signals that mean "stop now, cleanly".
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
#: Set by a parent (the demo) to its pid: the child ends when that parent dies (die_with_parent).
PARENT_ENV = "RUVIFIST_PARENT_PID"


class StoppableLoop:
    """A command's main loop (the sim's, the controller's): :meth:`run_once` until :meth:`stop`
    - the graceful stop a signal calls through :func:`on_stop`, also before :meth:`run` - or
    ``should_stop()``; :meth:`close` at the end whatever happened."""

    running = False
    _stop_requested = False

    def run_once(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def starting(self) -> None:
        """Called once before the first iteration (outside the loop's ``finally``)."""

    def run(self, should_stop: Callable[[], bool] = lambda: False) -> None:
        """Loop until ``should_stop()`` or :meth:`stop`."""
        self.running = not self._stop_requested
        self.starting()
        try:
            while self.running and not should_stop():
                self.run_once()
        finally:
            self.close()

    def stop(self) -> None:
        self._stop_requested = True
        self.running = False


class Interrupted(KeyboardInterrupt):
    """Raised in the main thread by a stop signal (a ``KeyboardInterrupt``, so Ctrl-C's cleanup
    paths handle it)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class _State:
    signum: int | None = None
    stop: Callable[[], None] | None = None


_state = _State()


def _handler(signum: int, frame) -> None:
    first = _state.signum is None
    if first:
        _state.signum = signum
    if first and _state.stop is not None:
        _state.stop()
        return
    raise Interrupted(signum)


def install() -> dict:
    """Route SIGINT, SIGTERM and SIGHUP to the handler above (main thread only; a no-op
    elsewhere). Resets what an earlier command in the same process recorded. Returns the
    handlers it replaced, for :func:`restore`."""
    _state.signum, _state.stop = None, None
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {s: signal.signal(s, _handler) for s in STOP_SIGNALS}


def restore(previous: dict) -> None:
    """Put back the handlers :func:`install` replaced (a caller that runs commands in-process)."""
    _state.stop = None
    for s, handler in previous.items():
        signal.signal(s, handler)


def die_with_parent() -> None:
    """If :data:`PARENT_ENV` names this process's parent: SIGTERM when it dies, even by SIGKILL
    (Linux ``PR_SET_PDEATHSIG``); a parent already gone (the race before the call) ends this
    process at once. The variable is removed, so it does not reach this process's own children."""
    parent = os.environ.pop(PARENT_ENV, None)
    if parent is None:
        return
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the parent's own cleanup is all there is
        return
    if str(os.getppid()) != parent:
        os.kill(os.getpid(), signal.SIGTERM)


def on_stop(stop: Callable[[], None] | None) -> None:
    """The graceful stop the first stop signal calls (None: raise :class:`Interrupted`)."""
    _state.stop = stop


def received() -> int | None:
    """The first stop signal received since :func:`install`, or None."""
    return _state.signum


def name(signum: int) -> str:
    return signal.Signals(signum).name


def exit_status(signum: int) -> int:
    """128 + N: how a shell reports a process ended by signal N."""
    return 128 + int(signum)


__all__ = ["STOP_SIGNALS", "PARENT_ENV", "Interrupted", "die_with_parent", "install", "restore", "on_stop", "received", "name", "exit_status"]
