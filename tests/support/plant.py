import pytest

import sim


@pytest.fixture(scope="session")
def ruvifist():
    return sim.load_vehicle()


@pytest.fixture(scope="session")
def neutral(ruvifist):
    """RUVIFIST trimmed to neutral buoyancy (W = B)."""
    return ruvifist.with_changes(B=ruvifist.W)

