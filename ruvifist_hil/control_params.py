"""The controller's tunables as vehicle parameters: one table for the sim and the controller.

A ground station tunes the controller with PARAM_SET on the vehicle. The ids are
:data:`~ruvifist_hil.control.PARAM_IDS` (at most 16 characters), values are the controller's SI
values (angles in rad), defaults :data:`~ruvifist_hil.control.DEFAULT_PARAMS` (surge and yaw
gains: thesis table 3.1). The sim's parameter service lists these entries; the controller
process follows their PARAM_VALUE broadcasts.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .control import DEFAULT_PARAMS, PARAM_IDS


@dataclass(frozen=True)
class ControlParam:
    """Vehicle parameter ``param_id`` <-> controller parameter ``name``."""

    param_id: str
    name: str
    unit: str
    lo: float
    hi: float
    doc: str

    @property
    def capacity_limit(self) -> bool:
        """Force/moment limits: NaN (the thrusters' capacity) travels as 0."""
        return self.name.endswith(("_max_n", "_max_nm"))

    @property
    def default(self) -> float:
        value = DEFAULT_PARAMS[self.name]
        return 0.0 if math.isnan(value) else value

    def to_controller(self, value: float) -> float:
        return math.nan if self.capacity_limit and value == 0.0 else value


_G = 1e5  # upper bound of gains: a typo guard, not a tuning limit
_SPEC: dict[str, tuple[str, float, float, str]] = {
    "los_lookahead_m": ("m", 0.01, 100, "LOS lookahead at rest, Delta_h (3.22); thesis 0.05 m"),
    "los_lookahead_time_s": ("s", 0, 60, "lookahead grows by this times the surge speed"),
    "crab_compensation": ("", 0, 1, "1: subtract the sideslip beta = atan2(v, u) in (3.25)"),
    "beta_min_speed_mps": ("m/s", 0, 5, "u is floored at this in beta = atan2(v, u)"),
    "beta_filter_s": ("s", 0, 600, "low-pass time constant of beta"),
    "surge_kp": ("N/m", 0, _G, "surge position PID (3.27) Kp; table 3.1: 35"),
    "surge_ki": ("N/(m s)", 0, _G, "surge position PID Ki; table 3.1: 0.10"),
    "surge_kd": ("N s/m", 0, _G, "surge position PID Kd; table 3.1: 20"),
    "yaw_kp": ("N m/rad", 0, _G, "yaw PID (3.27) Kp; table 3.1: 80"),
    "yaw_ki": ("N m/(rad s)", 0, _G, "yaw PID Ki; table 3.1: 0.15"),
    "yaw_kd": ("N m s/rad", 0, _G, "yaw PID Kd; table 3.1: 35"),
    "depth_kp": ("N/m", 0, _G, "depth PID Kp"),
    "depth_ki": ("N/(m s)", 0, _G, "depth PID Ki"),
    "depth_kd": ("N s/m", 0, _G, "depth PID Kd"),
    "roll_kp": ("N m/rad", 0, _G, "roll hold PID Kp"),
    "roll_ki": ("N m/(rad s)", 0, _G, "roll hold PID Ki"),
    "roll_kd": ("N m s/rad", 0, _G, "roll hold PID Kd"),
    "pitch_kp": ("N m/rad", 0, _G, "pitch hold PID Kp"),
    "pitch_ki": ("N m/(rad s)", 0, _G, "pitch hold PID Ki"),
    "pitch_kd": ("N m s/rad", 0, _G, "pitch hold PID Kd"),
    "heave_trim_n": ("N", -200, 200, "heave feed-forward for net buoyancy B - W (table 2.2: 12.2 N)"),
    "surge_max_n": ("N", 0, 1000, "surge force limit (0: thruster capacity)"),
    "yaw_max_nm": ("N m", 0, 1000, "yaw moment limit (0: thruster capacity)"),
    "heave_max_n": ("N", 0, 1000, "heave force limit (0: thruster capacity)"),
    "roll_max_nm": ("N m", 0, 1000, "roll moment limit (0: thruster capacity)"),
    "pitch_max_nm": ("N m", 0, 1000, "pitch moment limit (0: thruster capacity)"),
    "gate_full_rad": ("rad", 0, math.pi, "full surge while |heading error| is below this"),
    "gate_zero_rad": ("rad", 0, math.pi, "no surge while |heading error| is above this"),
    "gate_full_cruise_rad": ("rad", 0, math.pi, "full surge below this heading error when cruising"),
    "gate_zero_cruise_rad": ("rad", 0, math.pi, "no surge above this heading error when cruising"),
    "gate_speed_mps": ("m/s", 0, 5, "surge speed from which the cruise gate applies"),
    "stop_turn_rad": ("rad", 0, math.pi, "waypoints where the path turns more than this are stop points"),
    "settle_speed_mps": ("m/s", 0, 5, "a stop point is reached below this horizontal speed"),
    "capture_m": ("m", 0, 100, "closer than this to a stop point, steer at the point"),
    "settle_time_s": ("s", 0, 600, "or inside its radius for this long"),
    "brake_kd": ("N s/m", 0, _G, "braking gain while the surge gate is closed"),
    "speed_kp": ("N s/m", 0, _G, "gain above a DO_CHANGE_SPEED cap"),
}
#: A tunable without an entry above still reaches the vehicle (tests flag the missing entry).
_UNDOCUMENTED = ("", -_G, _G, "controller parameter")
CONTROL_PARAMS: tuple[ControlParam, ...] = tuple(
    ControlParam(PARAM_IDS[name], name, *_SPEC.get(name, _UNDOCUMENTED)) for name in DEFAULT_PARAMS)
UNDOCUMENTED = tuple(name for name in DEFAULT_PARAMS if name not in _SPEC)
BY_ID = {p.param_id: p for p in CONTROL_PARAMS}
