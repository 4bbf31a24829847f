"""SIGTERM and SIGHUP do what Ctrl-C does, in every command: children stopped, outputs written,
exit status 128 + N, no process of the command left behind."""
from __future__ import annotations

import json
import re
import signal

import pytest
from pymavlink import mavutil

from ruvifist_hil.mission.geo import DEFAULT_HOME
from ruvifist_hil.mission.files import save_mission
from ruvifist_hil.mission.items import waypoint_from_local

SIGNALS = [signal.SIGINT, signal.SIGTERM, signal.SIGHUP]


def short_mission(path, north_m: float = 6.0):
    items = [waypoint_from_local(0, 0.0, 0.0, 1.0, DEFAULT_HOME, 0.3),
             waypoint_from_local(1, north_m, 0.0, 1.0, DEFAULT_HOME, 0.3)]
    save_mission(items, path, DEFAULT_HOME)
    return path


def tlog_messages(path) -> list:
    log = mavutil.mavlink_connection(str(path), dialect="common")
    out = []
    while (m := log.recv_match()) is not None:
        out.append(m)
    return out


@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: s.name)
def test_sim_stops_cleanly_and_closes_its_tlog(runner, tmp_path, sig):
    p = runner.start("sim", "--gcs", "udpin:127.0.0.1:0", "--controller", "udpin:127.0.0.1:0",
                     "--state-dir", tmp_path / "state", "--tlog", tmp_path / "sim.tlog")
    p.wait_for('"ready"')
    p.signal(sig)
    assert p.wait() == 128 + sig, p.stderr
    assert runner.leftovers() == []
    assert "Traceback" not in p.stderr
    assert (tmp_path / "sim.tlog").exists()


@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: s.name)
def test_controller_waiting_for_a_vehicle_stops_on_a_signal(runner, tmp_path, sig):
    p = runner.start("control", "--connect", "udpout:127.0.0.1:9", "--record", tmp_path / "rec")
    p.wait_for("waiting for a HEARTBEAT")
    p.signal(sig)
    assert p.wait() == 128 + sig, p.stderr
    assert runner.leftovers() == []
    assert "Traceback" not in p.stderr
    assert "nothing recorded" in p.stderr
    assert not (tmp_path / "rec" / "record.f64").exists()  # no stream file left behind


@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: s.name)
def test_demo_stops_its_sim_and_controller_and_keeps_what_was_flown(runner, tmp_path, sig):
    mission = short_mission(tmp_path / "m.plan", north_m=40.0)  # ~2 min in real time: cut short
    out = tmp_path / "out"
    p = runner.start("demo", "--realtime", "--mission", mission, "--out", out)
    while sum("waypoint " in line for line in p.out) < 3:  # flown for a few s (a line every 2 s)
        p.lines.get(timeout=60)  # the next line of output
    assert len(runner.leftovers(settle_s=0)) >= 3  # the demo, its sim and its controller
    p.signal(sig)
    assert p.wait() == 128 + sig, p.stderr
    assert runner.leftovers() == []
    assert "interrupted" in p.stderr and "Traceback" not in p.stderr
    assert (out / "run.csv").exists() and (out / "metrics.json").exists()  # the controller's record
    metrics = json.loads((out / "metrics.json").read_text())  # completed by the demo itself
    assert metrics["stop_reason"].startswith("interrupted after") and metrics["mode"] == "realtime"
    assert metrics["completed"] is False and metrics["hil_wall_s"] > 0
    messages = tlog_messages(out / "demo.tlog")
    assert {"HEARTBEAT", "LOCAL_POSITION_NED"} <= {m.get_type() for m in messages}
    # the demo is a ground station: HEARTBEAT every second, also while it only listens
    beats = [m._timestamp for m in messages if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 255]
    assert len(beats) >= 4 and max(b - a for a, b in zip(beats, beats[1:])) < 1.5, beats


def test_a_killed_demo_takes_its_children_with_it(runner, tmp_path):
    """SIGKILL cannot be handled: the kernel tells the children (PR_SET_PDEATHSIG)."""
    p = runner.start("demo", "--realtime", "--mission", short_mission(tmp_path / "m.plan", 40.0),
                     "--out", tmp_path / "out")
    p.wait_for("waypoint ")
    p.signal(signal.SIGKILL)
    assert p.wait() == -signal.SIGKILL
    assert runner.leftovers() == []


def far_mission(path):
    """The first waypoint 950 m from home: ~1.5 h at cruise speed, so the default budget is
    capped (a 55 km mission once wrote 2 GB in 18 minutes; now MIS_MAX_DIST_M refuses it)."""
    items = [waypoint_from_local(0, 950.0, 0.0, 1.0, DEFAULT_HOME, 0.3),
             waypoint_from_local(1, 960.0, 0.0, 1.0, DEFAULT_HOME, 0.3)]
    save_mission(items, path, DEFAULT_HOME)
    return path


def test_the_demo_stops_at_its_budget_with_the_waypoint_and_the_distance_left(runner, tmp_path):
    out = tmp_path / "out"
    p = runner.start("demo", "--mission", far_mission(tmp_path / "far.plan"), "--out", out, "--t-max", "15")
    assert p.wait(300) == 1, p.stderr
    assert "NOT completed: mission not completed within --t-max 15 s: flying to waypoint 1 of 2" in p.stdout
    assert re.search(r"9[0-4]\d\.\d m left", p.stdout)
    assert runner.leftovers() == []
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["completed"] is False and metrics["t_max_s"] == 15 and " m left" in metrics["stop_reason"]


def test_the_demo_warns_at_the_start_when_the_default_budget_is_capped(runner, tmp_path):
    p = runner.start("demo", "--mission", far_mission(tmp_path / "far.plan"), "--out", tmp_path / "out")
    line = p.wait_for("warning: the mission needs about")
    assert "950.0 m to the first waypoint" in line and "stops after 3600 s" in line
    p.signal(signal.SIGTERM)
    assert p.wait() == 128 + signal.SIGTERM
    assert runner.leftovers() == []


@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: s.name)
def test_run_writes_what_was_flown_when_stopped(runner, tmp_path, sig):
    out = tmp_path / "out"
    p = runner.start("run", "--mission", far_mission(tmp_path / "far.plan"), "--out", out,
                     "--t-max", "100000", "--no-plots")  # a day of simulated time: minutes of wall
    p.wait_for("flying")
    p.signal(sig)
    assert p.wait() == 128 + sig, p.stderr
    assert runner.leftovers() == []
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["stop_reason"].startswith("interrupted after") and metrics["completed"] is False
    rows = (out / "run.csv").read_text().splitlines()
    assert len(rows) - 1 == metrics["steps"] >= 1000
