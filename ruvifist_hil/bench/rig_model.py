"""Physical model of the pulley rig: joint opening against rope force, with hysteresis and
preload loss by micro-sliding (thesis 7.1, table 7.4).

The held joint makes the rope carry Fc = Fd bd / bc (7.1). Static friction between rope and
groove plus the preload P hold the free joint until Fc exceeds P + h (h: friction reserve);
beyond that the rope slides and stretches and the joint opens with compliance c [rad/N].
Loading and unloading follow a play (backlash) operator of half-width h, so on unloading the
joint stays open until Fc has dropped by 2h: that is the hysteresis. While the rope slides
the preload is lost at a rate lambda per newton slid, dP = -lambda P dy, which is what
table 7.4 shows after each test. The rope-tension load cell reads P + Fc/2 on the loaded
branch (cross configuration: one branch gains what the other loses).

The default parameters are a least-squares fit to tables 7.1-7.4 (beta pulley: c and h shared
by the three tests, lambda = 0.0122, 0.0123, 0.0052 per kg for tests 1-3, 0.0099 on average);
:data:`FINAL_PULLEY` is fitted to table 9.1.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

G = 9.81


@dataclass(frozen=True)
class RigModelParams:
    """Model parameters, SI.

    Attributes
    ----------
    compliance_rad_per_n : float
        Joint opening per newton of rope force once the rope slides.
    friction_reserve_n : float
        Half-width h of the hysteresis band, in rope force.
    slip_loss_per_n : float
        lambda: fraction of the preload lost per newton of rope force slid.
    rest_opening_rad : float
        Encoder reading with no load.
    bd_m, bc_m : float
        Lever arms of (7.1).
    """

    compliance_rad_per_n: float = math.radians(0.1527) / G
    friction_reserve_n: float = 6.26 * G
    slip_loss_per_n: float = 0.0099 / G
    rest_opening_rad: float = math.radians(0.272)
    bd_m: float = 0.115
    bc_m: float = 0.045


BETA_PULLEY = RigModelParams()
FINAL_PULLEY = replace(BETA_PULLEY, compliance_rad_per_n=math.radians(0.277) / G,
                       friction_reserve_n=0.5 * G, slip_loss_per_n=0.0)


class RigModel:
    """State of the rig: the play-operator output and the current preload.

    Parameters
    ----------
    params : RigModelParams
    preload_n : float
        Rope preload at the start.
    """

    def __init__(self, params: RigModelParams = BETA_PULLEY, preload_n: float = 0.0):
        if preload_n < 0:
            raise ValueError(f"rope preload must be >= 0 N, got {preload_n}")
        self.params = params
        self.preload_n = float(preload_n)
        self._y_n = 0.0
        self.rope_force_n = 0.0

    def retension(self, preload_n: float) -> None:
        """The operator tightens (or slackens) the rope to ``preload_n`` with no load applied."""
        if preload_n < 0:
            raise ValueError(f"rope preload must be >= 0 N, got {preload_n}")
        self.preload_n = float(preload_n)
        self._y_n = min(self._y_n, 0.0)

    def apply(self, disturbance_force_n: float, max_substep_n: float = 1.0) -> None:
        """Move the applied disturbance force to a new value (quasi-static)."""
        p = self.params
        target = disturbance_force_n * p.bd_m / p.bc_m                   # (7.1)
        n = max(1, int(math.ceil(abs(target - self.rope_force_n) / max_substep_n)))
        start = self.rope_force_n
        for k in range(1, n + 1):
            fc = start + (target - start) * k / n
            x = fc - self.preload_n
            y = max(x - p.friction_reserve_n, min(x + p.friction_reserve_n, self._y_n))
            slid = y - max(self._y_n, 0.0)
            if slid > 0:
                self.preload_n *= math.exp(-p.slip_loss_per_n * slid)
            self._y_n = y
        self.rope_force_n = target

    @property
    def opening_rad(self) -> float:
        """Free-joint encoder reading."""
        return self.params.rest_opening_rad + self.params.compliance_rad_per_n * max(0.0, self._y_n)

    @property
    def rope_tension_n(self) -> float:
        """What the rope-tension load cell reads: preload plus half the rope force."""
        return max(0.0, self.preload_n + 0.5 * self.rope_force_n)
