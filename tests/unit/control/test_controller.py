"""The controller object: turn-then-surge, depth/attitude hold, progress, parameters."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ruvifist_hil.control.allocation import PwmMap
from ruvifist_hil.control.controller import D, DEFAULT_PARAMS, Controller
from ruvifist_hil.control.guidance import path_from_points


def state(n=0.0, e=0.0, z=2.0, yaw=0.0, roll=0.0, u=0.0):
    """Plant state at a pose (zyx Euler -> quaternion), at rest unless u is given."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    q = [cr * cy, sr * cy, sr * sy, cr * sy]  # q_z(yaw) q_x(roll), scalar first
    x = np.zeros(13)
    x[:3] = n, e, z
    x[3:7] = q
    x[7] = u
    return x


@pytest.fixture
def north(tcm, pwm_map_16v):
    path = path_from_points([[0, 0, 2], [10, 0, 2], [10, 10, 2]], radius_m=0.2)
    return Controller(path, tcm, pwm_map_16v)


def tau(diag):
    return diag[D["tau_x_n"]:D["tau_n_nm"] + 1]


def test_level_at_depth_hovers_on_the_buoyancy_trim(north):
    pwm, diag = north.step(0.0, state())
    # B - W = 12.2 N shared by the four vertical thrusters: 3.05 N each
    assert diag[D["f5_n"]:D["f8_n"] + 1] == pytest.approx([3.05] * 4)
    assert np.all(pwm[4:] > 1528.0)  # just above the zero band: forward thrust, down


def test_turns_first_then_surges(north):
    north.step(0.0, state(yaw=math.pi / 2))  # at the first waypoint: it is passed at once
    pwm, diag = north.step(0.01, state(yaw=math.pi / 2))  # facing east, the leg goes north
    t = tau(diag)
    assert diag[D["current_seq"]] == 1
    assert diag[D["heading_error_rad"]] == pytest.approx(-math.pi / 2)
    assert diag[D["surge_gate"]] == 0.0 and t[0] == 0.0  # no surge yet
    assert t[5] == pytest.approx(-north.params["yaw_max_nm"])  # full yaw to port
    # the moment comes from the left/right pairs: 2 and 4 push, 1 and 3 pull
    f = diag[D["f1_n"]:D["f4_n"] + 1]
    assert f[0] < 0 < f[1] and f[2] < 0 < f[3]
    # aligned: full surge, all four horizontal thrusters push the vehicle forward
    pwm, diag = north.step(0.02, state(yaw=0.0))
    assert diag[D["surge_gate"]] == 1.0
    assert tau(diag)[0] == pytest.approx(north.params["surge_max_n"])
    assert pwm[0] > 1500 and pwm[1] > 1500 and pwm[2] < 1500 and pwm[3] < 1500


def test_surge_gate_is_linear_between_its_limits(north):
    north.step(0.0, state())
    mid = 0.5 * (DEFAULT_PARAMS["gate_full_rad"] + DEFAULT_PARAMS["gate_zero_rad"])
    _, diag = north.step(0.01, state(yaw=-mid))
    assert diag[D["surge_gate"]] == pytest.approx(0.5)


def test_depth_and_roll_corrections(north):
    _, diag = north.step(0.0, state(z=1.9, roll=math.radians(5)))
    t = tau(diag)
    kp_z, kp_k = DEFAULT_PARAMS["depth_kp"], DEFAULT_PARAMS["roll_kp"]
    cos_tilt = math.cos(math.radians(5))
    assert t[2] == pytest.approx((12.2 + kp_z * 0.1) / cos_tilt)  # 0.1 m too shallow: push down
    assert t[3] == pytest.approx(-kp_k * math.radians(5))  # roll back to level
    assert diag[D["depth_error_m"]] == pytest.approx(0.1)


def test_progress_pass_through_stop_and_completion(tcm, pwm_map_16v):
    path = path_from_points([[0, 0, 2], [5, 0, 2], [10, 0, 2]], radius_m=0.2)
    c = Controller(path, tcm, pwm_map_16v)
    _, d = c.step(0.0, state())
    assert d[D["reached_seq"]] == 0 and d[D["current_seq"]] == 1
    # passing the perpendicular at waypoint 1 (straight on: pass-through) reaches it
    _, d = c.step(0.01, state(n=5.3, e=0.4, u=1.0))
    assert d[D["reached_seq"]] == 1 and d[D["current_seq"]] == 2
    # the last waypoint is a stop point: inside the radius but moving is not enough
    _, d = c.step(0.02, state(n=9.9, u=0.5))
    assert d[D["reached_seq"]] == -1 and not c.complete
    _, d = c.step(0.03, state(n=9.9, u=0.01))
    assert d[D["reached_seq"]] == 2 and c.complete and d[D["complete"]] == 1.0


