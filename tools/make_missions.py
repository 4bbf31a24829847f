"""Write the four thesis trajectories (ch. 4) as QGroundControl .plan files, and the same as
QGC WPL 110 ``.waypoints`` files (what MAVProxy's ``wp load`` reads), into the package
(``ruvifist_hil/mission/plans/``, shipped with it).

The thesis gives the shapes, not the coordinates; these are the geometry used here (local NED
around DEFAULT_HOME, all at 2 m depth, start at home facing north):

* straight.plan  diagonal straight line (0, 0) -> (10, 10) m (§4.1)
* l_shape.plan   north 10 m, then a 90° right turn and east 10 m (§4.2)
* curve.plan     north 8 m, then a smooth left curve: a quarter circle of radius 5 m, sampled
                 every ~0.5 m (§4.3)
* s_path.plan    cubic S: east = 5 m (3 s^2 - 2 s^3), s = north / 20 m, sampled every 1 m (§4.4)

Run: ``python tools/make_missions.py``.
"""
from __future__ import annotations

import math
from pathlib import Path

from ruvifist_hil.mission.geo import DEFAULT_HOME
from ruvifist_hil.mission.files import save_mission
from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.mission.items import waypoint_from_local

DEPTH_M = 2.0
STOP_RADIUS_M = 0.2  # corners and the end: reached within 0.2 m, at rest
PASS_RADIUS_M = 0.5  # samples of smooth curves: passed through


def straight():
    return [(0.0, 0.0, STOP_RADIUS_M), (10.0, 10.0, STOP_RADIUS_M)]


def l_shape():
    return [(0.0, 0.0, STOP_RADIUS_M), (10.0, 0.0, STOP_RADIUS_M), (10.0, 10.0, STOP_RADIUS_M)]


def curve(straight_m=8.0, radius_m=5.0, samples=16):
    pts = [(0.0, 0.0, STOP_RADIUS_M)]
    pts += [(straight_m * i / 4, 0.0, PASS_RADIUS_M) for i in range(1, 4)]
    for i in range(samples + 1):  # left turn: centre to the west of the straight's end
        a = 0.5 * math.pi * i / samples
        pts.append((straight_m + radius_m * math.sin(a), -radius_m + radius_m * math.cos(a),
                    PASS_RADIUS_M))
    pts[-1] = (*pts[-1][:2], STOP_RADIUS_M)
    return pts


def s_path(length_m=20.0, width_m=5.0, samples=20):
    pts = []
    for i in range(samples + 1):
        s = i / samples
        pts.append((length_m * s, width_m * (3 * s * s - 2 * s ** 3), PASS_RADIUS_M))
    pts[0] = (*pts[0][:2], STOP_RADIUS_M)
    pts[-1] = (*pts[-1][:2], STOP_RADIUS_M)
    return pts


MISSIONS = {"straight": straight, "l_shape": l_shape, "curve": curve, "s_path": s_path}


def main() -> None:
    here = Path(__file__).resolve().parents[1] / "ruvifist_hil" / "mission" / "plans"
    for name, make in MISSIONS.items():
        items = [waypoint_from_local(seq, n, e, DEPTH_M, DEFAULT_HOME, r,
                                     frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT)
                 for seq, (n, e, r) in enumerate(make())]
        save_mission(items, here / f"{name}.plan", DEFAULT_HOME)
        save_mission(items, here / f"{name}.waypoints", DEFAULT_HOME)  # QGC WPL 110: MAVProxy's `wp load`
        print(f"{name}.plan, {name}.waypoints: {len(items)} waypoints")


if __name__ == "__main__":
    main()
