"""Fixtures of the CAN bench tests: unique virtual channels, and no leaked virtual buses."""
from __future__ import annotations

import itertools
import os

import can.interfaces.virtual as virtual
import pytest

_channel_numbers = itertools.count()


@pytest.fixture(autouse=True)
def check_unclosed_virtual_channel():
    """Fail a test that leaves a python-can virtual bus open (python-can's own conftest idea)."""
    before = set(virtual.channels)
    yield
    leaked = set(virtual.channels) - before
    assert not leaked, f"virtual CAN channels left open by the test: {sorted(map(str, leaked))}"


@pytest.fixture
def channel(request) -> str:
    """A virtual channel name no other test uses."""
    return f"bench-{os.getpid()}-{next(_channel_numbers)}-{request.node.name}"
