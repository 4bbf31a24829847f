"""Shared fixtures of the control-code tests."""
from __future__ import annotations

import numpy as np
import pytest

from ruvifist_hil.control.allocation import PwmMap


def thesis_tcm() -> np.ndarray:
    """Thrust configuration matrix (2.52) as printed in the thesis."""
    return np.array([
        [1.0, 1.0, -1.0, -1.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0],
        [0.0, 0.0, 0.0, 0.0, -0.3, 0.3, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.8, 0.8],
        [0.4, -0.4, 0.4, -0.4, 0.0, 0.0, 0.0, 0.0],
    ])


@pytest.fixture(scope="session")
def tcm() -> np.ndarray:
    return thesis_tcm()


@pytest.fixture(scope="session")
def pwm_map_16v() -> PwmMap:
    return PwmMap.from_csv(16.0)
