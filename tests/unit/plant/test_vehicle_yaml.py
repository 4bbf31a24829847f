"""Vehicle YAML: the shipped file is table 2.2, and every kind of wrong file is named clearly."""
import copy

import numpy as np
import pytest
import yaml

import sim
from sim.vehicle import DEFAULT_VEHICLE, VehicleConfigError, vehicle_from_dict

BASE = yaml.safe_load(DEFAULT_VEHICLE.read_text())


def edited(path, value):
    tree = copy.deepcopy(BASE)
    node = tree
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[k]
    if value is DELETE:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return tree


DELETE = object()


def test_shipped_vehicle_is_table_2_2(ruvifist):
    assert ruvifist.m == 90.0 and ruvifist.B - ruvifist.W == pytest.approx(12.2)
    assert np.allclose(np.diag(ruvifist.M), [90.5, 90.5, 90.5, 4.35, 21.45, 24.01])
    assert ruvifist.tcm.shape == (6, 8)
    assert np.all(ruvifist.tcm[1] == 0)  # sway is unactuated
    assert list(ruvifist.tcm[0, :4]) == [1, 1, -1, -1]  # thrusters 3 and 4 push backwards
    assert ruvifist.voltage_v == 16.0


@pytest.mark.parametrize("path, value, message", [
    ("rigid_body.mass_kg", DELETE, r"missing key 'rigid_body.mass_kg'"),
    ("rigid_body.mass_kg", "ninety", r"'rigid_body.mass_kg' is 'ninety' \(str\); expected a number"),
    ("rigid_body.mass_kg", -90.0, r"'rigid_body.mass_kg' is -90.0; expected a positive number"),
    ("rigid_body.inertia_kg_m2.Iy", 0.0, r"'rigid_body.inertia_kg_m2.Iy' is 0.0; expected a positive"),
    ("damping.linear", [1, 2, 3], r"'damping.linear' has shape 3; expected 6"),
    ("damping.quadratic", [1, 2, 3, 4, 5, -6], r"expected magnitudes >= 0"),
    ("thrust_configuration", [[1] * 8] * 5, r"'thrust_configuration' has shape 5x8; expected 6x8"),
    ("thrust_configuration", [[1] * 7] * 6, r"has shape 6x7; expected 6x8"),
    ("thrusters.supply_voltage_v", 48.0, r"covers 10-20 V"),
    ("thrusters.time_constant_s", True, r"\(bool\); expected a number"),
    ("added_mass", [0.5, 0.5, float("nan"), 0.5, 0.5, 0.5], r"expected finite numbers"),
    # the free surface (sim/surface.py)
    ("hull.height_m", 0.30, r"displaces rho g V = 1883.5 N, but 'rigid_body.buoyancy_n' is 895.1 N;"
                            r" make them agree within 2 % \(height 0.1426 m would\)"),
    ("hull.center_m", [0.0, 0.0, 0.05], r"'hull.center_m' \[0.0, 0.0, 0.05\] is not 'rigid_body.center_of_buoyancy_m'"),
    ("hull.strips", [16, 0], r"'hull.strips' is \[16, 0\]; expected \[columns along x, columns along y\]"),
    ("hull.length_m", DELETE, r"missing key 'hull.length_m'"),
    ("thrusters.positions_m", [[0.3, -0.4, 0.0]] * 8, r"thruster 2 at \[0.3, -0.4, 0.0\] m with direction "
                                                       r"\[1.0, 0.0, 0.0\] gives moment \[0.0, 0.0, 0.4\]"),
    ("water.bottom_depth_m", -5.0, r"'water.bottom_depth_m' is -5.0; expected a positive number"),
    ("water.bottom_contact.damping_ratio", -1.0, r"expected a number >= 0"),
    ("sensors.gps_antenna_m", [0, 0], r"'sensors.gps_antenna_m' has shape 2; expected 3"),
])
def test_wrong_files_name_key_value_and_expectation(path, value, message):
    with pytest.raises(VehicleConfigError, match=message):
        vehicle_from_dict(edited(path, value), source="test.yaml")


def test_mass_matrix_must_be_positive_definite():
    # CG 0.5 m off CO with Ix = 3.85 kg m²: m z_G² = 22.5 > Ix, so M_RB is not a rigid body
    tree = edited("rigid_body.center_of_gravity_m", [0.0, 0.0, 0.5])
    with pytest.raises(VehicleConfigError, match=r"M_RB \(2.19\) is not positive definite"):
        vehicle_from_dict(tree, source="test.yaml")


def test_error_names_the_file(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text(yaml.safe_dump(edited("damping.linear", DELETE)))
    with pytest.raises(VehicleConfigError, match=r"broken.yaml: missing key 'damping.linear'"):
        sim.load_vehicle(path)
    path.write_text("rigid_body: [unclosed")
    with pytest.raises(VehicleConfigError, match="not valid YAML"):
        sim.load_vehicle(path)
    with pytest.raises(VehicleConfigError, match="cannot read vehicle file"):
        sim.load_vehicle(tmp_path / "missing.yaml")


def test_edited_file_changes_the_model(tmp_path):
    path = tmp_path / "heavy.yaml"
    path.write_text(yaml.safe_dump(edited("rigid_body.buoyancy_n", 882.9)))
    vehicle = sim.load_vehicle(path)
    deep = sim.rest_state()
    deep[2] = 20.0  # under the surface
    rows = sim.simulate(deep, np.zeros(8), t_end=5.0, vehicle=vehicle)
    assert np.allclose(rows[-1], deep, atol=1e-12)  # neutral: stays put


def test_a_missing_thruster_table_names_the_key(tmp_path):
    with pytest.raises(VehicleConfigError, match=r"'thrusters.performance_table': cannot read the T200 table"):
        vehicle_from_dict(edited("thrusters.performance_table", "no_such_table.csv"), base_dir=tmp_path,
                          source="test.yaml")


def test_a_vehicle_without_hull_has_no_surface():
    tree = edited("hull", DELETE)
    vehicle = vehicle_from_dict(tree, source="test.yaml")
    assert vehicle.hull is None
    assert sim.floating_state(vehicle)[2] == 0.0  # the unbounded ocean of ch. 2
