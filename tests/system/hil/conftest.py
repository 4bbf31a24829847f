"""The hil fixtures (tests/support/hil.py), for this tier."""
from tests.support.hil import *  # noqa: F401,F403
