"""Benchmark: CPU instructions the vehicle spends per mission-transfer message (valgrind callgrind).

The wall clock of a shared VM varies more than a 10 % change in the code (bench_mission.py
shows it); instruction counts do not. This runs the sim's own loop (``SimServer.run_once``) in
one process against a scripted ground station on a real UDP socket, with a frozen clock (no
physics steps, no telemetry: only the mission path), once with 1 and once with 3 upload +
download rounds of ``--items`` items, under callgrind; the difference divided by the messages
handled is what one message costs (user space: the kernel's share of the syscalls is not
counted). Baseline, measured the same way in the same run: pymavlink's own decode of a
MISSION_ITEM_INT plus pack of a MISSION_REQUEST_INT, the least a pymavlink-based vehicle would
do per item.

    .venv/bin/python tools/bench/bench_mission_cpu.py [--items 500]

Needs valgrind (Debian package ``valgrind``).
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _vehicle(items: int, rounds: int) -> None:
    """The measured body: ``rounds`` uploads and downloads through the sim's loop."""
    sys.path.insert(0, str(ROOT))
    from pymavlink.dialects.v20 import common as mavlink

    from ruvifist_hil.mission.geo import DEFAULT_HOME
    from ruvifist_hil.mission.items import waypoint_from_local
    from ruvifist_hil.simulator.server import SimServer

    enc = mavlink.MAVLink(None, 255, 190)
    its = [waypoint_from_local(i, 0.5 * i, (i % 7) * 0.3, 1.0 + (i % 5) * 0.1, DEFAULT_HOME) for i in range(items)]
    upload = [bytes(mavlink.MAVLink_mission_count_message(1, 1, items, 0).pack(enc))] + [
        bytes(mavlink.MAVLink_mission_item_int_message(1, 1, it.seq, it.frame, it.command, 0, 1, it.param1,
              it.param2, it.param3, it.param4, it.x, it.y, it.z, 0).pack(enc)) for it in its]
    download = [bytes(mavlink.MAVLink_mission_request_list_message(1, 1, 0).pack(enc))] + [
        bytes(mavlink.MAVLink_mission_request_int_message(1, 1, i, 0).pack(enc)) for i in range(items)]
    with tempfile.TemporaryDirectory() as state:
        srv = SimServer(gcs=["udpin:127.0.0.1:0"], state_dir=state, clock=lambda: 1000.0)
        port = srv.links[0].local_address()[1]
        gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        gcs.setblocking(False)
        answered = 0
        try:
            for _ in range(rounds):
                for frames in (upload, download):
                    for f in frames:
                        gcs.sendto(f, ("127.0.0.1", port))
                        srv.run_once(0.0)  # the vehicle handles it and answers
                        while True:
                            try:
                                gcs.recv(65535)
                                answered += 1
                            except BlockingIOError:
                                break
            stored = len(srv.autopilot.mission.items)
        finally:
            gcs.close()
            srv.close()
        if stored != items or answered < rounds * 2 * (items + 1):  # what was measured must be a transfer
            raise SystemExit(f"vehicle did not take the mission: {stored} items stored, {answered} answers")


def _codec(items: int, rounds: int) -> None:
    """Baseline body: pymavlink decode of an item + pack of a request, per item."""
    from pymavlink.dialects.v20 import common as mavlink

    enc, dec = mavlink.MAVLink(None, 255, 190), mavlink.MAVLink(None, 1, 1)
    item = bytes(mavlink.MAVLink_mission_item_int_message(1, 1, 7, 6, 16, 0, 1, 0.0, 0.5, 0.0, float("nan"),
                                                          437000000, 112000000, -2.0, 0).pack(enc))
    for _ in range(rounds * 2 * (items + 1)):
        dec.decode(bytearray(item))
        mavlink.MAVLink_mission_request_int_message(255, 190, 8, 0).pack(dec)


def _instructions(kind: str, items: int, rounds: int) -> int:
    # a fixed hash seed: set and dict layouts (and so start-up work) the same in every run; one
    # BLAS thread: OpenBLAS's idle workers spin, and valgrind counts a spin by how long it ran
    env = {**os.environ, "PYTHONHASHSEED": "0", "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    out = subprocess.run(["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null", sys.executable,
                          __file__, "--inner", kind, "--items", str(items), "--rounds", str(rounds)],
                         capture_output=True, text=True, check=True, env=env)
    m = re.search(r"Collected\s*:\s*(\d+)", out.stderr)
    if m is None:
        raise SystemExit(f"no instruction count from valgrind:\n{out.stderr[-2000:]}")
    return int(m.group(1))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--items", type=int, default=500)
    ap.add_argument("--inner", choices=("vehicle", "codec"), help=argparse.SUPPRESS)
    ap.add_argument("--rounds", type=int, default=1, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.inner:
        (_vehicle if args.inner == "vehicle" else _codec)(args.items, args.rounds)
        return 0
    if shutil.which("valgrind") is None:
        raise SystemExit("valgrind not found (apt-get install valgrind)")
    for kind in ("vehicle", "codec"):  # once without valgrind: .pyc and numba caches written, not counted
        subprocess.run([sys.executable, __file__, "--inner", kind, "--items", "2"], check=True)
    messages = 2 * 2 * (args.items + 1)  # 2 extra rounds x (upload + download) x (items + 1)
    per = {kind: (_instructions(kind, args.items, 3) - _instructions(kind, args.items, 1)) / messages
           for kind in ("vehicle", "codec")}
    print(f"mission transfer, vehicle side, {args.items} items, instructions per message (callgrind, user space)")
    print(f"  sim loop (receive, mission service, answer)   {per['vehicle']:10.0f}")
    print(f"  pymavlink decode item + pack request (floor)  {per['codec']:10.0f}")
    print(f"  ratio                                         {per['vehicle'] / per['codec']:10.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
