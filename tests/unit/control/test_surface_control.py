"""The controller at the sea surface (sim/surface.py): it floats there, it never flies out."""
import numpy as np
import pytest

import sim
from ruvifist_hil.control.controller import Controller
from ruvifist_hil.control.guidance.path import path_from_mission
from ruvifist_hil.mission.geo import DEFAULT_HOME
from ruvifist_hil.mission.items import waypoint_from_local
from ruvifist_hil.offline import COL_THRUST, COL_X, run_offline
from sim import surface


@pytest.fixture(scope="module")
def vehicle():
    return sim.load_vehicle()


def mission(*points):
    return [waypoint_from_local(i, n, e, d, DEFAULT_HOME) for i, (n, e, d) in enumerate(points)]


def test_a_mission_that_ends_at_the_surface_ends_afloat(vehicle):
    result = run_offline(mission((0, 0, 1.5), (8, 0, 1.5), (16, 0, 0.0)), vehicle=vehicle)
    assert result.metrics["completed"], result.metrics["stop_reason"]
    z = result.record[:, COL_X + 2]
    draft = surface.floating_draft(vehicle)
    assert result.metrics["min_depth_m"] > draft - 0.01  # never lifted out of the water
    # holding the last waypoint: it rises to the surface, the depth loop lets go, it floats
    end = sim.Plant(vehicle, x0=result.record[-1, COL_X:COL_X + 13])
    controller = Controller.for_vehicle(path_from_mission(mission((16, 0, 0.0)), DEFAULT_HOME), vehicle)
    for k in range(3000):
        pwm, _ = controller.step(k * 0.01, end.x)
        end.set_pwm(pwm)
        end.step()
    assert end.x[2] == pytest.approx(draft, abs=5e-3)
    assert abs(end.x[9]) < 1e-3
    assert z.max() < 1.6


def test_hold_at_the_surface_stays_at_the_surface_with_the_vertical_thrusters_idle(vehicle):
    """A target above the surface (say 3 m up) is the surface: no thrust to lift the hull out."""
    plant = sim.Plant(vehicle)  # afloat
    controller = Controller.for_vehicle(path_from_mission(mission((0, 0, -3.0)), DEFAULT_HOME), vehicle)
    forces = []
    for k in range(2000):
        pwm, _ = controller.step(k * 0.01, plant.x)
        plant.set_pwm(pwm)
        plant.step()
        forces.append(plant.thrust_n[4:].copy())
    assert plant.x[2] == pytest.approx(surface.floating_draft(vehicle), abs=2e-3)
    assert np.abs(np.array(forces[-500:])).sum(axis=1).max() < 1.0  # 5-8 idle (N, all four)
    assert controller.diagnostics()["depth_ref_m"] == pytest.approx(controller.params["surface_depth_m"])


def test_from_the_surface_the_vehicle_dives_to_the_first_waypoint(vehicle):
    result = run_offline(mission((0, 0, 0.0), (20, 0, 2.0), (25, 0, 2.0)), vehicle=vehicle)
    assert result.metrics["completed"], result.metrics["stop_reason"]
    assert result.record[0, COL_X + 2] == pytest.approx(surface.floating_draft(vehicle))  # started afloat
    assert result.metrics["max_depth_m"] > 1.8
    assert np.all(np.isfinite(result.record[:, COL_THRUST:COL_THRUST + 8]))
