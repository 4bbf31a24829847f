"""The control fixtures (tests/support/control.py), for this tier."""
from tests.support.control import *  # noqa: F401,F403
