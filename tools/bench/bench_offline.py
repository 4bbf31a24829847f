"""Offline closed loop speed: the S-path mission, plant + guidance + control + allocation at 100 Hz.

    .venv/bin/python tools/bench/bench_offline.py [--repeat N] [--json]

Reports the real-time factor of ``run_offline`` (simulated time / loop wall time, start-up and
file output excluded, best of N runs; goal >= 1000x on one core) and where the time of one step
goes: ``Controller.step``, ``Plant.set_pwm``, ``Plant.step``, and the rest of the loop (state
and diagnostics recording). The breakdown comes from a separate loop over the same mission with
a clock read around each call; the clock reads themselves are measured and subtracted.
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

import sim
from ruvifist_hil.control.controller import Controller
from ruvifist_hil.control.guidance import path_from_mission
from ruvifist_hil.mission.files import load_mission_with_home
from ruvifist_hil.offline import run_offline

MISSION = Path(__file__).resolve().parents[2] / "ruvifist_hil" / "mission" / "plans" / "s_path.plan"


def breakdown(items, home, vehicle) -> dict[str, float]:
    """Mean µs per step of each part, on the S-path run."""
    path = path_from_mission(items, home)
    ctrl = Controller.for_vehicle(path, vehicle)
    x0 = sim.rest_state()
    x0[2] = path.ned[0, 2]
    plant = sim.Plant(vehicle, x0=x0)
    clock = time.perf_counter
    ctrl.step(0.0, plant.x)
    ctrl.reset()
    t_c = t_s = t_p = 0.0
    n = 0
    while not ctrl.complete and n < 100_000:
        c0 = clock()
        pwm, _ = ctrl.step(plant.t, plant.x)
        c1 = clock()
        plant.set_pwm(pwm)
        c2 = clock()
        plant.step()
        c3 = clock()
        t_c += c1 - c0
        t_s += c2 - c1
        t_p += c3 - c2
        n += 1
    c0 = clock()
    for _ in range(n):
        clock()
    overhead = (clock() - c0) / n  # one clock() call
    return {"steps": n,
            "controller_us": (t_c / n - overhead) * 1e6,
            "set_pwm_us": (t_s / n - overhead) * 1e6,
            "plant_step_us": (t_p / n - overhead) * 1e6}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="runs; the best is reported")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON too")
    args = ap.parse_args(argv)
    items, home = load_mission_with_home(MISSION)
    vehicle = sim.load_vehicle()
    run_offline(items, home, vehicle=vehicle)  # JIT load
    runs = [run_offline(items, home, vehicle=vehicle).metrics for _ in range(args.repeat)]
    best = max(runs, key=lambda m: m["real_time_factor"])
    parts = min((breakdown(items, home, vehicle) for _ in range(args.repeat)),
                key=lambda b: b["controller_us"] + b["set_pwm_us"] + b["plant_step_us"])
    step_us = best["wall_s"] / best["steps"] * 1e6
    rest = step_us - parts["controller_us"] - parts["set_pwm_us"] - parts["plant_step_us"]
    plant_us = parts["set_pwm_us"] + parts["plant_step_us"]
    figures = {
        "mission": MISSION.name,
        "completed": best["completed"],
        "simulated_s": best["duration_s"],
        "steps": best["steps"],
        "wall_s": best["wall_s"],
        "real_time_factor": best["real_time_factor"],
        "median_real_time_factor": float(np.median([m["real_time_factor"] for m in runs])),
        "step_us": step_us,
        "controller_us": parts["controller_us"],
        "plant_us": plant_us,
        "set_pwm_us": parts["set_pwm_us"],
        "plant_step_us": parts["plant_step_us"],
        "loop_rest_us": max(rest, 0.0),
        "controller_share": parts["controller_us"] / step_us,
        "plant_share": plant_us / step_us,
        "load_average_1min": os.getloadavg()[0],
    }
    print(f"S-path offline ({figures['steps']} steps, {figures['simulated_s']:.1f} s simulated, "
          f"completed={figures['completed']}):")
    print(f"  real-time factor {figures['real_time_factor']:.0f}x (best of {args.repeat}; median "
          f"{figures['median_real_time_factor']:.0f}x), {step_us:.2f} µs per step; goal >= 1000x")
    print(f"  controller       {parts['controller_us']:6.2f} µs  "
          f"({100 * figures['controller_share']:.0f} %)")
    print(f"  plant            {plant_us:6.2f} µs  ({100 * figures['plant_share']:.0f} %): "
          f"set_pwm {parts['set_pwm_us']:.2f}, step {parts['plant_step_us']:.2f}")
    print(f"  loop and record  {figures['loop_rest_us']:6.2f} µs")
    print(f"  (1-min load average {figures['load_average_1min']:.2f} on {os.cpu_count()} cores)")
    if args.json:
        print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
