"""The four thesis trajectories closed-loop with the real plant, through ``ruvifist-hil run``.

Each mission runs once per module; the tests assert on the numbers in its ``metrics.json``.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from ruvifist_hil.cli import main

MISSIONS = Path(__file__).resolve().parents[3] / "ruvifist_hil" / "mission" / "plans"
#: Depth band held around the mission depth (docs/control.md), m.
DEPTH_BAND_M = 0.05
#: Thesis §4.2: about 0.25 m at the L-shape's corner.
L_SHAPE_MAX_CROSS_TRACK_M = 0.25
CASES = {
    "straight": ["--no-plots"],
    "l_shape": [],  # with plots
    "curve": ["--no-plots"],
    "s_path": ["--no-plots"],
    "s_path_current": ["--no-plots", "--current", "0,0.2,0"],
    "l_shape_pinv": ["--no-plots", "--allocation", "pinv"],
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = {}
    for case, extra in CASES.items():
        mission = MISSIONS / f"{case.replace('_current', '').replace('_pinv', '')}.plan"
        folder = tmp_path_factory.mktemp(case)
        code = main(["run", "--mission", str(mission), "--out", str(folder), *extra])
        metrics = json.loads((folder / "metrics.json").read_text())
        out[case] = {"code": code, "metrics": metrics, "dir": folder}
    return out


@pytest.mark.parametrize("case", ["straight", "l_shape", "curve", "s_path"])
def test_thesis_missions_complete_with_thesis_gains(runs, case):
    run = runs[case]
    m = run["metrics"]
    assert run["code"] == 0 and m["completed"] is True
    assert m["params"]["surge_kp"] == 35.0 and m["params"]["yaw_kd"] == 35.0
    assert 10.0 < m["duration_s"] < 90.0
    assert m["max_depth_error_m"] <= DEPTH_BAND_M
    assert m["max_roll_deg"] < 1.0 and m["max_pitch_deg"] < 1.0
    assert m["final_position_error_m"] <= 0.2 + 0.02
    assert 1.0 < m["energy_wh"] < 20.0
    assert [w["seq"] for w in m["waypoints_reached"]] == list(range(m["waypoints"]))
    assert m["wall_s"] > 0 and m["steps"] == round(m["duration_s"] / 0.01)


def test_l_shape_corner_within_the_thesis_error(runs):
    m = runs["l_shape"]["metrics"]
    assert m["max_cross_track_m"] <= L_SHAPE_MAX_CROSS_TRACK_M
    assert m["rms_cross_track_m"] < 0.15


@pytest.mark.parametrize("case, limit", [("straight", 0.2), ("curve", 0.3), ("s_path", 0.3)])
def test_cross_track_of_the_other_missions(runs, case, limit):
    assert runs[case]["metrics"]["max_cross_track_m"] <= limit


def test_s_path_completes_in_a_cross_current(runs):
    m = runs["s_path_current"]["metrics"]
    assert m["completed"] is True and runs["s_path_current"]["code"] == 0
    assert m["current_ned_mps"] == [0.0, 0.2, 0.0]
    assert m["max_depth_error_m"] <= DEPTH_BAND_M
    assert m["duration_s"] > runs["s_path"]["metrics"]["duration_s"]  # the current costs time


def test_pinv_allocation_also_flies_the_l_shape(runs):
    # the two differ only where thrusters saturate (docs/control.md compares them)
    bounded, pinv = runs["l_shape"]["metrics"], runs["l_shape_pinv"]["metrics"]
    assert pinv["allocation"] == "pinv" and bounded["allocation"] == "bounded"
    assert pinv["completed"] is True
    assert pinv["max_cross_track_m"] <= L_SHAPE_MAX_CROSS_TRACK_M


def test_outputs_of_a_run(runs):
    folder = runs["l_shape"]["dir"]
    for name in ("xy.png", "xy_time.png", "forces.png", "motors.png", "errors.png"):
        assert (folder / name).stat().st_size > 10_000
    with open(folder / "run.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    m = runs["l_shape"]["metrics"]
    assert len(rows) == m["steps"]
    for column in ("t_s", "x_m", "y_m", "z_m", "ref_n_m", "cross_track_m", "along_track_m",
                   "tau_x_n", "tau_n_nm", "thrust8_n", "pwm1_us", "current1_a"):
        assert column in rows[0]
    assert max(abs(float(r["cross_track_m"])) for r in rows) == pytest.approx(
        m["max_cross_track_m"], abs=1e-5)
    assert all(1100.0 <= float(r[f"pwm{i}_us"]) <= 1900.0 for r in rows[::50] for i in range(1, 9))


def test_metrics_of_a_record_match_the_run():
    # the controller process builds its metrics from its own record with metrics_of
    from ruvifist_hil.mission.geo import DEFAULT_HOME
    from ruvifist_hil.mission.files import load_mission
    from ruvifist_hil.offline import metrics_of, run_offline

    result = run_offline(load_mission(MISSIONS / "straight.plan"), DEFAULT_HOME)
    m = result.metrics
    again = metrics_of(result.record, result.current_a, result.path, dt=0.01,
                       completed=m["completed"], voltage_v=m["voltage_v"],
                       reached=[(w["seq"], w["t_s"]) for w in m["waypoints_reached"]],
                       params=m["params"], wall_s=m["wall_s"])
    run_only = {"stop_reason": "all 2 waypoints reached", "t_max_s": m["t_max_s"]}  # how the run ended
    assert again == {k: v for k, v in m.items() if k not in run_only} and m.items() >= run_only.items()
    assert result.x.shape == (m["steps"], 13) and result.thrust_n.shape == (m["steps"], 8)
    assert np.array_equal(result.column("cross_track_m"), result.record[:, 1 + 13 + 5])


def test_a_start_beside_the_first_waypoint_does_not_kick_the_yaw():
    # The HIL vehicle's home arrives as float32 parameters, so it starts up to ~0.2 m off
    # waypoint 0 (inside its radius). The first steps must steer along the first leg: no yaw
    # moment beyond what the S-path's bends need later.
    import sim

    from ruvifist_hil.mission.geo import DEFAULT_HOME
    from ruvifist_hil.mission.files import load_mission
    from ruvifist_hil.offline import run_offline

    x0 = sim.rest_state()
    x0[:3] = 0.173, 0.032, 2.0  # 0.18 m ahead of and right of waypoint 0 (radius 0.2 m)
    result = run_offline(load_mission(MISSIONS / "s_path.plan"), DEFAULT_HOME, x0=x0)
    assert result.metrics["completed"] is True
    tau_n = np.abs(result.column("tau_n_nm"))
    first = result.t < 1.0
    assert tau_n[first].max() <= tau_n[~first].max()
    assert tau_n[first].max() < 0.25 * result.metrics["params"]["yaw_max_nm"]


def test_from_the_surface_the_steady_depth_error_leaves_out_the_dive():
    # the HIL sim starts the vehicle afloat: max_depth_error_m is the dive itself, the
    # steady figures are what the depth loop holds once there
    import sim

    from ruvifist_hil.mission.geo import DEFAULT_HOME
    from ruvifist_hil.mission.files import load_mission
    from ruvifist_hil.offline import run_offline

    m = run_offline(load_mission(MISSIONS / "s_path.plan"), DEFAULT_HOME,
                    x0=sim.floating_state(sim.load_vehicle())).metrics
    assert m["completed"] is True
    draft = sim.surface.floating_draft(sim.load_vehicle())
    assert m["max_depth_error_m"] == pytest.approx(2.0 - draft, abs=1e-6)  # at the first step
    assert 0.0 < m["depth_reached_s"] < m["duration_s"]
    assert m["max_depth_error_steady_m"] <= DEPTH_BAND_M
    assert m["rms_depth_error_steady_m"] <= m["max_depth_error_steady_m"]
