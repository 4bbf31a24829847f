"""The tier's guard works: a socket or a process in a unit test is an error that names the tier."""
import socket
import subprocess
import sys

import pytest


def test_a_socket_in_a_unit_test_is_refused():
    with pytest.raises(RuntimeError, match="tests/system"):
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM)


def test_a_process_in_a_unit_test_is_refused():
    with pytest.raises(RuntimeError, match="tests/e2e"):
        subprocess.run([sys.executable, "-c", "pass"])
