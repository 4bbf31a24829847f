"""The bench's benchmark script runs as documented (tools/bench/bench_can_logger.py)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

TOOL = Path(__file__).resolve().parents[3] / "tools" / "bench" / "bench_can_logger.py"


def test_the_logger_benchmark_runs_its_repeats_each_into_a_fresh_session(processes):
    """--repeat N runs the bench logger N times: each run needs its own session directory (the
    logger refuses to overwrite one)."""
    proc = processes.start([sys.executable, str(TOOL), "--frames", "3000", "--repeat", "2"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err
    assert "best of 2" in out and "ratio ours / python-can" in out


THROUGHPUT = TOOL.with_name("bench_can_throughput.py")


def test_the_cross_process_throughput_benchmark_runs_and_loses_nothing(processes):
    """The CLI over socketcand against python-can on the same transport (a short run: the
    figures themselves are the benchmark's, not asserted here; that every frame was logged is)."""
    proc = processes.start([sys.executable, str(THROUGHPUT), "--frames", "3000", "--repeat", "1",
                            "--rate", "3000", "--paced-s", "1", "--paced-runs", "1", "--kills", "1", "--kill-after-s", "0.5"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err
    assert "ratio bench log / python-can" in out and "(0 lost)" in out
    assert "lost 0;" in out and "before the kill" in out
