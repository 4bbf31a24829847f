"""Geofence enforcement, vehicle side: FENCE_STATUS, STATUSTEXT and ``FENCE_ACTION`` (sans-IO).

The fence items arrive through the mission protocol (``mission_type`` FENCE, see
:mod:`.mission`); their geometry and the breach decision are
:mod:`ruvifist_hil.mission.fence`. This service looks at the plant's position every 0.1 s of
simulated time while a fence is stored (a lockstep run faster than real time is checked as
often per simulated metre; a plant that stands still is not re-checked) and:

* on a breach: STATUSTEXT (which zone, where), FENCE_STATUS at once, and the action of the
  parameter ``FENCE_ACTION`` if the vehicle is armed - 0 report only, 1 hold (POSHOLD),
  2 surface (SURFACE) - through the vehicle's own mode logic, as if a ground station had asked.
  A breach seen while disarmed is reported; its action is taken at the first check after
  arming, still outside (ArduSub's ``fence_check()`` looks only while armed, so its first armed
  check acts). Hold never replaces SURFACE (the vehicle is already leaving for the surface);
* arming is refused outside the fence when FENCE_ACTION is hold or surface (ArduPilot's fence
  pre-arm check, ``AC_Fence::pre_arm_check``: "vehicle outside fence");
* back inside: STATUSTEXT and FENCE_STATUS (the mode stays as the action left it, as in ArduPilot);
* FENCE_STATUS at 1 Hz while a fence is stored (ArduPilot streams it with the fence enabled);
  ``breach_time`` is the simulated time since boot in ms, as ``time_boot_ms`` of the telemetry;
* the parameter ``FENCE_ENABLE`` 0 (MAV_CMD_DO_FENCE_ENABLE 0) keeps the fence but checks
  nothing: no breach, no FENCE_STATUS, no action, no pre-arm check;
* a reboot (:meth:`FenceService.reset`) forgets breaches and their count, keeps the fence.
"""
from __future__ import annotations

import math
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission.fence import ACTIONS, Fence, FenceAction, FenceMonitor
from ruvifist_hil.mission.geo import Home
from ruvifist_hil.mavlink.message import Out, Scope, statustext

#: Position check period, s, and FENCE_STATUS period, s.
CHECK_PERIOD_S = 0.1
STATUS_PERIOD_S = 1.0
#: ArduSub's custom modes the actions switch to (ArduPilot ``ArduSub/mode.h``).
POSHOLD, SURFACE = 16, 9


def _m(value: float) -> str:
    """Metres to 0.1 m, without a "-0.0" for a vehicle that drifted a few mm south."""
    return f"{value:.1f}" if abs(value) >= 0.05 else "0.0"


