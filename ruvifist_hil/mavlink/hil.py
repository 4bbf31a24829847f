"""HIL microservice: the controller link (simulator -> controller state, controller -> ESCs).

Direction is reversed with respect to PX4 HIL: here the *simulator* is the vehicle and sends
the sensors, the controller process sends the actuators.

Per physics step ``k`` the sim sends, to controller links only, with
``time_usec = k * dt`` in µs (the step counter travels in ``time_usec``):

* ``HIL_STATE_QUATERNION`` - ground truth (attitude, rates, lat/lon/alt, NED velocity, specific force);
* ``HIL_SENSOR`` - accelerometer (specific force, m/s²), gyro (rad/s), magnetometer (gauss),
  absolute pressure (hPa, depth), with noise and bias from the SIM_* parameters;
* ``ODOMETRY`` - the same state in float32 SI units (position NED m, quaternion, body FRD
  velocity m/s, rates), so a controller needs no integer rounding of degE7 / cm/s;
* ``HIL_GPS`` - every 20 steps (5 Hz): a 3D fix only while the antenna is above the water
  (:mod:`.surface_sensors`).

ODOMETRY goes out every step (in lockstep it is the step's own message); a controller that does
not read the other two turns them off, or down, with ``MAV_CMD_SET_MESSAGE_INTERVAL`` (-1 off,
0 every step, else a period rounded to whole steps: the vehicle's setting, for every controller
link); ours does (``ruvifist-hil control --hil-state``).

The controller answers with ``HIL_ACTUATOR_CONTROLS``: ``controls[0..7]`` in [-1, 1] are the
eight ESC commands, PWM = 1500 + 400 c µs; ``time_usec`` echoes the state it was computed from;
``flags`` bit ``HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP`` asks for lockstep (as PX4 uses it).
"""
from __future__ import annotations

import math
import struct

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink import surface_sensors
from ruvifist_hil.mavlink.fastpath import Prepacked
from ruvifist_hil.mavlink.message import Out, Peer, Role, statustext
from ruvifist_hil.mavlink.telemetry import MAX_INTERVAL_US, WATER_TEMPERATURE_C, PlantSnapshot, pressure_pa
from sim.kinematics import rotation
from sim.t200 import PWM_NEUTRAL_US

HANDLES = frozenset({mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS})
#: state messages a controller may turn off or down (ODOMETRY is always sent)
OPTIONAL_STATE = (mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, mavlink.MAVLINK_MSG_ID_HIL_SENSOR,
                  mavlink.MAVLINK_MSG_ID_HIL_GPS)

#: Earth magnetic field in NED at the default home (Florence, WMM 2025), gauss.
EARTH_FIELD_NED_G = np.array([0.2290, 0.0123, 0.4020])
N_ESC = 8
GPS_PERIOD_S = 0.2
NEUTRAL_US = PWM_NEUTRAL_US  # the Basic ESC's neutral
FULL_SCALE_US = 400.0  # controls ±1 <-> 1100 / 1900 µs, the ESC's range
HIL_SENSOR_FIELDS = 0x1FFF  # acc, gyro, mag (x, y, z), abs/diff pressure, pressure alt, temperature
_NAN_COV = [math.nan] + [0.0] * 20  # covariance unknown (first element NaN, as the spec says)
_ODOMETRY = mavlink.MAVLink_odometry_message
_HSQ = mavlink.MAVLink_hil_state_quaternion_message
_SENSOR = mavlink.MAVLink_hil_sensor_message
_ODO_HEAD = struct.Struct("<Q13f")  # time_usec, x y z, q[4], vx vy vz, rates: the wire order
_ODO_TAIL = struct.pack("<21f21fBBBBb", *_NAN_COV, *_NAN_COV, mavlink.MAV_FRAME_LOCAL_NED,
                        mavlink.MAV_FRAME_BODY_FRD, 0, mavlink.MAV_ESTIMATOR_TYPE_NAIVE, 100)
