"""What the controller flew, as the offline run's outputs (CSV, plots, metrics.json).

The rows have the layout of :class:`~ruvifist_hil.offline.RunResult` so the same writers serve
both. In HIL the controller does not see the propellers: the thrust columns are the forces it
commanded (diagnostics f1..f8) and the currents are the T200 table's at those forces.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import offline
from ..control import D
from .node import ControllerNode


def result_from_node(node: ControllerNode, dt: float = 0.01) -> offline.RunResult | None:
    """A RunResult of the mission steps the node recorded (None if it recorded none)."""
    rec = node.record
    if rec is None or not rec.t or node.mission_path is None:
        return None
    n = len(rec.t)
    rows = np.empty((n, offline.N_COLUMNS))
    rows[:, offline.COL_T] = rec.t
    rows[:, offline.COL_X:offline.COL_DIAG] = np.array(rec.x)
    diag = np.array(rec.diag)
    rows[:, offline.COL_DIAG:offline.COL_THRUST] = diag
    forces = diag[:, D["f1_n"]:D["f1_n"] + 8]
    rows[:, offline.COL_THRUST:offline.COL_PWM] = forces
    rows[:, offline.COL_PWM:] = np.array(rec.pwm)
    current = np.asarray(node.vehicle.t200.current_for_thrust_a(forces, node.vehicle.voltage_v))
    ctl = node.mission_ctl
    metrics = offline.metrics_of(rows, current, node.mission_path, dt=dt,
                                 completed=bool(ctl is not None and ctl.complete),
                                 voltage_v=node.vehicle.voltage_v,
                                 reached=[(int(s), float(t)) for s, t in rec.reached],
                                 params=ctl.params if ctl is not None else {})
    return offline.RunResult(metrics, rows, current, node.mission_path)


def write_record(node: ControllerNode, out_dir: Path, dt: float = 0.01) -> Path | None:
    result = result_from_node(node, dt)
    if result is None:
        return None
    return offline.write_outputs(result, out_dir, title="HIL")

