"""MAVLink 2 signing policy (writes need the key, reads stay open) and MANUAL_CONTROL.

The sims run on loop links (the policy is the point, not the socket): pymavlink's own signing
on the ground-station side, the sim's link codec on the other."""
import hashlib

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mavlink.heartbeat import CustomMode
from ruvifist_hil.mavlink.manual import tau_from_axes
from ruvifist_hil.mavlink.signing import SigningKeyError, load_key

from tests.support.mavlink import after, command, recv

KEY = hashlib.sha256(b"ruvifist lab key").digest()


@pytest.fixture
def signed_sim(make_sim, tmp_path):
    key_file = tmp_path / "key.hex"
    key_file.write_text(KEY.hex() + "\n")
    return make_sim("loop", signing_key=load_key(key_file))


@pytest.fixture
def sim(make_sim):
    return make_sim("loop")


def test_key_file_formats(tmp_path):
    raw = tmp_path / "raw"
    raw.write_bytes(KEY)
    phrase = tmp_path / "phrase"
    phrase.write_text("ruvifist lab key\n")
    assert load_key(raw) == KEY and load_key(phrase) == KEY
    (tmp_path / "empty").write_text("")
    with pytest.raises(SigningKeyError):
        load_key(tmp_path / "empty")
    with pytest.raises(SigningKeyError):
        load_key(tmp_path / "missing")


def test_unsigned_ground_station_can_read_but_not_write(signed_sim, connect):
    c = connect(signed_sim.endpoint(0))  # the hello is a parameter read: reads stay open
    ack = command(c, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink.MAV_RESULT_DENIED
    after(c, ack, "STATUSTEXT", lambda m: "unsigned" in m.text)
    c.mav.param_set_send(1, 1, b"WP_SPEED", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)
    assert recv(c, "PARAM_VALUE", condition=lambda m: m.param_id == "WP_SPEED").param_value == 0.0
    c.mav.mission_count_send(1, 1, 3, 0)
    assert recv(c, "MISSION_ACK").type == mavlink.MAV_MISSION_DENIED
    c.mav.mission_request_list_send(1, 1, 0)
    assert recv(c, "MISSION_COUNT").count == 0  # download is a read
    armed, speed = signed_sim.call(lambda: (signed_sim.server.autopilot.state.armed,
                                            signed_sim.server.autopilot.params["WP_SPEED"]))
    assert not armed and speed == 0.0


def test_wrong_key_is_treated_as_unsigned(signed_sim, connect):
    c = connect(signed_sim.endpoint(0))
    # its own parser cannot verify the vehicle's signatures either: let them through to see the ACK
    c.setup_signing(hashlib.sha256(b"not the key").digest(), sign_outgoing=True,
                    allow_unsigned_callback=lambda mav, msg_id: True)
    assert command(c, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_DENIED


def test_signed_ground_station_writes_and_vehicle_signs_its_messages(signed_sim, connect):
    c = connect(signed_sim.endpoint(0), hello=False)
    c.setup_signing(KEY, sign_outgoing=True)
    c.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    assert command(c, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
    c.mav.param_set_send(1, 1, b"WP_SPEED", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)
    m = recv(c, "PARAM_VALUE", condition=lambda m: m.param_id == "WP_SPEED")
    assert m.param_value == pytest.approx(1.0)
    assert m._signed  # verified with the key by the client's parser
    assert signed_sim.call(lambda: signed_sim.server.autopilot.state.armed)


def test_joystick_drives_surge_yaw_heave_in_manual_and_times_out_to_neutral(sim, connect):
    c = connect(sim.endpoint(0))
    assert command(c, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
    flag = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert command(c, mavlink.MAV_CMD_DO_SET_MODE, flag, CustomMode.MANUAL).result == mavlink.MAV_RESULT_ACCEPTED
    for _ in range(200):
        c.mav.manual_control_send(1, 800, 0, 1000, 0, 0)  # forward, full up
        s = recv(c, "SERVO_OUTPUT_RAW")
        pwm = [getattr(s, f"servo{i}_raw") for i in range(1, 9)]
        if pwm[0] != 1500:
            break
    assert pwm[0] > 1500 and pwm[1] > 1500 and pwm[2] < 1500 and pwm[3] < 1500  # 3, 4 face aft
    assert all(p < 1500 for p in pwm[4:])  # vertical thrusters push down when positive: up is reverse
    # the joystick goes quiet: neutral after the timeout
    recv(c, "SERVO_OUTPUT_RAW", timeout=10, condition=lambda m: m.servo1_raw == 1500 and m.servo5_raw == 1500)


def test_axes_follow_ardusub_convention():
    assert tau_from_axes(0, 500, 0) == pytest.approx(np.zeros(6))
    t = tau_from_axes(1000, 0, -1000)
    assert t[0] > 0 and t[2] > 0 and t[5] < 0  # surge forward, heave down (NED), yaw left
    assert tau_from_axes(5000, 5000, 5000) == pytest.approx(tau_from_axes(1000, 1000, 1000))


def test_signing_timestamps_follow_the_wall_clock_not_the_frame_count():
    from ruvifist_hil.mavlink.link import Link
    from ruvifist_hil.mavlink.signing import configure, signing_timestamp

    class Sink:
        def write(self, data, peer=None):
            pass

    link = Link(Sink(), 0, configure_codec=configure(KEY))
    link._sender.signing.timestamp = 0  # as if the process had been running for long
    link.pack(mavlink.MAVLink_heartbeat_message(12, 0, 0, 0, 0, 3))
    assert abs(link._sender.signing.timestamp - signing_timestamp()) < 100_000  # within 1 s


def test_the_joystick_maps_with_the_vehicles_own_t200_table(tmp_path):
    """A vehicle YAML with its own thruster table (here twice as strong): MANUAL_CONTROL's PWM
    is computed from that table, as the plant turns PWM into thrust with it."""
    import csv

    import numpy as np

    import sim
    from ruvifist_hil.mavlink.manual import ManualControlService
    from sim.vehicle import DATA_DIR

    rows = list(csv.DictReader((DATA_DIR / "t200_performance.csv").open()))
    for r in rows:
        r["thrust_kgf"] = str(2 * float(r["thrust_kgf"]))
    strong = tmp_path / "strong.csv"
    with strong.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    vehicle = sim.load_vehicle().with_changes(t200=sim.vehicle.T200Table.from_csv(strong))
    manual = ManualControlService(vehicle.tcm, 16.0, vehicle.t200)
    manual.handle(type("M", (), {"x": 800, "z": 500, "r": 0})(), None, 0.0)
    pwm = manual.pwm(0.0)
    plant = sim.Plant(vehicle, x0=np.r_[0, 0, 20.0, 1, 0, 0, 0, np.zeros(6)])
    plant.set_pwm(pwm)
    plant.step(200)  # past the dead time and the lag
    assert vehicle.tcm[0] @ plant.thrust_n == pytest.approx(800 / 1000 * 30.0, rel=0.02)  # the demanded surge
