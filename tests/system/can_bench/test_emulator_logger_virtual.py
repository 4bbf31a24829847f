"""Emulator -> logger on python-can's virtual bus: the session, its files and its health."""
from __future__ import annotations

import csv
import json
import math

import can
import pytest

from firmware_protocol import decode, encode
from ruvifist_hil.bench import report as bench_report
from ruvifist_hil.bench.geometry import load_rig
from ruvifist_hil.bench.logger import (
    EVENTS_FILE, HEALTH_FILE, RAW_LOG, BenchLogger, LoggerError, SessionRecorder,
)
from ruvifist_hil.bench.script import ScriptError, load_script, parse_script
from ruvifist_hil.bench import sessions
from ruvifist_hil.bench.sessions import SAMPLES_FILE
from ruvifist_hil.bench.thesis_data import TESTS


RIG = load_rig()


@pytest.fixture(scope="module")
def thesis_session(tmp_path_factory, session_runner):
    """One emulated run of the chapter 7 script, logged (shared by the tests below)."""
    out = tmp_path_factory.mktemp("ch7")
    channel = f"module-ch7-{id(out)}"
    with can.Bus(interface="virtual", channel=channel, preserve_timestamps=True) as tx, \
            can.Bus(interface="virtual", channel=channel) as rx:
        summary, result = session_runner(tx, rx, load_script("thesis_ch7"), out)
    return out, summary, result


def test_scripted_chapter_7_session_reproduces_tables_7_1_to_7_4(thesis_session):
    out, _, result = thesis_session
    assert result.ok, result.reason
    tests = sessions.tests_from_session(out)
    assert len(tests) == 3
    report = bench_report.write_report(tests, RIG, out, "emulated ch. 7")
    for got, printed in zip(report["tests"], TESTS[:3]):
        fd = [r["fd_kg"] for r in got["rows"]]
        assert fd == pytest.approx([row[0] for row in printed.rows], abs=0.02)
        assert [r["fc_kg"] for r in got["rows"]] == pytest.approx([f * 115 / 45 for f in fd])
        # shape and magnitude of the openings: within 1.7 deg of the thesis at every step
        assert [r["opening_deg"] for r in got["rows"]] == pytest.approx([row[2] for row in printed.rows], abs=1.7)
        openings = [r["opening_deg"] for r in got["rows"]]
        # opens monotonically with load (to within the encoder noise)
        assert all(b > a - 0.01 for a, b in zip(openings, openings[1:]))
        assert got["preload"]["before_kg"] == pytest.approx(printed.preload_before_kg, abs=0.05)
        # table 7.4: micro-sliding loses preload; after the test within 0.5 kg of the thesis
        assert got["preload"]["after_kg"] == pytest.approx(printed.preload_after_kg, abs=0.5)
        assert 9 < got["modulus"]["modulus_ex_gpa"] < 15         # thesis: 13.38 GPa (test 3)
    assert (out / bench_report.FIGURE_PNG).stat().st_size > 0



