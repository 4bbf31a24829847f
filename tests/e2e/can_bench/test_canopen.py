"""CANopen sensors (CiA 406 encoders, CiA 404 load cells) through the canopen package: EDS
configuration, PDO decoding per the object dictionary, NMT start, heartbeat supervision, and the
same report as the bench protocol for the same loads, in one process and across processes."""
from __future__ import annotations

import json
import subprocess

import can
import pytest

from ruvifist_hil.bench import report as bench_report, sessions
from ruvifist_hil.bench.canopen_nodes import (
    ENCODER_EDS, LOAD_CELL_EDS, CanopenConfigError, load_nodes,
)
from ruvifist_hil.bench.emulator import BenchEmulator
from ruvifist_hil.bench.geometry import load_rig
from ruvifist_hil.bench.logger import EVENTS_FILE, HEALTH_FILE, RAW_LOG, BenchLogger, LoggerError
from ruvifist_hil.bench.script import parse_script

SCRIPT = {"name": "one test", "hold_s": 0.7, "ramp_s": 0.2, "rest_s": 1.0,
          "tests": [{"preload_kg": 8.0, "loads_kg": [5.0, 15.0, 25.0]}]}


def test_the_nodes_are_configured_from_their_eds_files():
    nodes = load_nodes()
    assert [hex(n.cob_id) for n in nodes.values()] == ["0x181", "0x182", "0x183", "0x184"]   # 1800h sub 1
    assert {(n.data_period_s, n.heartbeat_period_s) for n in nodes.values()} == {(0.01, 0.1)}   # 1800h sub 5, 1017h
    assert (nodes[2].units_per_rev, nodes[4].decimal_digits) == (3_600_000, 3)                # 6001h, 6132h
    # PDOs through canopen's map: a negative joint angle (single-turn, wrapped) and a force
    angle, ok, _ = nodes[2].decode(nodes[2].encode(-12.3456), 1.0)
    assert angle == pytest.approx(-12.3456, abs=1e-12) and ok
    assert nodes[2].encode(-12.3456) == (3_600_000 - 123_456).to_bytes(4, "little")
    force, ok, status = nodes[3].decode(nodes[3].encode(245.678), 1.0)
    assert (force, ok, status) == (pytest.approx(245.678), True, 0)
    _, ok, status = nodes[4].decode(nodes[4].encode(2500.0, 0x02), 1.0)       # AI status: overload
    assert (ok, status) == (False, 2)


def test_an_eds_that_does_not_fit_the_node_is_refused_in_plain_words(tmp_path):
    with pytest.raises(CanopenConfigError, match=r"device type 0x00010196 is not CiA 404.*node 3"):
        load_nodes({3: ENCODER_EDS})
    no_position = tmp_path / "enc.eds"
    no_position.write_text(ENCODER_EDS.read_text().replace("DefaultValue=0x60040020", "DefaultValue=0x60010020"))
    with pytest.raises(CanopenConfigError, match=r"TPDO1 \(1A00h\) does not map 6004h"):
        load_nodes({1: no_position})
    with pytest.raises(LoggerError, match="does not exist"):
        BenchLogger(None, tmp_path / "s", protocol="canopen", eds={4: tmp_path / "missing.eds"})
    assert LOAD_CELL_EDS.exists()


def _session(tx, rx, script, out, protocol):
    logger = BenchLogger(rx, out, protocol=protocol)
    try:
        logger.start()   # CANopen: sends NMT start; the emulator's nodes wait for it
        summary = BenchEmulator(tx, script, speed=0, t0_epoch_s=1.7e9, protocol=protocol).run()
        result = logger.run(duration_s=60, until=lambda: logger.recorder.frames >= summary.frames_sent)
    finally:
        logger.stop()
    return summary, result


def _tables(directory):
    """The report's tables and modulus chain (not the steps' clock times: a process's session
    starts when it starts)."""
    tests = sessions.tests_from_session(directory)
    return [{"rows": [{k: v for k, v in row.items() if k not in ("start_s", "end_s")} for row in t["rows"]],
             "preload": t["preload"], "modulus": t["modulus"]}
            for t in bench_report.build_report(tests, load_rig(), "")["tests"]]


def _printed(directory):
    """report.txt as `bench report` prints it, without the line naming the source."""
    tests = sessions.tests_from_session(directory)
    text = bench_report.format_report(bench_report.build_report(tests, load_rig(), "session"))
    return [line for line in text.splitlines() if "session" not in line]


