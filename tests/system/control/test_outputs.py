"""What a run's outputs tell an engineer: the metrics of a known record, and the plots."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ruvifist_hil.control.controller import D
from ruvifist_hil.control.guidance import path_from_points
from ruvifist_hil.offline import (COL_DIAG, COL_T, COL_X, DEPTH_REACHED_M, N_COLUMNS, PLOTS,
                                  RunResult, metrics_of, write_outputs)

DT = 0.01
PATH = path_from_points([[0, 0, 2], [10, 0, 2]], radius_m=0.2)


def record_of(depth_error, cross_track=None, reached=()):
    """A record at rest and level with the given depth (and cross-track) error per step, and
    waypoints reached at the given (step, seq)."""
    n = len(depth_error)
    rec = np.zeros((n, N_COLUMNS))
    rec[:, COL_T] = np.arange(n) * DT
    rec[:, COL_X + 3] = 1.0  # level, facing north
    rec[:, COL_DIAG + D["depth_error_m"]] = depth_error
    rec[:, COL_DIAG + D["cross_track_m"]] = 0.0 if cross_track is None else cross_track
    rec[:, COL_DIAG + D["reached_seq"]] = -1.0
    for k, seq in reached:
        rec[k, COL_DIAG + D["reached_seq"]] = seq
    return rec


def metrics(rec, **kwargs):
    return metrics_of(rec, np.zeros((len(rec), 8)), PATH, dt=DT, completed=True, voltage_v=16.0,
                      **kwargs)


def test_steady_depth_error_starts_where_the_vehicle_reached_its_depth():
    # a 2 m dive (every step more than 1 cm off), then: at the depth, an overshoot of 3 cm
    # (after reaching the depth it counts as tracking error), then +-2 mm
    dive = np.linspace(2.0, 0.02, 300)
    steady = np.array([0.008, 0.0, -0.01, -0.03, -0.02, -0.005] + [0.002, -0.002] * 100)
    m = metrics(record_of(np.concatenate([dive, steady])))
    assert m["max_depth_error_m"] == 2.0  # kept as it was: the dive included
    assert m["depth_reached_tolerance_m"] == DEPTH_REACHED_M == 0.01
    assert m["depth_reached_s"] == pytest.approx(300 * DT)
    assert m["max_depth_error_steady_m"] == pytest.approx(0.03)
    assert m["rms_depth_error_steady_m"] == pytest.approx(math.sqrt(np.mean(steady ** 2)))


def test_a_vehicle_started_at_its_depth_is_steady_from_the_first_step():
    e = 0.003 * np.sin(np.arange(500) * 0.05)  # starts at 0 error
    m = metrics(record_of(e))
    assert m["depth_reached_s"] == 0.0
    assert m["max_depth_error_steady_m"] == m["max_depth_error_m"]
    assert m["rms_depth_error_steady_m"] == pytest.approx(math.sqrt(np.mean(e ** 2)))


def test_never_at_depth_gives_no_steady_figures_and_valid_json():
    m = metrics(record_of(np.full(100, 0.05)))  # 5 cm short of the depth all along
    assert m["depth_reached_s"] is None
    assert m["max_depth_error_steady_m"] is None and m["rms_depth_error_steady_m"] is None
    json.dumps(m, allow_nan=False)  # metrics.json is strict JSON


def test_the_tolerance_of_reaching_the_depth_is_a_parameter():
    e = np.arange(100, -1, -1) / 100.0  # 1 m to 0, 1 cm per step
    assert metrics(record_of(e))["depth_reached_s"] == pytest.approx(99 * DT)
    m = metrics(record_of(e), depth_reached_m=0.1)
    assert m["depth_reached_s"] == pytest.approx(90 * DT)
    assert m["depth_reached_tolerance_m"] == 0.1
    assert m["max_depth_error_steady_m"] == pytest.approx(0.1)


def test_wall_time_and_real_time_factor():
    rec = record_of(np.zeros(100))  # 1 s of steps
    unmeasured = metrics(rec)
    assert "wall_s" in unmeasured and unmeasured["wall_s"] is None
    assert unmeasured["real_time_factor"] is None
    measured = metrics(rec, wall_s=0.25)  # as the controller process passes it
    assert measured["wall_s"] == 0.25 and measured["real_time_factor"] == pytest.approx(4.0)
    assert metrics(rec, wall_s=0.0)["real_time_factor"] is None


def _result(n=600):
    t = np.arange(n) * DT
    rec = record_of(2.0 * np.exp(-t), cross_track=0.1 * np.sin(t), reached=[(0, 0), (300, 1)])
    yaw = np.pi - 0.01 + 0.02 * np.arange(n) / n  # turning through south: crosses +-180 deg
    rec[:, COL_DIAG + D["yaw_rad"]] = np.angle(np.exp(1j * yaw))  # wrapped as the controller does
    rec[:, COL_DIAG + D["heading_error_rad"]] = 0.05
    return RunResult(metrics(rec), rec, np.zeros((n, 8)), PATH)


def test_outputs_include_the_error_plot(tmp_path):
    write_outputs(_result(), tmp_path, title="t")
    assert json.loads((tmp_path / "metrics.json").read_text())["depth_reached_s"] is not None
    assert (tmp_path / "run.csv").is_file()
    for name in ("xy.png", "xy_time.png", "forces.png", "motors.png", "errors.png"):
        assert (tmp_path / name).stat().st_size > 10_000, name


@pytest.mark.parametrize("name", sorted(PLOTS))
def test_every_panel_has_a_legend_outside_its_axes(name):
    fig = PLOTS[name](_result(), "t")
    fig.draw_without_rendering()  # lay out, as savefig does
    for ax in fig.axes:
        legend = ax.get_legend()
        assert legend is not None, f"{name}: a panel without a legend"
        assert not legend.get_window_extent().overlaps(ax.get_window_extent())


def test_error_plot_shows_the_diagnostics_it_names():
    result = _result()
    fig = PLOTS["errors.png"](result)
    cross, heading, depth = fig.axes
    lines = {line.get_label().split("\n")[0]: line for ax in fig.axes for line in ax.get_lines()}
    assert np.array_equal(lines["cross-track y_e"].get_ydata(), result.column("cross_track_m"))
    assert np.array_equal(lines["z_ref − z"].get_ydata(), result.column("depth_error_m"))
    # heading in degrees, continuous through +-180, the desired one heading_error ahead
    yaw = lines["vehicle ψ"].get_ydata()
    assert np.max(np.abs(np.diff(yaw))) < 1.0
    assert lines["desired ψ_d"].get_ydata() - yaw == pytest.approx(np.degrees(0.05))
    # one mark per waypoint reached (at its time) in every panel, and where the depth was reached
    marks = [line.get_xdata()[0] for line in cross.get_lines()
             if line.get_linestyle() == ":" and len(line.get_xdata())]
    assert marks == pytest.approx([0.0, 3.0])
    k = int(np.argmax(np.abs(result.column("depth_error_m")) <= DEPTH_REACHED_M))
    reached = [ln for ln in depth.get_lines() if ln.get_label().startswith("depth reached")]
    assert reached[0].get_xdata()[0] == pytest.approx(result.t[k])
