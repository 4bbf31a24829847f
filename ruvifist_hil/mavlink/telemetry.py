"""Telemetry microservice: periodic streams to ground stations, built from a plant snapshot.

Streams and their default rates come from the SR_* parameters; SET_MESSAGE_INTERVAL overrides a
rate for the running session (0 restores the default, -1 stops the stream). Units are converted
here, once: SI inside, degE7 / mm / cm/s / cdeg / µs only in the messages.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink import surface_sensors
from ruvifist_hil.mavlink.message import Out, Scope
from ruvifist_hil.mission.geo import Home
from sim.kinematics import euler_from_quat as euler, rotation  # R(q) (2.72), zyx angles (2.83)

HANDLES: frozenset[int] = frozenset()  # produces messages only; rates are set by command.py

# for a snapshot without a vehicle description (the plant's own g = W/m and rho are used otherwise)
WATER_DENSITY_KG_M3 = 1000.0  # test basin: fresh water
GRAVITY_M_S2 = 9.80665
SURFACE_PRESSURE_PA = 101325.0
WATER_TEMPERATURE_C = 15.0


class PlantSnapshot:
    """What the services need of the plant at one instant (SI units, NED / body FRD).

    The thruster currents (a T200 table look-up) are computed on first read: the sim takes a
    snapshot every physics step, the battery telemetry reads it a few times per second.
    """

    __slots__ = ("t", "step", "x", "nu_dot", "pwm_us", "voltage_v", "_current_a", "_current_of",
                 "vehicle", "bottom_m")

    def __init__(self, t: float = 0.0, step: int = 0, x=None, nu_dot=None, pwm_us=None, current_a=None,
                 voltage_v: float = 16.0, current_of: Callable[[], np.ndarray] | None = None,
                 vehicle=None, bottom_m: float | None = None) -> None:
        self.t, self.step, self.voltage_v = t, step, voltage_v
        self.vehicle, self.bottom_m = vehicle, bottom_m  # geometry for surface_sensors
        self.x = np.array([0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0], float) if x is None else x
        self.nu_dot = np.zeros(6) if nu_dot is None else nu_dot
        self.pwm_us = np.full(8, 1500.0) if pwm_us is None else pwm_us
        self._current_a, self._current_of = current_a, current_of

    @property
    def g_m_s2(self) -> float:
        """Gravity of the plant's world (W/m of its YAML: the accelerometers' and the barometer's)."""
        return self.vehicle.g if self.vehicle is not None else GRAVITY_M_S2

    @property
    def rho_kg_m3(self) -> float:
        return self.vehicle.rho_kg_m3 if self.vehicle is not None else WATER_DENSITY_KG_M3

    @property
    def current_a(self) -> np.ndarray:
        """Electrical current of each thruster, A (8,)."""
        if self._current_a is None:
            self._current_a = self._current_of() if self._current_of is not None else np.zeros(8)
        return self._current_a

    @current_a.setter
    def current_a(self, value) -> None:
        self._current_a = value

    @classmethod
    def of(cls, plant, step: int) -> "PlantSnapshot":
        t200, thrust, volts = plant.vehicle.t200, plant.thrust_n.copy(), float(plant.voltage_v)
        return cls(plant.t, step, plant.x.copy(), plant.nu_dot, plant.pwm_us.copy(), None, volts,
                   lambda: t200.current_for_thrust_a(thrust, volts), plant.vehicle, plant.bottom_depth_m)


def pressure_pa(depth_m: float, rho_kg_m3: float = WATER_DENSITY_KG_M3, g_m_s2: float = GRAVITY_M_S2) -> float:
    """Absolute pressure at ``depth_m`` below the surface: atmospheric at and above it."""
    return SURFACE_PRESSURE_PA + rho_kg_m3 * g_m_s2 * max(depth_m, 0.0)


def _i32(v: float) -> int:
    return int(max(-(2**31), min(2**31 - 1, round(v))))


def _i16(v: float) -> int:
    return int(max(-32768, min(32767, round(v))))


