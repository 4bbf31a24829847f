"""The packaged missions: each .plan has a QGC WPL 110 twin (MAVProxy's `wp load` format) with
the same items, and tools/make_missions.py writes both."""
from ruvifist_hil.mission.files import load_mission
from ruvifist_hil.mission.items import same_mission
from ruvifist_hil.mission.plans import NAMES, packaged


def test_every_packaged_plan_has_a_waypoints_twin_with_the_same_items():
    for name in NAMES:
        plan = packaged(name)
        twin = plan.with_suffix(".waypoints")
        assert twin.read_text().startswith("QGC WPL 110")
        assert same_mission(load_mission(twin), load_mission(plan)), name
