"""One case flown step by step from Python: the loop of :func:`ruvifist_hil.offline.run_offline`,
with the plant's vehicle apart from the controller's (thruster faults, vehicle uncertainty) and
a divergence ending the case with its reason instead of an exception.

This is the reference the batch kernel (:mod:`.batch`) must reproduce bit for bit
(tests/unit/campaign/test_kernel.py), and what ``ruvifist-hil sweep DIR --rerun CASE_ID`` runs to write the full
outputs of ``ruvifist-hil run`` (run.csv, the PNG plots, metrics.json).
"""
from __future__ import annotations

from .setup import CaseSetup

DT = 0.01  # the offline runner's step, s
DIVERGED, BAD_PWM = "diverged", "bad_pwm"


def failure_text(kind: str, t: float) -> str:
    """The failure reason of a case whose plant stopped at step time ``t`` (as :func:`.offline.fly` says it)."""
    from ruvifist_hil import offline

    return f"diverged at t = {t:.2f} s: {offline.DIVERGED if kind == DIVERGED else offline.BAD_PWM}"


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
    from ruvifist_hil.offline import fly

    controller, plant = build(setup, dt)
    return fly(controller, plant, setup.path, setup.t_max_s, dt, setup.allocation, setup.current_ned,
               should_stop, on_failure="row")
