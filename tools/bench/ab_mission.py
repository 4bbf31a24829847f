"""Benchmark: this tree's mission transfer against another revision's, measured in turns.

The host's speed moves 1.5-2x within minutes, so two runs of ``bench_mission.py`` one after the
other compare the host more than the code. Here one ground station (pymavlink's codec, polling,
as in ``bench_mission.py``) talks to two sim processes at once - this tree's and ``--base``'s
(checked out into a temporary git worktree) - and uploads and downloads the same 1000 items to
each in turn, alternating which goes first: each pair is measured ~0.1 s apart. The sim that
starts second reads a few per cent slower (measured with the same tree twice), so the session
is run twice with the start order swapped and the ratio is the geometric mean of the two.

    .venv/bin/python tools/bench/ab_mission.py --base 10af704 [--rounds 40] [--items 1000]
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools" / "bench"))

from bench_mission import Gcs  # noqa: E402
from revision import checkout, run_main  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from ruvifist_hil.launch import read_line, spawn, stop  # noqa: E402
from ruvifist_hil.mission.geo import DEFAULT_HOME  # noqa: E402
from ruvifist_hil.mission.items import waypoint_from_local  # noqa: E402
from ruvifist_hil.waiting import WaitNotice  # noqa: E402


def start_sim(tree: Path, state: str) -> tuple[subprocess.Popen, int]:
    """``ruvifist-hil sim`` of the source tree ``tree`` (its own code on PYTHONPATH, this venv)."""
    import os

    env = {**os.environ, "PYTHONPATH": str(tree)}
    sim = spawn([sys.executable, "-m", "ruvifist_hil.cli", "sim", "--gcs", "udpin:127.0.0.1:0", "--state-dir", state],
                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=tree, env=env)
    line = read_line(sim, 120.0, WaitNotice(lambda text: print(text, file=sys.stderr)))
    return sim, json.loads(line)["links"][0]["address"][1]


def session(first: Path, second: Path, items, rounds: int) -> dict:
    """Pairs of transfers to the two trees' sims (``first`` started first): {tree: (ups, downs)}."""
    sims, gcss = [], []
    with tempfile.TemporaryDirectory() as s1, tempfile.TemporaryDirectory() as s2:
        try:
            for tree, state in ((first, s1), (second, s2)):
                sim, port = start_sim(tree, state)
                sims.append(sim)
                g = Gcs(port, False, True)
                g.download()  # warm-up (and the sim learns our address)
                gcss.append(g)
            msgs = Gcs.load(items)
            times = [([], []), ([], [])]
            for r in range(rounds):
                for k in ((0, 1) if r % 2 == 0 else (1, 0)):
                    t0 = time.perf_counter()
                    assert gcss[k].upload(msgs) == mavlink.MAV_MISSION_ACCEPTED
                    t1 = time.perf_counter()
                    assert gcss[k].download() == len(items)
                    t2 = time.perf_counter()
                    times[k][0].append(t1 - t0)
                    times[k][1].append(t2 - t1)
        finally:
            for sim in sims:
                stop(sim, 5.0)
    return {first: times[0], second: times[1]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", required=True, help="the revision to compare with (anything git rev-parse takes)")
    ap.add_argument("--rounds", type=int, default=40, help="pairs per session (two sessions)")
    ap.add_argument("--items", type=int, default=1000)
    args = ap.parse_args(argv)
    items = [waypoint_from_local(i, 0.5 * i, (i % 7) * 0.3, 1.0 + (i % 5) * 0.1, DEFAULT_HOME)
             for i in range(args.items)]
    with checkout(args.base) as base:
        runs = [session(ROOT, base, items, args.rounds), session(base, ROOT, items, args.rounds)]
    print(f"mission transfer, {args.items} items, this tree against {args.base}: one polling pymavlink ground "
          f"station, {args.rounds} pairs in each of two sessions (start order swapped)")
    print(f"{'':10}{'this tree median s':>20}{'base median s':>15}{'pair ratio (this/base)':>24}")
    for i, what in enumerate(("upload", "download")):
        ratios = []
        for run in runs:
            ratios.append(statistics.median(a / b for a, b in zip(run[ROOT][i], run[base][i])))
        ours = statistics.median([t for run in runs for t in run[ROOT][i]])
        theirs = statistics.median([t for run in runs for t in run[base][i]])
        print(f"{what:10}{ours:20.4f}{theirs:15.4f}{math.sqrt(ratios[0] * ratios[1]):24.3f}"
              f"   (sessions {ratios[0]:.3f}, {ratios[1]:.3f})")
    return 0


if __name__ == "__main__":
    run_main(main, __file__)
