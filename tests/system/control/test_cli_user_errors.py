"""User errors at the command line get one line that says what is wrong, before any work is
done, and an exit code - never a traceback, never results lost after a run (found by an audit)."""
from __future__ import annotations

import pytest

from ruvifist_hil.cli import main

MISSION = "ruvifist_hil/mission/plans/straight.plan"


@pytest.fixture
def blocker(tmp_path):
    """A plain file where a directory would have to be created."""
    f = tmp_path / "afile"
    f.write_text("")
    return f


def _run(capsys, *argv):
    with pytest.raises(SystemExit) as exit_:  # argparse's own refusals
        main(list(argv))
    return exit_.value.code, capsys.readouterr().err


@pytest.mark.parametrize("argv, expected", [
    (["run", "--mission", MISSION, "--out", "{b}/run", "--no-plots"], "ruvifist-hil run: --out: cannot write to"),
    (["demo", "--open-loop", "--out", "{b}/x"], "ruvifist-hil demo: --out: cannot write to"),
    (["control", "--connect", "udpout:127.0.0.1:9", "--record", "{b}/rec"],
     "ruvifist-hil control: --record: cannot write to"),
    (["sim", "--gcs", "udpin:127.0.0.1:0", "--tlog", "{b}/x.tlog"], "ruvifist-hil sim: --tlog: cannot write to"),
    (["bench", "emulate", "--interface", "virtual", "--channel", "cli-errors", "--script", "thesis_ch9",
      "--speed", "0", "--truth", "{b}/truth.json"], "--truth: cannot write to"),
])
def test_an_output_under_a_file_is_refused_before_the_work(capsys, blocker, argv, expected):
    rc = main([a.format(b=blocker) for a in argv])
    err = capsys.readouterr().err
    assert rc == 2 and expected in err and "is a file, not a directory" in err, err
    assert "Traceback" not in err


@pytest.mark.parametrize("option, value, words", [
    ("--t-max", "-5", "a simulated time in s above 0"), ("--t-max", "nan", "a simulated time in s above 0"),
    ("--current", "nan,0,0", "three finite numbers"),
])
def test_numbers_that_cannot_be_meant_are_refused_by_name(capsys, tmp_path, option, value, words):
    code, err = _run(capsys, "run", "--mission", MISSION, "--out", str(tmp_path), option, value)
    assert code == 2 and f"argument {option}" in err and words in err, err


def test_a_wpl_coordinate_beyond_any_number_names_the_item(capsys, tmp_path):
    wpl = tmp_path / "huge.txt"
    wpl.write_text("QGC WPL 110\n0\t1\t3\t16\t0\t0.5\t0\t0\t1e305\t11.25\t-1\t1\n")
    rc = main(["run", "--mission", str(wpl), "--out", str(tmp_path / "o"), "--no-plots"])
    err = capsys.readouterr().err
    assert rc == 2 and "item 0" in err and "not usable coordinates" in err, err


def test_an_open_loop_demo_with_a_bad_vehicle_file_names_the_key(capsys, tmp_path):
    bad = tmp_path / "v.yaml"
    bad.write_text(__import__("sim.vehicle").vehicle.DEFAULT_VEHICLE.read_text().replace(
        "mass_kg:", "mass_kg: .nan #", 1))
    rc = main(["demo", "--open-loop", "--vehicle", str(bad), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and "mass_kg" in err and "Traceback" not in err, err


def test_an_os_error_inside_a_command_is_one_line(capsys, monkeypatch):
    import ruvifist_hil.commands.run as run

    def disk_full(args):
        raise OSError(28, "No space left on device", "out/run/run.csv")

    monkeypatch.setattr(run, "main", disk_full)
    rc = main(["run", "--mission", MISSION, "--out", "x"])
    assert rc == 1 and capsys.readouterr().err == "ruvifist-hil run: No space left on device: out/run/run.csv\n"


def test_sim_state_dir_and_tlog_that_cannot_be_are_refused_by_option(capsys, blocker, tmp_path):
    assert main(["sim", "--gcs", "udpin:127.0.0.1:0", "--state-dir", str(blocker / "state")]) == 2
    assert "--state-dir: cannot write to" in capsys.readouterr().err
    assert main(["sim", "--gcs", "udpin:127.0.0.1:0", "--tlog", str(tmp_path)]) == 2
    assert "--tlog: " in (err := capsys.readouterr().err) and "is a directory" in err


@pytest.mark.parametrize("text, words", [
    ("QGC WPL 110\n0\t1\t3\t16\t0\t0.5\t0\t0\tnan\t11.25\t-1\t1\n", "item 0"),  # a NaN waypoint
    ("QGC WPL 110\n0\t1\t3\t178\t0\t0.5\t0\t0\t0\t0\t0\t1\n", "no position item"),  # DO_CHANGE_SPEED only
])
def test_a_bad_mission_is_bad_input_for_the_demo_as_for_run(capsys, tmp_path, text, words):
    """Exit 2 in both (it was 1 in the demo), before any process is started."""
    wpl = tmp_path / "bad.txt"
    wpl.write_text(text)
    codes = []
    for cmd in ("demo", "run"):
        codes.append(main([cmd, "--mission", str(wpl), "--out", str(tmp_path / cmd)]))
        err = capsys.readouterr().err
        assert words in err and "Traceback" not in err, err
    assert codes == [2, 2]
    assert not (tmp_path / "demo" / "sim_state").exists()  # refused before the sim started
