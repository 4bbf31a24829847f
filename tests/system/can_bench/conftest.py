"""The can_bench fixtures (tests/support/can_bench.py), for this tier."""
from tests.support.can_bench import *  # noqa: F401,F403
