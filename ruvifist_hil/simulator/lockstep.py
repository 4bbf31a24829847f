"""Lockstep pacing of the sim's physics, as a sans-IO state machine.

In lockstep the sim publishes the state of step k and integrates k -> k+1 only once the
controller's HIL_ACTUATOR_CONTROLS for step k has arrived. :meth:`Lockstep.decide` takes the
time and the facts of the moment (plain values: no socket, no clock, no message objects) and
returns a :class:`Decision` the server executes:

* ``STEP`` - integrate one step (and publish the new state);
* ``HOLD`` - do nothing yet;
* ``PUBLISH_AGAIN`` - publish the held step's state again;
* ``REAL_TIME`` - step on the wall clock with the latest command instead (the server's
  real-time stepping);

each with a typed :class:`Reason`, and, when the mode changes, the STATUSTEXT to say
(``Lockstep resumed`` / ``Lockstep: ..., running in real time``).

The rules (the times are the server's clock, s):

* no command heard yet: hold step 0; publish its state every ``FS_TIMEOUT``, and at once when a
  new controller peer appears (``WAITING_FOR_CONTROLLER``, ``NEW_CONTROLLER_PEER``);
* at most one step per received command; no command for the published step after
  :data:`LOCKSTEP_RESEND_S`: publish it again (``LOST_DATAGRAM``, UDP);
* so that a run does not depend on how fast a ground station clicks, the command is applied
  only if it was computed for the vehicle's state (:func:`hold_reason`): held while disarmed
  (the state published again every ``FS_TIMEOUT``/2, ``DISARMED``); a command whose ``mode``
  flags do not match the vehicle (computed before an arm, mode or mission change reached the
  controller) is answered with the held state again, once per command and at most every
  :data:`STALE_REPEAT_S` (``STALE_COMMAND``);
* real time with a STATUSTEXT when no command came for ``FS_TIMEOUT``
  (``CONTROLLER_SILENT``), when the controller does not ask for lockstep
  (``LOCKSTEP_NOT_REQUESTED``), or when its commands stayed inconsistent with the vehicle for
  more than ``max(FS_TIMEOUT, STALE_FALLBACK_S)`` (``INCONSISTENT_COMMANDS``); lockstep resumes
  (STATUSTEXT) once commands are fresh, ask for lockstep and match the vehicle again.

The decisions without a STATUSTEXT are module constants, so the ~10^4 calls per second of a
lockstep run allocate nothing.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.hil import time_usec_of_step

#: A stale command (computed before an arm/mode/mission change reached the controller) is
#: answered with the held state again, at most this often, s.
STALE_REPEAT_S = 0.005
#: No command for the published step after this long: publish it again (lost datagram), s.
LOCKSTEP_RESEND_S = 0.05
#: Commands inconsistent with the vehicle's state for this long (at least FS_TIMEOUT) -> real
#: time with a STATUSTEXT. A controller that joins late needs a moment to read the parameters
#: and download the mission; one that cannot fly the mission must not freeze the sim. s.
STALE_FALLBACK_S = 5.0

_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
_AUTO = mavlink.MAV_MODE_FLAG_AUTO_ENABLED
_INFO = mavlink.MAV_SEVERITY_INFO
_WARNING = mavlink.MAV_SEVERITY_WARNING

RESUMED_TEXT = "Lockstep resumed"
SILENT_TEXT = "Lockstep: controller silent, running in real time"
INCONSISTENT_TEXT = ("Lockstep: the controller's commands do not match the vehicle's state (is it "
                     "flying the mission?), running in real time")


class Kind(enum.Enum):
    """What the server does."""

    STEP = "step"  #: integrate one step with the command, publish the new state
    HOLD = "hold"  #: nothing yet
    PUBLISH_AGAIN = "publish again"  #: publish the held step's state again
    REAL_TIME = "real time"  #: step on the wall clock with the latest command


class Reason(enum.Enum):
    """Why."""

    COMMAND = "command for the step, computed for the vehicle's state"  # STEP
    MANUAL = "command for the step; manual mode, the joystick drives"  # STEP (the command paces)
    WAITING_FOR_CONTROLLER = "no command heard yet"  # HOLD / PUBLISH_AGAIN every FS_TIMEOUT
    NEW_CONTROLLER_PEER = "a new controller peer"  # PUBLISH_AGAIN (before the first command)
    WAITING_FOR_COMMAND = "the step's command has not arrived"  # HOLD
    LOST_DATAGRAM = "no command for the published step"  # PUBLISH_AGAIN after LOCKSTEP_RESEND_S
    DISARMED = "the vehicle is disarmed"  # HOLD / PUBLISH_AGAIN every FS_TIMEOUT/2
    STALE_COMMAND = "the command's mode does not match the vehicle's"  # HOLD / PUBLISH_AGAIN
    CONTROLLER_SILENT = "no command for FS_TIMEOUT"  # REAL_TIME
    LOCKSTEP_NOT_REQUESTED = "the controller does not ask for lockstep"  # REAL_TIME
    INCONSISTENT_COMMANDS = "commands inconsistent with the vehicle for too long"  # REAL_TIME


@dataclass(frozen=True, slots=True)
class Decision:
    """What to do now, why, and what to say first (STATUSTEXT, when the mode changes)."""

    kind: Kind
    reason: Reason
    say: str | None = None
    severity: int = _INFO  #: MAV_SEVERITY_* of ``say``

    def saying(self, text: str, severity: int) -> "Decision":
        return Decision(self.kind, self.reason, text, severity)


STEP, HOLD, PUBLISH_AGAIN, REAL_TIME = Kind.STEP, Kind.HOLD, Kind.PUBLISH_AGAIN, Kind.REAL_TIME
_R = Reason
STEP_COMMAND = Decision(STEP, _R.COMMAND)
STEP_MANUAL = Decision(STEP, _R.MANUAL)
HOLD_WAITING_FOR_CONTROLLER = Decision(HOLD, _R.WAITING_FOR_CONTROLLER)
PUBLISH_WAITING_FOR_CONTROLLER = Decision(PUBLISH_AGAIN, _R.WAITING_FOR_CONTROLLER)
PUBLISH_NEW_CONTROLLER_PEER = Decision(PUBLISH_AGAIN, _R.NEW_CONTROLLER_PEER)
HOLD_WAITING_FOR_COMMAND = Decision(HOLD, _R.WAITING_FOR_COMMAND)
PUBLISH_LOST_DATAGRAM = Decision(PUBLISH_AGAIN, _R.LOST_DATAGRAM)
HOLD_DISARMED = Decision(HOLD, _R.DISARMED)
PUBLISH_DISARMED = Decision(PUBLISH_AGAIN, _R.DISARMED)
HOLD_STALE_COMMAND = Decision(HOLD, _R.STALE_COMMAND)
PUBLISH_STALE_COMMAND = Decision(PUBLISH_AGAIN, _R.STALE_COMMAND)
REAL_TIME_CONTROLLER_SILENT = Decision(REAL_TIME, _R.CONTROLLER_SILENT)
REAL_TIME_NOT_REQUESTED = Decision(REAL_TIME, _R.LOCKSTEP_NOT_REQUESTED)
REAL_TIME_INCONSISTENT = Decision(REAL_TIME, _R.INCONSISTENT_COMMANDS)

_DISARMED, _STALE = _R.DISARMED, _R.STALE_COMMAND


def hold_reason(armed: bool, manual: bool, executing: bool, command_mode: int) -> Reason | None:
    """Why the command for the held step must not be applied yet (None: apply it).

    ``command_mode`` is HIL_ACTUATOR_CONTROLS.mode, the MAV_MODE_FLAG_* the controller computed
    it for: it must have SAFETY_ARMED, and AUTO_ENABLED exactly while a mission is being
    executed (``executing``). In manual mode the joystick drives and the command only paces.
    """
    if not armed:
        return _DISARMED
    if manual:
        return None
    if not command_mode & _ARMED or bool(command_mode & _AUTO) != executing:
        return _STALE
    return None


class Lockstep:
    """The lockstep decisions of one sim (see the module docstring).

    Parameters
    ----------
    dt_s : float
        Physics step, s (which ``time_usec`` carries which step).
    active : bool
        Start in lockstep (the sim's ``lockstep`` flag); :attr:`active` is False while it runs
        in real time after a fall-back.
    """

    __slots__ = ("dt_s", "active", "_waiting_since", "_known_peers", "_consumed", "_stale_since",
                 "_asked_for", "_held_since")

    def __init__(self, dt_s: float, active: bool = True) -> None:
        self.dt_s = float(dt_s)
        self.active = active
        self._waiting_since: float | None = None  # last publication before the first command
        self._known_peers = 0  # controller peers at that publication
        self._consumed = 0  # ``received`` of the command that released the last step
        self._stale_since: float | None = None  # first stale command for the held step
        self._asked_for = -1  # ``received`` when a stale command was last answered
        self._held_since: float | None = None  # last re-publication of a held step

    def decide(self, now: float, timeout: float, published_s: float, last_rx_s: float | None,
               requested: bool, received: int, command_usec: int | None, step: int, armed: bool,
               manual: bool, executing: bool, command_mode: int, peers: int = 0) -> Decision:
        """What to do now.

        Parameters
        ----------
        now : float
            The clock, s.
        timeout : float
            FS_TIMEOUT, s.
        published_s : float
            When the state was last published (any publication), s.
        last_rx_s : float or None
            When the last HIL_ACTUATOR_CONTROLS arrived (None: never).
        requested : bool
            It has ``HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP``.
        received : int
            HIL_ACTUATOR_CONTROLS received so far (which command it is).
        command_usec : int or None
            The last command's ``time_usec`` (None: none yet); it is the held step's command if
            it is at least the step's ``time_usec``.
        step : int
            The held step (whose state was published).
        armed, manual, executing : bool
            The vehicle is armed; in MANUAL mode; executing a mission (AUTO, mission active).
        command_mode : int
            The last command's ``mode`` (MAV_MODE_FLAG_*).
        peers : int
            Controller peers; read only before the first command.
        """
        if last_rx_s is None:  # no controller yet: hold step 0, repeat its state
            ws = self._waiting_since
            if ws is None or now - ws >= timeout:
                d = PUBLISH_WAITING_FOR_CONTROLLER
            elif peers > self._known_peers:  # at once to a newcomer
                d = PUBLISH_NEW_CONTROLLER_PEER
            else:
                return HOLD_WAITING_FOR_CONTROLLER
            self._waiting_since = now
            self._known_peers = peers
            return d
        stale_since = self._stale_since
        stale_too_long = stale_since is not None and now - stale_since > max(timeout, STALE_FALLBACK_S)
        fresh = now - last_rx_s <= timeout
        if fresh and requested and not stale_too_long:
            if (received != self._consumed and command_usec is not None
                    and command_usec >= time_usec_of_step(step, self.dt_s)):
                hold = hold_reason(armed, manual, executing, command_mode)
                if hold is None:  # exactly one step per command
                    self._consumed = received
                    self._stale_since = None
                    d = STEP_MANUAL if manual else STEP_COMMAND
                elif hold is _STALE:  # answered once per command, at most every STALE_REPEAT_S
                    if stale_since is None:
                        self._stale_since = now
                    if received != self._asked_for and now - (self._held_since or -1.0) >= STALE_REPEAT_S:
                        self._asked_for, self._held_since = received, now
                        d = PUBLISH_STALE_COMMAND
                    else:
                        d = HOLD_STALE_COMMAND
                else:  # disarmed: the state again every timeout/2
                    self._stale_since = None
                    held = self._held_since
                    if held is None or now - held >= timeout / 2:
                        self._held_since = now
                        d = PUBLISH_DISARMED
                    else:
                        d = HOLD_DISARMED
            elif now - published_s >= LOCKSTEP_RESEND_S:
                d = PUBLISH_LOST_DATAGRAM  # the state or its answer was lost (UDP): say it again
            else:
                d = HOLD_WAITING_FOR_COMMAND
            if not self.active:
                self.active = True
                return d.saying(RESUMED_TEXT, _INFO)
            return d
        if stale_too_long:
            d = REAL_TIME_INCONSISTENT
            if hold_reason(armed, manual, executing, command_mode) is None:
                self._stale_since = None  # consistent again: lockstep resumes at the next call
        else:
            d = REAL_TIME_CONTROLLER_SILENT if not fresh else REAL_TIME_NOT_REQUESTED
        if self.active:
            self.active = False
            return d.saying(INCONSISTENT_TEXT if stale_too_long else SILENT_TEXT, _WARNING)
        return d


__all__ = ["Lockstep", "Decision", "Kind", "Reason", "hold_reason", "STALE_REPEAT_S",
           "LOCKSTEP_RESEND_S", "STALE_FALLBACK_S"]