assert _ODO_HEAD.size + len(_ODO_TAIL) == _ODOMETRY.unpacker.size


def controls_from_pwm(pwm_us) -> list[float]:
    """HIL_ACTUATOR_CONTROLS.controls of ESC commands: (pwm - 1500) / 400, 16 slots."""
    c = [(p - NEUTRAL_US) / FULL_SCALE_US for p in (pwm_us.tolist() if hasattr(pwm_us, "tolist") else pwm_us)]
    return c + [0.0] * (16 - len(c))


def pwm_from_controls(controls) -> np.ndarray:
    """ESC commands in µs from HIL_ACTUATOR_CONTROLS.controls[0..7] (NaN -> neutral)."""
    isfinite = math.isfinite  # scalars: this runs every lockstep step, numpy would cost 4x
    return np.array([NEUTRAL_US + FULL_SCALE_US * min(1.0, max(-1.0, c)) if isfinite(c) else NEUTRAL_US
                     for c in controls[:N_ESC]])


def time_usec_of_step(step: int, dt_s: float) -> int:
    """``time_usec`` carrying physics step ``step``."""
    return int(round(step * dt_s * 1e6))


def step_of_time_usec(time_usec: int, dt_s: float) -> int:
    return int(round(time_usec / (dt_s * 1e6)))


class SensorModel:
    """Noise and bias of the HIL sensors (parameters SIM_*_NOISE, SIM_*_BIAS_*, SIM_NOISE_SEED)."""

    def __init__(self, params) -> None:
        self.params = params
        self._seed = None
        self.rng = None

    def _rng(self) -> np.random.Generator:
        seed = int(self.params["SIM_NOISE_SEED"])
        if seed != self._seed:
            self._seed, self.rng = seed, np.random.default_rng(seed)
        return self.rng

    def noisy3(self, value, noise: str, bias: tuple[str, ...] = ()) -> list[float]:
        """Three readings plus the bias parameters plus white noise of std ``noise`` (floats)."""
        p = self.params
        out = [value[0], value[1], value[2]]
        if bias:
            out = [out[0] + p[bias[0]], out[1] + p[bias[1]], out[2] + p[bias[2]]]
        sd = p[noise]
        if sd > 0:
            n = self._rng().normal(0.0, sd, 3)
            out = [out[0] + float(n[0]), out[1] + float(n[1]), out[2] + float(n[2])]
        return out

    def noisy1(self, value: float, noise: str) -> float:
        sd = self.params[noise]
        return value + float(self._rng().normal(0.0, sd)) if sd > 0 else value


def specific_force_body(s: PlantSnapshot) -> np.ndarray:
    """What an accelerometer at the origin of the body frame reads: a - g, in body FRD, m/s²."""
    v, w = s.x[7:10], s.x[10:13]
    accel = s.nu_dot[0:3] + np.cross(w, v)
    g_body = rotation(s.x[3:7]).T @ np.array([0.0, 0.0, s.g_m_s2])
    return accel - g_body


