"""Waits are said, not silent: after 2 s, then every 10 s, with what to check."""
from __future__ import annotations

import subprocess
import sys

from ruvifist_hil.launch import read_line
from ruvifist_hil.waiting import WaitNotice


def test_a_wait_is_said_after_two_seconds_then_every_ten():
    said = []
    notice = WaitNotice(said.append)
    for k in range(0, 250):  # 25 s in 0.1 s loop iterations
        notice.check(100.0 + k * 0.1, "waiting for X")
    assert [s.split("(waiting ")[1] for s in said] == ["2 s)", "12 s)", "22 s)"]
    notice.check(200.0, None)  # the wait is over: a new one starts from zero
    notice.check(201.0, "waiting for Y")
    notice.check(202.9, "waiting for Y")
    assert len(said) == 3
    notice.check(203.0, "waiting for Y")
    assert said[-1] == "waiting for Y (waiting 2 s)"


def test_the_demo_says_it_waits_for_a_slow_sim_to_start():
    said = []
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(3); print('{}', flush=True)"],
                             stdout=subprocess.PIPE, text=True)
    try:
        assert read_line(child, 60.0, WaitNotice(said.append)) == "{}\n"
    finally:
        child.kill()
        child.wait()
    assert len(said) == 1 and "waiting for the sim to start" in said[0] and "compiles" in said[0]


def test_a_sim_that_exits_at_start_is_reported_with_its_exit_code():
    import pytest

    from ruvifist_hil.launch import LaunchError

    child = subprocess.Popen([sys.executable, "-c", "import sys; sys.exit(3)"], stdout=subprocess.PIPE, text=True)
    try:
        with pytest.raises(LaunchError, match="exited with code 3"):
            read_line(child, 60.0, WaitNotice(lambda text: None))
    finally:
        child.kill()
        child.wait()
