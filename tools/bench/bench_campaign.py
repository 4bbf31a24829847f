"""Benchmark: a Monte Carlo campaign of the S-path (``ruvifist-hil sweep``, the batch kernel on a
local Dask cluster) against a sequential loop of the offline runner, measured in the same run.

* baseline: :func:`ruvifist_hil.offline.run_offline` case after case in this process (what a
  script over ``ruvifist-hil run`` would do, minus the process start-ups) on ``--sample`` cases
  of the campaign, extrapolated to all of them. The campaign has no thruster fault and no
  voltage factor, so ``run_offline(vehicle=perturbed vehicle)`` is exactly the campaign's case:
  the bench checks that the sampled cases' metrics equal the campaign's rows.
* campaign: ``ruvifist-hil sweep`` as a user runs it (a new process: cluster start-up, worker
  imports, kernels loaded from numba's cache, results written, no report), wall time.

Prints both, the ratio (goal >= 6) and the campaign's wall time (goal <= 60 s for 10,000 cases
on the 2-core machine). The machine is shared, so the wall figures move with its load: half of
the baseline sample is flown before the campaign and half after, and the CPU times (the
baseline's process time; the sweep's, its workers' included, from getrusage of the child)
are printed too, with the ratio of CPU time per case, which the load hardly moves.

Every metric column of the sampled cases' rows must equal run_offline's (the batch kernel keeps
no record and recomputes metrics_of's reductions: this checks it on the S-path). ``--repeat N``
measures N times (baseline halves and sweep each time) and prints the medians.

Usage: python tools/bench/bench_campaign.py [--cases 10000] [--sample 40] [--workers N] [--repeat 1]
"""
from __future__ import annotations

import argparse
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CAMPAIGN = """\
name: bench_s_path
missions: [s_path]
samples: {samples}
seed: 1
factors:
  current_speed_mps: {{uniform: [0.0, 0.15]}}
  current_direction_deg: {{uniform: [0, 360]}}
  mass: {{normal: [1.0, 0.05]}}
  inertia: {{uniform: [0.9, 1.1]}}
  added_mass: {{uniform: [0.5, 2.0]}}
  damping_linear: {{uniform: [0.8, 1.2]}}
  damping_quadratic: {{uniform: [0.8, 1.2]}}
  yaw_kp: {{uniform: [60, 100]}}
  surge_kp: {{uniform: [25, 45]}}
success:
  completed: true
  max_cross_track_m: 1.0
"""


def _same(a, b) -> bool:
    """A row's value against the metric (NaN in the table where metrics.json has None)."""
    if hasattr(a, "item"):
        a = a.item()
    if b is None or (isinstance(b, float) and math.isnan(b)):
        return a is None or (isinstance(a, float) and math.isnan(a))
    return a == b


def measure(args, campaign, spec: Path, out: Path, setups, sample) -> dict:
    """One measurement: half the baseline sample, the sweep, the other half."""
    import pandas as pd

    from ruvifist_hil.campaign import cases, rows
    from ruvifist_hil.offline import run_offline

    baseline = []
    seq_s = seq_cpu = 0.0

    def fly_baseline(part):
        nonlocal seq_s, seq_cpu
        t0, c0 = time.perf_counter(), time.process_time()
        for s in part:
            baseline.append(run_offline(s.items, s.home, vehicle=s.plant_vehicle,
                                        current_ned=s.current_ned, params=s.params,
                                        t_max_s=s.t_max_s).metrics)
        seq_s += time.perf_counter() - t0
        seq_cpu += time.process_time() - c0

    half = len(setups) // 2
    fly_baseline(setups[:half])
    # ---- the campaign, as a user runs it
    cmd = [sys.executable, "-m", "ruvifist_hil.cli", "sweep", str(spec), "--out", str(out),
           "--no-report"] + (["--workers", str(args.workers)] if args.workers else [])
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    sweep_s = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    sweep_cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    fly_baseline(setups[half:])
    df = pd.read_parquet(out / "results.parquet")
    assert len(df) == args.cases, len(df)
    table = df.set_index("case_id")
    keys = [k for k in rows.METRIC_COLUMNS if k != "waypoints_reached"]
    same = sum(all(_same(table.loc[cases.case_id(i), k], m[k]) for k in keys)
               and table.loc[cases.case_id(i), "waypoints_reached"] == len(m["waypoints_reached"])
               for i, m in zip(sample, baseline))
    return {"per_case": seq_s / len(setups), "per_case_cpu": seq_cpu / len(setups),
            "sweep_s": sweep_s, "sweep_cpu": sweep_cpu, "same": same,
            "steps": int(df["steps"].sum()), "success": float(df["success"].mean()),
            "load": os.getloadavg()[0]}


