"""Benchmark: 1000-item mission upload and download against the sim process over UDP loopback.

The sim runs as its own process (``ruvifist-hil sim``, physics stepping at 100 Hz in real time
meanwhile); the ground stations - pymavlink's codec on a plain UDP socket (waiting in select, or
polling), the sim's fast codec, a minimal script on pymavlink's mavutil connection layer and the
project's ground station on it (:class:`~ruvifist_hil.mavlink.client.GroundStation`, the demo's
and the tests'), MAVSDK's C++ client - get one request answered at a time, as the mission
protocol prescribes. For scale, the same run measures a bare UDP round trip to an echo process
(same interpreter, same loopback), and prints time per item next to it.

    .venv/bin/python tools/bench/bench_mission.py [--items 1000] [--repeat 9]
"""
from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from ruvifist_hil.launch import cli, read_line, spawn, stop  # noqa: E402
from ruvifist_hil.mission.geo import DEFAULT_HOME  # noqa: E402
from ruvifist_hil.mavlink.fastpath import HOT_MESSAGES, FastCodec  # noqa: E402
from ruvifist_hil.mavlink.link import single_frame  # noqa: E402
from ruvifist_hil.mavlink.transport import LOCKSTEP_SPIN_S, wait_readable  # noqa: E402
from ruvifist_hil.mission.items import waypoint_from_local  # noqa: E402
from ruvifist_hil.waiting import WaitNotice  # noqa: E402

ECHO = """
import socket, sys
poll = sys.argv[1] == "poll"
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", 0)); s.setblocking(not poll)
print(s.getsockname()[1], flush=True)
while True:
    try:
        d, a = s.recvfrom(65535)
    except BlockingIOError:
        continue
    if d == b"quit": break
    s.sendto(d, a)
"""


def start_echo(mode: str) -> tuple[subprocess.Popen, int]:
    p = spawn([sys.executable, "-c", ECHO, mode], stdout=subprocess.PIPE, text=True)
    return p, int(read_line(p, 30.0, WaitNotice(lambda text: None)))


