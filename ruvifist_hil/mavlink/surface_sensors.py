"""The sensors that depend on the sea surface and the sea floor (sim/surface.py).

* **GPS** (GPS_RAW_INT to ground stations, HIL_GPS to the controller): a 3D fix only while the
  antenna (``sensors.gps_antenna_m`` in the vehicle YAML) is above the water, as a real AUV's
  receiver: a few centimetres of water block the L1 signal. Under water: NO_FIX, no satellites,
  position fields 0 and accuracies unknown. No reacquisition delay is modelled.
* **Altimeter** (DISTANCE_SENSOR, downward, like Blue Robotics' Ping2 echosounder on a BlueROV2):
  the slant range from the bottom of the hull to the sea floor along body z; out of range (no
  floor, beyond the maximum, or a beam tilted more than 60°) reads ``max_distance + 1`` cm.

The pressure sensor is in :func:`ruvifist_hil.mavlink.telemetry.pressure_pa`: atmospheric at and
above the surface.
"""
from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.fastpath import Prepacked
from sim.kinematics import rotation

GPS_SATELLITES = 12
GPS_HDOP = 0.8  # eph/epv are DOP x 100 on the wire
GPS_H_ACC_M, GPS_V_ACC_M, GPS_VEL_ACC_M_S = 1.5, 3.0, 0.1
ALTIMETER_MIN_M, ALTIMETER_MAX_M = 0.3, 50.0  # Ping2: 0.3-100 m; a conservative 50 m
ALTIMETER_MAX_TILT_COS = 0.5  # 60°
COG_MIN_SPEED_M_S = 0.05  # below this a receiver's course over ground is noise
_U16_UNKNOWN = 65535


def _row3(q) -> np.ndarray:
    """Third row of R(q), body -> NED: depth = z + row · r_body."""
    return rotation(q)[2]


def antenna_depth_m(s) -> float:
    """Depth of the GPS antenna, m (negative: above the water)."""
    r = s.vehicle.gps_antenna_m if s.vehicle is not None else (0.0, 0.0, 0.0)
    e = _row3(s.x[3:7])
    return float(s.x[2] + e[0] * r[0] + e[1] * r[1] + e[2] * r[2])


def has_fix(s) -> bool:
    return antenna_depth_m(s) < 0.0


def altimeter_range_m(s) -> float | None:
    """Slant range to the floor along body z from the hull's bottom centre, or None out of range."""
    if s.bottom_m is None or s.vehicle is None or s.vehicle.hull is None:
        return None
    hull = s.vehicle.hull
    r = (hull.center_m[0], hull.center_m[1], hull.center_m[2] + hull.height_m / 2)
    e = _row3(s.x[3:7])
    if e[2] < ALTIMETER_MAX_TILT_COS:
        return None
    depth = s.x[2] + e[0] * r[0] + e[1] * r[1] + e[2] * r[2]
    rng = (s.bottom_m - depth) / e[2]
    return rng if rng <= ALTIMETER_MAX_M else None


def _fix_fields(s, home, ned_vel):
    """(fix_type, lat, lon, alt_mm, eph, epv, vel_cms, cog_cdeg, sats) for either GPS message."""
    if not has_fix(s):
        return (mavlink.GPS_FIX_TYPE_NO_FIX, 0, 0, 0, _U16_UNKNOWN, _U16_UNKNOWN, _U16_UNKNOWN,
                _U16_UNKNOWN, 0)
    # the antenna's position: its altitude is what a receiver reports (the origin is under water)
    lat, lon, alt = home.to_geodetic(float(s.x[0]), float(s.x[1]), antenna_depth_m(s))
    vn, ve = float(ned_vel[0]), float(ned_vel[1])
    speed = math.hypot(vn, ve)
    # course over ground is unknown at a standstill (the spec's UINT16_MAX), not the noise's angle
    cog = (int(round(math.degrees(math.atan2(ve, vn)) % 360 * 100)) % 36000 if speed >= COG_MIN_SPEED_M_S
           else _U16_UNKNOWN)
    return (mavlink.GPS_FIX_TYPE_3D_FIX, int(round(lat * 1e7)), int(round(lon * 1e7)),
            int(round(alt * 1000)), int(GPS_HDOP * 100), int(GPS_HDOP * 100),
            min(_U16_UNKNOWN - 1, int(round(speed * 100))), cog, GPS_SATELLITES)


def gps_raw_int(s, home, ned_vel):
    fix, lat, lon, alt, eph, epv, vel, cog, sats = _fix_fields(s, home, ned_vel)
    accurate = fix == mavlink.GPS_FIX_TYPE_3D_FIX
    return mavlink.MAVLink_gps_raw_int_message(
        int(s.t * 1e6), fix, lat, lon, alt, eph, epv, vel, cog, sats,
        alt, int(GPS_H_ACC_M * 1000) if accurate else 0, int(GPS_V_ACC_M * 1000) if accurate else 0,
        int(GPS_VEL_ACC_M_S * 1000) if accurate else 0, 0, 0)


_HIL_GPS = Prepacked.factory(mavlink.MAVLink_hil_gps_message)  # packed like the other HIL state


def hil_gps(s, home, ned_vel, time_usec: int):
    fix, lat, lon, alt, eph, epv, vel, cog, sats = _fix_fields(s, home, ned_vel)
    if fix == mavlink.GPS_FIX_TYPE_3D_FIX:
        vn, ve, vd = (int(max(-32768, min(32767, round(c * 100)))) for c in ned_vel)
    else:
        vn = ve = vd = 0
    return _HIL_GPS(time_usec, fix, lat, lon, alt, eph, epv, vel, vn, ve, vd, cog, sats, 0, 0)


def distance_sensor(s):
    rng = altimeter_range_m(s)
    max_cm = int(ALTIMETER_MAX_M * 100)
    reading = max_cm + 1 if rng is None else int(round(max(rng, 0.0) * 100))
    return mavlink.MAVLink_distance_sensor_message(
        int(s.t * 1000) & 0xFFFFFFFF, int(ALTIMETER_MIN_M * 100), max_cm, min(reading, _U16_UNKNOWN - 1),
        mavlink.MAV_DISTANCE_SENSOR_ULTRASOUND, 0, mavlink.MAV_SENSOR_ROTATION_PITCH_270, 255)


def ned_velocity(s) -> np.ndarray:
    """NED velocity of the body origin, m/s (R(q) v, (2.17))."""
    return rotation(s.x[3:7]) @ s.x[7:10]
