"""The path the vehicle follows: the mission's position items as straight legs (thesis §3.1).

Smooth paths (the thesis's straight-then-left-curve and cubic S-path) are given as densely
sampled waypoints, so the same straight-leg LOS serves all four trajectories. Each waypoint
carries what the controller needs about it (position, acceptance radius, hold time, speed cap,
turn angle, distance along the path); :meth:`Path.table` packs that for the compiled controller.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission.geo import DEFAULT_HOME, Home
from ruvifist_hil.mission.items import MissionItem, check_item, to_local_ned

#: Columns of :meth:`Path.table`.
COL_N, COL_E, COL_D, COL_RADIUS, COL_HOLD, COL_SPEED, COL_TURN, COL_CUM, COL_SEQ = range(9)
N_COLS = 9
#: Acceptance radius used when an item gives 0 (MAVLink: "0 = use the default"), m.
DEFAULT_ACCEPTANCE_M = 0.3


@dataclass(frozen=True)
class Path:
    """Waypoints in local NED (home at the origin), one row per position item of the mission.

    Attributes
    ----------
    seq : ndarray of int
        Mission sequence number of each waypoint's item.
    ned : ndarray (n, 3)
        North, east, down, m.
    radius_m : ndarray
        Acceptance radius, m.
    hold_s : ndarray
        Time to hold position once reached, s (NAV_WAYPOINT param1, NAV_LOITER_TIME param1).
    speed_max_mps : ndarray
        Speed cap from the last DO_CHANGE_SPEED before the waypoint, else the cruise speed
        (WP_SPEED; inf: none).
    """

    seq: np.ndarray
    ned: np.ndarray
    radius_m: np.ndarray
    hold_s: np.ndarray
    speed_max_mps: np.ndarray

    def __post_init__(self) -> None:
        if len(self.seq) == 0:
            raise ValueError("the mission has no position item (NAV_WAYPOINT / NAV_LOITER_TIME)")

    def __len__(self) -> int:
        return len(self.seq)

    @property
    def turn_rad(self) -> np.ndarray:
        """Change of course at each waypoint, rad in [0, pi] (0 at the first and last)."""
        xy = self.ned[:, :2]
        turn = np.zeros(len(self))
        for i in range(1, len(self) - 1):
            a, b = xy[i] - xy[i - 1], xy[i + 1] - xy[i]
            if np.hypot(*a) > 1e-9 and np.hypot(*b) > 1e-9:
                turn[i] = abs(math.remainder(math.atan2(b[1], b[0]) - math.atan2(a[1], a[0]),
                                             2 * math.pi))
        return turn

    @property
    def cumulative_m(self) -> np.ndarray:
        """Horizontal path length from the first waypoint to each waypoint, m."""
        steps = np.hypot(*np.diff(self.ned[:, :2], axis=0).T)
        return np.concatenate([[0.0], np.cumsum(steps)])

    def table(self) -> np.ndarray:
        """(n, N_COLS) float array for the compiled controller (columns ``COL_*``)."""
        t = np.empty((len(self), N_COLS))
        t[:, COL_N:COL_D + 1] = self.ned
        t[:, COL_RADIUS] = self.radius_m
        t[:, COL_HOLD] = self.hold_s
        t[:, COL_SPEED] = self.speed_max_mps
        t[:, COL_TURN] = self.turn_rad
        t[:, COL_CUM] = self.cumulative_m
        t[:, COL_SEQ] = self.seq
        return np.ascontiguousarray(t)

    def index_of_seq(self, seq: int) -> int:
        """Index of the first waypoint whose item has sequence number >= ``seq`` (len if none)."""
        return int(np.searchsorted(self.seq, seq, side="left"))


def path_from_mission(items: Iterable[MissionItem], home: Home = DEFAULT_HOME,
                      default_radius_m: float = DEFAULT_ACCEPTANCE_M,
                      cruise_speed_mps: float = 0.0) -> Path:
    """The path of a mission: every position item in order, DO_CHANGE_SPEED applied onwards.

    ``cruise_speed_mps`` (the vehicle's WP_SPEED) caps the speed up to the first DO_CHANGE_SPEED,
    as a DO_CHANGE_SPEED at the start would; 0 (or less, or not finite): no cap - the surge PID
    alone, as the thesis flies (3.27), and as every figure of the docs was flown.

    NAV_RETURN_TO_LAUNCH is a waypoint at home (north 0, east 0) at the surface (depth 0), and
    the items after it are flown on, as in ArduSub: ``do_RTL()`` is ``auto_wp_start(home)`` with
    home always at the water's surface, ``verify_RTL()`` is ``reached_wp_destination()``, then
    the mission goes on (ArduSub/commands_logic.cpp).

    Raises
    ------
    MissionItemError
        If an item is not accepted by :func:`~ruvifist_hil.mission.items.check_item`.
    """
    seq, ned, radius, hold, speed = [], [], [], [], []
    speed_cap = float(cruise_speed_mps) if math.isfinite(cruise_speed_mps) and cruise_speed_mps > 0 else math.inf
    for item in items:
        check_item(item)
        if item.command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            if item.param2 > 0:  # param2 = speed, m/s (-1 or 0: no change)
                speed_cap = float(item.param2)
            continue
        if item.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            seq.append(item.seq)
            ned.append((0.0, 0.0, 0.0))  # home, at the surface
            radius.append(default_radius_m)
            hold.append(0.0)
            speed.append(speed_cap)
            continue
        if not item.has_position:
            continue
        seq.append(item.seq)
        ned.append(to_local_ned(item, home))
        if item.command == mavlink.MAV_CMD_NAV_WAYPOINT:
            r = item.param2  # acceptance radius
        else:  # NAV_LOITER_TIME: param3 is the loiter radius
            r = item.param3 if math.isfinite(item.param3) else 0.0
        radius.append(float(r) if r > 0 else default_radius_m)
        hold.append(max(0.0, float(item.param1)) if math.isfinite(item.param1) else 0.0)
        speed.append(speed_cap)
    return Path(np.array(seq, dtype=int), np.array(ned, dtype=float).reshape(-1, 3),
                np.array(radius), np.array(hold), np.array(speed))


def path_from_points(points_ned: Sequence[Sequence[float]], radius_m: float = DEFAULT_ACCEPTANCE_M,
                     ) -> Path:
    """A path straight from (north, east, down) points, sequence numbers 0..n-1 (for tests)."""
    ned = np.asarray(points_ned, dtype=float).reshape(-1, 3)
    n = len(ned)
    return Path(np.arange(n), ned, np.full(n, float(radius_m)), np.zeros(n), np.full(n, np.inf))