def test_resume_from_the_vehicles_current_item(north):
    _, d = north.step(0.0, state(n=10.0, e=3.0, yaw=math.pi / 2), current_seq=2)
    assert d[D["current_seq"]] == 2
    assert d[D["gamma_p_rad"]] == pytest.approx(math.pi / 2)  # leg 1 -> 2, eastwards
    assert d[D["along_track_m"]] == pytest.approx(3.0)
    assert d[D["to_go_m"]] == pytest.approx(7.0)


def test_gains_change_at_run_time(north):
    north.step(0.0, state())
    north.set_param("yaw_kp", 10.0)
    _, d = north.step(0.01, state(yaw=-0.1))
    assert tau(d)[5] == pytest.approx(10.0 * 0.1 + 0.15 * 0.1 * 0.01)
    with pytest.raises(KeyError, match="unknown controller parameter 'yaw_kq'"):
        north.set_param("yaw_kq", 1.0)
    with pytest.raises(ValueError, match=r"los_lookahead_m \(LOS_LOOKAHEAD\) must be within 0.01 .. 100 m"):
        north.set_param("los_lookahead_m", 0.0)
    with pytest.raises(ValueError, match="finite"):
        north.set_param("surge_kp", math.inf)
    with pytest.raises(ValueError, match=r"heave_trim_n \(HEAVE_TRIM\) must be within -200 .. 200 N, got -250"):
        north.set_param("HEAVE_TRIM", -250.0)  # the vehicle's range, by id too
    assert north.params["heave_trim_n"] == 12.2  # a refused value changes nothing
    north.set_param("surge_max_n", math.nan)  # NaN: back to the allocator's capacity
    assert north.params["surge_max_n"] == pytest.approx(2 * (5.245 + 4.069) * 9.80665, rel=1e-3)


def test_same_inputs_same_outputs(tcm, pwm_map_16v):
    path = path_from_points([[0, 0, 2], [10, 10, 2]])
    a, b = Controller(path, tcm, pwm_map_16v), Controller(path, tcm, pwm_map_16v)
    for i in range(50):
        x = state(n=0.01 * i, e=0.02 * i, z=2.0 + 0.001 * i, yaw=0.01 * i, u=0.1)
        pa, da = a.step(0.01 * i, x)
        pb, db = b.step(0.01 * i, x)
        assert np.array_equal(pa, pb) and np.array_equal(da, db)


def test_pinv_and_general_allocators_plug_in(tcm, pwm_map_16v):
    path = path_from_points([[0, 0, 2], [10, 0, 2]])
    ref = Controller(path, tcm, pwm_map_16v)
    pinv = Controller(path, tcm, pwm_map_16v, allocation="pinv")
    other = tcm.copy()
    other[1, 0] = 0.05  # not the RUVIFIST layout: lsq_linear allocation
    general = Controller(path, other, pwm_map_16v)
    x = state(n=9.5, z=1.95, yaw=0.05)  # near the end: nothing saturates
    _, d_ref = ref.step(0.0, x, current_seq=1)
    _, d_pinv = pinv.step(0.0, x, current_seq=1)
    pwm_g, d_gen = general.step(0.0, x, current_seq=1)
    f = d_ref[D["f1_n"]:D["f8_n"] + 1].copy()
    assert np.allclose(f, d_pinv[D["f1_n"]:D["f8_n"] + 1], atol=1e-9)  # same inside limits
    assert np.allclose(tcm @ f, tau(d_ref), atol=1e-9)
    assert np.allclose(other @ d_gen[D["f1_n"]:D["f8_n"] + 1], tau(d_gen), atol=1e-3)
    assert pwm_g.shape == (8,)
    assert isinstance(ref.pwm_map, PwmMap)


def test_every_parameter_has_a_mavlink_id(north):
    from ruvifist_hil.control.controller import PARAM_IDS, PARAM_NAMES

    assert set(PARAM_IDS) == set(PARAM_NAMES)
    ids = list(PARAM_IDS.values())
    assert len(set(ids)) == len(ids) and all(len(i) <= 16 and i.isupper() for i in ids)
    north.set_param("YAW_KP", 12.5)  # as a ground station's PARAM_SET names it
    assert north.params["yaw_kp"] == 12.5


def test_a_new_mission_restarts_progress_but_keeps_gains(north):
    north.set_param("surge_kp", 20.0)
    north.step(0.0, state())
    north.step(0.01, state(n=9.95, u=0.0))
    north.set_path(path_from_points([[0, 0, 3], [0, 10, 3]]))
    assert north.current_seq == 0 and not north.complete
    _, d = north.step(0.02, state(z=3.0))
    assert d[D["depth_ref_m"]] == 3.0 and north.params["surge_kp"] == 20.0


