"""Plant speed: compiled RK4 step vs the readable numpy reference, single vehicle and batch.

    .venv/bin/python tools/bench/bench_plant.py [--quick] [--before REV]

Both implementations are measured in the same run on the same state; the ratio is printed.
The first call of each kernel (JIT load/compile) is excluded. The vehicle is 50 m deep
(fully submerged), plus one row with it afloat at the surface, partly wet (sim/surface.py).
``--before REV`` also times ``sim/fast.py`` as it was at git revision REV on the same deep
state (default: fbcbcfc, the kernel before the free surface), for the surface's cost when
submerged.
"""
from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

import sim
from sim import fast, integrator


def per_call(fn, repeat: int) -> float:
    """Best of 5 rounds of the mean time per call, s."""
    fn()
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(repeat):
            fn()
        best = min(best, (time.perf_counter() - t0) / repeat)
    return best


def kernel_at(rev: str):
    """``sim/fast.py`` of git revision ``rev`` as a module of its own (same numba, same run)."""
    root = Path(__file__).resolve().parents[2]
    source = subprocess.run(["git", "-C", str(root), "show", f"{rev}:sim/fast.py"], check=True,
                            capture_output=True, text=True).stdout
    folder = Path(tempfile.mkdtemp(prefix="fast_before_"))
    path = folder / "fast_before.py"
    path.write_text(source.replace("from . import ", "from sim import ").replace("from .", "from sim."))
    spec = importlib.util.spec_from_file_location("fast_before", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["fast_before"] = module
    spec.loader.exec_module(module)
    return module


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    parser.add_argument("--before", default="fbcbcfc", metavar="REV",
                        help="git revision whose kernel is timed beside today's ('' to skip)")
    args = parser.parse_args()
    k = 0.1 if args.quick else 1.0

    vehicle = sim.load_vehicle()
    x13 = sim.rest_state()
    x13[2] = 50.0  # deep: the ch. 2 model
    x13[7:13] = [0.5, 0.05, 0.02, 0.02, 0.01, 0.1]
    forces = np.array([20.0, 18.0, -15.0, -17.0, 3.0, 3.5, 2.5, 3.0])
    current = (0.1, 0.05, 0.0)

    ref = per_call(lambda: integrator.reference_step(x13.copy(), forces, vehicle, current, 0.01), int(2000 * k))

    def advance_time(kernel, x, n_per_call, repeat):
        buf = kernel.new_buffer(kernel.pack(vehicle, current, lag=False), np.zeros(2), 0, 0.01, direct=True)
        state = np.concatenate([x, forces])
        buf[kernel.O_X:kernel.O_X + kernel.N_FULL] = state

        def call():
            buf[kernel.O_X:kernel.O_X + kernel.N_FULL] = state  # same state every call
            kernel.advance(buf, n_per_call)
        return per_call(call, repeat) / n_per_call

    one = advance_time(fast, x13, 1, int(200_000 * k))
    many = advance_time(fast, x13, 1000, int(300 * k))
    afloat = sim.floating_state(vehicle)
    afloat[7:13] = [0.5, 0.0, 0.0, 0.0, 0.0, 0.0]  # under way at the surface, partly wet
    surfaced = advance_time(fast, afloat, 1000, int(300 * k))

    plant = sim.Plant(vehicle, x0=x13)
    plant.set_pwm([1700, 1700, 1300, 1300, 1550, 1550, 1550, 1550])
    plant_one = per_call(lambda: plant.step(1), int(200_000 * k))

    rows = [
        ("numpy reference RK4 step (integrator.reference_step)", ref, 1.0),
        ("compiled RK4 step, one Python call per step (fast.advance)", one, ref / one),
        ("compiled RK4 step, 1000 steps per call", many, ref / many),
        ("  the same afloat at the surface (partly wet hull)", surfaced, ref / surfaced),
    ]
    if args.before:  # interleaved rounds, best of each: a busy machine slows both alike
        before = kernel_at(args.before)
        now_best = old_best = float("inf")
        for _ in range(7):
            now_best = min(now_best, advance_time(fast, x13, 1000, int(100 * k) + 1))
            old_best = min(old_best, advance_time(before, x13, 1000, int(100 * k) + 1))
        many, old_many = min(many, now_best), old_best
        rows[2] = ("compiled RK4 step, 1000 steps per call", many, ref / many)
        rows.append((f"  the same with sim/fast.py of {args.before} (no surface)", old_many, ref / old_many))
    rows.append(("Plant.step(1): ESC dead time + T200 map + lag + RK4", plant_one, ref / plant_one))

    n = 1000
    X = np.tile(np.concatenate([x13, forces]), (n, 1))
    PWM = np.tile(np.array([1700.0, 1700, 1300, 1300, 1550, 1550, 1550, 1550]), (n, 1))
    P = np.tile(fast.pack(vehicle, current), (n, 1))
    grid = np.ascontiguousarray(vehicle.t200.at_voltage(16.0)[0])
    steps = 20
    for threads in sorted({1, numba.config.NUMBA_NUM_THREADS}):
        numba.set_num_threads(threads)
        t = per_call(lambda: fast.batch_steps(X, PWM, grid, P, 0.01, steps), max(1, int(20 * k)))
        per = t / (n * steps)
        rows.append((f"batch of {n} vehicles, {threads} thread(s), per vehicle-step", per, ref / per))

    print(f"{'what':<66} {'µs/step':>10} {'speed-up vs numpy':>18}")
    for name, seconds, ratio in rows:
        print(f"{name:<66} {seconds * 1e6:>10.3f} {ratio:>17.0f}x")
    print("goals: <= 1 µs per single-vehicle step from Python; <= 0.3 µs per vehicle-step in batch (N = 1000)")
    if args.before:
        print(f"submerged step, today / {args.before}: {many / old_many:.2f} (issue 14 goal: <= 1.20)")


if __name__ == "__main__":
    main()
