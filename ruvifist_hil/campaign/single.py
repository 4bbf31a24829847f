"""One case flown step by step from Python: the loop of :func:`ruvifist_hil.offline.run_offline`,
with the plant's vehicle apart from the controller's (thruster faults, vehicle uncertainty) and
a divergence ending the case with its reason instead of an exception.

This is the reference the batch kernel (:mod:`.batch`) must reproduce bit for bit
(tests/campaign), and what ``ruvifist-hil sweep DIR --rerun CASE_ID`` runs to write the full
outputs of ``ruvifist-hil run`` (run.csv, the PNG plots, metrics.json).
"""
from __future__ import annotations

import math
import time

import numpy as np

from .setup import CaseSetup

DT = 0.01  # the offline runner's step, s
DIVERGED, BAD_PWM = "diverged", "bad_pwm"


def failure_text(kind: str, t: float) -> str:
    """The failure reason of a case whose plant stopped at step time ``t``."""
    if kind == DIVERGED:
        return f"diverged at t = {t:.2f} s: the plant cannot be integrated (more than the RK4 sub-steps allowed, or not finite)"
    return f"diverged at t = {t:.2f} s: an ESC command is not a number"


def build(setup: CaseSetup, dt: float = DT):
    """The controller and the plant of a case, as :func:`run_offline` builds them."""
    import sim
    from ruvifist_hil.control.controller import Controller

    controller = Controller.for_vehicle(setup.path, setup.controller_vehicle, params=setup.params,
                                        allocation=setup.allocation)
    plant = sim.Plant(setup.plant_vehicle, x0=setup.x0, current_ned=setup.current_ned, dt=dt)
    return controller, plant


def run_case(setup: CaseSetup, dt: float = DT, should_stop=None):
    """Fly the case; returns ``(RunResult, failure)``, failure None or why the plant stopped."""
    import sim
    from ruvifist_hil.control.controller import D
    from ruvifist_hil.mission import budget
    from ruvifist_hil.offline import N_COLUMNS, COL_THRUST, COL_PWM, RunResult, _record, metrics_of

    controller, plant = build(setup, dt)
    path = setup.path
    n_max = int(math.ceil(setup.t_max_s / dt)) + 1
    rec = np.empty((n_max, N_COLUMNS))
    reached: list[tuple[int, float]] = []
    i_reached, i_complete = D["reached_seq"], D["complete"]
    outputs = controller.outputs
    failure = None
    k = 0
    start = time.perf_counter()
    while k < n_max:
        t, x = k * dt, plant.x
        pwm, diag = controller.step(t, x)
        _record(rec, k, t, x, plant.thrust_n, outputs)
        try:
            plant.set_pwm(pwm)
            plant.step()
        except sim.SimulationDiverged:
            failure = failure_text(DIVERGED, t)
            k += 1
            break
        except ValueError:  # a non-finite ESC command
            failure = failure_text(BAD_PWM, t)
            k += 1
            break
        k += 1
        if diag[i_reached] >= 0:
            reached.append((int(diag[i_reached]), t))
            if diag[i_complete]:
                break
        if should_stop is not None and k % 1000 == 0 and should_stop():
            break
    wall_s = time.perf_counter() - start
    rec = rec[:k]
    current = np.asarray(setup.plant_vehicle.t200.current_for_thrust_a(rec[:, COL_THRUST:COL_PWM],
                                                                       plant.voltage_v))
    metrics = metrics_of(rec, current, path, dt=dt, completed=controller.complete,
                         voltage_v=plant.voltage_v, reached=reached, params=controller.params,
                         wall_s=wall_s, allocation=setup.allocation, current_ned=setup.current_ned)
    if failure:
        metrics["stop_reason"] = failure
    elif controller.complete:
        metrics["stop_reason"] = f"all {len(path)} waypoints reached"
    elif k >= n_max:
        k_target = path.index_of_seq(controller.current_seq)
        metrics["stop_reason"] = budget.out_of_time(path, setup.t_max_s, k_target, plant.x[:3])
    else:
        metrics["stop_reason"] = f"interrupted after {k * dt:.1f} s simulated"
    metrics["t_max_s"] = setup.t_max_s
    return RunResult(metrics, rec, current, path), failure
