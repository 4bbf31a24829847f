"""Sensors that depend on the sea surface and floor, read by a pymavlink ground station and a
controller on loop links (the sensors are the point, not the socket): GPS fix only at the surface, atmospheric pressure out of
the water, the downward altimeter over a SIM_BOTTOM_M floor, bottom contact said in words."""

import pytest
from pymavlink.dialects.v20 import common as mavlink

import sim
from ruvifist_hil.mavlink.telemetry import SURFACE_PRESSURE_PA
from ruvifist_hil.mavlink.surface_sensors import ALTIMETER_MAX_M
from sim import surface
from tests.support.mavlink import client, plant_at, recv, set_param


def test_afloat_the_gps_has_a_fix_and_submerged_it_has_none(make_sim, connect):
    afloat = make_sim("loop")  # the plant starts afloat at its draft
    deep = make_sim("loop", plant=plant_at(3.0))
    fix = recv(connect(afloat.endpoint()), "GPS_RAW_INT")
    assert fix.fix_type == mavlink.GPS_FIX_TYPE_3D_FIX and fix.satellites_visible >= 6
    home = afloat.call(afloat.server.autopilot.home)
    assert fix.lat == pytest.approx(home.lat_deg * 1e7, abs=2) and fix.lon == pytest.approx(home.lon_deg * 1e7, abs=2)
    vehicle = sim.load_vehicle()  # the antenna's altitude, 0.18 m above the deck; no course at rest
    antenna = -(surface.floating_draft(vehicle) + vehicle.gps_antenna_m[2])
    assert fix.alt == pytest.approx((home.alt_m + antenna) * 1000, abs=5) and fix.cog == 65535
    none = recv(connect(deep.endpoint()), "GPS_RAW_INT")
    assert none.fix_type == mavlink.GPS_FIX_TYPE_NO_FIX and none.satellites_visible == 0
    assert none.lat == 0 and none.eph == 65535


def test_pressure_is_atmospheric_out_of_the_water_and_hydrostatic_under_it(make_sim, connect):
    air = make_sim("loop", plant=plant_at(-0.5), lockstep=True)  # half a metre above the water, held: disarmed
    m = recv(connect(air.endpoint()), "SCALED_PRESSURE", timeout=10)
    assert m.press_abs == pytest.approx(SURFACE_PRESSURE_PA / 100, abs=1e-3)
    deep = make_sim("loop", plant=plant_at(3.0), lockstep=True)
    m = recv(connect(deep.endpoint()), "SCALED_PRESSURE")
    assert m.press_abs == pytest.approx((SURFACE_PRESSURE_PA + 1000 * 9.81 * 3.0) / 100, abs=0.05)  # the plant's rho, g = W/m


def test_altimeter_reads_the_sim_bottom_and_contact_is_said(make_sim, connect):
    handle = make_sim("loop", plant=plant_at(3.0))
    gcs = connect(handle.endpoint())
    off = recv(gcs, "DISTANCE_SENSOR")
    assert off.current_distance == ALTIMETER_MAX_M * 100 + 1  # no floor: out of range
    assert off.orientation == mavlink.MAV_SENSOR_ROTATION_PITCH_270
    set_param(gcs, "SIM_BOTTOM_M", 10.0)
    hull_bottom = 3.0 + sim.load_vehicle().hull.height_m / 2
    m = recv(gcs, "DISTANCE_SENSOR", condition=lambda m: m.current_distance < 5000)
    assert m.current_distance == pytest.approx((10.0 - hull_bottom) * 100, abs=10)  # rising 1.6 cm/s
    # a floor above the vehicle's keel: it is on the bottom (pushed up), and the sim says so
    set_param(gcs, "SIM_BOTTOM_M", 3.05)
    said = recv(gcs, "STATUSTEXT", condition=lambda m: "bottom" in m.text.lower())
    assert "3.05" in said.text


def test_the_controller_link_gets_hil_gps_at_5_hz(make_sim):
    handle = make_sim("loop")
    ctl = client(handle.endpoint(2), sysid=1, compid=191)
    try:
        ctl.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        first = recv(ctl, "HIL_GPS")
        second = recv(ctl, "HIL_GPS")
    finally:
        ctl.close()
    assert first.fix_type == mavlink.GPS_FIX_TYPE_3D_FIX
    assert second.time_usec - first.time_usec == 200_000  # 20 physics steps
