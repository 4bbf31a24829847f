"""--cpu of the sim and controller processes (lockstep: a core each)."""
import os
import subprocess
import sys

import pytest

from ruvifist_hil.cpu import pin_to_cpu, usable_cpus

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="CPU affinity is Linux-only")


def test_pinning_restricts_the_process_to_that_cpu():
    cpu = usable_cpus()[-1]
    code = ("import os; from ruvifist_hil.cpu import pin_to_cpu; "
            f"pin_to_cpu({cpu}); print(sorted(os.sched_getaffinity(0)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == f"[{cpu}]"


def test_a_cpu_the_process_may_not_use_is_refused_with_the_ones_it_may():
    first = usable_cpus()[0]
    with pytest.raises(ValueError, match=rf"CPU 100000 is not available to this process \(available: {first}\b"):
        pin_to_cpu(100000)
    assert os.sched_getaffinity(0) == set(usable_cpus())  # unchanged


@pytest.mark.parametrize("command", [["sim", "--gcs", "udpin:127.0.0.1:0"],
                                     ["control", "--connect", "udpout:127.0.0.1:9"]])
def test_sim_and_control_exit_with_a_clear_error_on_a_bad_cpu(command):
    out = subprocess.run([sys.executable, "-m", "ruvifist_hil.cli", *command, "--cpu", "100000"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert "--cpu 100000: CPU 100000 is not available" in out.stderr
