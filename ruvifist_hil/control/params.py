"""The controller's tunables: one table, and everything else derived from it.

:data:`CONTROL_PARAMS` is the single source of each tunable's name, MAVLink id, default, range,
unit and meaning. From it come

* :data:`DEFAULT_PARAMS`, :data:`PARAM_NAMES`, :data:`PARAM_IDS`, :data:`BY_ID`,
  :data:`BY_NAME` (re-exported by :mod:`ruvifist_hil.control.controller`);
* the compiled kernel's parameter vector: :data:`KERNEL_SLOTS` (name -> index, in name order, so
  that the table's order does not matter to the kernel; :mod:`ruvifist_hil.control.controller` looks its
  indices up by name);
* the vehicle's PARAM definitions (:data:`ruvifist_hil.mavlink.param.PARAMS`, in table order:
  this order is the PARAM_VALUE index order);
* validation, :meth:`ControlParam.check`, on both sides (the vehicle's PARAM_SET and
  :meth:`~ruvifist_hil.control.controller.Controller.set_param` use the same range);
* the parameter table of docs/control.md, :func:`markdown_table` (a test keeps the two equal).

Values are the controller's SI values (angles in rad) on both sides. The one exception is a
force/moment limit (``capacity``): the controller's NaN, "the thrusters' capacity", travels as 0
(:meth:`ControlParam.to_wire`, :meth:`ControlParam.from_wire`). Surge and yaw gains are thesis
table 3.1.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ControlParam:
    """One controller tunable: controller name <-> vehicle parameter ``mavlink_id``."""

    name: str
    mavlink_id: str  # PARAM_SET / PARAM_VALUE id, at most 16 characters
    default: float  # controller value, SI; NaN only for a capacity limit
    lo: float
    hi: float
    unit: str
    doc: str
    capacity: bool = False  # a force/moment limit: NaN (controller) / 0 (wire) = thruster capacity

    @property
    def wire_default(self) -> float:
        """The default as the vehicle lists it."""
        return self.to_wire(self.default)

    def to_wire(self, value: float) -> float:
        """Controller value -> vehicle parameter value."""
        return 0.0 if self.capacity and math.isnan(value) else value

    def from_wire(self, value: float) -> float:
        """Vehicle parameter value -> controller value."""
        return math.nan if self.capacity and value == 0.0 else value

    to_controller = from_wire  # the name the controller process uses

    def check(self, value: float) -> str | None:
        """None if the controller value ``value`` is acceptable, else why not (in words, with
        the parameter, its range and unit). NaN is acceptable for a capacity limit."""
        if self.capacity and math.isnan(value):
            return None
        if not math.isfinite(value):
            return f"controller parameter {self.label} must be a finite number, got {value!r}"
        if not self.lo <= value <= self.hi:
            return (f"controller parameter {self.label} must be within {self.range_text}, "
                    f"got {value:g}")
        return None

    @property
    def label(self) -> str:
        return f"{self.name} ({self.mavlink_id})"

    @property
    def range_text(self) -> str:
        return f"{_num(self.lo)} .. {_num(self.hi)} {self.unit}".rstrip()


_G = 1e5  # upper bound of gains: a typo guard, not a tuning limit
_P = ControlParam
#: The controller's tunables, in the vehicle's PARAM_VALUE index order.
CONTROL_PARAMS: tuple[ControlParam, ...] = (
    # Delta_h (3.22). The thesis uses 0.05 m; with the T200s' 0.1 s dead time and 0.15 s lag that
    # makes heading oscillate and no mission completes (docs/control.md), so 1 m is the default.
    _P("los_lookahead_m", "LOS_LOOKAHEAD", 1.0, 0.01, 100, "m",
       "LOS lookahead at rest, Delta_h (3.22); thesis 0.05 m"),
    _P("los_lookahead_time_s", "LOS_LA_TIME", 0.0, 0, 60, "s",
       "lookahead grows by this times the surge speed"),
    _P("crab_compensation", "LOS_CRAB", 1.0, 0, 1, "",
       "1: subtract the sideslip beta = atan2(v, u) in (3.25)"),
    _P("beta_min_speed_mps", "LOS_BETA_UMIN", 0.2, 0, 5, "m/s",
       "u is floored at this in beta = atan2(v, u)"),
    # turns make transient sway: beta is low-passed
    _P("beta_filter_s", "LOS_BETA_TAU", 5.0, 0, 600, "s", "low-pass time constant of beta"),
    _P("surge_kp", "SURGE_KP", 35.0, 0, _G, "N/m", "surge position PID (3.27) Kp; table 3.1: 35"),
    _P("surge_ki", "SURGE_KI", 0.10, 0, _G, "N/(m s)", "surge position PID Ki; table 3.1: 0.10"),
    _P("surge_kd", "SURGE_KD", 20.0, 0, _G, "N s/m", "surge position PID Kd; table 3.1: 20"),
    _P("yaw_kp", "YAW_KP", 80.0, 0, _G, "N m/rad", "yaw PID (3.27) Kp; table 3.1: 80"),
    _P("yaw_ki", "YAW_KI", 0.15, 0, _G, "N m/(rad s)", "yaw PID Ki; table 3.1: 0.15"),
    _P("yaw_kd", "YAW_KD", 35.0, 0, _G, "N m s/rad", "yaw PID Kd; table 3.1: 35"),
    _P("depth_kp", "DEPTH_KP", 1000.0, 0, _G, "N/m", "depth PID Kp"),
    _P("depth_ki", "DEPTH_KI", 100.0, 0, _G, "N/(m s)", "depth PID Ki"),
    _P("depth_kd", "DEPTH_KD", 0.0, 0, _G, "N s/m", "depth PID Kd"),
    _P("roll_kp", "ROLL_KP", 50.0, 0, _G, "N m/rad", "roll hold PID Kp"),
    _P("roll_ki", "ROLL_KI", 2.0, 0, _G, "N m/(rad s)", "roll hold PID Ki"),
    _P("roll_kd", "ROLL_KD", 0.0, 0, _G, "N m s/rad", "roll hold PID Kd"),
    _P("pitch_kp", "PITCH_KP", 300.0, 0, _G, "N m/rad", "pitch hold PID Kp"),
    _P("pitch_ki", "PITCH_KI", 10.0, 0, _G, "N m/(rad s)", "pitch hold PID Ki"),
    _P("pitch_kd", "PITCH_KD", 0.0, 0, _G, "N m s/rad", "pitch hold PID Kd"),
    # B - W (table 2.2): the downward thrust that holds a level vehicle
    _P("heave_trim_n", "HEAVE_TRIM", 12.2, -200, 200, "N",
       "heave feed-forward for net buoyancy B - W (table 2.2: 12.2 N)"),
    # ArduSub's SURFACE_DEPTH: above it the vehicle is at the surface and floats (sim/surface.py:
    # RUVIFIST floats with its origin 0.069 m down, its deck 2 mm out of the water)
    _P("surface_depth_m", "SURFACE_DEPTH", 0.10, 0, 10, "m",
       "at the surface above this depth: a depth target above it is this depth, reached from "
       "below, and there the vertical thrust stops and the vehicle floats"),
    _P("surge_max_n", "SURGE_MAX", math.nan, 0, 1000, "N",
       "surge force limit (0: thruster capacity)", capacity=True),
    _P("yaw_max_nm", "YAW_MAX", math.nan, 0, 1000, "N m",
       "yaw moment limit (0: thruster capacity)", capacity=True),
    _P("heave_max_n", "HEAVE_MAX", math.nan, 0, 1000, "N",
       "heave force limit (0: thruster capacity)", capacity=True),
    _P("roll_max_nm", "ROLL_MAX", math.nan, 0, 1000, "N m",
       "roll moment limit (0: thruster capacity)", capacity=True),
    _P("pitch_max_nm", "PITCH_MAX", math.nan, 0, 1000, "N m",
       "pitch moment limit (0: thruster capacity)", capacity=True),
    _P("gate_full_rad", "GATE_FULL", math.radians(2.0), 0, math.pi, "rad",
       "full surge while |heading error| is below this"),
    _P("gate_zero_rad", "GATE_ZERO", math.radians(10.0), 0, math.pi, "rad",
       "no surge while |heading error| is above this"),
    _P("stop_turn_rad", "WP_STOP_TURN", math.radians(30.0), 0, math.pi, "rad",
       "waypoints where the path turns more than this are stop points"),
    _P("settle_speed_mps", "WP_SETTLE_V", 0.05, 0, 5, "m/s",
       "a stop point is reached below this horizontal speed"),
    _P("capture_m", "WP_CAPTURE", 1.0, 0, 100, "m",
       "closer than this to a stop point, steer at the point"),
    # a current may never let the vehicle rest at a stop point
    _P("settle_time_s", "WP_SETTLE_T", 3.0, 0, 600, "s", "or inside its radius for this long"),
    # while the surge gate is closed, X = -(1 - gate) brake_kd u
    _P("brake_kd", "SURGE_BRAKE", 100.0, 0, _G, "N s/m",
       "braking gain while the surge gate is closed"),
    _P("speed_kp", "SPEED_KP", 300.0, 0, _G, "N s/m", "gain above a DO_CHANGE_SPEED cap"),
)
del _P

#: Controller name -> default (SI; NaN: the allocator's capacity).
DEFAULT_PARAMS: dict[str, float] = {p.name: p.default for p in CONTROL_PARAMS}
PARAM_NAMES: tuple[str, ...] = tuple(DEFAULT_PARAMS)
#: Controller name -> MAVLink parameter id.
PARAM_IDS: dict[str, str] = {p.name: p.mavlink_id for p in CONTROL_PARAMS}
BY_NAME: dict[str, ControlParam] = {p.name: p for p in CONTROL_PARAMS}
BY_ID: dict[str, ControlParam] = {p.mavlink_id: p for p in CONTROL_PARAMS}


def kernel_slots(params: tuple[ControlParam, ...]) -> dict[str, int]:
    """Name -> index in the compiled kernel's parameter vector: name order, not table order.
    numba caches the kernel with these indices frozen in, and only an edit of control/controller.py itself
    invalidates that cache, so reordering the table must not move a parameter."""
    return {name: i for i, name in enumerate(sorted(p.name for p in params))}


KERNEL_SLOTS: dict[str, int] = kernel_slots(CONTROL_PARAMS)


def _check_table(params: tuple[ControlParam, ...]) -> None:
    names = [p.name for p in params]
    ids = [p.mavlink_id for p in params]
    assert len(set(names)) == len(names), "duplicate controller parameter name"
    assert len(set(ids)) == len(ids), "duplicate controller parameter MAVLink id"
    for p in params:
        assert len(p.mavlink_id) <= 16 and p.mavlink_id.isupper(), p
        assert p.lo < p.hi and p.doc, p
        assert (math.isnan(p.default) and p.capacity) or p.lo <= p.default <= p.hi, p
        assert not p.capacity or p.lo == 0.0, p  # 0 on the wire must be inside the range


_check_table(CONTROL_PARAMS)


def _num(value: float) -> str:
    return str(int(value)) if value == int(value) else f"{value:g}"


def _cell(text: str) -> str:
    return text.replace("|", r"\|")


def markdown_table(params: tuple[ControlParam, ...] = CONTROL_PARAMS) -> str:
    """The controller-parameter table of docs/control.md (``python -m
    ruvifist_hil.control.params`` prints it)."""
    rows = ["| name | MAVLink id | default | range | unit | meaning |",
            "| --- | --- | --- | --- | --- | --- |"]
    for p in params:
        if p.capacity:
            default = "capacity (0 on the wire)"
        elif p.unit == "rad":
            default = f"{p.default:.6g} ({math.degrees(p.default):.6g}°)"
        else:
            default = _num(p.default)
        rows.append(f"| `{p.name}` | `{p.mavlink_id}` | {default} | {_num(p.lo)} .. {_num(p.hi)} "
                    f"| {_cell(p.unit)} | {_cell(p.doc)} |")
    return "\n".join(rows) + "\n"


if __name__ == "__main__":
    print(markdown_table(), end="")