class HilService:
    """State out to the controller, actuator commands in.

    Parameters
    ----------
    params : mapping
        SIM_* noise parameters (a :class:`~ruvifist_hil.mavlink.param.ParamStore`).
    home : callable
        The current home position.
    dt_s : float
        Physics step, s.
    """

    handles = HANDLES

    def __init__(self, params, home, dt_s: float) -> None:
        self.params = params
        self.home = home
        self.dt_s = float(dt_s)
        self.sensors = SensorModel(params)
        self.controls_pwm: np.ndarray | None = None
        self.last_time_usec: int | None = None
        self.last_rx_s: float | None = None
        self.lockstep_requested = False
        self.last_mode = 0
        self.received = 0
        self._peer: Peer | None = None
        #: steps between two HIL_STATE_QUATERNION / HIL_SENSOR (0 = off)
        #: default steps between two messages: the state every step, the GPS receiver at 5 Hz
        self.default_every = {msg_id: 1 for msg_id in OPTIONAL_STATE}
        self.default_every[mavlink.MAVLINK_MSG_ID_HIL_GPS] = max(1, round(GPS_PERIOD_S / self.dt_s))
        self.every_steps = dict(self.default_every)

    # ------------------------------------------------------------------ rates
    def set_interval(self, msg_id: int, interval_us: float) -> int:
        """SET_MESSAGE_INTERVAL for an optional state message: -1 off, 0 the default (every step;
        HIL_GPS 5 Hz), else the period in µs, rounded to whole physics steps (at least one)."""
        if msg_id not in self.every_steps or not math.isfinite(interval_us) or (
                interval_us < 0 and interval_us != -1) or interval_us > MAX_INTERVAL_US:
            return mavlink.MAV_RESULT_DENIED
        if interval_us == -1:
            steps = 0
        elif interval_us == 0:
            steps = self.default_every[msg_id]
        else:  # half up (round() would take 2.5 steps to 2)
            steps = max(1, math.floor(interval_us / (self.dt_s * 1e6) + 0.5))
        self.every_steps[msg_id] = steps
        return mavlink.MAV_RESULT_ACCEPTED

    def get_interval(self, msg_id: int) -> int:
        """The period in µs, -1 if off (MESSAGE_INTERVAL semantics)."""
        n = self.every_steps[msg_id]
        return -1 if n == 0 else min(MAX_INTERVAL_US, int(round(n * self.dt_s * 1e6)))

    # ------------------------------------------------------------------ in
    def handle(self, msg, peer: Peer, now: float) -> list[Out]:
        if peer.role is not Role.CONTROLLER:
            return []
        outs = []
        if self._peer is None or not self._peer.same_endpoint(peer):
            # what the controller asks for (its LOCKSTEP flag) and, if the server said it
            # (``sim_lockstep``), what this sim does: only a --lockstep sim steps in lockstep
            lock = bool(msg.flags & mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP)
            sim_lock = getattr(self, "sim_lockstep", None)
            mode = ("" if sim_lock is None else "; the sim steps in lockstep" if sim_lock and lock
                    else "; the sim runs in real time (started without --lockstep)" if lock
                    else "; the sim runs in real time" if sim_lock else "")
            outs += statustext(f"Controller {peer.sysid}/{peer.compid} connected (it asks for "
                               f"{'lockstep' if lock else 'real time'}{mode}; first time_usec {msg.time_usec})")
            self._peer = peer
        self.controls_pwm = pwm_from_controls(msg.controls)
        self.last_time_usec = int(msg.time_usec)
        self.last_rx_s = now
        self.lockstep_requested = bool(msg.flags & mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP)
        self.last_mode = int(msg.mode)  # MAV_MODE_FLAG_* the command was computed for
        self.received += 1
        return outs

    def fresh(self, now: float, timeout_s: float) -> bool:
        """A command arrived within ``timeout_s``."""
        return self.last_rx_s is not None and now - self.last_rx_s <= timeout_s

    def has_command_for(self, step: int) -> bool:
        """Lockstep: the command computed from the state of ``step`` has arrived."""
        return self.last_time_usec is not None and self.last_time_usec >= time_usec_of_step(step, self.dt_s)

    # ------------------------------------------------------------------ out
    def state_messages(self, s: PlantSnapshot) -> list:
        """ODOMETRY, HIL_STATE_QUATERNION and HIL_SENSOR of step ``s.step`` (those due; pymavlink
        messages)."""
        return [p.message() for p in (self.odometry(s), *self.truth_and_sensors(s))]

    def odometry(self, s: PlantSnapshot) -> Prepacked:
        """ODOMETRY of step ``s.step``: what the controller flies on, so the sim sends it first and
        builds the other two while the controller computes. The state vector is already in the
        message's wire order (x y z, q, body velocity, rates); frames and covariances are fixed."""
        return Prepacked(_ODOMETRY, _ODO_HEAD.pack(time_usec_of_step(s.step, self.dt_s), *s.x.tolist())
                         + _ODO_TAIL)

    def truth_and_sensors(self, s: PlantSnapshot) -> list[Prepacked]:
        """HIL_STATE_QUATERNION and HIL_SENSOR of step ``s.step``, those due at their intervals
        (scalars, packed straight into the payloads, whose wire order is the declared one)."""
        n_hsq = self.every_steps[mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION]
        n_sensor = self.every_steps[mavlink.MAVLINK_MSG_ID_HIL_SENSOR]
        n_gps = self.every_steps[mavlink.MAVLINK_MSG_ID_HIL_GPS]
        want_hsq = n_hsq > 0 and s.step % n_hsq == 0
        want_sensor = n_sensor > 0 and s.step % n_sensor == 0
        want_gps = n_gps > 0 and s.step % n_gps == 0
        if not (want_hsq or want_sensor or want_gps):
            return []
        tu = time_usec_of_step(s.step, self.dt_s)
        px, py, pz, qw, qx, qy, qz, u, v, w, p, q, r = s.x.tolist()
        # R(q) body -> NED (Fossen (2.72)); its third row is R^T e3, gravity in the body frame
        r00, r01, r02 = 1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)
        r10, r11, r12 = 2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)
        r20, r21, r22 = 2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)
        vn, ve, vd = r00 * u + r01 * v + r02 * w, r10 * u + r11 * v + r12 * w, r20 * u + r21 * v + r22 * w
        # specific force a - g in body FRD: a = ν̇_1 + ω × v (see specific_force_body)
        du, dv, dw = s.nu_dot[0:3].tolist()
        g = s.g_m_s2
        f_b = (du + q * w - r * v - g * r20, dv + r * u - p * w - g * r21, dw + p * v - q * u - g * r22)
        out = []
        if want_hsq:
            lat, lon, alt = self.home().to_geodetic(px, py, pz)
            spd_cms = min(65535, int(round(math.sqrt(u * u + v * v + w * w) * 100)))
            mg = [int(max(-32768, min(32767, round(a / g * 1000)))) for a in f_b]
            cms = [int(max(-32768, min(32767, round(c * 100)))) for c in (vn, ve, vd)]
            out.append(Prepacked(_HSQ, _HSQ.unpacker.pack(
                tu, qw, qx, qy, qz, p, q, r, int(round(lat * 1e7)), int(round(lon * 1e7)),
                int(round(alt * 1000)), *cms, spd_cms, spd_cms, *mg)))
        if want_gps:
            out.append(surface_sensors.hil_gps(s, self.home(), (vn, ve, vd), tu))
        if not want_sensor:
            return out
        sm = self.sensors
        acc = sm.noisy3(f_b, "SIM_ACC_NOISE", ("SIM_ACC_BIAS_X", "SIM_ACC_BIAS_Y", "SIM_ACC_BIAS_Z"))
        gyr = sm.noisy3((p, q, r), "SIM_GYR_NOISE", ("SIM_GYR_BIAS_X", "SIM_GYR_BIAS_Y", "SIM_GYR_BIAS_Z"))
        fn, fe, fd = EARTH_FIELD_NED_G.tolist()
        mag = sm.noisy3((r00 * fn + r10 * fe + r20 * fd, r01 * fn + r11 * fe + r21 * fd,
                         r02 * fn + r12 * fe + r22 * fd), "SIM_MAG_NOISE")
        p_hpa = sm.noisy1(pressure_pa(pz, s.rho_kg_m3, g) / 100.0, "SIM_BARO_NOISE")
        out.append(Prepacked(_SENSOR, _SENSOR.unpacker.pack(
            tu, *acc, *gyr, *mag, p_hpa, 0.0, -pz, WATER_TEMPERATURE_C, HIL_SENSOR_FIELDS, 0)))
        return out
