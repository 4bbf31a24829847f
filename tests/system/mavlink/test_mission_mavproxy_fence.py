"""MAVProxy (a real ground station, driven on its console) loads and lists a fence and rally
points: ``fence load/list``, ``rally load/list`` over the mission protocol (mission_type FENCE
and RALLY), a bad fence refused with the spec's code while the old one is kept, ``fence
addhomecircle`` and ``fence enable/disable``. One session."""
import re

import pytest
from ruvifist_hil.mission.items import FENCE, RALLY

from tests.system.mavlink.test_mavproxy import MAVPROXY, mavproxy  # noqa: F401 (the fixture)

# QGC WPL 110 lines as MAVProxy's fence and rally loaders read them: seq current frame command
# p1 p2 p3 p4 lat lon alt autocontinue (a square of 4 inclusion vertices around home, an
# exclusion circle of 3 m, ArduPilot's return point)
FENCE_WPL = """QGC WPL 110
0\t0\t0\t5001\t4\t0\t0\t0\t43.7682\t11.2528\t0\t1
1\t0\t0\t5001\t4\t0\t0\t0\t43.7682\t11.2534\t0\t1
2\t0\t0\t5001\t4\t0\t0\t0\t43.7678\t11.2534\t0\t1
3\t0\t0\t5001\t4\t0\t0\t0\t43.7678\t11.2528\t0\t1
4\t0\t0\t5004\t3\t0\t0\t0\t43.7681\t11.2530\t0\t1
5\t0\t0\t5000\t0\t0\t0\t0\t43.7680\t11.2531\t0\t1
"""
# a polygon that claims 4 vertices and has 3: MAV_MISSION_INVALID_PARAM1 at the last item
BAD_FENCE_WPL = "\n".join(FENCE_WPL.splitlines()[:4]) + "\n"
RALLY_WPL = """QGC WPL 110
0\t0\t3\t5100\t0\t0\t0\t0\t43.7683\t11.2532\t-2\t1
1\t0\t3\t5100\t0\t0\t0\t0\t43.7677\t11.2529\t0\t1
"""


@pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy is a test extra: pip install -e '.[test]'")
def test_mavproxy_fence_and_rally_load_and_list(sim, mavproxy, tmp_path):  # noqa: F811
    for name, text in (("fence.txt", FENCE_WPL), ("bad_fence.txt", BAD_FENCE_WPL), ("rally.txt", RALLY_WPL)):
        (tmp_path / name).write_text(text)
    mp = mavproxy(sim.port(0), modules="fence,rally")
    mp.expect(r"online system 1", timeout=60)
    mission = sim.server.autopilot.mission

    mp.send(f"fence load {tmp_path / 'fence.txt'}")
    mp.expect(r"Loaded 6 fence items")
    mp.expect(r"Got MISSION_ACK: TYPE_FENCE: ACCEPTED")
    assert [(i.command, i.param1, i.mission_type) for i in mission.fence_items] == [
        (5001, 4.0, FENCE)] * 4 + [(5004, 3.0, FENCE), (5000, 0.0, FENCE)]
    assert (mission.fence_items[0].x, mission.fence_items[0].y) == (437682000, 112528000)
    assert mission.items == ()  # the mission is another store

    mp.send("fence list")
    listed = [mp.expect(r"^500[0-4] 0 ") for _ in range(6)]
    assert [int(line.split()[0]) for line in listed] == [5001] * 4 + [5004, 5000]
    lat = float(listed[4].split()[2])
    assert lat == pytest.approx(43.7681, abs=2e-7)

    # a home-centred inclusion circle (ArduPilot's 5005), added to the fence MAVProxy holds
    mp.send("fence addhomecircle 50")
    mp.expect(r"Got MISSION_ACK: TYPE_FENCE: ACCEPTED")
    assert [(i.command, i.param1) for i in mission.fence_items][-1] == (5005, 50.0)
    assert len(mission.fence_items) == 7
    params = sim.server.autopilot.params
    mp.send("fence disable")  # MAV_CMD_DO_FENCE_ENABLE 0: FENCE_ENABLE 0, the fence kept
    mp.expect(r"Got COMMAND_ACK: DO_FENCE_ENABLE: ACCEPTED")
    assert params["FENCE_ENABLE"] == 0 and not sim.server.autopilot.fence.checking
    mp.send("fence enable")
    mp.expect(r"Got COMMAND_ACK: DO_FENCE_ENABLE: ACCEPTED")
    assert params["FENCE_ENABLE"] == 1 and len(mission.fence_items) == 7

    mp.send(f"fence load {tmp_path / 'bad_fence.txt'}")
    mp.expect(r"Got MISSION_ACK: TYPE_FENCE: INVALID_PARAM1")
    mp.expect(r"Fence rejected, item 0: polygon of 4 vertices")
    assert len(mission.fence_items) == 7  # the old fence kept

    mp.send(f"rally load {tmp_path / 'rally.txt'}")
    mp.expect(r"Got MISSION_ACK: TYPE_RALLY: ACCEPTED")
    assert [(i.command, i.z, i.mission_type) for i in mission.rally_items] == [(5100, -2.0, RALLY), (5100, 0.0, RALLY)]
    mp.send("rally list")
    listed = [mp.expect(r"^5100 3 ") for _ in range(2)]
    assert [float(line.split()[4]) for line in listed] == [-2.0, 0.0]
    assert len(mission.fence_items) == 7 and not any(re.search(r"Traceback", line) for line in mp.drain())