def bare_rtt(port: int, n: int, size: int = 51, poll: bool = False) -> float:
    """Median bare UDP round trip, s (payload the size of a MISSION_ITEM_INT frame); ``poll``: both
    ends poll instead of sleeping in recv (the echo must have been started with "poll")."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setblocking(not poll)
    payload = bytes(size)
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        s.sendto(payload, ("127.0.0.1", port))
        while True:
            try:
                s.recv(65535)
                break
            except BlockingIOError:
                continue
        times.append(time.perf_counter() - t0)
    s.close()
    return statistics.median(times)


def codec_floor(n: int = 2000) -> float:
    """pymavlink work one item costs at least, s: pack + decode of a MISSION_REQUEST_INT and of
    a MISSION_ITEM_INT (each side does half of it), measured in this process."""
    enc, dec = mavlink.MAVLink(None, 1, 1), mavlink.MAVLink(None, 255, 190)
    it = waypoint_from_local(7, 3.0, 1.0, 2.0, DEFAULT_HOME)
    req = mavlink.MAVLink_mission_request_int_message(255, 190, 7, 0)
    item = mavlink.MAVLink_mission_item_int_message(1, 1, 7, it.frame, it.command, 0, 1, it.param1,
                                                    it.param2, it.param3, it.param4, it.x, it.y, it.z, 0)
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(n):
            dec.decode(bytearray(req.pack(enc)))
            dec.decode(bytearray(item.pack(enc)))
        best = min(best, (time.perf_counter() - t0) / n)
    return best


class Gcs:
    """Ground station: pymavlink codec on a UDP socket (``fast=True``: the sim's own fast codec for
    the mission messages, to show what the vehicle side costs without pymavlink's client cost;
    ``poll=True``: polls for the answer instead of sleeping in select, as the sim does during a
    transfer - waking a sleeping process costs about a bare round trip on this VM).
    Deliberately minimal (no retries, no checks): it times the vehicle, not mavlink/mission_client.py."""

    def __init__(self, port: int, fast: bool = False, poll: bool = False) -> None:
        self.fast = FastCodec(HOT_MESSAGES) if fast else None
        self.spin_s = LOCKSTEP_SPIN_S if poll else 0.0
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.addr = ("127.0.0.1", port)
        self.enc = mavlink.MAVLink(None, 255, 190)
        self.dec = mavlink.MAVLink(None, 255, 190)
        self.dec.robust_parsing = True
        self.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))

    def send(self, msg) -> None:
        buf = self.fast.pack(msg, self.enc) if self.fast else None
        self.sock.sendto(buf or msg.pack(self.enc), self.addr)
        self.enc.seq = (self.enc.seq + 1) % 256

    def recv(self, ids: set[int], timeout: float = 5.0):
        deadline = time.monotonic() + timeout
        while True:
            r = wait_readable([self.sock.fileno()], max(0.0, deadline - time.monotonic()), self.spin_s)
            if not r:
                raise TimeoutError("vehicle silent")
            data = self.sock.recv(65535)
            # one frame per datagram (as the sim sends): pymavlink's decode() directly
            m = self.fast.decode(data) if self.fast else None
            msgs = [m] if m is not None else [self.dec.decode(bytearray(data))] if single_frame(data) else (
                self.dec.parse_buffer(data) or [])
            for m in msgs:
                if m.get_msgId() in ids:
                    return m

    @staticmethod
    def load(items) -> list:
        """The mission as MISSION_ITEM_INT messages, built before an upload starts (as pymavlink's
        MAVWPLoader and MAVProxy's ``wp load`` hold a mission)."""
        return [mavlink.MAVLink_mission_item_int_message(
            1, 1, it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1, it.param2,
            it.param3, it.param4, it.x, it.y, it.z, 0) for it in items]

    def upload(self, msgs: list) -> int:
        req = {mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT, mavlink.MAVLINK_MSG_ID_MISSION_ACK}
        self.send(mavlink.MAVLink_mission_count_message(1, 1, len(msgs), 0))
        while True:
            m = self.recv(req)
            if m.get_msgId() == mavlink.MAVLINK_MSG_ID_MISSION_ACK:
                return m.type
            self.send(msgs[m.seq])

    def download(self) -> int:
        self.send(mavlink.MAVLink_mission_request_list_message(1, 1, 0))
        n = self.recv({mavlink.MAVLINK_MSG_ID_MISSION_COUNT}).count
        want = {mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT}
        for seq in range(n):
            self.send(mavlink.MAVLink_mission_request_int_message(1, 1, seq, 0))
            while self.recv(want).seq != seq:
                pass
        self.send(mavlink.MAVLink_mission_ack_message(1, 1, 0, 0))
        return n


def mavutil_times(port: int, msgs: list, repeat: int) -> tuple[list[float], list[float]]:
    """Upload and download times of a minimal script on pymavlink's own connection layer
    (``mavutil.mavlink_connection`` + ``recv_match``, as pymavlink scripts and MAVProxy read; no
    checks, no retries): the floor of a mavutil client, measured beside the project's."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
    try:
        conn.mav.heartbeat_send(6, 8, 0, 0, 0)
        ups, downs = [], []
        for _ in range(repeat):
            t0 = time.perf_counter()
            conn.mav.mission_count_send(1, 1, len(msgs), 0)
            while True:
                m = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True, timeout=5)
                if m is None:
                    raise SystemExit("mavutil upload: vehicle silent")
                if m.get_type() == "MISSION_ACK":
                    assert m.type == mavlink.MAV_MISSION_ACCEPTED, m
                    break
                conn.mav.send(msgs[m.seq])
            ups.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            conn.mav.mission_request_list_send(1, 1, 0)
            n = conn.recv_match(type="MISSION_COUNT", blocking=True, timeout=5).count
            for seq in range(n):
                conn.mav.mission_request_int_send(1, 1, seq, 0)
                while conn.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=5).seq != seq:
                    pass
            conn.mav.mission_ack_send(1, 1, 0, 0)
            downs.append(time.perf_counter() - t0)
            assert n == len(msgs)
        return ups, downs
    finally:
        conn.close()


def _timed_transfers(upload, download, n: int, repeat: int) -> tuple[list[float], list[float]]:
    """Wall times of ``repeat`` uploads and downloads by a client's own calls; each download
    must return the ``n`` items."""
    ups, downs = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        upload()
        ups.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        got = download()
        downs.append(time.perf_counter() - t0)
        assert len(got) == n
    return ups, downs


def ground_station_times(port: int, items, repeat: int) -> tuple[list[float], list[float]]:
    """Upload and download times of the project's ground station (``GroundStation``, the demo's
    and the tests': mavutil + ``recv_match`` driving the sans-IO transfers of mission_client.py,
    with their checks, timeouts and retries)."""
    from ruvifist_hil.mavlink.client import GroundStation

    gcs = GroundStation(f"udpout:127.0.0.1:{port}")
    try:
        gcs.wait_heartbeat(30.0)
        return _timed_transfers(lambda: gcs.upload(items), gcs.download, len(items), repeat)
    finally:
        gcs.close()


def mavsdk_times(port: int, items, repeat: int) -> tuple[list[float], list[float]]:
    """Upload and download times of MAVSDK's own C++ client (``mavsdk`` 4.x, MissionRaw)."""
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.mission_raw import MissionItem, MissionRaw

    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        m.add_any_connection(f"udpout://127.0.0.1:{port}")
        system = m.first_autopilot(timeout_s=30.0)
        if system is None:
            raise SystemExit("MAVSDK did not find the sim")
        mission = MissionRaw(system)
        mitems = [MissionItem(it.seq, it.frame, it.command, 1 if it.seq == 0 else 0, it.autocontinue,
                              it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, 0) for it in items]
        return _timed_transfers(lambda: mission.upload_mission(mitems), mission.download_mission,
                                len(items), repeat)
    finally:
        m.destroy()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--items", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=9)
    ap.add_argument("--json", action="store_true", help="print the figures as JSON too")
    args = ap.parse_args(argv)
    items = [waypoint_from_local(i, 0.5 * i, (i % 7) * 0.3, 1.0 + (i % 5) * 0.1, DEFAULT_HOME)
             for i in range(args.items)]
    variants = (("pymavlink GCS, select", False, False), ("pymavlink GCS, polling", False, True),
                ("fast GCS, polling", True, True))
    times = {name: ([], []) for name, _, _ in variants}
    rtts, prtts = [], []
    for _ in range(3):  # before the sim starts: a polling echo keeps a core busy
        for mode, out in (("block", rtts), ("poll", prtts)):
            echo, echo_port = start_echo(mode)
            try:
                out.append(bare_rtt(echo_port, args.items, poll=mode == "poll"))
            finally:
                socket.socket(socket.AF_INET, socket.SOCK_DGRAM).sendto(b"quit", ("127.0.0.1", echo_port))
                stop(echo, 5.0)
    with tempfile.TemporaryDirectory() as state:
        sim = None
        try:
            sim = spawn(cli("sim", "--gcs", "udpin:127.0.0.1:0", "--state-dir", state), stdout=subprocess.PIPE,
                        stderr=subprocess.DEVNULL, text=True)
            line = read_line(sim, 120.0, WaitNotice(lambda text: print(text, file=sys.stderr)))
            port = json.loads(line)["links"][0]["address"][1]
            gcss = {name: Gcs(port, fast, poll) for name, fast, poll in variants}
            loaded = Gcs.load(items)
            for g in gcss.values():
                g.download()  # warm-up (and the sim learns our addresses)
            for _ in range(args.repeat):
                for name, g in gcss.items():
                    ups, downs = times[name]
                    t0 = time.perf_counter()
                    result = g.upload(loaded)
                    ups.append(time.perf_counter() - t0)
                    assert result == mavlink.MAV_MISSION_ACCEPTED, result
                    t0 = time.perf_counter()
                    assert g.download() == args.items
                    downs.append(time.perf_counter() - t0)
            times["pymavlink mavutil, select"] = mavutil_times(port, loaded, args.repeat)
            times["GroundStation, mavutil"] = ground_station_times(port, items, args.repeat)
            times["MAVSDK (C++ client)"] = mavsdk_times(port, items, args.repeat)
        finally:
            if sim is not None:
                stop(sim, 5.0)
    rtt, prtt = statistics.median(rtts), statistics.median(prtts)
    codec = codec_floor()
    n = args.items
    print(f"mission transfer, {n} items, UDP loopback, sim process stepping physics at 100 Hz "
          f"(best of {args.repeat}; medians in brackets)")
    print(f"{'':37}{'total s':>9}{'per item us':>13}{'x bare RTT':>12}")
    for name, _, poll in variants + (("pymavlink mavutil, select", False, False), ("GroundStation, mavutil", False, False),
                                     ("MAVSDK (C++ client)", True, True)):
        ups, downs = times[name]
        r = prtt if poll else rtt
        for what, v in (("upload", ups), ("download", downs)):
            best = min(v)
            print(f"{what + ', ' + name:37}{best:9.3f}{best / n * 1e6:13.1f}{best / n / r:12.1f}"
                  f"   [{statistics.median(v):.3f} s]")
    print(f"bare UDP round trip: {rtt * 1e6:.1f} us sleeping in recv, {prtt * 1e6:.1f} us polling; pymavlink "
          f"pack + decode of one request and one item: {codec * 1e6:.1f} us")
    print(f"floor per item (pymavlink GCS, polling): {(prtt + codec / 2) * 1e6:.1f} us = the polling round "
          f"trip + the GCS's half of the codec -> {(prtt + codec / 2) * n:.3f} s per {n} items")
    print("goal: <= 0.040 s each way (MAVSDK C++ mission server: 0.042 s up / 0.038 s down)")
    if args.json:
        out = {"items": n, "bare_rtt_s": rtt, "bare_rtt_polling_s": prtt, "codec_floor_s": codec}
        for name in times:
            key = name.replace(", ", "_").replace(" ", "_").replace("(", "").replace(")", "").replace("+", "p")
            out[key + "_upload_s"], out[key + "_download_s"] = min(times[name][0]), min(times[name][1])
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
