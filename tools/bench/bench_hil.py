"""Lockstep HIL speed: the full loop (sim process + controller process) against its floor.

    .venv/bin/python tools/bench/bench_hil.py [--mission tools/missions/s_path.plan] [--floor-steps 20000] [--repeat 3]

The floor is what one lockstep step cannot avoid, measured in the same run on the same loopback
with the same codec and the same waiting as the loop (``FastCodec``, ``wait_readable`` polling):
the sim side packs ODOMETRY and sends it; an echo process parses it and answers one packed
HIL_ACTUATOR_CONTROLS, which the sim side parses - the messages the demo's loop exchanges, its
controller having turned HIL_STATE_QUATERNION and HIL_SENSOR off (SET_MESSAGE_INTERVAL). For
reference, as measured before that: the 4-message floor (those two packed into a second
datagram and parsed too), the same with only ODOMETRY parsed, and the 4-message floor the plain
way (pymavlink's codec, sleeping in ``select``). No physics, no control, no services, no .tlog.
The HIL figure is the demo's own lockstep run of the mission (physics and control at 100 Hz,
.tlog on, a ground station reading telemetry): steps per second of wall time from MISSION_START
to the last waypoint.
"""
from __future__ import annotations

import argparse
import math
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

ECHO = r"""
import socket, sys
sys.path.insert(0, sys.argv[1])
fast, parse_all = sys.argv[2] == "fast", sys.argv[3] == "all"
from pymavlink.dialects.v20 import common as mavlink
from ruvifist_hil.mavlink.fastpath import HIL_MESSAGES, FastCodec
from ruvifist_hil.mavlink.transport import LOCKSTEP_SPIN_S, wait_readable
codec = FastCodec(HIL_MESSAGES)
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", 0)); s.setblocking(False)
print(s.getsockname()[1], flush=True)
mav = mavlink.MAVLink(None, 1, 191); mav.robust_parsing = True
controls = [0.1] * 8 + [0.0] * 8
while True:
    wait_readable([s.fileno()], 10.0, LOCKSTEP_SPIN_S if fast else 0.0)  # spin 0: plain select
    try:
        d, a = s.recvfrom(65535)
    except BlockingIOError:
        continue
    if d == b"quit": break
    if (d[7] | d[8] << 8 | d[9] << 16) != mavlink.MAVLINK_MSG_ID_ODOMETRY:
        if parse_all:  # the truth + sensor datagram: two frames
            n = 12 + d[1]
            for frame in (d[:n], d[n:]):
                codec.decode(frame) if fast else mav.decode(bytearray(frame))
        continue
    m = codec.decode(d) if fast else mav.decode(bytearray(d))
    cmd = mavlink.MAVLink_hil_actuator_controls_message(m.time_usec, controls, 0, 2)
    s.sendto(codec.pack(cmd, mav) if fast else cmd.pack(mav), a)
    mav.seq = (mav.seq + 1) % 256
"""