def test_the_cli_report_plots_each_test_against_time_next_to_figure_7_4(thesis_session, tmp_path, capsys):
    """`bench report SESSION`: one PNG per test (load, opening, tension against time)."""
    from ruvifist_hil.cli import main

    out_dir, _, _ = thesis_session
    assert main(["bench", "report", str(out_dir), "--out", str(tmp_path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    names = ["opening_vs_torque.png", "test_1_vs_time.png", "test_2_vs_time.png", "test_3_vs_time.png"]
    assert data["figures"] == names
    for name in names:
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_each_row_says_which_part_of_its_plateau_was_averaged(thesis_session):
    """The tables average the end of a rest (after any re-tensioning: the preload is applied at
    rest) and a loaded step without its edges; report.json and the time plots show that window,
    and the rest's opening is the one after the preload, not the plateau's mean."""
    out, _, _ = thesis_session
    samples = sessions.read_samples(out / SAMPLES_FILE)
    angle = samples[(sessions.FREE_JOINT_NODE, "joint_angle")]
    report = bench_report.build_report(sessions.tests_from_session(out), RIG, "emulated ch. 7")
    for test in report["tests"]:
        rest, *loaded = test["rows"]
        a, b = rest["mean_window_s"]
        assert rest["start_s"] <= a < b == rest["end_s"] and b - a == pytest.approx(0.3, abs=1e-6)  # (epoch seconds)
        assert math.radians(rest["opening_deg"]) == pytest.approx(angle.mean_between(a, b))
        for row in loaded:
            a, b = row["mean_window_s"]
            trim = 0.1 * (row["end_s"] - row["start_s"])
            assert (a, b) == pytest.approx((row["start_s"] + trim, row["end_s"] - trim))


def test_every_sent_frame_is_in_the_raw_log_and_decoded_samples(thesis_session):
    out, summary, result = thesis_session
    assert result.frames == summary.frames_sent
    with can.LogReader(out / RAW_LOG) as reader:
        frames = list(reader)
    assert len(frames) == summary.frames_sent
    data_frames = [m for m in frames if 0x181 <= m.arbitration_id <= 0x184]
    assert all(decode(m.arbitration_id, bytes(m.data)).checksum_ok for m in data_frames)
    with open(out / SAMPLES_FILE, newline="") as f:
        rows = list(csv.DictReader(f))
    # two quantities per encoder frame, three per load-cell frame
    encoders = sum(1 for m in data_frames if m.arbitration_id in (0x181, 0x182))
    assert len(rows) == 2 * encoders + 3 * (len(data_frames) - encoders)
    units = {(r["quantity"], r["unit"]) for r in rows}
    assert units == {("joint_angle", "deg"), ("angular_rate", "deg/s"), ("force", "N"),
                     ("raw_adc", "count"), ("tare_state", "")}
    health = json.loads((out / HEALTH_FILE).read_text())
    assert health["running"] is False and health["frames"] == summary.frames_sent
    for node in health["nodes"].values():
        assert node["timeouts"] == node["counter_gaps"] == node["checksum_failures"] == 0


#: emulator truth key -> logger health counter
TRUTH_TO_HEALTH = {"dropouts": "timeouts", "counter_gaps": "counter_gaps", "missing_frames": "missing_frames",
                   "bad_checksum": "checksum_failures", "out_of_range": "out_of_range",
                   "wrong_dlc": "wrong_dlc", "babbling": "babbling_episodes"}


def test_every_injected_fault_is_detected_and_counted_exactly(virtual_pair, tmp_path, session_runner):
    tx, rx = virtual_pair
    summary, result = session_runner(tx, rx, load_script("faults_demo"), tmp_path)
    assert result.ok, result.reason
    injected = summary.as_dict()["injected"]
    assert sum(sum(v.values()) for v in injected.values()) >= 7   # every kind is in the script
    for node, counts in result.health.items():
        expected = {h: injected.get(node, {}).get(t, 0) for t, h in TRUTH_TO_HEALTH.items()}
        got = {h: counts[h] for h in TRUTH_TO_HEALTH.values()}
        assert got == expected, f"node {node}"
        assert counts["returns"] == counts["timeouts"]   # every dropped node came back
    kinds = [json.loads(line)["type"] for line in (tmp_path / EVENTS_FILE).read_text().splitlines()]
    for kind in ("node_lost", "node_returned", "counter_gap", "checksum_failure", "out_of_range",
                 "wrong_dlc", "babbling_start", "babbling_end"):
        assert kind in kinds


def test_a_dropout_longer_than_the_test_is_one_loss_and_one_return(virtual_pair, tmp_path, session_runner):
    tx, rx = virtual_pair
    script = parse_script({"hold_s": 0.5, "ramp_s": 0.1, "rest_s": 0.6,
                           "tests": [{"preload_kg": 5, "loads_kg": [10]}],
                           "faults": [{"at_s": 0.3, "node": 3, "kind": "dropout", "duration_s": 0.9},
                                      {"at_s": 1.3, "node": 3, "kind": "counter_gap", "frames": 14}]})
    _, result = session_runner(tx, rx, script, tmp_path)
    h = result.health["3"]
    assert (h["timeouts"], h["returns"], h["counter_gaps"], h["missing_frames"]) == (1, 1, 1, 14)


def test_host_commands_are_acknowledged_and_change_the_publish_rate(virtual_pair, tmp_path, session_runner):
    tx, rx = virtual_pair
    rx.send(can.Message(arbitration_id=0x603, is_extended_id=False,
                        data=encode("Command_3", {"CommandCode": 3, "Sequence": 7, "PublishRate": 50})))
    rx.send(can.Message(arbitration_id=0x601, is_extended_id=False,
                        data=encode("Command_1", {"CommandCode": 1, "Sequence": 8, "PublishRate": 0})))
    script = parse_script({"hold_s": 0.5, "ramp_s": 0.1, "rest_s": 0.4, "tests": [{"preload_kg": 5, "loads_kg": [10]}]})
    summary, result = session_runner(tx, rx, script, tmp_path)
    acks = [e for e in map(json.loads, (tmp_path / EVENTS_FILE).read_text().splitlines()) if e["type"] == "command_ack"]
    by_seq = {a["Sequence"]: a for a in acks}
    assert by_seq[7]["node"] == 3 and by_seq[7]["Result"] == 0 and by_seq[7]["PublishRate"] == 50
    assert by_seq[8]["node"] == 1 and by_seq[8]["Result"] == 1        # an encoder cannot tare
    assert summary.frames_by_node[3] < summary.frames_by_node[4]      # node 3 now publishes at 50 Hz


@pytest.mark.parametrize("fmt", ["blf", "mf4"])
def test_the_raw_log_converts_with_every_frame(virtual_pair, tmp_path, session_runner, fmt):
    tx, rx = virtual_pair
    script = parse_script({"hold_s": 0.3, "ramp_s": 0.1, "rest_s": 0.4, "tests": [{"preload_kg": 5, "loads_kg": [10]}]})
    summary, _ = session_runner(tx, rx, script, tmp_path, convert=(fmt,))
    with can.LogReader(tmp_path / f"raw.{fmt}") as reader:
        assert sum(1 for _ in reader) == summary.frames_sent


def test_a_silent_bus_stops_the_logger_with_an_explanation(virtual_pair, tmp_path, session_runner):
    _, rx = virtual_pair
    logger = BenchLogger(rx, tmp_path, silence_timeout_s=0.3)
    result = logger.run(duration_s=30)
    assert not result.ok
    assert "no CAN frame for" in result.reason and "transport" in result.reason
    assert json.loads((tmp_path / HEALTH_FILE).read_text())["reason"] == result.reason


class _FailingBus(can.BusABC):
    """A transport that delivers a few frames, then fails like an unplugged USB adapter."""

    def __init__(self, frames):
        super().__init__(channel="failing")
        self._frames = list(frames)

    def _recv_internal(self, timeout):
        if self._frames:
            return self._frames.pop(0), False
        raise can.CanOperationError("device not found (USB adapter unplugged)")

    def send(self, msg, timeout=None):
        raise can.CanOperationError("device not found")


def test_a_failing_adapter_stops_the_logger_with_a_readable_log(tmp_path):
    frames = [can.Message(arbitration_id=0x704, is_extended_id=False, timestamp=1.0 + i,
                          data=encode("Heartbeat_4", {"NodeState": 5, "FaultBits": 0, "FirmwareMajor": 1,
                                                      "FirmwareMinor": 2, "Uptime": float(i)}))
              for i in range(3)]
    bus = _FailingBus(frames)
    try:
        result = BenchLogger(bus, tmp_path).run(duration_s=30)
    finally:
        bus.shutdown()
    assert not result.ok and "USB adapter unplugged" in result.reason
    with can.LogReader(tmp_path / RAW_LOG) as reader:
        assert [m.arbitration_id for m in reader] == [0x704] * 3


class FullDisk:
    """A session file on a disk that is full once ``full(text)`` says so (ENOSPC from then on)."""

    def __init__(self, f, full):
        self.f, self.full = f, full

    def write(self, text):   # the logger writes many lines at once
        if self.full(text):
            raise OSError(28, "No space left on device")
        return self.f.write(text)

    def flush(self):
        self.f.flush()

    def close(self):
        self.f.close()


def _samples_on(monkeypatch, full) -> None:
    """samples.csv of the next session on a :class:`FullDisk`."""
    original = SessionRecorder._open
    monkeypatch.setattr(SessionRecorder, "_open", staticmethod(
        lambda path: FullDisk(original(path), full) if path.name == SAMPLES_FILE else original(path)))


def test_disk_full_stops_the_logger_and_names_the_problem(virtual_pair, tmp_path, monkeypatch, session_runner):
    tx, rx = virtual_pair
    lines = [0]

    def after_50_lines(text):
        lines[0] += text.count("\n")
        return lines[0] > 50

    _samples_on(monkeypatch, after_50_lines)
    script = parse_script({"hold_s": 0.5, "ramp_s": 0.1, "rest_s": 0.4, "tests": [{"preload_kg": 5, "loads_kg": [10]}]})
    _, result = session_runner(tx, rx, script, tmp_path)
    assert not result.ok and "disk full" in result.reason
    with can.LogReader(tmp_path / RAW_LOG) as reader:
        assert sum(1 for _ in reader) > 50


def test_a_disk_that_fills_at_the_last_write_fails_a_session_that_had_ended(virtual_pair, tmp_path, monkeypatch,
                                                                          session_runner):
    """The emulator ends its script (every node STOPPED: a normal end), and samples.csv's last
    lines, written when the logger closes, do not fit: the session is not "ok", it says why."""
    tx, rx = virtual_pair
    original_close = SessionRecorder.close
    closing = []

    def close(self):
        closing.append(True)
        original_close(self)

    _samples_on(monkeypatch, lambda text: bool(closing))
    monkeypatch.setattr(SessionRecorder, "close", close)
    script = parse_script({"hold_s": 0.5, "ramp_s": 0.1, "rest_s": 0.4, "tests": [{"preload_kg": 5, "loads_kg": [10]}]})
    _, result = session_runner(tx, rx, script, tmp_path)
    assert closing and not result.ok
    assert "disk full" in result.reason and "cannot write the session files" in result.reason


def test_a_second_session_into_the_same_directory_is_refused_and_the_first_kept(virtual_pair, tmp_path,
                                                                                  session_runner):
    tx, rx = virtual_pair
    script = parse_script({"hold_s": 0.3, "ramp_s": 0.1, "rest_s": 0.2, "tests": [{"preload_kg": 5, "loads_kg": [10]}]})
    session_runner(tx, rx, script, tmp_path)
    before = {f.name: f.read_bytes() for f in tmp_path.iterdir()}
    assert len(before[RAW_LOG]) > 0
    with pytest.raises(LoggerError, match="already holds a session .* give each session its own --out"):
        BenchLogger(rx, tmp_path)
    assert {f.name: f.read_bytes() for f in tmp_path.iterdir()} == before


def test_a_disk_that_is_full_at_start_is_named_not_a_traceback(virtual_pair, tmp_path, monkeypatch):
    _, rx = virtual_pair

    def full(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(SessionRecorder, "__init__", full)
    with pytest.raises(LoggerError, match="cannot write the session files .* No space left on device .disk full."):
        BenchLogger(rx, tmp_path / "new")


def test_bad_scripts_and_options_are_refused_in_plain_words(tmp_path):
    with pytest.raises(ScriptError, match="'tests' must be a non-empty list"):
        parse_script({"tests": []})
    with pytest.raises(ScriptError, match="kind must be one of"):
        parse_script({"tests": [{"loads_kg": [1]}], "faults": [{"at_s": 1, "node": 1, "kind": "meltdown"}]})
    with pytest.raises(ScriptError, match="node must be one of"):
        parse_script({"tests": [{"loads_kg": [1]}], "faults": [{"at_s": 1, "node": 9, "kind": "dropout", "duration_s": 1}]})
    with pytest.raises(ScriptError, match="at most 14"):
        parse_script({"tests": [{"loads_kg": [1]}], "faults": [{"at_s": 1, "node": 1, "kind": "counter_gap", "frames": 16}]})
    with pytest.raises(ScriptError, match="duration_s' is required"):
        parse_script({"tests": [{"loads_kg": [1]}], "faults": [{"at_s": 1, "node": 1, "kind": "dropout"}]})
    with pytest.raises(ScriptError, match="within 0..200 kg"):
        parse_script({"tests": [{"loads_kg": [-3]}]})
    with pytest.raises(LoggerError, match="cannot convert to xlsx"):
        BenchLogger(None, tmp_path, convert=("xlsx",))
    try:
        import asammdf  # noqa: F401
    except ImportError:
        with pytest.raises(LoggerError, match="asammdf"):
            BenchLogger(None, tmp_path, convert=("mf4",))


class _WrongBitrateBus(can.BusABC):
    """What a controller at the wrong bitrate delivers: error frames, never a valid frame."""

    def __init__(self):
        super().__init__(channel="wrong-bitrate")
        self._t = 0.0

    def _recv_internal(self, timeout):
        self._t += 0.01
        return can.Message(is_error_frame=True, timestamp=self._t), False

    def send(self, msg, timeout=None):
        pass


def test_only_error_frames_stop_the_logger_pointing_at_the_bitrate(tmp_path):
    bus = _WrongBitrateBus()
    try:
        result = BenchLogger(bus, tmp_path, silence_timeout_s=0.3).run(duration_s=30)
    finally:
        bus.shutdown()
    assert not result.ok and "wrong bitrate" in result.reason and result.error_frames > 0
    kinds = [json.loads(line)["type"] for line in (tmp_path / EVENTS_FILE).read_text().splitlines()]
    assert "error_frames" in kinds


def test_operator_marks_give_the_same_tables_as_plateau_detection(thesis_session):
    out, _, _ = thesis_session
    script = load_script("thesis_ch7")
    points = script.profile()
    # mark the end of every hold (a load step) and of every rest (a preload reading)
    t0 = min(sessions.read_samples(out / SAMPLES_FILE)[(3, "force")].t_s)
    marks = []
    for (ta, fa, _), (tb, fb, _) in zip(points, points[1:]):
        if fa == fb == 0 and tb - ta >= script.rest_s / 2 - 1e-9:
            marks.append(sessions.Mark(t0 + tb - 0.05, "preload"))
        elif fa == fb and tb - ta >= script.hold_s - 1e-9:
            marks.append(sessions.Mark(t0 + tb - 0.05, "step"))
    by_marks = sessions.tests_from_marks(sessions.read_samples(out / SAMPLES_FILE), marks)
    by_plateaus = sessions.tests_from_session(out)
    assert len(by_marks) == len(by_plateaus) == 3
    for a, b in zip(by_marks, by_plateaus):
        assert [s.disturbance_force_n for s in a.steps] == pytest.approx([s.disturbance_force_n for s in b.steps], abs=0.5)
        assert [s.opening_rad for s in a.steps] == pytest.approx([s.opening_rad for s in b.steps], abs=math.radians(0.05))
        assert a.preload_after_n == pytest.approx(b.preload_after_n, abs=0.5)


def test_scripted_chapter_9_session_reproduces_table_9_1(virtual_pair, tmp_path, session_runner):
    tx, rx = virtual_pair
    _, result = session_runner(tx, rx, load_script("thesis_ch9"), tmp_path)
    assert result.ok, result.reason
    tests = sessions.tests_from_session(tmp_path)
    report = bench_report.build_report(tests, RIG, "emulated ch. 9")
    printed = TESTS[3].rows
    loading = report["tests"][0]["rows"]
    assert [r["fd_kg"] for r in loading] == pytest.approx([row[0] for row in printed[:7]], abs=0.02)
    assert [r["opening_deg"] for r in loading] == pytest.approx([row[2] for row in printed[:7]], abs=1.5)
    assert report["tests"][0]["preload"]["loss_percent"] is None      # no preload: no loss figure
    direct = report["tests"][1]["rows"][-1]                           # re-tensioned, max load at once
    assert direct["fd_kg"] == pytest.approx(28.1, abs=0.02)
    assert direct["opening_deg"] == pytest.approx(13.104, abs=0.5)


def test_operator_marks_are_recorded_at_the_latest_frame_time(virtual_pair, tmp_path):
    tx, rx = virtual_pair
    logger = BenchLogger(rx, tmp_path)
    try:
        logger.start()
        tx.send(can.Message(arbitration_id=0x703, is_extended_id=False, timestamp=123.25,
                            data=encode("Heartbeat_3", {"NodeState": 5, "FaultBits": 0, "FirmwareMajor": 1,
                                                        "FirmwareMinor": 2, "Uptime": 1.0})))

        def mark_once_a_frame_arrived():
            if logger.recorder.frames < 1:
                return False
            logger.mark("preload")
            logger.mark("step 1")
            return True

        logger.run(duration_s=30, until=mark_once_a_frame_arrived)
        with pytest.raises(LoggerError, match="session is closed"):
            logger.mark("too late")
    finally:
        logger.stop()
    marks = sessions.read_marks(tmp_path / EVENTS_FILE)
    assert [(m.t_s, m.label, m.is_rest) for m in marks] == [(123.25, "preload", True), (123.25, "step 1", False)]


def test_loading_unloading_cycles_show_hysteresis_in_the_report(virtual_pair, tmp_path, session_runner):
    tx, rx = virtual_pair
    script = parse_script({"hold_s": 0.8, "ramp_s": 0.2, "rest_s": 1.0,
                           "tests": [{"preload_kg": 6, "loads_kg": [10, 20, 28], "cycles": 2}]})
    _, result = session_runner(tx, rx, script, tmp_path)
    assert result.ok
    tests = sessions.tests_from_session(tmp_path)
    assert len(tests) == 2                                   # one per cycle, rest in between
    for test in tests:
        directions = [s.direction for s in test.steps]
        assert directions == ["rest", "loading", "loading", "loading", "unloading", "unloading"]
        by_force = {round(s.disturbance_force_n / 9.81): s.opening_rad for s in test.steps if s.direction == "loading"}
        unloading_20 = next(s for s in test.steps if s.direction == "unloading" and round(s.disturbance_force_n / 9.81) == 20)
        assert unloading_20.opening_rad > by_force[20]     # the joint stays more open on the way down
    assert tests[1].preload_before_n < tests[0].preload_before_n   # no re-tension between cycles


def test_host_commands_from_the_logger_wait_for_the_nodes_acknowledgement(virtual_pair, tmp_path):
    import threading

    from ruvifist_hil.bench.host_commands import Command, CommandError, Result
    from ruvifist_hil.bench.emulator import BenchEmulator
    from firmware_protocol import SignalRangeError

    tx, rx = virtual_pair
    script = parse_script({"hold_s": 30, "ramp_s": 0.1, "rest_s": 30, "tests": [{"preload_kg": 5, "loads_kg": [10]}]})
    stop = threading.Event()
    emulator = threading.Thread(target=BenchEmulator(tx, script, speed=1.0).run, args=(stop,), daemon=True)
    logger = BenchLogger(rx, tmp_path)
    try:
        logger.start()
        emulator.start()
        ready = threading.Event()
        # a load cell tares only once it has a steady history: wait for 10 frames of node 3
        deadline = 200
        while logger.monitor.nodes[3].data_frames < 10 and deadline:
            ready.wait(0.05)
            deadline -= 1
        assert logger.command(3, Command.TARE, timeout_s=10) == Result.ACCEPTED       # at rest: steady
        assert logger.command(1, Command.TARE, timeout_s=10) == Result.NOT_SUPPORTED  # an encoder
        assert logger.command(2, Command.ZERO_ENCODER, timeout_s=10) == Result.ACCEPTED
        assert logger.command(4, Command.SET_PUBLISH_RATE, 200, timeout_s=10) == Result.ACCEPTED
        with pytest.raises(SignalRangeError, match="PublishRate"):
            logger.command(4, Command.SET_PUBLISH_RATE, 5000)
        with pytest.raises(CommandError, match="no bench node 9"):
            logger.command(9, Command.TARE)
    finally:
        stop.set()
        emulator.join(timeout=30)
        logger.stop()
    events = [json.loads(line) for line in (tmp_path / EVENTS_FILE).read_text().splitlines()]
    assert sum(e["type"] == "command_sent" for e in events) == 6
    assert sum(e["type"] == "command_ack" for e in events) == 4


def test_samples_keep_the_full_protocol_resolution(virtual_pair, tmp_path):
    tx, rx = virtual_pair
    frames = [
        (0x183, encode("LoadCellData_3", {"Force": 1234.567, "RawAdc": -8388608, "TareState": 1, "Overload": 0}, counter=0)),
        (0x182, encode("EncoderData_2", {"Angle": -123.4567, "AngularRate": 299.99, "ZeroSet": 1}, counter=0)),
    ]
    logger = BenchLogger(rx, tmp_path)
    try:
        logger.start()
        for i, (fid, data) in enumerate(frames):
            tx.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False, timestamp=100.0 + i))
        logger.run(duration_s=30, until=lambda: logger.recorder.frames >= len(frames))
    finally:
        logger.stop()
    with open(tmp_path / SAMPLES_FILE, newline="") as f:
        values = {(r["node"], r["quantity"]): r["value"] for r in csv.DictReader(f)}
    assert values[("3", "force")] == "1234.567"
    assert values[("3", "raw_adc")] == "-8388608"
    assert values[("2", "joint_angle")] == "-123.4567"
    assert values[("2", "angular_rate")] == "299.99"


def test_a_report_can_be_made_from_a_session_that_is_still_recording(virtual_pair, tmp_path):
    from ruvifist_hil.bench.emulator import BenchEmulator

    tx, rx = virtual_pair
    script = parse_script({"hold_s": 0.8, "ramp_s": 0.2, "rest_s": 1.0,
                           "tests": [{"preload_kg": 6, "loads_kg": [10, 20]}, {"preload_kg": 8, "loads_kg": [15]}]})
    played = []

    class Tap:   # the emulator's frames, to send all but the nodes' final STOPPED heartbeats:
        def send(self, msg, timeout=None):   # the nodes go on, the session is still recording
            played.append(msg)

        def recv(self, timeout=None):
            return None

    BenchEmulator(Tap(), script, speed=0).run()
    running = played[:-4]
    logger = BenchLogger(rx, tmp_path)
    try:
        logger.start()
        for msg in running:
            tx.send(msg)
        live = {}

        def report_while_recording():
            if logger.recorder.frames < len(running):
                return False
            with logger.recorder.lock:
                logger.recorder.flush()          # what the 50 ms flush does anyway
            live["tests"] = sessions.tests_from_session(tmp_path)
            live["running"] = not logger._stopped
            return True

        logger.run(duration_s=60, until=report_while_recording)
    finally:
        logger.stop()
    assert live["running"]
    assert [len(t.steps) for t in live["tests"]] == [3, 2]
    assert live["tests"][1].preload_before_n == pytest.approx(8 * 9.81, abs=0.5)


def test_an_ack_with_a_result_code_this_host_does_not_know_is_logged_not_fatal(virtual_pair, tmp_path):
    """Newer firmware may answer with a code the host does not know: the session goes on, the
    ack is in events.jsonl, and a command waiting for it gets the raw code, named in words."""
    from ruvifist_hil.bench.host_commands import HostCommands, result_name

    tx, rx = virtual_pair
    odd_ack = can.Message(arbitration_id=0x583, data=bytes([0xFF] * 5), is_extended_id=False, timestamp=100.0)
    after = can.Message(arbitration_id=0x183, is_extended_id=False, timestamp=100.1, data=encode(
        "LoadCellData_3", {"Force": 12.0, "RawAdc": 1, "TareState": 1, "Overload": 0}, counter=0))
    logger = BenchLogger(rx, tmp_path)
    try:
        logger.start()
        tx.send(odd_ack)
        tx.send(after)
        result = logger.run(duration_s=30, until=lambda: logger.recorder.frames >= 2)
    finally:
        logger.stop()
    assert result.ok and logger.recorder.fatal is None, result.reason
    events = [json.loads(line) for line in (tmp_path / EVENTS_FILE).read_text().splitlines()]
    assert [e["Result"] for e in events if e["type"] == "command_ack"] == [255]
    commands = HostCommands(None)
    commands.on_ack(3, {"CommandCode": 1, "Sequence": 7, "Result": 255})
    assert commands._acks[(3, 1, 7)] == 255 and result_name(255) == "unknown result code 255"


@pytest.mark.parametrize("at_s, what", [(2.6, "kg step"), (0.2, "the rest before the test")])
def test_a_node_dropping_out_during_one_step_costs_that_step_not_the_report(virtual_pair, tmp_path,
                                                                             session_runner, at_s, what):
    """The free-joint encoder goes silent for a while in test 1: that step (or, at rest, that
    test) is left out with a note in session time; the other tests are reported as without it."""
    import yaml

    from ruvifist_hil.bench.script import SCRIPTS_DIR

    tx, rx = virtual_pair
    doc = yaml.safe_load((SCRIPTS_DIR / "thesis_ch7.yaml").read_text())
    clean = parse_script(doc)
    doc["faults"] = [{"at_s": at_s, "node": 2, "kind": "dropout", "duration_s": 1.5}]
    session_runner(tx, rx, parse_script(doc), tmp_path / "dropout")
    with can.Bus(interface="virtual", channel=f"clean-{id(tmp_path)}", preserve_timestamps=True) as tx2, \
            can.Bus(interface="virtual", channel=f"clean-{id(tmp_path)}") as rx2:
        session_runner(tx2, rx2, clean, tmp_path / "clean")
    got = bench_report.build_report(sessions.tests_from_session(tmp_path / "dropout"), RIG, "dropout")["tests"]
    ref = bench_report.build_report(sessions.tests_from_session(tmp_path / "clean"), RIG, "clean")["tests"]
    assert [t["name"] for t in got] == [t["name"] for t in ref] and len(ref) >= 3
    (note,) = [n for n in got[0]["notes"] if "samples during" in n]
    assert what in note and "node 2" in note and "s into the session" in note
    assert len(got[0]["rows"]) < len(ref[0]["rows"])
    for a, b in zip(got[1:], ref[1:]):  # the other tests: as if nothing had happened (same emulated
        # loads; the sensor noise of two runs differs)
        assert [r["direction"] for r in a["rows"]] == [r["direction"] for r in b["rows"]]
        assert [r["fd_kg"] for r in a["rows"]] == pytest.approx([r["fd_kg"] for r in b["rows"]], abs=0.05)
        assert [r["opening_deg"] for r in a["rows"]] == pytest.approx([r["opening_deg"] for r in b["rows"]], abs=0.02)
        assert a["modulus"]["modulus_ex_gpa"] == pytest.approx(b["modulus"]["modulus_ex_gpa"], rel=0.1)


def test_a_session_cut_by_a_killed_logger_reports_its_last_test_as_incomplete(thesis_session, tmp_path):
    """What kill -9 leaves (whole lines up to the kill, no session_end): the tests before are
    reported as usual; the one the log ends in gets no modulus and says why."""
    import shutil

    src, _, _ = thesis_session
    cut = tmp_path / "killed"
    shutil.copytree(src, cut)
    full = sessions.tests_from_session(src)
    t_kill = 0.5 * (full[1].steps[1].start_s + full[1].steps[-1].end_s)  # during test 2's loads
    lines = (cut / SAMPLES_FILE).read_text().splitlines(keepends=True)
    (cut / SAMPLES_FILE).write_text(lines[0] + "".join(l for l in lines[1:] if float(l.split(",")[0]) < t_kill))
    events = (cut / EVENTS_FILE).read_text().splitlines(keepends=True)
    (cut / EVENTS_FILE).write_text("".join(e for e in events if '"session_end"' not in e))
    assert sessions.session_closed(src) and not sessions.session_closed(cut)
    got = bench_report.build_report(sessions.tests_from_session(cut), RIG, "killed")["tests"]
    ref = bench_report.build_report(full, RIG, "full")["tests"]
    assert len(got) == 2 and got[0]["rows"] == ref[0]["rows"] and got[0]["modulus"] == ref[0]["modulus"]
    assert got[1]["modulus"] is None and len(got[1]["rows"]) < len(ref[1]["rows"])
    notes = " ".join(got[1]["notes"])
    assert "may be incomplete, so no modulus" in notes and "session was not closed" in notes


def test_a_session_stopped_before_the_load_came_off_keeps_its_last_modulus(thesis_session, tmp_path):
    """Closed by the operator (session_end written) with the last load still on: the steps are
    whole, so the modulus stands; only the preload after the test is missing."""
    import shutil

    src, _, _ = thesis_session
    cut = tmp_path / "stopped"
    shutil.copytree(src, cut)
    full = sessions.tests_from_session(src)
    t_stop = full[1].steps[-1].end_s + 0.3  # just after test 2's last load step
    lines = (cut / SAMPLES_FILE).read_text().splitlines(keepends=True)
    (cut / SAMPLES_FILE).write_text(lines[0] + "".join(l for l in lines[1:] if float(l.split(",")[0]) < t_stop))
    got = bench_report.build_report(sessions.tests_from_session(cut), RIG, "stopped")["tests"]
    ref = bench_report.build_report(full, RIG, "full")["tests"]
    assert len(got) == 2 and got[1]["rows"] == ref[1]["rows"]
    assert got[1]["modulus"] == ref[1]["modulus"] and got[1]["modulus"] is not None
    assert any("before the load was removed" in n for n in got[1]["notes"])


def test_a_start_that_recorded_nothing_can_be_retried_in_the_same_directory(virtual_pair, tmp_path):
    _, rx = virtual_pair
    BenchLogger(rx, tmp_path, silence_timeout_s=0.2).run(duration_s=5)  # a silent bus: 0 frames
    assert (tmp_path / RAW_LOG).stat().st_size == 0
    BenchLogger(rx, tmp_path).stop()  # not refused: there was nothing to lose


def test_on_the_virtual_bus_the_end_of_the_emulators_script_ends_the_session(virtual_pair, tmp_path):
    """The virtual bus has no connection to close: the nodes' STOPPED heartbeats end the session
    (the watchdog, 10 s here, would fail it instead)."""
    from ruvifist_hil.bench.emulator import BenchEmulator
    from ruvifist_hil.bench.logger import END_OF_SCRIPT

    tx, rx = virtual_pair
    script = parse_script({"hold_s": 0.3, "ramp_s": 0.1, "rest_s": 0.4, "tests": [{"preload_kg": 5, "loads_kg": [10]}]})
    logger = BenchLogger(rx, tmp_path, silence_timeout_s=10)
    try:
        logger.start()
        summary = BenchEmulator(tx, script, speed=0).run()
        result = logger.run(duration_s=60)    # nothing but the source ends it
    finally:
        logger.stop()
    assert result.ok and result.reason == END_OF_SCRIPT and result.frames == summary.frames_sent
    assert json.loads((tmp_path / EVENTS_FILE).read_text().splitlines()[-1])["reason"] == END_OF_SCRIPT


def test_an_extended_id_is_kept_apart_from_the_standard_id_with_the_same_number(virtual_pair, tmp_path):
    """0x00000183 (29-bit) is not node 3's data frame 0x183 and is counted under its own key."""
    tx, rx = virtual_pair
    data = encode("LoadCellData_3", {"Force": 10.0, "RawAdc": 1, "TareState": 1, "Overload": 0}, counter=0)
    frames = [can.Message(arbitration_id=0x183, data=data, is_extended_id=False, timestamp=100.0),
              can.Message(arbitration_id=0x183, data=data, is_extended_id=True, timestamp=100.001),
              can.Message(arbitration_id=0x183, data=data, is_extended_id=True, timestamp=100.002),
              can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False, timestamp=100.003)]
    logger = BenchLogger(rx, tmp_path)
    try:
        logger.start()
        for m in frames:
            tx.send(m)
        logger.run(duration_s=30, until=lambda: logger.recorder.frames >= len(frames))
    finally:
        result = logger.stop()
    assert result.unknown_ids == {"0x00000183": 2, "0x123": 1}
    assert result.health["3"]["data_frames"] == 1
    health = json.loads((tmp_path / HEALTH_FILE).read_text())
    assert health["unknown_ids"] == {"0x00000183": 2, "0x123": 1}


def test_dropouts_are_measured_in_time_per_stream_against_the_emulators_truth(virtual_pair, tmp_path,
                                                                               session_runner):
    """The emulator stops node 2's data for 0.5 s (its heartbeat goes on) and node 4's heartbeat
    for 0.35 s: health.json has one dropout of each, with the exact number of frames the
    emulator held back, and events.jsonl announces them. Before, this read as a counter gap
    of 2 frames (the 4-bit counter wrapped) and nothing else."""
    tx, rx = virtual_pair
    script = parse_script({"hold_s": 0.5, "ramp_s": 0.1, "rest_s": 0.6,
                           "tests": [{"preload_kg": 5, "loads_kg": [10]}],
                           "faults": [{"at_s": 0.4, "node": 2, "kind": "dropout", "stream": "data", "duration_s": 0.5},
                                      {"at_s": 0.6, "node": 4, "kind": "dropout", "stream": "heartbeat",
                                       "duration_s": 0.35}]})
    summary, result = session_runner(tx, rx, script, tmp_path)
    assert result.ok, result.reason
    truth = summary.as_dict()["injected"]
    health = json.loads((tmp_path / HEALTH_FILE).read_text())["nodes"]
    n2, n4 = health["2"], health["4"]
    assert (n2["counter_gaps"], n2["timeouts"], n4["timeouts"]) == (0, 0, 0)
    assert n2["dropouts"]["data"]["dropouts"] == 1 and n2["dropouts"]["heartbeat"]["dropouts"] == 0
    assert n2["dropouts"]["data"]["missing_frames"] == truth["2"]["dropped_data_frames"] == 50
    (d,) = n2["dropouts"]["data"]["list"]
    assert d["duration_s"] == pytest.approx(0.5, abs=0.011)
    assert d["start_s"] - summary_t0(tmp_path) == pytest.approx(0.4, abs=0.011)
    assert n4["dropouts"]["heartbeat"]["missing_frames"] == truth["4"]["dropped_heartbeats"]
    assert n4["dropouts"]["data"]["dropouts"] == 0
    for n in ("1", "3"):
        assert health[n]["dropouts"]["data"]["dropouts"] == health[n]["dropouts"]["heartbeat"]["dropouts"] == 0
    events = [json.loads(line) for line in (tmp_path / EVENTS_FILE).read_text().splitlines()]
    assert [(e["node"], e["stream"]) for e in events if e["type"] == "dropout_start"] == [(2, "data"), (4, "heartbeat")]


def summary_t0(session_dir):
    """Session start: the time of the first frame in the raw log."""
    with can.LogReader(session_dir / RAW_LOG) as reader:
        return next(iter(reader)).timestamp


def test_health_json_reports_the_receive_lag_percentiles(virtual_pair, tmp_path):
    """Frames stamped with the wall clock (socketcand's, SLCAN's arrival times) 0.3 s before they
    reach the logger: health.json's ``receive`` gives the lag of the sampled frames as p50, p99
    and max, all at least 0.3 s, and counts every sample as over 100 ms."""
    import time

    tx, rx = virtual_pair
    payloads = [encode("LoadCellData_3", {"Force": 12.0, "RawAdc": 1, "TareState": 1, "Overload": 0}, counter=c)
                for c in range(16)]
    frames = 2000
    logger = BenchLogger(rx, tmp_path)
    try:
        logger.start()
        for i in range(frames):
            tx.send(can.Message(arbitration_id=0x183, data=payloads[i % 16], is_extended_id=False,
                                timestamp=time.time() - 0.3))
        logger.run(duration_s=60, until=lambda: logger.recorder.frames >= frames)
    finally:
        logger.stop()
    receive = json.loads((tmp_path / HEALTH_FILE).read_text())["receive"]
    assert receive["lag_samples"] == frames // receive["lag_sample_every"] > 0
    assert receive["lag_samples_over_100ms"] == receive["lag_samples"]
    assert 0.3 <= receive["lag_p50_s"] <= receive["lag_p99_s"] and 0.3 <= receive["max_lag_s"]
    assert receive["lag_p99_s"] <= receive["max_lag_s"] + 0.001   # 1 ms bins: p99 is a bin's upper edge
