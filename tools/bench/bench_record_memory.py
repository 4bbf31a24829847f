"""Memory of the controller process over a long mission: is the record bounded?

    .venv/bin/python tools/bench/bench_record_memory.py [--minutes 10] [--realtime]

Flies a lawnmower survey (longer than the run) against ``ruvifist-hil sim`` for ``--minutes``
of simulated time (lockstep by default: a few seconds of wall time per simulated minute;
``--realtime`` for the wall-clock run of the issue) three times, the controller stopping at
its time budget:

* ``no record``: ``ruvifist-hil control`` without ``--record`` (what the process costs anyway);
* ``in memory``: the same node keeping its record in memory (:class:`Record`, the old
  behaviour of ``--record``), started by this script;
* ``--record``: ``ruvifist-hil control --record DIR``, which streams rows to ``DIR/record.f64``.

It samples the controller's resident memory (``/proc/PID/status`` VmRSS) every 0.5 s of wall
time while the mission flies (not while the outputs are written at the end) and prints, per
row, the RSS at 5 % and at 95 % of the run and the growth in between, with the growth
relative to the no-record row measured in the same run.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from ruvifist_hil.launch import HilLaunch  # noqa: E402
from ruvifist_hil.launch import stop as stop_process  # noqa: E402
from ruvifist_hil.mission.files import Plan  # noqa: E402
from ruvifist_hil.mission.geo import DEFAULT_HOME  # noqa: E402
from ruvifist_hil.mission.items import waypoint_from_local  # noqa: E402

IN_MEMORY = r"""
import sys
import sim
from ruvifist_hil.companion.node import CompanionNode
from ruvifist_hil.companion.process import CompanionProcess
url, t_max, realtime = sys.argv[1], float(sys.argv[2]), sys.argv[3] == "1"
node = CompanionNode(sim.load_vehicle(), lockstep=not realtime, record=True, t_max_s=t_max)
CompanionProcess(url, node).run(should_stop=lambda: node.finished is not None)
print(len(node.record), "rows in memory", file=sys.stderr)
"""


def survey(legs: int = 16, length_m: float = 40.0, spacing_m: float = 5.0):
    points = []
    for i in range(legs):
        n0, n1 = (0.0, length_m) if i % 2 == 0 else (length_m, 0.0)
        points += [(n0, i * spacing_m), (n1, i * spacing_m)]
    return [waypoint_from_local(seq, n, e, 2.0, DEFAULT_HOME, 0.5) for seq, (n, e) in enumerate(points)]


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def fly(kind: str, seconds: float, realtime: bool, tmp: Path) -> dict:
    """One run (the HIL launch sequence, :class:`~ruvifist_hil.launch.HilLaunch`); returns RSS
    samples [(simulated s, MB)] of the controller and its outcome."""
    run = HilLaunch(tmp / "state", realtime=realtime, pin=False)
    try:
        run.start_sim()
        if kind == "in memory":
            ctl = run.start_controller(command=[sys.executable, "-c", IN_MEMORY, run.controller_url, str(seconds),
                                                "1" if realtime else "0"])
        else:
            ctl = run.start_controller("--t-max", str(seconds), record=tmp / "rec" if kind == "--record" else None,
                                       stderr=subprocess.DEVNULL)
        gcs = run.connect()
        run.fly(Plan(survey()))
        samples, t0 = [], time.monotonic()
        stop = threading.Event()

        def sample() -> None:
            while not stop.is_set() and ctl.poll() is None and gcs.t_sim <= seconds:  # (then it writes)
                if (mb := rss_mb(ctl.pid)) is not None:
                    samples.append((gcs.t_sim, mb))
                stop.wait(0.5)

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        if kind == "no record":  # no budget without a record: stop it at the same simulated time
            while gcs.t_sim < seconds and ctl.poll() is None:
                gcs.recv()
            stop_process(ctl)
        while ctl.poll() is None:
            gcs.recv()
        stop.set()
        sampler.join()
        return {"samples": samples, "wall_s": time.monotonic() - t0, "t_sim": gcs.t_sim}
    finally:
        run.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="simulated minutes per run (default 10)")
    ap.add_argument("--realtime", action="store_true", help="real time instead of lockstep")
    args = ap.parse_args()
    seconds = args.minutes * 60.0
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, kind in enumerate(("no record", "in memory", "--record")):
            run = fly(kind, seconds, args.realtime, Path(tmp) / str(i))
            # 5 % to 95 %: the telemetry's clock lags the controller's by up to a stream period
            flying = [mb for t, mb in run["samples"] if 0.05 * seconds <= t <= 0.95 * seconds]
            if not flying:
                raise SystemExit(f"{kind}: no sample during the mission")
            rows.append((kind, flying[0], flying[-1], max(flying), run["t_sim"], run["wall_s"]))
    base_growth = rows[0][2] - rows[0][1]
    mode = "real time" if args.realtime else "lockstep"
    print(f"controller RSS over {seconds:.0f} s simulated ({mode}), MB")
    print(f"{'':<11} {'at 5 %':>8} {'at 95 %':>8} {'max':>8} {'growth':>8} {'vs no record':>13} {'sim s':>7} {'wall s':>7}")
    for kind, first, last, peak, t_sim, wall in rows:
        growth = last - first
        print(f"{kind:<11} {first:8.1f} {last:8.1f} {peak:8.1f} {growth:8.1f} {growth - base_growth:+12.1f}"
              f" {t_sim:7.0f} {wall:7.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
