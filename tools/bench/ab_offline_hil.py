"""Benchmark: this tree's offline loop and lockstep HIL against another revision's, in turns.

Each tree runs its own ``bench_offline.py --repeat 1`` (real-time factor of the S-path loop) and
``bench_hil.py --repeat 1`` (lockstep steps/s of the S-path, two processes), one tree after the
other in the order A B B A ... (``--base`` checked out into a temporary git worktree, numba's
cache compiled there first), so that the host's drift (1.5-2x within minutes on this VM) falls
on both alike. Printed: the median of each tree and the median of the pair ratios.
(The mission transfer has its own, finer-grained A/B: ``ab_mission.py``.)

    .venv/bin/python tools/bench/ab_offline_hil.py --base 10af704 [--pairs 8] [--only offline|hil]
"""
from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from revision import checkout, run_main  # noqa: E402

_HIL_ROW = re.compile(r"^lockstep HIL.*?\s(\d+)\s+[\d.]+x$", re.M)


def offline_rtf(tree: Path) -> float:
    """The tree's S-path offline real-time factor (one run)."""
    out = _run(tree, ["tools/bench/bench_offline.py", "--repeat", "1", "--json"])
    return json.loads(out.strip().splitlines()[-1])["real_time_factor"]


def hil_steps_per_s(tree: Path) -> float:
    """The tree's lockstep HIL steps/s on the S-path (one run; the floors kept short)."""
    m = _HIL_ROW.search(_run(tree, ["tools/bench/bench_hil.py", "--repeat", "1", "--floor-steps", "2000"]))
    if m is None:
        raise SystemExit(f"{tree}: no 'lockstep HIL' row in bench_hil.py's output")
    return float(m.group(1))


def _run(tree: Path, args: list[str]) -> str:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    done = subprocess.run([sys.executable, *args], cwd=tree, env=env, capture_output=True, text=True, timeout=900)
    if done.returncode != 0:
        raise SystemExit(f"{tree}: {' '.join(args)} failed:\n{done.stderr[-2000:]}")
    return done.stdout


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", required=True, help="the revision to compare with (anything git rev-parse takes)")
    ap.add_argument("--pairs", type=int, default=8)
    ap.add_argument("--only", choices=("offline", "hil"))
    args = ap.parse_args(argv)
    benches = {"offline": ("S-path offline, real-time factor", offline_rtf),
               "hil": ("lockstep HIL, S-path, steps/s", hil_steps_per_s)}
    if args.only:
        benches = {args.only: benches[args.only]}
    results = {}
    with checkout(args.base) as base:
        for key, (name, measure) in benches.items():
            measure(base)  # numba compiles the base's kernels into its fresh worktree
            ours, theirs = [], []
            for i in range(args.pairs):
                order = ((ROOT, ours), (base, theirs)) if i % 2 == 0 else ((base, theirs), (ROOT, ours))
                for tree, into in order:
                    into.append(measure(tree))
            results[key] = (name, ours, theirs)
    print(f"this tree against {args.base}, {args.pairs} pairs each, in the order A B B A ... "
          f"(higher is faster)")
    print(f"{'':36}{'this tree':>11}{'base':>9}{'pair ratio (this/base)':>25}")
    for name, ours, theirs in results.values():
        ratios = sorted(a / b for a, b in zip(ours, theirs))
        print(f"{name:36}{statistics.median(ours):11.0f}{statistics.median(theirs):9.0f}"
              f"{statistics.median(ratios):25.3f}   (pairs {ratios[0]:.2f}-{ratios[-1]:.2f})")
    return 0


if __name__ == "__main__":
    run_main(main, __file__)