def floor_steps_per_s(steps: int, fast: bool, parse_all: bool = True, extras: bool = True) -> float:
    """Steps per second of the bare exchange (see the module docstring); ``parse_all=False``: the
    echo parses only the ODOMETRY it answers; ``extras=False``: HIL_STATE_QUATERNION and
    HIL_SENSOR are not sent at all (what our controller asks the sim for)."""
    from pymavlink.dialects.v20 import common as mavlink

    from ruvifist_hil.mavlink.fastpath import HIL_MESSAGES, FastCodec
    from ruvifist_hil.mavlink.transport import LOCKSTEP_SPIN_S, wait_readable

    codec = FastCodec(HIL_MESSAGES)
    echo = subprocess.Popen([sys.executable, "-c", ECHO, str(ROOT), "fast" if fast else "plain",
                             "all" if parse_all else "odometry"],
                            stdout=subprocess.PIPE, text=True)
    try:
        port = int(echo.stdout.readline())
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.connect(("127.0.0.1", port))
        s.setblocking(False)
        mav = mavlink.MAVLink(None, 1, 1)
        rx = mavlink.MAVLink(None, 255, 0)

        def pack(m):
            buf = codec.pack(m, mav) if fast else m.pack(mav)
            mav.seq = (mav.seq + 1) % 256
            return buf

        nan = [math.nan] + [0.0] * 20
        t0 = time.perf_counter()
        for k in range(steps):
            tu = k * 10_000
            s.send(pack(mavlink.MAVLink_odometry_message(tu, 1, 12, 1.0, 2.0, 3.0, [1.0, 0, 0, 0], 0.5, 0.0,
                                                         0.0, 0.0, 0.0, 0.1, nan, nan, 0, 0, 100)))
            if extras:
                s.send(pack(mavlink.MAVLink_hil_state_quaternion_message(
                    tu, [1.0, 0, 0, 0], 0.1, 0.2, 0.3, 437680000, 112531000, -1000, 10, 20, 30, 40, 40, 1, 2, 3))
                    + pack(mavlink.MAVLink_hil_sensor_message(tu, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.01,
                                                              0.4, 1113.0, 0.0, -1.0, 15.0, 0x1FFF, 0)))
            while True:
                wait_readable([s.fileno()], 10.0, LOCKSTEP_SPIN_S if fast else 0.0)  # spin 0: plain select
                try:
                    data = s.recv(65535)
                    break
                except BlockingIOError:
                    continue
            reply = codec.decode(data) if fast else rx.decode(bytearray(data))
            assert reply.time_usec == tu
        return steps / (time.perf_counter() - t0)
    finally:
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM).sendto(b"quit", ("127.0.0.1", port))
        echo.wait(5)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mission", type=Path, default=ROOT / "ruvifist_hil" / "mission" / "plans" / "s_path.plan")
    parser.add_argument("--floor-steps", type=int, default=20_000)
    parser.add_argument("--repeat", type=int, default=3, help="HIL runs (best and median reported)")
    args = parser.parse_args()
    sys.path.insert(0, str(ROOT))
    from ruvifist_hil.hil_demo import run_demo

    floor = floor_steps_per_s(args.floor_steps, fast=True, extras=False)
    four = floor_steps_per_s(args.floor_steps, fast=True)
    tight = floor_steps_per_s(args.floor_steps, fast=True, parse_all=False)
    plain = floor_steps_per_s(args.floor_steps, fast=False)
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeat):
            result = run_demo(args.mission, Path(tmp) / str(i))
            if not result.completed:
                print(f"run {i}: mission NOT completed", file=sys.stderr)
                return 1
            runs.append(result.metrics["steps_per_s"])
    hil, med = max(runs), statistics.median(runs)
    rows = (("floor: 1 round trip, ODOMETRY out, HIL_ACTUATOR_CONTROLS back (same codec/polling)", floor),
            ("  4 messages: HIL_STATE_QUATERNION + HIL_SENSOR sent and parsed too", four),
            ("  4 sent, only ODOMETRY and HIL_ACTUATOR_CONTROLS parsed", tight),
            ("  4 messages, plain: pymavlink codec, sleeping in select", plain),
            (f"lockstep HIL, sim + controller processes ({args.mission.stem}), best of {args.repeat}", hil),
            ("  median", med))
    print(f"{'what':<84} {'steps/s':>8} {'x real time':>11}")
    for name, v in rows:
        print(f"{name:<84} {v:>8.0f} {v / 100:>10.1f}x")
    print(f"HIL (best) is {floor / hil:.2f}x slower than the floor of the messages it exchanges (goal <= 3x; "
          f"{four / hil:.2f}x the 4-message floor) at {hil:.0f} steps/s (goal >= 5000); "
          f"{result.metrics.get('steps', 0)} steps per run")
    return 0


if __name__ == "__main__":
    sys.exit(main())
