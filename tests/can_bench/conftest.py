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


@pytest.fixture
def virtual_pair(channel):
    """(emulator bus, logger bus) on one fresh virtual channel; both closed afterwards.

    The emulator's bus keeps the simulated timestamps (python-can applies
    ``preserve_timestamps`` on the sending side).
    """
    import can

    tx = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    try:
        rx = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
        try:
            yield tx, rx
        finally:
            rx.shutdown()
    finally:
        tx.shutdown()


@pytest.fixture(scope="session")
def session_runner():
    """The :func:`run_session` helper, as a fixture (test modules cannot import conftest)."""
    return run_session


def run_session(tx, rx, script, out_dir, speed=0, **logger_kwargs):
    """Play ``script`` (as fast as possible by default) and log it until every frame is recorded."""
    from ruvifist_hil.bench.emulator import BenchEmulator
    from ruvifist_hil.bench.logger import BenchLogger

    logger = BenchLogger(rx, out_dir, **logger_kwargs)
    try:
        logger.start()
        summary = BenchEmulator(tx, script, speed=speed).run()
        result = logger.run(duration_s=60, until=lambda: logger.recorder.frames >= summary.frames_sent)
    finally:
        logger.stop()
    return summary, result