def report(args, m: dict, workers: int, label: str) -> None:
    extrapolated = m["per_case"] * args.cases
    print(f"{label}: load average {m['load']:.2f}")
    print(f"  sequential offline runner: {m['per_case'] * 1e3:.1f} ms/case on {args.sample} cases "
          f"-> {extrapolated:.0f} s for {args.cases}")
    print(f"  ruvifist-hil sweep:        {m['sweep_s']:.1f} s wall ({args.cases / m['sweep_s']:.0f} "
          f"cases/s, {m['sweep_s'] / m['steps'] * 1e6 * workers:.2f} us per step per worker)")
    print(f"  ratio: {extrapolated / m['sweep_s']:.1f}x (goal >= 6x); 10,000 cases in "
          f"{m['sweep_s'] * 10_000 / args.cases:.0f} s (goal <= 60 s)")
    print(f"  CPU time per case: offline runner {m['per_case_cpu'] * 1e3:.1f} ms, sweep "
          f"{m['sweep_cpu'] / args.cases * 1e3:.1f} ms (start-up, Dask and results included): "
          f"{m['per_case_cpu'] * args.cases / m['sweep_cpu']:.1f}x; on {workers} idle cores the "
          f"sweep would take ~{m['sweep_cpu'] / workers:.0f} s")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=10_000)
    ap.add_argument("--sample", type=int, default=40, help="cases flown by the sequential baseline")
    ap.add_argument("--workers", type=int, default=None, help="Dask workers (default: one per core)")
    ap.add_argument("--repeat", type=int, default=1, help="measurements (medians printed)")
    args = ap.parse_args()

    from ruvifist_hil.campaign import cases, single
    from ruvifist_hil.campaign.setup import setup_case
    from ruvifist_hil.campaign.spec import loads_campaign
    from ruvifist_hil.offline import run_offline

    workers = args.workers or len(os.sched_getaffinity(0))
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        spec = tmp / "bench.yaml"
        spec.write_text(CAMPAIGN.format(samples=args.cases))
        campaign = loads_campaign(spec.read_text())
        # ---- baseline: the offline runner, case after case (evenly spread sample)
        step = max(1, args.cases // args.sample)
        sample = list(range(0, args.cases, step))[:args.sample]
        args.sample = len(sample)
        setups = [setup_case(campaign, cases.case(campaign, i)) for i in sample]
        run_offline(setups[0].items, setups[0].home, t_max_s=1.0)  # kernels loaded, not timed
        for k in range(args.repeat):
            runs.append(measure(args, campaign, spec, tmp / f"out{k}", setups, sample))
    m0 = runs[0]
    print(f"S-path Monte Carlo, {args.cases} cases ({m0['steps'] / args.cases:.0f} steps of "
          f"{single.DT} s per case on average, {m0['success']:.1%} success), {workers} workers, "
          f"{os.cpu_count()} CPUs")
    for k, m in enumerate(runs):
        report(args, m, workers, f"run {k + 1}/{len(runs)}")
    if len(runs) > 1:
        med = {key: statistics.median(m[key] for m in runs)
               for key in ("per_case", "per_case_cpu", "sweep_s", "sweep_cpu", "load")}
        ratios = [m["per_case"] * args.cases / m["sweep_s"] for m in runs]
        cpu_ratios = [m["per_case_cpu"] * args.cases / m["sweep_cpu"] for m in runs]
        print(f"medians of {len(runs)}: ratio {statistics.median(ratios):.1f}x (each run: "
              f"{', '.join(f'{r:.1f}' for r in ratios)}), sweep {med['sweep_s']:.1f} s wall "
              f"(10,000 cases in {med['sweep_s'] * 10_000 / args.cases:.0f} s), CPU ratio "
              f"{statistics.median(cpu_ratios):.1f}x, offline runner {med['per_case'] * 1e3:.1f} "
              f"ms/case, load {med['load']:.2f}")
    same = min(m["same"] for m in runs)
    print(f"  sampled cases whose campaign row equals run_offline's metrics (every metric column): "
          f"{same}/{len(sample)}")
    return 0 if same == len(sample) and all(math.isfinite(m["sweep_s"]) for m in runs) else 1


if __name__ == "__main__":
    sys.exit(main())
