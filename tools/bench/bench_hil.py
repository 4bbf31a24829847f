"""Lockstep HIL speed: the full loop (sim process + controller process) against its floor.

    .venv/bin/python tools/bench/bench_hil.py [--mission tools/missions/s_path.plan] [--floor-steps 20000]

The floor is what one lockstep step cannot avoid, measured in the same run on the same
loopback: the sim side packs the three state messages of a step (HIL_STATE_QUATERNION,
HIL_SENSOR, ODOMETRY) and sends them in one datagram, as the sim does; an echo process parses
them and answers one packed HIL_ACTUATOR_CONTROLS, which the sim side parses. The HIL figure is the demo's own
lockstep run of the mission (physics and control at 100 Hz): steps per second of wall time
from MISSION_START to the last waypoint.
"""
from __future__ import annotations

import argparse
import math
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

ECHO = r"""
import socket, sys
from pymavlink.dialects.v20 import common as mavlink
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", 0))
print(s.getsockname()[1], flush=True)
mav = mavlink.MAVLink(None, 1, 191); mav.robust_parsing = True
while True:
    d, a = s.recvfrom(65535)
    if d == b"quit": break
    for m in mav.parse_buffer(d) or []:
        if m.get_type() == "ODOMETRY":
            cmd = mavlink.MAVLink_hil_actuator_controls_message(m.time_usec, [0.1] * 8 + [0.0] * 8, 0, 2)
            s.sendto(cmd.pack(mav), a)
"""


def floor_steps_per_s(steps: int) -> float:
    from pymavlink.dialects.v20 import common as mavlink

    echo = subprocess.Popen([sys.executable, "-c", ECHO], stdout=subprocess.PIPE, text=True)
    try:
        port = int(echo.stdout.readline())
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.connect(("127.0.0.1", port))
        mav = mavlink.MAVLink(None, 1, 1)
        rx = mavlink.MAVLink(None, 255, 0)
        nan = [math.nan] * 21
        t0 = time.perf_counter()
        for k in range(steps):
            tu = k * 10_000
            msgs = [
                mavlink.MAVLink_hil_state_quaternion_message(tu, [1.0, 0, 0, 0], 0.1, 0.2, 0.3, 437680000,
                                                             112531000, -1000, 10, 20, 30, 40, 40, 1, 2, 3),
                mavlink.MAVLink_hil_sensor_message(tu, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.01, 0.4,
                                                   1113.0, 0.0, -1.0, 15.0, 0x1FFF, 0),
                mavlink.MAVLink_odometry_message(tu, 1, 12, 1.0, 2.0, 3.0, [1.0, 0, 0, 0], 0.5, 0.0, 0.0,
                                                 0.0, 0.0, 0.1, nan, nan, 0, 0, 100),
            ]
            s.send(b"".join(m.pack(mav) for m in msgs))  # one datagram, as the sim sends them
            reply = rx.parse_buffer(s.recv(65535))
            assert reply and reply[0].time_usec == tu
        return steps / (time.perf_counter() - t0)
    finally:
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM).sendto(b"quit", ("127.0.0.1", port))
        echo.wait(5)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mission", type=Path, default=ROOT / "tools" / "missions" / "s_path.plan")
    parser.add_argument("--floor-steps", type=int, default=20_000)
    args = parser.parse_args()
    sys.path.insert(0, str(ROOT))
    from ruvifist_hil.hil_demo import run_demo

    floor = floor_steps_per_s(args.floor_steps)
    with tempfile.TemporaryDirectory() as tmp:
        result = run_demo(args.mission, Path(tmp))
    m = result.metrics
    hil = m.get("steps_per_s", float("nan"))
    print(f"{'what':<58} {'steps/s':>9} {'x real time':>11}")
    print(f"{'floor: 1 UDP round trip + pack/parse of a step messages':<58} {floor:>9.0f} {floor / 100:>10.1f}x")
    print(f"{'lockstep HIL, sim + controller processes (' + args.mission.stem + ')':<58} {hil:>9.0f} {hil / 100:>10.1f}x")
    print(f"HIL / floor = {floor / hil:.2f}x slower than the floor (goal <= 3x; goal >= 5000 steps/s); "
          f"mission {'completed' if result.completed else 'NOT completed'}, {m.get('steps', 0)} steps")
    return 0


if __name__ == "__main__":
    sys.exit(main())
