"""The bench's benchmark script runs as documented (tools/bench/bench_can_logger.py)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

TOOL = Path(__file__).resolve().parents[2] / "tools" / "bench" / "bench_can_logger.py"


def test_the_logger_benchmark_runs_its_repeats_each_into_a_fresh_session(processes):
    """--repeat N runs the bench logger N times: each run needs its own session directory (the
    logger refuses to overwrite one)."""
    proc = processes.start([sys.executable, str(TOOL), "--frames", "3000", "--repeat", "2"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err
    assert "best of 2" in out and "ratio ours / python-can" in out
