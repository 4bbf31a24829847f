"""The campaign fixtures (tests/support/campaign.py), for this tier."""
from tests.support.campaign import *  # noqa: F401,F403
