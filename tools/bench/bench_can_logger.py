"""Benchmark: the bench logger's sustained rate against python-can's own Logger + Notifier.

Both consume the same pre-queued bench traffic (the emulator's frames: encoders, load cells,
heartbeats) from a python-can virtual bus on one core; the figure is frames per second from
Notifier start until the last frame is recorded, and the ratio ours / python-can.

* python-can baseline: ``can.Notifier(bus, [can.Logger("raw.log")])`` (candump writer only)
* ours: ``BenchLogger`` = the same candump writer + DBC-compiled decode + CRC/counter check +
  node health + dropouts + decoded-samples CSV + events, handed to the disk-writer thread every 50 ms

The cross-process figures (the CLI over socketcand, paced lag, kill -9) are
``bench_can_throughput.py``'s.

``--soak S`` then feeds paced traffic at ``--rate`` frames/s for S seconds (600 for the
10-minute figure) and samples the resident memory every 10 s to show it stays flat, and that
nothing was lost.

Usage: python tools/bench/bench_can_logger.py [--frames 200000] [--soak 60 --rate 9000]
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import can

from ruvifist_hil.bench.emulator import BenchEmulator
from ruvifist_hil.bench.logger import BenchLogger
from ruvifist_hil.bench.script import load_script


def rss_mib() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


class _Collect:
    """A bus stand-in that keeps what the emulator sends."""

    def __init__(self):
        self.frames: list[can.Message] = []

    def send(self, msg, timeout=None):
        self.frames.append(msg)

    def recv(self, timeout=None):
        return None


def bench_traffic(n: int) -> list[can.Message]:
    """n frames of realistic bench traffic: the chapter 7 script replayed, without the STOPPED
    heartbeats that end each play (they would end the logger's session: the emulator's end)."""
    sink = _Collect()
    BenchEmulator(sink, load_script("thesis_ch7"), speed=0, t0_epoch_s=1.7e9).run()
    base = [m for m in sink.frames if not (m.arbitration_id >> 7 == 0x700 >> 7 and m.data[0] == 4)]
    out = []
    dt = base[-1].timestamp - base[0].timestamp + 0.01
    k = 0
    while len(out) < n:
        for m in base:
            out.append(can.Message(arbitration_id=m.arbitration_id, data=m.data, is_extended_id=False,
                                   timestamp=m.timestamp + k * dt))
            if len(out) == n:
                break
        k += 1
    return out


def _fill(channel: str, frames) -> can.BusABC:
    rx = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    with can.Bus(interface="virtual", channel=channel, preserve_timestamps=True) as tx:
        for m in frames:
            tx.send(m)
    return rx


def run_python_can(frames, out_dir: Path) -> float:
    rx = _fill("bench-baseline", frames)
    done = threading.Event()
    count = [0]

    class Counter(can.Listener):
        def on_message_received(self, msg):
            count[0] += 1
            if count[0] == len(frames):
                done.set()

    writer = can.Logger(out_dir / "baseline.log")
    t0 = time.perf_counter()
    notifier = can.Notifier(rx, [writer, Counter()], timeout=0.05)
    done.wait(600)
    elapsed = time.perf_counter() - t0
    notifier.stop()
    writer.stop()
    rx.shutdown()
    return len(frames) / elapsed


def run_ours(frames, out_dir: Path) -> float:
    rx = _fill("bench-ours", frames)
    # each run a session of its own: the logger refuses a directory that holds one
    logger = BenchLogger(rx, tempfile.mkdtemp(prefix="ours-", dir=out_dir), silence_timeout_s=60)
    t0 = time.perf_counter()
    logger.start()
    result = logger.run(until=lambda: logger.recorder.frames >= len(frames))
    elapsed = time.perf_counter() - t0
    rx.shutdown()
    assert result.frames == len(frames), result
    return len(frames) / elapsed


def soak(duration_s: float, rate_hz: float, out_dir: Path) -> None:
    frames = bench_traffic(int(rate_hz))           # one second of traffic, replayed
    tx = can.Bus(interface="virtual", channel="bench-soak", preserve_timestamps=True)
    rx = can.Bus(interface="virtual", channel="bench-soak", preserve_timestamps=True)
    logger = BenchLogger(rx, out_dir / "soak", silence_timeout_s=10)
    sent = [0]
    stop = threading.Event()

    def produce():
        # the producer stands in for the bus: on Linux the affinity call below moves only this
        # thread, so the logger (main + Notifier threads) keeps its own core
        cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
        all_cores = sorted(range(os.cpu_count() or 1))
        if len(all_cores) > 1 and hasattr(os, "sched_setaffinity"):
            os.sched_setaffinity(0, {c for c in all_cores if c not in cores[:1]} or set(all_cores))
        t0 = time.monotonic()
        second = 0
        while not stop.is_set() and second < duration_s:
            for i, m in enumerate(frames):
                if i % 500 == 0:
                    delay = t0 + second + i / rate_hz - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                tx.send(can.Message(arbitration_id=m.arbitration_id, data=m.data, is_extended_id=False,
                                    timestamp=time.time()))
                sent[0] += 1
            second += 1

    samples = []
    producer = threading.Thread(target=produce, daemon=True)
    logger.start()
    producer.start()
    t_start = time.monotonic()

    def sample():
        while producer.is_alive():
            samples.append((time.monotonic() - t_start, rss_mib(), logger.recorder.frames, sent[0]))
            if stop.wait(10):
                return

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    result = logger.run(until=lambda: not producer.is_alive() and logger.recorder.frames >= sent[0])
    stop.set()
    tx.shutdown()
    rx.shutdown()
    print(f"\nsoak: {duration_s:.0f} s at {rate_hz:.0f} frames/s paced: sent {sent[0]}, logged {result.frames}, "
          f"lost {sent[0] - result.frames}")
    print(f"  {'t [s]':>6} {'RSS [MiB]':>10} {'logged':>9} {'sent':>9} {'backlog':>8}")
    for t, rss, logged, s in samples:
        print(f"  {t:6.0f} {rss:10.1f} {logged:9d} {s:9d} {s - logged:8d}")
    if len(samples) >= 2:
        print(f"  RSS change from the first to the last sample: {samples[-1][1] - samples[0][1]:+.1f} MiB")
        kept_up = [x for x in samples if x[3] - x[2] < rate_hz]   # less than 1 s behind
        if len(kept_up) >= 2:
            print(f"  RSS change over the samples where the logger was < 1 s behind: "
                  f"{kept_up[-1][1] - kept_up[0][1]:+.1f} MiB ({len(kept_up)} of {len(samples)} samples)")
        print("  (a backlog waits in python-can's unbounded virtual-bus queue, so it shows as RSS; "
              "the logger itself keeps no per-frame state)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200_000)
    parser.add_argument("--repeat", type=int, default=3, help="N runs each; best and median reported")
    parser.add_argument("--soak", type=float, default=0.0, help="paced soak test duration (s); 600 = 10 min")
    parser.add_argument("--rate", type=float, default=9000.0, help="soak rate, frames/s")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})   # one core, as specified
    frames = bench_traffic(args.frames)
    print(f"{len(frames)} frames of bench traffic, pinned to one core, best of {args.repeat}")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        import statistics
        base_runs = [run_python_can(frames, out) for _ in range(args.repeat)]
        our_runs = [run_ours(frames, out) for _ in range(args.repeat)]
        baseline, ours = max(base_runs), max(our_runs)
        print(f"python-can Logger(.log) + Notifier : {baseline:10.0f} frames/s  (raw log only; "
              f"median {statistics.median(base_runs):.0f})")
        print(f"ruvifist bench logger              : {ours:10.0f} frames/s  (raw log + decode + health + CSV; "
              f"median {statistics.median(our_runs):.0f})")
        print(f"ratio ours / python-can            : {ours / baseline:10.2f}  "
              f"(medians: {statistics.median(our_runs) / statistics.median(base_runs):.2f})")
        print(f"goal 27 000 frames/s (3x a saturated 1 Mbit/s bus): {'met' if ours >= 27_000 else 'NOT met'}")
        print(f"peak RSS so far: {rss_mib():.1f} MiB")
        if args.soak:
            soak(args.soak, args.rate, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
