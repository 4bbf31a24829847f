"""``ruvifist-hil bench ...``: what a lab engineer types, and the errors they get."""
from __future__ import annotations

import json

import pytest

from ruvifist_hil.cli import main


def run(capsys, *argv):
    code = main(["bench", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_design_prints_chapter_6_and_8_numbers_as_json(capsys):
    code, out, _ = run(capsys, "design", "--json")
    assert code == 0
    data = json.loads(out)
    assert round(data["design"]["min_rope_length_mm"]) == 1437
    assert data["design"]["pawl_reaction_n"] == pytest.approx(526.42, abs=0.01)
    assert {c["equation"] for c in data["printed_results"] if not c["follows"]} == {"7.20", "7.21", "7.22"}


def test_design_text_marks_the_printed_values_that_are_off(capsys):
    code, out, _ = run(capsys, "design")
    assert code == 0
    assert "OFF (7.22)" in out and "ok  (8.6)" in out


def test_report_on_the_thesis_tables_writes_json_text_and_png(capsys, tmp_path):
    code, out, _ = run(capsys, "report", "--thesis", "--out", str(tmp_path), "--json")
    assert code == 0
    data = json.loads(out)
    assert [t["name"] for t in data["tests"]][:3] == ["test 1 (table 7.1)", "test 2 (table 7.2)", "test 3 (table 7.3)"]
    assert data["tests"][2]["modulus"]["modulus_ex_gpa"] == pytest.approx(13.32, abs=0.01)
    assert {p.name for p in tmp_path.iterdir()} == {"report.json", "report.txt", "opening_vs_torque.png"}


def test_report_on_a_missing_or_empty_session_explains_itself(capsys, tmp_path):
    code, _, err = run(capsys, "report", str(tmp_path / "nope"))
    assert code == 2 and err.startswith("ruvifist-hil bench report: ") and "does not exist" in err
    code, _, err = run(capsys, "report", str(tmp_path))
    assert code == 2 and err.startswith("ruvifist-hil bench report: ")
    assert "no samples.csv" in err and "bench log" in err


def test_log_with_socketcand_needs_the_server_address(capsys, tmp_path):
    code, _, err = run(capsys, "log", "--interface", "socketcand", "--channel", "can0", "--out", str(tmp_path))
    assert code == 2 and err.startswith("ruvifist-hil bench log: ") and "--host and --port" in err


def test_log_on_an_unknown_interface_names_it(capsys, tmp_path):
    code, _, err = run(capsys, "log", "--interface", "no_such_adapter", "--channel", "x", "--out", str(tmp_path))
    assert code == 2 and err.startswith("ruvifist-hil bench log: ") and "no_such_adapter" in err


def test_emulate_with_a_broken_script_names_the_problem(capsys, tmp_path, channel):
    script = tmp_path / "bad.yaml"
    script.write_text("tests:\n  - preload_kg: 5\n")
    code, _, err = run(capsys, "emulate", "--interface", "virtual", "--channel", channel, "--script", str(script))
    assert code == 2 and err.startswith("ruvifist-hil bench emulate: ") and "loads_kg" in err


def test_emulate_on_a_virtual_bus_plays_the_whole_script(capsys, tmp_path, channel):
    script = tmp_path / "short.yaml"
    script.write_text("hold_s: 0.3\nramp_s: 0.1\nrest_s: 0.4\ntests:\n  - {preload_kg: 5, loads_kg: [10]}\n")
    truth = tmp_path / "truth.json"
    code, _, err = run(capsys, "emulate", "--interface", "virtual", "--channel", channel, "--script", str(script),
                       "--speed", "0", "--truth", str(truth))
    assert code == 0
    data = json.loads(truth.read_text())
    # rest 0.4 + ramp 0.1 + hold 0.3 + ramp 0.1 + rest 0.4 = 1.3 s; 4 nodes x (100 Hz data + 10 Hz
    # heartbeat), and the STOPPED heartbeat of each node at the end
    assert data["frames_sent"] == pytest.approx(1.3 * 4 * 110 + 4, abs=4)


def test_report_on_a_damaged_can_log_reports_what_it_has_or_says_what_it_is_not(capsys, tmp_path, caplog):
    """A candump log whose last line a crash cut short: reported up to there, with a warning;
    a file that only claims to be BLF: one line, no traceback."""
    import time

    import can

    from ruvifist_hil.bench.emulator import BenchEmulator
    from ruvifist_hil.bench.script import load_script

    log = tmp_path / "session.log"
    with can.Bus(interface="virtual", channel=f"torn-{id(tmp_path)}", preserve_timestamps=True) as tx, \
            can.Bus(interface="virtual", channel=f"torn-{id(tmp_path)}") as rx:
        with can.Logger(str(log)) as writer:
            notifier = can.Notifier(rx, [writer])
            summary = BenchEmulator(tx, load_script("thesis_ch9"), speed=0).run()
            deadline = time.monotonic() + 30
            while True:  # until the notifier thread has written every frame sent
                writer.file.flush()
                if sum(1 for _ in open(log)) >= summary.frames_sent:
                    break
                assert time.monotonic() < deadline, "frames not logged"
                time.sleep(0.01)
            notifier.stop()
    text = log.read_text()
    log.write_text(text + "(17972649")  # the last line, torn by a crash
    code, out, _ = run(capsys, "report", str(log), "--no-plot", "--out", str(tmp_path / "r"))
    assert code == 0 and "test 1" in out
    assert "cut short after" in caplog.text
    fake = tmp_path / "fake.blf"
    fake.write_bytes(bytes(range(256)) * 4)  # not BLF inside
    code, _, err = run(capsys, "report", str(fake), "--no-plot", "--out", str(tmp_path / "r2"))
    assert code == 2 and "not a log python-can reads" in err and "Traceback" not in err
    assert err.startswith("ruvifist-hil bench report: ")


def test_no_bench_error_says_error_colon_like_no_other_command_does(capsys, tmp_path, channel):
    """Every bench error names the command (`ruvifist-hil bench CMD: ...`), as sim, control and
    run do; bad input exits 2."""
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "raw.log").write_text("(1.0) can0 181#00\n")
    cases = [
        (("design", "--rig", str(tmp_path / "no_rig.yaml")), "design"),
        (("report",), "report"),
        (("emulate", "--interface", "virtual", "--channel", channel, "--script", str(tmp_path / "none.yaml")),
         "emulate"),
        (("log", "--interface", "virtual", "--channel", channel, "--out", str(tmp_path / "s")), "log"),
        (("log", "--interface", "virtual", "--channel", channel, "--out", str(tmp_path / "t"), "--convert", "xlsx"),
         "log"),
    ]
    for argv, command in cases:
        code, _, err = run(capsys, *argv)
        assert code == 2, (argv, err)
        assert err.startswith(f"ruvifist-hil bench {command}: ") and "error:" not in err, (argv, err)


@pytest.mark.parametrize("bitrate", ["-5", "0", "5000000", "fast"])
def test_log_and_emulate_refuse_a_bitrate_no_can_bus_has(capsys, tmp_path, bitrate):
    """Operator trial 7: --bitrate -5 was taken (the virtual bus logged on, pcan got 123)."""
    for command in (["log", "--interface", "virtual", "--channel", "v", "--out", str(tmp_path / "s")],
                    ["emulate", "--interface", "virtual", "--channel", "v"]):
        with pytest.raises(SystemExit) as exit_:
            main(["bench", *command, "--bitrate", bitrate])
        assert exit_.value.code == 2
        assert "CAN bit rate in bit/s from 5000 to 1000000" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize("option", ["--duration", "--silence-timeout"])
@pytest.mark.parametrize("value", ["-1", "0", "nan"])
def test_log_refuses_a_time_that_is_not_positive(capsys, tmp_path, option, value):
    """Operator trial 7: --duration -1 stopped at once with exit 0; --silence-timeout 0 and -3
    ended the session with 'no CAN frame for 0.1 s'."""
    with pytest.raises(SystemExit) as exit_:
        main(["bench", "log", "--interface", "virtual", "--channel", "v", "--out", str(tmp_path / "s"),
              option, value])
    assert exit_.value.code == 2
    assert f"argument {option}: expected a time in s above 0, got '{value}'" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()


def test_emulate_refuses_a_negative_speed_before_it_plays(capsys):
    """Operator trial 7: --speed -2 printed 'playing ... at speed -2', then a traceback (exit 1)."""
    with pytest.raises(SystemExit) as exit_:
        main(["bench", "emulate", "--interface", "virtual", "--channel", "v", "--speed", "-2"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "argument --speed: expected simulated seconds per wall second >= 0" in err
    assert "Traceback" not in err


def _health(running=False, reason="socketcand server closed the connection", **node1):
    node = {"node_state": 5, "dropouts": {"data": {"dropouts": 0}, "heartbeat": {"dropouts": 0}}}
    return {"running": running, "reason": reason, "frames": 1072,
            "nodes": {"1": {**node, **node1}, "2": dict(node), "3": {**node, "node_state": 4}}}


def test_the_report_says_in_words_how_the_session_ended_and_which_node_dropped_out():
    """Operator trial 7: the emulator killed mid-test ended the log with exit 0 ('server closed
    the connection') and a dropout was only in events.jsonl: the report said neither."""
    from ruvifist_hil.bench import report
    from ruvifist_hil.bench.report import session_summary

    s = session_summary(_health())
    assert s["end"] == "socketcand server closed the connection"
    assert s["nodes"] == ["nodes 1, 2 had not reported STOPPED when the connection closed: the "
                          "nodes or their server stopped in the middle of the session"]
    drop = {"data": {"dropouts": 1, "missing_frames": 100, "list": [
                {"duration_s": 1.0, "ongoing": False}]},
            "heartbeat": {"dropouts": 2, "missing_frames": 12, "list": [
                {"duration_s": 1.0, "ongoing": False}, {"duration_s": 0.3, "ongoing": True}]}}
    s = session_summary(_health(reason="--duration reached", dropouts=drop, counter_gaps=3,
                                checksum_failures=1, lost=True))
    assert s["nodes"] == ["node 1 (held joint): data stopped 1 time, 1.00 s in all (100 frames "
                          "missing); heartbeat stopped 2 times, 1.30 s in all (12 frames missing, "
                          "still silent at the end); 3 counter gaps; 1 checksum failure; lost at the end"]
    killed = session_summary({**_health(running=True), "frames": None})  # health.json of a kill -9
    assert killed["end"].startswith("not closed")
    assert "Session: ended: not closed" in report.format_report({"source": "s", "tests": [], "session": killed})


def test_a_session_report_ends_with_its_summary(capsys, tmp_path):
    """The report of a session directory carries its health.json in words (text and JSON)."""

    from ruvifist_hil.bench import report
    from ruvifist_hil.bench.geometry import load_rig
    from ruvifist_hil.bench.results import from_printed
    from ruvifist_hil.bench.thesis_data import TESTS

    rig = load_rig(None)
    data = report.write_report([from_printed(TESTS[0], rig)], rig, tmp_path, "s", plot=False,
                               health=_health())
    text = (tmp_path / report.REPORT_TEXT).read_text()
    assert "Session: 1072 frames, ended: socketcand server closed the connection" in text
    assert "nodes 1, 2 had not reported STOPPED" in text
    assert json.loads((tmp_path / report.REPORT_JSON).read_text())["session"] == data["session"]


def test_a_sessions_figure_7_4_has_the_thesis_tests_beside_its_own(capsys, tmp_path):
    """Operator trial 7: 'cf. thesis fig. 7.4' with nothing of the thesis on it: now its tests
    7.1-7.3 are drawn beside the session's (torque Fd g bd of the printed Fd in kg)."""
    from ruvifist_hil.bench import report
    from ruvifist_hil.bench.geometry import load_rig
    from ruvifist_hil.bench.results import from_printed
    from ruvifist_hil.bench.thesis_data import TESTS

    rig = load_rig(None)
    ref = report.thesis_figure_7_4(rig)
    assert [label for label, _, _ in ref] == ["thesis test 1 (table 7.1)", "thesis test 2 (table 7.2)",
                                              "thesis test 3 (table 7.3)"]
    assert ref[0][1][-1] == pytest.approx(28.00 * 9.81 * 0.115, rel=1e-3) and ref[0][2][-1] == 10.083
    data = report.write_report([from_printed(TESTS[0], rig)], rig, tmp_path, "s", compare_thesis=True)
    assert data["figure_7_4_compared_with"][0] == "thesis test 1 (table 7.1)"
    assert (tmp_path / report.FIGURE_PNG).stat().st_size > 10_000
    # the thesis's own report is not compared with itself
    code, out, _ = run(capsys, "report", "--thesis", "--out", str(tmp_path / "t"), "--json")
    assert code == 0 and "figure_7_4_compared_with" not in json.loads(out)


def test_the_loggers_last_lines_name_a_dropout_in_words(virtual_pair, tmp_path, session_runner, capsys):
    """Operator trial 7: `bench log` ended with 'stopped: ...; N frames' while node 3 had gone
    silent for 0.9 s; the end of the run now says it (from the health.json the session wrote)."""
    from ruvifist_hil.bench.cli import _tell_session
    from ruvifist_hil.bench.script import parse_script

    tx, rx = virtual_pair
    script = parse_script({"hold_s": 0.5, "ramp_s": 0.1, "rest_s": 0.6,
                           "tests": [{"preload_kg": 5, "loads_kg": [10]}],
                           "faults": [{"at_s": 0.3, "node": 3, "kind": "dropout", "duration_s": 0.9}]})
    session_runner(tx, rx, script, tmp_path)
    capsys.readouterr()
    _tell_session(tmp_path)
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("  node 3 (Fd load cell): data stopped 1 time") and "frames missing" in line