class FenceService:
    """The fence monitor on the vehicle's clock.

    Parameters
    ----------
    home : callable
        The vehicle's home (origin of the plant's NED frame).
    action : callable
        The parameter FENCE_ACTION.
    armed : callable
        True if the vehicle is armed (actions apply only then).
    request_mode : callable, optional
        ``(base_mode, custom_mode, peer, now) -> (MAV_RESULT, outs)``: the vehicle's mode logic.
    mode : callable, optional
        The vehicle's custom mode now (hold does not replace SURFACE).
    home_ne : callable, optional
        Home (DO_SET_HOME) north/east of the origin, m: the centre of home circles (5005).
    home_key : callable, optional
        Changes when home moves (cheap, compared at every poll; ``home_ne`` is asked then).
    enabled : callable, optional
        The parameter FENCE_ENABLE (0: the fence is kept but not checked).
    set_enabled : callable, optional
        ``(value) -> None or why not``: sets FENCE_ENABLE (MAV_CMD_DO_FENCE_ENABLE).
    """

    handles = frozenset()  # fence items travel by the mission service

    def __init__(self, home: Callable[[], Home], action: Callable[[], float], armed: Callable[[], bool],
                 request_mode: Callable | None = None, mode: Callable[[], int] | None = None,
                 home_ne: Callable[[], tuple[float, float]] = lambda: (0.0, 0.0),
                 home_key: Callable[[], object] = lambda: None,
                 enabled: Callable[[], bool] = lambda: True,
                 set_enabled: Callable[[int], str | None] | None = None) -> None:
        self.home = home
        self.action = action
        self.armed = armed
        self.request_mode = request_mode
        self.mode = mode
        self.home_ne = home_ne
        self.home_key = home_key
        self.enabled = enabled
        self.set_enabled = set_enabled
        self.items: tuple = ()
        self.reset()

    def reset(self) -> None:
        """A (re)boot: no breach seen, none counted; the fence itself is kept."""
        self.monitor = FenceMonitor()
        self._home_used = None
        self._next_check_s = -math.inf
        self._next_status_s = -math.inf
        self._acted = False  # the action of the breach in progress was taken (or is not due)
        self._position: tuple[float, float] | None = None
        if self.items:
            self._fence()

    def enable_command(self, value: float, peer=None) -> tuple[int, list[Out]]:
        """MAV_CMD_DO_FENCE_ENABLE param1: 1 enable, 0 disable (FENCE_ENABLE), 2 disable the floor
        only (this fence has no floor: nothing to do)."""
        if value == 2.0:
            return mavlink.MAV_RESULT_ACCEPTED, statustext("Fence: no floor (altitude) fence here, nothing disabled",
                                                           mavlink.MAV_SEVERITY_INFO, peer)
        if value not in (0.0, 1.0) or self.set_enabled is None:
            return mavlink.MAV_RESULT_DENIED, statustext(
                f"DO_FENCE_ENABLE param1 must be 0 (disable), 1 (enable) or 2 (floor only), got {value:g}",
                mavlink.MAV_SEVERITY_WARNING, peer)
        why = self.set_enabled(int(value))
        if why is not None:
            return mavlink.MAV_RESULT_FAILED, statustext(f"Fence not {'en' if value else 'dis'}abled: {why}",
                                                         mavlink.MAV_SEVERITY_WARNING, peer)
        what = "enabled" if value else "disabled (kept, not checked)"
        return mavlink.MAV_RESULT_ACCEPTED, statustext(f"Fence {what} (FENCE_ENABLE {int(value)})", peer=None)

    def arm_refusal(self) -> str | None:
        """Why arming is refused now (outside the fence with FENCE_ACTION hold or surface), or None."""
        action = self._action()
        if (action is FenceAction.REPORT or self._position is None or not self.enabled()
                or not self._fence()):
            return None
        zone = self.monitor.fence.violated(*self._position)
        if zone is None:
            return None
        return (f"Arming refused: outside the fence ({zone.describe()}) at {_m(self._position[0])} m N, "
                f"{_m(self._position[1])} m E of the origin with FENCE_ACTION {action.value} "
                f"({action.name.lower()}); move inside, or FENCE_ACTION 0 (report only)")

    @property
    def present(self) -> bool:
        """A fence is stored (SYS_STATUS MAV_SYS_STATUS_GEOFENCE present)."""
        return bool(self._fence())

    @property
    def checking(self) -> bool:
        """A stored fence is checked, FENCE_ENABLE 1 (SYS_STATUS MAV_SYS_STATUS_GEOFENCE enabled)."""
        return bool(self.enabled()) and bool(self._fence())

    @property
    def breached(self) -> bool:
        return self.monitor.breached

    def set_items(self, items: tuple) -> None:
        """A fence was accepted (or cleared): its zones now (SYS_STATUS says so at once), the
        position checked at the next poll."""
        self.items = tuple(items)
        self._home_used = None
        self._next_check_s = -math.inf
        self._fence()

    def _frame(self) -> tuple:
        return self.home(), self.home_key()

    def _fence(self) -> Fence:
        frame = self._frame()
        if frame != self._home_used:  # a new fence, origin or home: the zones in the new frame
            self._home_used = frame
            self.monitor.set_fence(Fence.from_items(self.items, frame[0], tuple(map(float, self.home_ne()))))
        return self.monitor.fence

    def status_message(self):
        fields = self.monitor.status_fields(self._action())
        return mavlink.MAVLink_fence_status_message(*fields)

    def _action(self) -> FenceAction:
        try:
            return FenceAction(int(self.action()))
        except ValueError:
            return FenceAction.REPORT

    def poll(self, now: float, north_m: float, east_m: float, sim_t: float | None = None) -> list[Out]:
        """Check the position (north, east of home, m) at simulated time ``sim_t`` (s; None: the
        wall clock ``now``) when due; returns what to send. FENCE_STATUS's period is wall time."""
        if not (self.items or self.monitor.fence):
            return []
        if not self.enabled():  # FENCE_ENABLE 0: no checks, no FENCE_STATUS (as ArduPilot)
            self.monitor.breached, self.monitor.zone, self._acted = False, None, False  # decided afresh when enabled
            return []
        t = now if sim_t is None else sim_t
        moved_home = self._frame() != self._home_used  # (the frame moved under a plant standing still)
        due = not self._acted and self.monitor.breached and self.armed()  # armed while outside
        if t < self._next_check_s and now < self._next_status_s and not moved_home and not due:
            return []
        event = None
        if t >= self._next_check_s or moved_home:
            self._next_check_s = t + CHECK_PERIOD_S
            self._position = (north_m, east_m)
            if not self._fence():
                return []
            event = self.monitor.update(north_m, east_m, round(t * 1000))  # ms since boot (sim time)
        outs: list[Out] = []
        if event is not None:
            where = f"at {_m(event.north)} m N, {_m(event.east)} m E of the origin"
            if event.breached:
                outs += statustext(f"Fence breach {where}: {event.zone.describe()}",
                                   mavlink.MAV_SEVERITY_CRITICAL)
                self._acted = False
                outs += self._apply(now)
            else:
                outs += statustext(f"Fence: back inside {where}", mavlink.MAV_SEVERITY_NOTICE)
        elif due and self.monitor.breached:  # armed since the breach was seen: act now
            outs += statustext(f"Fence: armed outside the fence ({self.monitor.zone.describe()})",
                               mavlink.MAV_SEVERITY_CRITICAL) + self._apply(now)
        if event is not None or now >= self._next_status_s:
            self._next_status_s = now + STATUS_PERIOD_S
            outs.append(Out(self.status_message(), None, Scope.ALL))
        return outs

    def _apply(self, now: float) -> list[Out]:
        action = self._action()
        if action is FenceAction.REPORT:
            self._acted = True
            return []
        if not self.armed():
            return statustext(f"Fence action {action.name.lower()} not taken: disarmed (no arming outside the fence)",
                              mavlink.MAV_SEVERITY_INFO)
        self._acted = True
        mode = POSHOLD if action is FenceAction.HOLD else SURFACE
        if self.mode is not None and int(self.mode()) == SURFACE:  # already rising: safer than a hold
            return statustext(f"Fence action {action.name.lower()} not taken: surfacing (SURFACE kept)",
                              mavlink.MAV_SEVERITY_WARNING)
        result, outs = mavlink.MAV_RESULT_UNSUPPORTED, []
        if self.request_mode is not None:
            result, outs = self.request_mode(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode, None, now)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            return statustext(f"Fence action {action.name.lower()} failed (mode {mode} refused): "
                              f"reporting only; FENCE_ACTION: {ACTIONS}", mavlink.MAV_SEVERITY_WARNING)
        return outs + statustext(f"Fence action: {action.name.lower()}", mavlink.MAV_SEVERITY_WARNING)