def test_swept_past_the_end_it_heads_back_to_the_point(tcm, pwm_map_16v):
    path = path_from_points([[0, 0, 2], [10, 0, 2]], radius_m=0.2)
    c = Controller(path, tcm, pwm_map_16v)
    # 1 m past the last waypoint along-track and 5 m to its east, facing west
    _, d = c.step(0.0, state(n=11.0, e=5.0, yaw=-math.pi / 2), current_seq=1)
    bearing = math.atan2(0.0 - 5.0, 10.0 - 11.0)
    assert d[D["psi_d_rad"]] == pytest.approx(bearing)
    assert d[D["to_go_m"]] == pytest.approx(math.hypot(1, 5) * math.cos(bearing + math.pi / 2))
    assert tau(d)[0] >= 0.0  # never backs away from the point it faces


def _mission_path(items):
    from ruvifist_hil.mission.geo import DEFAULT_HOME
    from ruvifist_hil.control.guidance import path_from_mission

    return path_from_mission(items, DEFAULT_HOME)


def test_speed_cap_and_hold_time(tcm, pwm_map_16v):
    from pymavlink.dialects.v20 import common as mavlink

    from ruvifist_hil.mission.geo import DEFAULT_HOME
    from ruvifist_hil.mission.items import MissionItem, waypoint_from_local

    items = [
        waypoint_from_local(0, 0.0, 0.0, 2.0, DEFAULT_HOME, 0.2),
        MissionItem(1, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 0.3, -1),
        waypoint_from_local(2, 10.0, 0.0, 2.0, DEFAULT_HOME, 0.2),
        MissionItem(3, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_CMD_NAV_LOITER_TIME, 2.0, 0, 0.2,
                    math.nan, 200000, 0, 2.0),  # hold 2 s at 20 m north
    ]
    c = Controller(_mission_path(items), tcm, pwm_map_16v)
    c.step(0.0, state())
    _, d = c.step(0.01, state(n=2.0, u=0.5))  # 0.2 m/s over the 0.3 m/s cap: brake
    assert tau(d)[0] == pytest.approx(DEFAULT_PARAMS["speed_kp"] * (0.3 - 0.5), rel=1e-6)
    # at the loiter point at rest: reached only after its 2 s hold
    for i, t in enumerate((1.0, 2.0, 2.99)):
        _, d = c.step(t, state(n=20.0), current_seq=3 if i == 0 else None)
        assert d[D["reached_seq"]] == -1
    _, d = c.step(3.0, state(n=20.0))
    assert d[D["reached_seq"]] == 3 and c.complete


def test_holding_a_single_point_pulls_back_from_afar(tcm, pwm_map_16v):
    # a one-waypoint path (station keeping): started on the point, then pushed 3 m east
    c = Controller(path_from_points([[0, 0, 2]], radius_m=0.2), tcm, pwm_map_16v)
    c.step(0.0, state())
    assert c.complete
    _, d = c.step(0.01, state(e=3.0, yaw=-math.pi / 2))  # facing west, towards the point
    assert d[D["psi_d_rad"]] == pytest.approx(-math.pi / 2)
    assert d[D["to_go_m"]] == pytest.approx(3.0)
    assert tau(d)[0] > 0.0


def test_started_inside_the_first_radius_it_steers_along_the_first_leg(north):
    # A HIL vehicle starts a few cm off waypoint 0 (its home travels as float32 parameters): here
    # 0.17 m past it and 0.03 m right, inside its 0.2 m radius. Waypoint 0 is reached at once, and
    # the same step steers along the leg 0 -> 1, not back at waypoint 0 behind the vehicle.
    _, d = north.step(0.0, state(n=0.17, e=0.03))
    assert d[D["reached_seq"]] == 0 and d[D["current_seq"]] == 1
    assert d[D["gamma_p_rad"]] == pytest.approx(0.0)  # the leg 0 -> 1, northwards
    assert d[D["cross_track_m"]] == pytest.approx(0.03)
    e_psi = math.atan(-0.03 / DEFAULT_PARAMS["los_lookahead_m"])  # (3.22), at rest: beta = 0
    assert d[D["heading_error_rad"]] == pytest.approx(e_psi)
    assert tau(d)[5] == pytest.approx(DEFAULT_PARAMS["yaw_kp"] * e_psi)  # first step: P only


def test_sent_back_to_the_first_item_the_leg_starts_at_the_vehicle(north):
    north.step(0.0, state())
    north.step(0.01, state(n=10.0, e=3.0, yaw=math.pi / 2), current_seq=2)
    # MISSION_CURRENT 0 (a restart, or "set current item 0"): waypoint 0 has no previous
    # waypoint, so its leg runs from where the vehicle is
    _, d = north.step(0.02, state(n=10.0, e=3.0, yaw=math.pi / 2), current_seq=0)
    assert d[D["current_seq"]] == 0
    assert d[D["gamma_p_rad"]] == pytest.approx(math.atan2(-3.0, -10.0))
    assert d[D["cross_track_m"]] == pytest.approx(0.0, abs=1e-12)
    assert d[D["to_go_m"]] == pytest.approx(math.hypot(10.0, 3.0) + 10.0)  # to the corner, 1