class Telemetry:
    """Message builders for one snapshot."""

    def __init__(self, home: Callable[[], Home]) -> None:
        self.home = home

    def build(self, msg_id: int, s: PlantSnapshot, ctx: dict):
        fn = BUILDERS.get(msg_id)
        return fn(self, s, ctx) if fn else None

    def _ned_vel(self, s: PlantSnapshot) -> np.ndarray:
        return rotation(s.x[3:7]) @ s.x[7:10]

    def sys_status(self, s, ctx):
        """SYS_STATUS bits that are true: the simulated sensors present, enabled and healthy; motor
        outputs enabled when armed, unhealthy in failsafe; the geofence present when one is
        stored, enabled when it is also checked (FENCE_ENABLE), and healthy unless breached (health 1 = no error: a vehicle without a fence
        reports it healthy, else MAVProxy says "fence breach" on connect)."""
        sensors = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                   | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY)
        health = sensors & ~mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS if ctx.get("failsafe") else sensors
        enabled = sensors if ctx.get("armed") else sensors & ~mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        fence = mavlink.MAV_SYS_STATUS_GEOFENCE
        if ctx.get("fence_present"):  # stored
            sensors |= fence
        if ctx.get("fence_enabled"):  # stored and checked (FENCE_ENABLE 1)
            enabled |= fence
        if not ctx.get("fence_breached"):
            health |= fence
        current_ca = int(min(32767, round(float(np.sum(s.current_a)) * 100)))
        return mavlink.MAVLink_sys_status_message(
            sensors, enabled, health, 0, int(round(s.voltage_v * 1000)), current_ca, -1,
            0, 0, 0, 0, 0, 0)

    def extended_sys_status(self, s, ctx):
        """EXTENDED_SYS_STATE (MAVSDK subscribes to it): no VTOL; a submarine has no "landed",
        so IN_AIR stands for "armed, under way in the water" and ON_GROUND for disarmed."""
        landed = mavlink.MAV_LANDED_STATE_IN_AIR if ctx.get("armed") else mavlink.MAV_LANDED_STATE_ON_GROUND
        return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED, landed)

    def attitude(self, s, ctx):
        r, p, y = euler(s.x[3:7])
        return mavlink.MAVLink_attitude_message(int(s.t * 1000), r, p, y, *map(float, s.x[10:13]))

    def attitude_quaternion(self, s, ctx):
        q = s.x[3:7]
        return mavlink.MAVLink_attitude_quaternion_message(
            int(s.t * 1000), *map(float, q), *map(float, s.x[10:13]), [0.0, 0.0, 0.0, 0.0])

    def local_position_ned(self, s, ctx):
        v = self._ned_vel(s)
        return mavlink.MAVLink_local_position_ned_message(int(s.t * 1000), *map(float, s.x[0:3]), *map(float, v))

    def global_position_int(self, s, ctx):
        home = self.home()
        lat, lon, alt = home.to_geodetic(float(s.x[0]), float(s.x[1]), float(s.x[2]))
        v = self._ned_vel(s)
        yaw = euler(s.x[3:7])[2]
        return mavlink.MAVLink_global_position_int_message(
            int(s.t * 1000), _i32(lat * 1e7), _i32(lon * 1e7), _i32(alt * 1000), _i32(-s.x[2] * 1000),
            _i16(v[0] * 100), _i16(v[1] * 100), _i16(v[2] * 100), int(round(math.degrees(yaw) % 360 * 100)) % 36000)

    def scaled_pressure(self, s, ctx):
        return mavlink.MAVLink_scaled_pressure_message(
            int(s.t * 1000), pressure_pa(float(s.x[2]), s.rho_kg_m3, s.g_m_s2) / 100.0, 0.0, int(WATER_TEMPERATURE_C * 100), 0)

    def vfr_hud(self, s, ctx):
        v = self._ned_vel(s)
        yaw = euler(s.x[3:7])[2]
        throttle = int(round(float(np.max(np.abs(s.pwm_us - 1500.0))) / 400 * 100))
        return mavlink.MAVLink_vfr_hud_message(
            float(np.linalg.norm(s.x[7:10])), float(math.hypot(v[0], v[1])),
            int(round(math.degrees(yaw))) % 360, min(throttle, 100), float(self.home().alt_m - s.x[2]),
            float(-v[2]))

    def servo_output_raw(self, s, ctx):
        pwm = [int(round(p)) for p in s.pwm_us]
        return mavlink.MAVLink_servo_output_raw_message(
            int(s.t * 1e6) & 0xFFFFFFFF, 0, *pwm, *([0] * 8))

    def rc_channels(self, s, ctx):
        pwm = [int(round(p)) for p in s.pwm_us]
        return mavlink.MAVLink_rc_channels_message(int(s.t * 1000), 8, *pwm, *([65535] * 10), 255)

    def mission_current(self, s, ctx):
        return ctx["mission_current"]()

    def gps_raw_int(self, s, ctx):
        return surface_sensors.gps_raw_int(s, self.home(), self._ned_vel(s))

    def distance_sensor(self, s, ctx):
        return surface_sensors.distance_sensor(s)


