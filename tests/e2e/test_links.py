"""Links as an operator meets them: a busy port is refused at start, a wait is said in words,
a ground station that only listens keeps its telemetry."""
from __future__ import annotations

import json
import socket
import time

import pytest
from pymavlink import mavutil


def sim_args(tmp_path, *links: str) -> list[str]:
    return ["sim", *links, "--state-dir", str(tmp_path / "state")]


def ready_ports(proc) -> dict[str, int]:
    links = json.loads(proc.wait_for('"ready"'))["links"]
    return {l["role"]: l["address"][1] for l in links if l["address"]}


@pytest.mark.parametrize("kind", ["udpin", "tcpin"])
def test_a_second_sim_on_the_same_port_is_refused(runner, tmp_path, kind):
    first = runner.start(*sim_args(tmp_path / "a", "--gcs", f"{kind}:127.0.0.1:0"))
    port = ready_ports(first)["gcs"]
    second = runner.start(*sim_args(tmp_path / "b", "--gcs", f"{kind}:127.0.0.1:{port}"))
    assert second.wait() == 1
    assert f"{kind}:127.0.0.1:{port}" in second.stderr and "Address already in use" in second.stderr
    assert "another program" in second.stderr and '"ready"' not in second.stdout
    assert first.popen.poll() is None  # the first one is untouched


def test_a_port_mavproxy_holds_is_refused_for_the_controller_too(runner):
    holder = mavutil.mavlink_connection("udpin:127.0.0.1:0")  # pymavlink binds with SO_REUSEADDR
    try:
        port = holder.port.getsockname()[1]
        p = runner.start("control", "--connect", f"udpin:127.0.0.1:{port}")
        assert p.wait() == 1
        assert "Address already in use" in p.stderr and "another program" in p.stderr
    finally:
        holder.close()


def test_the_sim_says_what_it_waits_for_when_no_tcp_server_accepts(runner, tmp_path):
    closed = socket.socket()
    closed.bind(("127.0.0.1", 0))
    port = closed.getsockname()[1]
    closed.close()  # nobody listens there
    p = runner.start(*sim_args(tmp_path, "--gcs", f"tcp:127.0.0.1:{port}"))
    p.wait_for('"ready"')
    line = p.wait_for("no TCP server accepts", timeout_s=60)
    assert f"tcp:127.0.0.1:{port}" in line and f"tcpin:127.0.0.1:{port}" in line  # what to start


def test_the_controller_says_which_vehicle_it_waits_for(runner):
    p = runner.start("control", "--connect", "udpout:127.0.0.1:14999")
    line = p.wait_for("waiting for a HEARTBEAT", timeout_s=60)
    assert "udpout:127.0.0.1:14999" in line and "ruvifist-hil sim --controller udpin:127.0.0.1:14999" in line


def test_a_listener_that_sent_one_heartbeat_keeps_its_telemetry_past_the_peer_timeout(runner, tmp_path):
    """A pymavlink script that says hello once and then only listens (the realtime demo's old
    hang). The sim's peer timeout is 1 s here; the listener must still get telemetry 5 s later,
    and a second silent peer is dropped with a line on the console."""
    p = runner.start(*sim_args(tmp_path, "--gcs", "udpin:127.0.0.1:0"), "--udp-peer-timeout", "1")
    port = ready_ports(p)["gcs"]
    listener = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, dialect="common")
    other = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=254, dialect="common")
    try:
        other.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        listener.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        first = listener.recv_match(type="SYS_STATUS", blocking=True, timeout=30)
        assert first is not None
        p.wait_for("silent for", timeout_s=60)  # one of the two was dropped, and said so
        start = time.monotonic()
        while time.monotonic() - start < 5.0:  # five peer timeouts of silence later...
            m = listener.recv_match(type="SYS_STATUS", blocking=True, timeout=5)
            assert m is not None, "the only listener left stopped receiving telemetry"
    finally:
        listener.close()
        other.close()


def test_a_controller_that_cannot_open_its_link_leaves_no_record_behind(runner, tmp_path):
    p = runner.start("control", "--connect", "tcpin:192.0.2.1:5760", "--record", tmp_path / "rec")  # not ours
    assert p.wait() == 1 and "cannot open" in p.stderr
    assert not (tmp_path / "rec" / "record.f64").exists()


def test_the_sim_flies_the_vehicle_yaml_it_is_given(runner, tmp_path):
    """--vehicle: a lab's own YAML, here with a sea floor 3 m down; a wrong one is named."""
    import yaml

    from sim.vehicle import DEFAULT_VEHICLE

    tree = yaml.safe_load(DEFAULT_VEHICLE.read_text())
    tree["water"]["bottom_depth_m"] = 3.0
    tree["thrusters"]["performance_table"] = str(DEFAULT_VEHICLE.parent / "data" / "t200_performance.csv")
    good = tmp_path / "shallow.yaml"
    good.write_text(yaml.safe_dump(tree))
    p = runner.start(*sim_args(tmp_path, "--gcs", "udpin:127.0.0.1:0"), "--vehicle", good)
    port = ready_ports(p)["gcs"]
    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, dialect="common")
    try:
        gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        m = gcs.recv_match(type="DISTANCE_SENSOR", blocking=True, timeout=30)
    finally:
        gcs.close()
    assert m is not None and 280 <= m.current_distance <= 300  # afloat: 3 m - draft - half the hull
    tree["hull"]["height_m"] = 0.5
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(tree))
    q = runner.start(*sim_args(tmp_path / "b", "--gcs", "udpin:127.0.0.1:0"), "--vehicle", bad)
    assert q.wait() == 2 and "'rigid_body.buoyancy_n'" in q.stderr and "hull" in q.stderr


def test_a_second_sim_on_the_same_state_dir_is_refused_and_the_lock_dies_with_its_holder(runner, tmp_path):
    """udpout links bind no fixed port, so nothing else stops two sims from sharing one
    --state-dir (and overwriting each other's mission.json, params.json, fence.json)."""
    import signal

    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # where both would send telemetry
    listener.bind(("127.0.0.1", 0))
    gcs = f"udpout:127.0.0.1:{listener.getsockname()[1]}"
    try:
        first = runner.start(*sim_args(tmp_path, "--gcs", gcs))
        first.wait_for('"ready"')
        second = runner.start(*sim_args(tmp_path, "--gcs", gcs))
        assert second.wait() == 1 and '"ready"' not in second.stdout
        state = str(tmp_path / "state")
        assert state in second.stderr and f"pid {first.popen.pid}" in second.stderr, second.stderr
        assert "--state-dir" in second.stderr and first.popen.poll() is None  # the first one is untouched
        first.signal(signal.SIGKILL)  # even a crashed sim leaves no stale lock behind
        first.wait()
        third = runner.start(*sim_args(tmp_path, "--gcs", gcs))
        third.wait_for('"ready"')
    finally:
        listener.close()
