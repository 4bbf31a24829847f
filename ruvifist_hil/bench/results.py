"""A bench test as the thesis tabulates it: load steps, preload before/after, modulus chain.

Built either from the thesis's own tables (:func:`from_printed`) or from a logged session
(:mod:`ruvifist_hil.bench.sessions`); both end in the same :class:`BenchTest`, so the report
code cannot tell them apart.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from ruvifist_hil.bench import pulley
from ruvifist_hil.bench.geometry import RigGeometry
from ruvifist_hil.bench.thesis_data import PrintedTest


@dataclass(frozen=True)
class LoadStep:
    """One plateau of the disturbance force, SI units.

    ``direction`` is "rest" (no load), "loading" or "unloading" relative to the previous step.
    ``start_s``/``end_s``: the plateau; ``mean_window_s``: the part of it the opening and the
    rope tension are averaged over (the end of a rest, a loaded step without its edges).
    """

    disturbance_force_n: float
    opening_rad: float
    direction: str = "loading"
    start_s: float | None = None
    end_s: float | None = None
    rope_tension_n: float | None = None
    mean_window_s: tuple[float, float] | None = None


@dataclass(frozen=True)
class BenchTest:
    """One test: its load steps in order and the rope preload before and after."""

    name: str
    steps: tuple[LoadStep, ...]
    preload_before_n: float | None = None
    preload_after_n: float | None = None
    notes: tuple[str, ...] = field(default=())
    #: False when the log ends during the test (the logger stopped or was killed): its steps are
    #: what was measured, but the largest planned load may not have been reached
    complete: bool = True

    def rope_forces_n(self, rig: RigGeometry) -> list[float]:
        return [pulley.rope_force_n(s.disturbance_force_n, rig.bd_m, rig.bc_m) for s in self.steps]

    @property
    def rest_opening_rad(self) -> float:
        rest = [s.opening_rad for s in self.steps if s.direction == "rest"]
        return rest[0] if rest else self.steps[0].opening_rad

    def preload_loss_fraction(self) -> float | None:
        """(before - after) / before, table 7.4; None without a measurable preload (< 1 N)."""
        if self.preload_before_n is None or self.preload_after_n is None or self.preload_before_n < 1.0:
            return None
        return (self.preload_before_n - self.preload_after_n) / self.preload_before_n

    def largest_loading_step(self) -> LoadStep:
        loaded = [s for s in self.steps if s.direction != "rest"]
        if not loaded:
            raise ValueError(f"{self.name}: no load was applied, so there is nothing to analyse")
        # the table's last loading row; for ties on the force, the first one reached
        return max(loaded, key=lambda s: s.disturbance_force_n)

    def modulus_chain(self, rig: RigGeometry) -> pulley.ModulusChain | None:
        """(7.2)-(7.21) from the largest load step, or None if the joint never opened."""
        step = self.largest_loading_step()
        try:
            return pulley.rope_modulus_chain(
                rig, pulley.rope_force_n(step.disturbance_force_n, rig.bd_m, rig.bc_m),
                step.opening_rad, self.rest_opening_rad)
        except ValueError:
            return None


def from_printed(test: PrintedTest, rig: RigGeometry) -> BenchTest:
    """A thesis table as a :class:`BenchTest` (Fd and preloads in kg, openings in deg)."""
    steps = []
    previous = None
    for fd_kg, _fc_kg, opening_deg in test.rows:
        if fd_kg == 0:
            direction = "rest"
        elif previous is not None and fd_kg < previous:
            direction = "unloading"
        else:
            direction = "loading"
        steps.append(LoadStep(rig.kg_to_n(fd_kg), math.radians(opening_deg), direction))
        previous = fd_kg
    return BenchTest(
        name=f"{test.name} (table {test.table})",
        steps=tuple(steps),
        preload_before_n=None if test.preload_before_kg is None else rig.kg_to_n(test.preload_before_kg),
        preload_after_n=None if test.preload_after_kg is None else rig.kg_to_n(test.preload_after_kg),
    )
