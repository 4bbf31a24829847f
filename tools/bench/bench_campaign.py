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

``--kernel-vs REV`` measures instead, in this one process, today's batch kernel against the one of
git revision REV (its sim/ and ruvifist_hil/ extracted under other package names), interleaved on
the same S-path cases, in thread CPU time per case-step (medians of ``--repeat``, default 5): the
controller step alone (packed_step replayed over a recorded run's states), the plant alone
(ESC chain + fast.step replayed over its commands), and fly_setups all-in; it checks that the
two kernels' rows are equal. The host is shared: the ratio is the figure, not the microseconds.

Usage: python tools/bench/bench_campaign.py [--cases 10000] [--sample 40] [--workers N] [--repeat 1]
       python tools/bench/bench_campaign.py --kernel-vs REV [--cases 12] [--repeat 5]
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


def kernel_at(rev: str, folder: Path):
    """(sim.fast, controller, batch) of git revision ``rev`` as packages simrev/ruvirev."""
    import importlib
    import re

    root = Path(__file__).resolve().parents[2]
    archive = subprocess.run(["git", "-C", str(root), "archive", rev, "sim", "ruvifist_hil"], check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(folder)], input=archive, check=True)
    (folder / "sim").rename(folder / "simrev")
    (folder / "ruvifist_hil").rename(folder / "ruvirev")
    for path in list((folder / "simrev").rglob("*.py")) + list((folder / "ruvirev").rglob("*.py")):
        text = path.read_text()
        text = re.sub(r"\bruvifist_hil\b", "ruvirev", text)
        text = re.sub(r"(?m)^(\s*)from sim([ .])", r"\1from simrev\2", text)
        text = re.sub(r"(?m)^(\s*)import sim$", r"\1import simrev as sim", text)
        text = text.replace('"sim.fast"', '"simrev.fast"')
        path.write_text(text)
    sys.path.insert(0, str(folder))
    return (importlib.import_module("simrev.fast"), importlib.import_module("ruvirev.control.controller"),
            importlib.import_module("ruvirev.campaign.batch"))


def _replayers(fast, ctl):
    from numba import njit
    import numpy as np

    packed_step, step, steady = ctl.packed_step, fast.step, fast.steady_thrust

    @njit(nogil=True)
    def controller(XS, wp, cw, pmap, dt):
        k_wp = 0
        for k in range(XS.shape[0]):
            k_wp = packed_step(k * dt, XS[k], k_wp, wp, cw, pmap)
        return k_wp

    @njit(nogil=True)
    def plant(x, CMD, ring, grid, p, dt, work):
        nd = ring.shape[0]
        applied, f_ss = np.empty(8), np.empty(8)
        head = 0
        for k in range(CMD.shape[0] - 1):
            for j in range(8):
                if nd > 0:
                    applied[j] = ring[head, j]
                    ring[head, j] = CMD[k, j]
                else:
                    applied[j] = CMD[k, j]
            if nd > 0:
                head = (head + 1) % nd
            steady(applied, grid, f_ss)
            if step(x, f_ss, p, dt, work) < 0:
                return -1
        return 0
    return controller, plant


def kernel_vs(args) -> int:
    """Today's kernel against REV's, interleaved in this process (see the module docstring)."""
    import numpy as np

    from sim import fast
    from ruvifist_hil.campaign import batch, cases, single
    from ruvifist_hil.campaign.setup import setup_case
    from ruvifist_hil.campaign.spec import loads_campaign
    from ruvifist_hil.control import controller as ctl
    from ruvifist_hil.offline import _C_F, _C_PWM, _C_X

    dt = single.DT
    clock = time.thread_time
    with tempfile.TemporaryDirectory() as tmp:
        old = kernel_at(args.kernel_vs, Path(tmp))
        new = (fast, ctl, batch)
        campaign = loads_campaign(CAMPAIGN.format(samples=10_000))
        setups = [setup_case(campaign, cases.case(campaign, i)) for i in range(0, 37 * args.cases, 37)]
        recorded = []
        for s in setups[:max(4, len(setups) // 2)]:
            rec = single.run_case(s)[0].record
            recorded.append((s, np.ascontiguousarray(np.hstack([rec[:, _C_X:_C_X + 13], rec[:, _C_F:_C_F + 8]])),
                             np.ascontiguousarray(np.clip(rec[:, _C_PWM:_C_PWM + 8], 1100, 1900))))
        kernels = {"new": new, "old": old}
        replay = {w: _replayers(k[0], k[1]) for w, k in kernels.items()}
        steps = sum(len(XS) for _, XS, _ in recorded)
        times = {(w, part): [] for w in ("new", "old") for part in ("controller", "plant", "fly_setups")}
        rows = {}
        for r in range(-1, args.repeat):  # round -1: compile and load, not counted
            for w in ("new", "old") if r % 2 else ("old", "new"):
                kfast, _, kbatch = kernels[w]
                ctl_replay, plant_replay = replay[w]
                controllers = kbatch._Controllers()
                tc = tp = 0.0
                for s, XS, CMD in recorded:
                    cw, pmap, _, _ = controllers.packed(s)
                    t0 = clock()
                    ctl_replay(XS, s.path.table(), cw, pmap, dt)
                    tc += clock() - t0
                    p = kfast.pack(s.plant_vehicle, s.current_ned, lag=True)
                    grid = np.ascontiguousarray(s.plant_vehicle.t200.at_voltage(s.plant_vehicle.voltage_v)[0])
                    ring = np.full((int(round(s.plant_vehicle.dead_time_s / dt)), 8), 1500.0)
                    x = XS[0].copy()
                    t0 = clock()
                    status = plant_replay(x, CMD, ring, grid, p, dt, kfast.new_work())
                    tp += clock() - t0
                    assert status == 0 and np.array_equal(x, XS[-1]), "the plant replay left the record"
                t0 = clock()
                rows[w] = kbatch.fly_setups(setups, dt)
                tf = clock() - t0
                if r >= 0:
                    times[(w, "controller")].append(tc / steps * 1e6)
                    times[(w, "plant")].append(tp / steps * 1e6)
                    times[(w, "fly_setups")].append(tf / sum(m["steps"] for m, _ in rows[w]) * 1e6)
    same = sum(a == b for a, b in zip(rows["new"], rows["old"]))
    print(f"batch kernel today vs {args.kernel_vs}: {len(setups)} S-path cases ({len(recorded)} replayed), "
          f"thread CPU time per case-step, medians of {args.repeat}, load {os.getloadavg()[0]:.2f}")
    for part in ("controller", "plant", "fly_setups"):
        a, b = (statistics.median(times[(w, part)]) for w in ("new", "old"))
        print(f"  {part:10s} today {a:.3f} us, {args.kernel_vs} {b:.3f} us: {b / a:.2f}x")
    print(f"  rows equal: {same}/{len(setups)}")
    return 0 if same == len(setups) else 1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=10_000)
    ap.add_argument("--sample", type=int, default=40, help="cases flown by the sequential baseline")
    ap.add_argument("--workers", type=int, default=None, help="Dask workers (default: one per core)")
    ap.add_argument("--repeat", type=int, default=None, help="measurements (medians printed; default 1, "
                    "5 with --kernel-vs)")
    ap.add_argument("--kernel-vs", metavar="REV", help="today's batch kernel against REV's, in this process")
    args = ap.parse_args()
    if args.kernel_vs:
        if args.cases == 10_000:
            args.cases = 12
        args.repeat = args.repeat or 5
        return kernel_vs(args)
    args.repeat = args.repeat or 1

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
