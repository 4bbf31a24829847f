"""Guidance (thesis ch. 3): the path from the mission's waypoints, LOS (3.17)-(3.26), PID (3.27)."""
from __future__ import annotations

from ruvifist_hil.control.guidance.los import los, wrap_angle
from ruvifist_hil.control.guidance.path import Path, path_from_mission, path_from_points
from ruvifist_hil.control.guidance.pid import PID, pid_update

__all__ = ["PID", "Path", "los", "path_from_mission", "path_from_points", "pid_update",
           "wrap_angle"]
