"""The unit tier is sans-IO: a test here that opens a socket or starts a process fails.

Sockets and processes belong to tests/system (services on loopback, real ground stations) and
tests/e2e (the project's own processes). Fixtures of wider scope are set up before this guard;
they are the tier's shared, in-process state (a compiled kernel, a loaded vehicle).
"""
import socket
import subprocess

import pytest


class _NoSocket(socket.socket):
    def __init__(self, *args, **kwargs):
        raise RuntimeError("tests/unit is sans-IO: this test opened a socket (it belongs in tests/system)")


def _no_process(self, *args, **kwargs):
    raise RuntimeError("tests/unit is sans-IO: this test started a process (it belongs in tests/e2e)")


@pytest.fixture(autouse=True)
def sans_io(monkeypatch):
    monkeypatch.setattr(socket, "socket", _NoSocket)
    monkeypatch.setattr(subprocess.Popen, "__init__", _no_process)