BUILDERS: dict[int, Callable] = {
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: Telemetry.sys_status,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: Telemetry.extended_sys_status,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: Telemetry.attitude,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: Telemetry.attitude_quaternion,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: Telemetry.local_position_ned,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: Telemetry.global_position_int,
    mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE: Telemetry.scaled_pressure,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: Telemetry.vfr_hud,
    mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: Telemetry.servo_output_raw,
    mavlink.MAVLINK_MSG_ID_RC_CHANNELS: Telemetry.rc_channels,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: Telemetry.mission_current,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: Telemetry.gps_raw_int,
    mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR: Telemetry.distance_sensor,
}

#: stream message -> parameter holding its default rate, Hz
STREAM_RATE_PARAM: dict[int, str] = {
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: "SR_SYS_STATUS",
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: "SR_SYS_STATUS",
    mavlink.MAVLINK_MSG_ID_ATTITUDE: "SR_ATTITUDE",
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: "SR_ATTITUDE",
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "SR_POSITION",
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "SR_POSITION",
    mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE: "SR_PRESSURE",
    mavlink.MAVLINK_MSG_ID_VFR_HUD: "SR_VFR_HUD",
    mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: "SR_OUTPUTS",
    mavlink.MAVLINK_MSG_ID_RC_CHANNELS: "SR_OUTPUTS",
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: "SR_MISSION",
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: "SR_SYS_STATUS",  # ArduPilot's EXT_STAT group
    mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR: "SR_POSITION",
}

MAX_RATE_HZ = 100.0
#: the longest period MESSAGE_INTERVAL can report (int32 µs, ~36 min)
MAX_INTERVAL_US = 2**31 - 1


class TelemetryService:
    """Streams to the ground-station links at their rates.

    Parameters
    ----------
    rate_hz : callable
        ``rate_hz(param_name)`` -> default rate of a stream group (the SR_* parameter).
    home : callable
        The current home position.
    """

    handles = HANDLES

    def __init__(self, rate_hz: Callable[[str], float], home: Callable[[], Home]) -> None:
        self.rate_hz = rate_hz
        self.builder = Telemetry(home)
        self.override_us: dict[int, float] = {}
        self._next: dict[int, float] = {}
        self._earliest = -math.inf

    def interval_s(self, msg_id: int) -> float | None:
        """Current period of a stream in s, or None when it is off."""
        if msg_id in self.override_us:
            us = self.override_us[msg_id]
            return None if us < 0 else us / 1e6
        hz = self.rate_hz(STREAM_RATE_PARAM[msg_id])
        return 1.0 / hz if hz > 0 else None

    def set_interval(self, msg_id: int, interval_us: float) -> int:
        """SET_MESSAGE_INTERVAL: -1 off, 0 default, else period in µs (>= 10 ms)."""
        if msg_id not in STREAM_RATE_PARAM or not math.isfinite(interval_us):
            return mavlink.MAV_RESULT_DENIED
        if interval_us == 0:
            self.override_us.pop(msg_id, None)
        elif interval_us == -1:
            self.override_us[msg_id] = -1
        elif 1e6 / MAX_RATE_HZ <= interval_us <= MAX_INTERVAL_US:
            self.override_us[msg_id] = float(interval_us)
        else:
            return mavlink.MAV_RESULT_DENIED
        self._next.pop(msg_id, None)
        self._earliest = -math.inf
        return mavlink.MAV_RESULT_ACCEPTED

    def rates_changed(self) -> None:
        """An SR_* parameter changed: re-plan the streams at the next poll."""
        self._next.clear()
        self._earliest = -math.inf

    def get_interval(self, msg_id: int) -> int:
        if msg_id not in STREAM_RATE_PARAM:
            return 0
        i = self.interval_s(msg_id)
        return -1 if i is None else int(round(i * 1e6))

    def poll(self, now: float, snap: PlantSnapshot, ctx: dict) -> list[Out]:
        if now < self._earliest:
            return []  # the common case in a busy loop: nothing due
        outs = []
        for msg_id in STREAM_RATE_PARAM:
            period = self.interval_s(msg_id)
            if period is None:
                continue
            due = self._next.get(msg_id, now)
            if now < due:
                continue
            nxt = due + period
            self._next[msg_id] = nxt if nxt > now else now + period
            outs.append(Out(self.builder.build(msg_id, snap, ctx), None, Scope.GCS))
        self._earliest = min(self._next.values(), default=now + 1.0)
        return outs

    def next_deadline(self) -> float:
        return self._earliest
