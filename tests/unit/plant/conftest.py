"""The plant fixtures (tests/support/plant.py), for this tier."""
from tests.support.plant import *  # noqa: F401,F403
