"""``ruvifist-hil run``: argument and mission-file errors are reported, not raised."""
from __future__ import annotations

import json

import pytest

from ruvifist_hil.cli import main


def test_bad_mission_file_names_the_item(tmp_path, capsys):
    plan = tmp_path / "bad.plan"
    plan.write_text(json.dumps({"fileType": "Plan", "mission": {"items": [
        {"type": "SimpleItem", "command": 16, "frame": 3,
         "params": [0, 0.2, 0, None, 43.768, 11.2531, -2.0]},
        {"type": "SimpleItem", "command": 31000, "frame": 3,
         "params": [0, 0, 0, 0, 43.768, 11.2531, -2.0]}]}}))
    assert main(["run", "--mission", str(plan), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "bad.plan: item 1: command 31000 is not supported" in err
    assert not (tmp_path / "o").exists()


def test_unknown_parameter_and_bad_current(tmp_path, capsys):
    mission = tmp_path / "m.waypoints"
    mission.write_text("QGC WPL 110\n0\t1\t3\t16\t0\t0.2\t0\t0\t43.768\t11.2531\t-2\t1\n")
    assert main(["run", "--mission", str(mission), "--out", str(tmp_path / "o"),
                 "--param", "yaw_kq=3"]) == 2
    assert "unknown controller parameter 'yaw_kq'" in capsys.readouterr().err
    # the vehicle's WP_SPEED is not silently dropped offline: said, with what does cap a run
    assert main(["run", "--mission", str(mission), "--out", str(tmp_path / "o"), "--param", "WP_SPEED=0.3"]) == 2
    err = capsys.readouterr().err
    assert "WP_SPEED is a parameter of the vehicle" in err and "DO_CHANGE_SPEED" in err
    with pytest.raises(SystemExit):
        main(["run", "--mission", str(mission), "--out", str(tmp_path / "o"), "--current", "1,2"])
    assert "expected N,E,D" in capsys.readouterr().err


def test_a_wpl_mission_with_a_parameter_runs(tmp_path, capsys):
    mission = tmp_path / "m.waypoints"
    mission.write_text("QGC WPL 110\n"
                       "0\t1\t3\t16\t0\t0.2\t0\t0\t43.768\t11.2531\t-2\t1\n"
                       "1\t0\t3\t16\t0\t0.2\t0\t0\t43.76803\t11.2531\t-2\t1\n")
    code = main(["run", "--mission", str(mission), "--out", str(tmp_path / "o"), "--no-plots",
                 "--param", "YAW_KP=60"])
    metrics = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert code == 0 and metrics["completed"] and metrics["params"]["yaw_kp"] == 60.0
    assert "completed in" in capsys.readouterr().out
