"""What the sim says to the operator (STATUSTEXT, read by a pymavlink ground station on loop
links: the words are the point, not the socket): a sea floor moved above the vehicle, and a
controller connecting - what it asks for and what this sim does."""
import sim
from pymavlink.dialects.v20 import common as mavlink

from tests.support.mavlink import client, plant_at, recv, set_param


def test_a_sea_floor_moved_above_the_vehicle_is_said(make_sim, connect, tmp_path):
    handle = make_sim("loop", plant=plant_at(3.0), state_dir=tmp_path / "floor")
    gcs = connect(handle.endpoint())
    keel = 3.0 + sim.load_vehicle().hull.height_m / 2
    set_param(gcs, "SIM_BOTTOM_M", 10.0)  # below the vehicle: nothing to say
    set_param(gcs, "SIM_BOTTOM_M", 3.05)  # above its keel: it is pushed up 0.2 m at once
    said = []
    text = recv_text(gcs, "Sea floor", said)
    assert [t for t in said if t.startswith("Sea floor")] == [text]  # once, for the floor above it
    assert text == (f"Sea floor moved to 3.05 m: above the vehicle (its lowest point at {keel:.2f} m), "
                    "which is pushed up onto it")


def recv_text(gcs, prefix: str, said: list | None = None) -> str:
    """The next whole STATUSTEXT starting with ``prefix`` (its 50-character chunks joined by id);
    every whole text received on the way is appended to ``said``."""
    parts: dict[int, str] = {}
    said = [] if said is None else said

    def whole(m) -> bool:
        text = parts.pop(m.id, "") + m.text
        if len(m.text) == 50 and m.id:  # more chunks of this id follow
            parts[m.id] = text
            return False
        said.append(text)
        return text.startswith(prefix)

    recv(gcs, "STATUSTEXT", timeout=20, condition=whole)
    return said[-1]


def _connected_text(handle, gcs, flags: int) -> str:
    ctl = client(handle.endpoint(2), sysid=1, compid=191)
    try:
        ctl.mav.hil_actuator_controls_send(0, [0.0] * 16, 0, flags)
        return recv_text(gcs, "Controller ")
    finally:
        ctl.close()


def test_a_controller_s_lockstep_request_is_not_called_the_sim_s_mode(make_sim, connect, tmp_path):
    lock = mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
    real_time = make_sim("loop", state_dir=tmp_path / "rt")
    text = _connected_text(real_time, connect(real_time.endpoint()), lock)
    assert text.startswith("Controller 1/191 connected (it asks for lockstep; the sim runs in real "
                           "time (started without --lockstep); first time_usec 0)"), text
    stepped = make_sim("loop", state_dir=tmp_path / "ls", lockstep=True)
    text = _connected_text(stepped, connect(stepped.endpoint()), lock)
    assert text.startswith("Controller 1/191 connected (it asks for lockstep; the sim steps in lockstep;"), text