@pytest.fixture(scope="module")
def bench_protocol_session(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench_protocol")
    with can.Bus(interface="virtual", channel=f"co-ref-{id(out)}", preserve_timestamps=True) as tx, \
            can.Bus(interface="virtual", channel=f"co-ref-{id(out)}") as rx:
        _, result = _session(tx, rx, parse_script(SCRIPT), out, "bench")
    assert result.ok, result.reason
    return out


@pytest.fixture(scope="module")
def bench_protocol_tables(bench_protocol_session):
    return _tables(bench_protocol_session)


@pytest.fixture(scope="module")
def bench_protocol_printed(bench_protocol_session):
    return _printed(bench_protocol_session)


def test_a_canopen_session_gives_the_same_report_as_the_bench_protocol(virtual_pair, tmp_path, bench_protocol_tables,
                                                                       bench_protocol_printed):
    tx, rx = virtual_pair
    summary, result = _session(tx, rx, parse_script(SCRIPT), tmp_path, "canopen")
    assert result.ok and result.frames == summary.frames_sent
    assert _tables(tmp_path) == bench_protocol_tables          # the same numbers, to the last bit
    assert _printed(tmp_path) == bench_protocol_printed
    events = [json.loads(line) for line in (tmp_path / EVENTS_FILE).read_text().splitlines()]
    assert [e["type"] for e in events][:2] == ["session_start", "nmt_start"]
    assert sum(e["type"] == "boot_up" for e in events) == 4
    with can.LogReader(tmp_path / RAW_LOG) as reader:   # the same raw log format
        frames = list(reader)
    assert frames[0].arbitration_id == 0x701 and bytes(frames[0].data) == b"\x00"       # boot-up
    # boot-up, then operational heartbeats only: the nodes waited for the logger's NMT start
    assert {bytes(m.data) for m in frames if m.arbitration_id == 0x704} == {b"\x00", b"\x05"}
    assert all(len(m.data) == 5 for m in frames if m.arbitration_id in (0x183, 0x184))  # 9130h + 6150h


def test_a_node_that_stops_by_itself_is_a_dropout_measured_in_time(virtual_pair, tmp_path):
    """Heartbeat supervision: node 2 goes STOPPED for 0.4 s (its heartbeat goes on and says
    so): its data silence is a dropout of exactly the frames it did not send."""
    tx, rx = virtual_pair
    script = parse_script(dict(SCRIPT, faults=[{"at_s": 1.5, "node": 2, "kind": "nmt_stop", "duration_s": 0.4}]))
    summary, result = _session(tx, rx, script, tmp_path, "canopen")
    assert result.ok
    n2 = json.loads((tmp_path / HEALTH_FILE).read_text())["nodes"]["2"]
    assert n2["dropouts"]["data"]["dropouts"] == 1 and n2["timeouts"] == 0
    assert n2["dropouts"]["data"]["missing_frames"] == summary.injected[2]["dropped_data_frames"] == 40
    states = [json.loads(line) for line in (tmp_path / EVENTS_FILE).read_text().splitlines()]
    assert [e["state"] for e in states if e["type"] == "node_state" and e["node"] == 2][-2:] == [4, 5]


def test_cross_process_canopen_over_socketcand_gives_the_same_report(processes, tmp_path, bench_protocol_tables,
                                                                     bench_protocol_printed):
    """`bench emulate --protocol canopen` and `bench log --protocol canopen` as real processes:
    the logger starts the nodes (NMT), the session ends when the server closes."""
    import yaml

    script = tmp_path / "script.yaml"
    script.write_text(yaml.safe_dump(SCRIPT))
    emulator = processes.bench("emulate", "--protocol", "canopen", "--serve-socketcand", "127.0.0.1:0",
                               "--script", str(script), "--speed", "0",
                               stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    port = processes.lines(emulator.stdout).wait_for("server listening on", timeout=60).split()[4].rsplit(":", 1)[1]
    out = tmp_path / "session"
    logger = processes.bench("log", "--protocol", "canopen", "--interface", "socketcand", "--channel", "can0",
                             "--host", "127.0.0.1", "--port", port, "--out", str(out), "--quiet",
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    assert emulator.wait(timeout=120) == 0
    _, stderr = logger.communicate(timeout=120)
    assert logger.returncode == 0 and "stopped: socketcand server closed the connection" in stderr, stderr
    # socketcand carries timestamps in µs, so a step's averaging window may hold one sample more
    # or less than on the virtual bus: the printed report is the same; the numbers move by at most
    # one sample's distance from the mean over the window's ~35 samples (a few thousandths of a
    # degree or a kilogram of sensor noise: 1.25e-4 deg seen), hence 1e-3
    assert _printed(out) == bench_protocol_printed
    got = _tables(out)
    for g, w in zip(got, bench_protocol_tables):
        assert [r["direction"] for r in g["rows"]] == [r["direction"] for r in w["rows"]]
        for rg, rw in zip(g["rows"], w["rows"]):
            assert rg["opening_deg"] == pytest.approx(rw["opening_deg"], rel=1e-5, abs=1e-3)
            assert rg["fd_kg"] == pytest.approx(rw["fd_kg"], rel=1e-5, abs=1e-3)
        assert g["modulus"]["modulus_ex_gpa"] == pytest.approx(w["modulus"]["modulus_ex_gpa"], rel=1e-3)  # a slope: δ over ~5 deg


def test_faults_canopen_cannot_carry_are_refused_before_playing(capsys):
    from ruvifist_hil.cli import main

    assert main(["bench", "emulate", "--protocol", "canopen", "--interface", "virtual", "--channel", "x",
                 "--script", "faults_demo"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ruvifist-hil bench emulate: ") and "bad_checksum, counter_gap, wrong_dlc" in err
    with pytest.raises(ValueError, match="nmt_stop is for --protocol canopen"):
        BenchEmulator(None, parse_script(dict(SCRIPT, faults=[{"at_s": 1, "node": 1, "kind": "nmt_stop",
                                                               "duration_s": 1}])))
