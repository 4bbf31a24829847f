"""The mavlink fixtures (tests/support/mavlink.py), for this tier."""
from tests.support.mavlink import *  # noqa: F401,F403
