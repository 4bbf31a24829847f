"""MAVSDK flies a mission end to end: its own QGC .plan importer, upload, start, arm, and its
mission-progress stream, against the sim and controller processes (lockstep)."""
import queue

from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.mission_raw import MissionRaw
from mavsdk.plugins.param import Param

from ruvifist_hil.mission.files import load_mission_with_home

from tests.support.hil import MISSIONS, START_S


def test_mavsdk_imports_the_plan_uploads_starts_and_follows_it_to_the_end(rig):
    r = rig()
    plan = MISSIONS / "straight.plan"
    _, home = load_mission_with_home(plan)
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert m.add_any_connection(f"udpout://127.0.0.1:{r.gcs_port}") == ConnectionResult.SUCCESS
        system = m.first_autopilot(timeout_s=START_S)
        assert system is not None
        params, mission, action = Param(system), MissionRaw(system), Action(system)
        for name, value in (("HOME_LAT", home.lat_deg), ("HOME_LON", home.lon_deg), ("HOME_ALT", home.alt_m)):
            params.set_param_float(name, value)
        items = mission.import_qgroundcontrol_mission(str(plan)).mission_items
        assert len(items) >= 2
        progress: queue.Queue = queue.Queue()
        mission.subscribe_mission_progress(lambda p, _: progress.put((p.current, p.total)))
        mission.upload_mission(items)
        mission.start_mission()
        action.arm()
        seen = []
        while not seen or seen[-1] != (len(items), len(items)):  # MAVSDK: current == total at the end
            seen.append(progress.get(timeout=240.0))
        currents = [c for c, _ in seen]
        assert currents == sorted(currents) and currents[-1] == len(items)  # monotone, to the end
    finally:
        m.destroy()
