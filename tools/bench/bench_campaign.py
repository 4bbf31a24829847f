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

Usage: python tools/bench/bench_campaign.py [--cases 10000] [--sample 40] [--workers N]
"""
from __future__ import annotations

import argparse
import math
import os
import resource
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=10_000)
    ap.add_argument("--sample", type=int, default=40, help="cases flown by the sequential baseline")
    ap.add_argument("--workers", type=int, default=None, help="Dask workers (default: one per core)")
    args = ap.parse_args()

    import pandas as pd

    from ruvifist_hil.campaign import cases, single
    from ruvifist_hil.campaign.setup import setup_case
    from ruvifist_hil.campaign.spec import loads_campaign
    from ruvifist_hil.offline import run_offline

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        spec = tmp / "bench.yaml"
        spec.write_text(CAMPAIGN.format(samples=args.cases))
        campaign = loads_campaign(spec.read_text())
        # ---- baseline: the offline runner, case after case (evenly spread sample)
        step = max(1, args.cases // args.sample)
        sample = list(range(0, args.cases, step))[:args.sample]
        setups = [setup_case(campaign, cases.case(campaign, i)) for i in sample]
        run_offline(setups[0].items, setups[0].home, t_max_s=1.0)  # kernels loaded, not timed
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
        out = tmp / "out"
        cmd = [sys.executable, "-m", "ruvifist_hil.cli", "sweep", str(spec), "--out", str(out),
               "--no-report"] + (["--workers", str(args.workers)] if args.workers else [])
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        sweep_s = time.perf_counter() - t0
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        sweep_cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
        fly_baseline(setups[half:])
        per_case = seq_s / len(setups)
        per_case_cpu = seq_cpu / len(setups)
        df = pd.read_parquet(out / "results.parquet")
        assert len(df) == args.cases, len(df)
        rows = df.set_index("case_id")
        same = sum(all(rows.loc[cases.case_id(i), k] == m[k] for k in
                       ("duration_s", "max_cross_track_m", "rms_cross_track_m", "energy_wh"))
                   for i, m in zip(sample, baseline))
        steps = int(df["steps"].sum())
    extrapolated = per_case * args.cases
    workers = args.workers or len(os.sched_getaffinity(0))
    print(f"S-path Monte Carlo, {args.cases} cases ({steps / args.cases:.0f} steps of {single.DT} s "
          f"per case on average, {df['success'].mean():.1%} success), {workers} workers, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    print(f"  sequential offline runner: {per_case * 1e3:.1f} ms/case on {len(setups)} cases "
          f"-> {extrapolated:.0f} s for {args.cases}")
    print(f"  ruvifist-hil sweep:        {sweep_s:.1f} s wall ({args.cases / sweep_s:.0f} cases/s, "
          f"{sweep_s / steps * 1e6 * workers:.2f} us per step per worker)")
    print(f"  ratio: {extrapolated / sweep_s:.1f}x (goal >= 6x); 10,000 cases in "
          f"{sweep_s * 10_000 / args.cases:.0f} s (goal <= 60 s)")
    print(f"  CPU time per case: offline runner {per_case_cpu * 1e3:.1f} ms, sweep "
          f"{sweep_cpu / args.cases * 1e3:.1f} ms (start-up, Dask and results included): "
          f"{per_case_cpu * args.cases / sweep_cpu:.1f}x; on {workers} idle cores the sweep would "
          f"take ~{sweep_cpu / workers:.0f} s")
    print(f"  sampled cases whose campaign row equals run_offline's metrics: {same}/{len(sample)}")
    return 0 if same == len(sample) and math.isfinite(sweep_s) else 1


if __name__ == "__main__":
    sys.exit(main())
