"""Benchmark: `ruvifist-hil bench log` over socketcand, cross-process, against python-can's own
Notifier + can.Logger on the same transport, the same bytes and the same core, in the same run.

A socketcand server in this process (its own core) serves pre-rendered bench traffic (the
emulator's frames of the chapter 7 script, packed from bench.dbc) to one client process:

* python-can baseline: ``can.Bus(interface="socketcand")`` + ``can.Notifier`` +
  ``can.Logger("raw.log")`` (candump writer only), in a child process;
* ours: the CLI, ``python -m ruvifist_hil.cli bench log --interface socketcand ...`` (raw log +
  decode + CRC/counter + node health + dropouts + samples CSV + events).

Both client processes are pinned to the same core. Figures:

1. **saturated**: the server writes all ``--frames`` as fast as TCP takes them; each receiver
   stamps its first and last frame (``time.monotonic``) and the rate is frames / span. Runs
   alternate baseline, ours, ... ``--repeat`` times; the medians and the ratio of medians are
   printed, with the ratio of each pair;
2. **paced** at ``--rate`` frames/s for ``--paced-s`` s, ``--paced-runs`` times (frames stamped
   with the server's wall clock when sent; the logger not pinned unless ``--paced-pinned``): the
   logger's receive lag (wall clock minus the frame's stamp, sampled on every 16th frame,
   health.json's ``receive``) as p50 / p99 / max over the run, the share of frames over 100 ms
   (goal: max under 100 ms), and every frame must be in raw.log; medians over the runs;
3. **kill -9** during a paced run: the time from the last frame in raw.log to the kill;
   also, for the saturated runs, each client process's CPU time per frame (``getrusage`` of
   the finished child, minus a 200-frame run's: start-up and shut-down), whose ratio depends
   less on what else the machine runs than the wall-clock rates do;
4. the recorder's own CPU cost per frame, in this process (``time.thread_time``), against
   python-can's candump writer alone on the same frames.

A/B (``--ab-baseline TREE``, e.g. a ``git worktree`` of the old commit): paced and kill -9 runs
only, alternating the old code (PYTHONPATH=TREE) and this one, both through the same lag probe
(tools/bench/can_lag_probe.py), with the load average beside each run.

Usage: python tools/bench/bench_can_throughput.py [--frames 200000] [--repeat 5]
       [--rate 27000 --paced-s 60 --paced-runs 5] [--kills 3 --kill-after-s 3]
       python tools/bench/bench_can_throughput.py --ab-baseline /tmp/base --paced-runs 4 --paced-s 30
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_can_logger import bench_traffic  # noqa: E402  (the same traffic as the in-process benchmark)

PROBE = Path(__file__).resolve().parent / "can_lag_probe.py"

PYTHON = sys.executable
SETTLE_S = 0.3   # python-can's client reads the handshake with one exact-match recv(256)

BASELINE = r'''
import json, sys, time, can, logging
logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)
host, port, n, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
bus = can.Bus(interface="socketcand", host=host, port=port, channel="can0")
writer = can.Logger(out + "/baseline.log")
state = {"n": 0, "first": None, "last": None, "max_lag": 0.0}
class Stamp(can.Listener):
    def on_message_received(self, msg):
        state["n"] += 1
        now = time.monotonic()
        if state["first"] is None:
            state["first"] = now
        state["last"] = now
        if state["n"] % 64 == 0:
            state["max_lag"] = max(state["max_lag"], time.time() - msg.timestamp)
notifier = can.Notifier(bus, [writer, Stamp()], timeout=0.05)
while state["n"] < n:
    time.sleep(0.01)
notifier.stop(); writer.stop(); bus.shutdown()
json.dump(state, open(out + "/baseline.json", "w"))
'''


def running_traffic(n: int):
    """``n`` frames of bench traffic (no STOPPED heartbeats: here the session ends when the
    server closes the connection)."""
    return bench_traffic(n)


def render(frames) -> list[tuple[bytes, bytes]]:
    """Each frame as socketcand's ``< frame ID `` prefix and `` DATA >`` suffix (stamp between)."""
    return [(f"< frame {m.arbitration_id:03X} ".encode(), f" {bytes(m.data).hex().upper()} >".encode())
            for m in frames]


class Server:
    """socketcand server for one client: handshake, then saturated or paced frames, then FIN."""

    def __init__(self, lines, rate_hz: float | None = None, duration_s: float | None = None):
        self.lines = lines
        self.rate_hz = rate_hz
        self.duration_s = duration_s
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.sent = 0
        self.kill_at_sent = None    # callback(sent) -> bool, paced runs: kill the client now?
        self.killed_at_wall = None
        self.late_max_s = 0.0       # paced: the server's own lateness (a frame sent after it was due)
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _handshake(self, conn) -> None:
        conn.sendall(b"< hi >")
        buf = b""
        for reply in (b"< ok >", b"< ok >"):    # open can0, rawmode
            while b">" not in buf:
                buf += conn.recv(256)
            buf = buf[buf.index(b">") + 1:]
            conn.sendall(reply)
        time.sleep(SETTLE_S)

    def _serve(self) -> None:
        conn, _ = self.sock.accept()
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        try:
            self._handshake(conn)
            if self.rate_hz is None:
                stamp = f"{time.time():.6f}".encode()
                blob = b"".join(p + stamp + s for p, s in self.lines)
                conn.sendall(blob)
                self.sent = len(self.lines)
            else:
                self._paced(conn)
        except OSError:
            pass   # the client was killed
        finally:
            try:
                conn.shutdown(socket.SHUT_WR)
            except OSError:
                pass
            conn.close()
            self.sock.close()

    def _paced(self, conn) -> None:
        n_total = int(self.rate_hz * self.duration_s)
        t0, i, lines, k = time.monotonic(), 0, self.lines, len(self.lines)
        while i < n_total:
            due = int((time.monotonic() - t0) * self.rate_hz) + 1
            if due <= i:
                time.sleep(0.0005)
                continue
            due = min(due, n_total)
            late = time.monotonic() - t0 - i / self.rate_hz   # frame i was due at i / rate
            if late > self.late_max_s:
                self.late_max_s = late
            stamp = f"{time.time():.6f}".encode()
            conn.sendall(b"".join(lines[j % k][0] + stamp + lines[j % k][1] for j in range(i, due)))
            i = self.sent = due
            if self.kill_at_sent is not None and self.kill_at_sent(i):
                self.killed_at_wall = time.time()
                self.kill_at_sent = None
                return


def _pin(pid: int, core: int) -> None:
    if hasattr(os, "sched_setaffinity"):
        try:
            os.sched_setaffinity(pid, {core})
        except OSError:
            pass


def _start(cmd, core: int | None, env=None, cwd=None) -> subprocess.Popen:
    """Start a client, pinned to ``core`` (None: wherever the OS schedules it)."""
    pin = None if core is None else (lambda: _pin(0, core))
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=pin,
                            env=env, cwd=cwd)


class Arm:
    """Which logger runs: this tree's CLI (``tree=None, probe=False``: what the lead's run
    measures, lag from health.json), or a tree's CLI through the lag probe (A/B runs)."""

    def __init__(self, name: str, tree: Path | None = None, probe: bool = False):
        self.name, self.tree, self.probe = name, tree, probe

    def cmd_env(self, port: int, out: Path):
        args = ["bench", "log", "--interface", "socketcand", "--channel", "can0", "--host", "127.0.0.1",
                "--port", str(port), "--out", str(out), "--quiet", "--silence-timeout", "30"]
        env = dict(os.environ)
        if self.tree is not None:
            env["PYTHONPATH"] = str(self.tree)
        if not self.probe:
            return [PYTHON, "-m", "ruvifist_hil.cli", *args], env
        env["CAN_LAG_PROBE_OUT"] = str(out) + ".lag.json"
        return [PYTHON, str(PROBE), *args], env


OURS = Arm("bench log")


def _ours_cmd(port: int, out: Path) -> list[str]:
    return OURS.cmd_env(port, out)[0]


def _count_lines(path: Path) -> int:
    with open(path, "rb") as f:
        return sum(1 for _ in f)


def _child_cpu_s() -> float:
    """CPU time (user + system) of this process's finished children so far."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_baseline(lines, out: Path, core: int) -> dict:
    out.mkdir(parents=True)
    server = Server(lines)
    cpu0 = _child_cpu_s()
    proc = _start([PYTHON, "-c", BASELINE, "127.0.0.1", str(server.port), str(len(lines)), str(out)], core)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    s = json.loads((out / "baseline.json").read_text())
    return {"fps": (s["n"] - 1) / (s["last"] - s["first"]), "frames": _count_lines(out / "baseline.log"),
            "cpu_s": _child_cpu_s() - cpu0}


def run_ours(lines, out: Path, core: int, rate_hz=None, duration_s=None, arm: Arm = OURS) -> dict:
    from ruvifist_hil.bench.logger import lag_percentile

    server = Server(lines, rate_hz, duration_s)
    cpu0 = _child_cpu_s()
    load = os.getloadavg()[0]
    cmd, env = arm.cmd_env(server.port, out)
    proc = _start(cmd, core, env, arm.tree)   # in the tree: '' on sys.path is the tree's code
    _, err = proc.communicate(timeout=600 + (duration_s or 0))
    assert proc.returncode == 0, err
    cpu_s = _child_cpu_s() - cpu0
    health = json.loads((out / "health.json").read_text())
    r = health["receive"]
    result = {"fps": r["frames_per_s"], "frames": _count_lines(out / "raw.log"), "sent": server.sent,
              "cpu_s": cpu_s, "reason": health["reason"], "load": load, "server_late_s": server.late_max_s,
              "disk_max_write_s": r.get("disk_max_write_s")}
    if arm.probe:
        probe = json.loads(Path(str(out) + ".lag.json").read_text())
        h = probe["histogram_ms"]
        result.update(max_lag_s=probe["max_s"], p50_s=lag_percentile(h, 50), p99_s=lag_percentile(h, 99),
                      over_100ms=sum(h[100:]) / max(1, sum(h)))
    else:
        result.update(max_lag_s=r["max_lag_s"], p50_s=r.get("lag_p50_s"), p99_s=r.get("lag_p99_s"),
                      over_100ms=r["lag_samples_over_100ms"] / max(1, r["lag_samples"]))
    return result


def _ms(x) -> str:
    if x is None:
        return "-"
    if x >= 10.0:   # the probe's and the logger's last bin: 10 s and more
        return ">10000"
    return f"{x * 1000:.0f}" if x >= 0.0995 else f"{x * 1000:.1f}"


def paced_line(p: dict) -> str:
    lost = p["sent"] - p["frames"]
    return (f"lag p50 {_ms(p['p50_s'])} / p99 {_ms(p['p99_s'])} / max {_ms(p['max_lag_s'])} ms, "
            f"frames over 100 ms {100 * p['over_100ms']:.1f} %, lost {lost}; sent {p['sent']}  "
            f"(load {p['load']:.2f}; the logger's CPU {p['cpu_s'] / max(1, p['sent']) * 1e6:.1f} us/frame, start-up "
            f"included; server late <= {_ms(p['server_late_s'])} ms"
            + ("" if p.get("disk_max_write_s") is None else f"; longest disk write {_ms(p['disk_max_write_s'])} ms")
            + ")")


def paced_summary(runs: list[dict]) -> str:
    med = statistics.median
    return (f"median of {len(runs)}: lag p50 {_ms(med(p['p50_s'] for p in runs))} / p99 "
            f"{_ms(med(p['p99_s'] for p in runs))} / max {_ms(med(p['max_lag_s'] for p in runs))} ms "
            f"(worst run's max {_ms(max(p['max_lag_s'] for p in runs))} ms), frames over 100 ms "
            f"{100 * med(p['over_100ms'] for p in runs):.1f} %, lost {sum(p['sent'] - p['frames'] for p in runs)} "
            f"in all (goal: max < 100 ms, 0 lost; load {min(p['load'] for p in runs):.2f}-"
            f"{max(p['load'] for p in runs):.2f})")


def run_kill(lines, out: Path, core: int, rate_hz: float, after_s: float, arm: Arm = OURS) -> float:
    """kill -9 the logger ``after_s`` into a paced run; ms from the last frame on disk to the kill."""
    server = Server(lines, rate_hz, after_s + 60)
    cmd, env = arm.cmd_env(server.port, out)
    proc = _start(cmd, core, env, arm.tree)   # in the tree: '' on sys.path is the tree's code
    raw = out / "raw.log"

    def kill_now(sent: int) -> bool:
        # not before the logger has a frame on disk (a busy machine may start it late)
        if sent < rate_hz * after_s or not raw.exists() or raw.stat().st_size == 0:
            return False
        proc.send_signal(signal.SIGKILL)
        return True

    server.kill_at_sent = kill_now
    proc.communicate(timeout=180)
    server.thread.join(30)
    last = None
    with open(raw) as f:
        for line in f:
            if line.startswith("(") and ")" in line:
                last = float(line[1:line.index(")")])
    assert last is not None and server.killed_at_wall is not None, "the logger was not killed while logging"
    return (server.killed_at_wall - last) * 1000.0


def recorder_cost(frames, repeat: int) -> tuple[list[float], list[float]]:
    """CPU µs per frame (this process's CPU time, all its threads - the recorder's disk writer
    included - so other processes' load counts less than in wall time; the server thread is
    idle by now): python-can's candump writer alone, and the recorder (which includes it), each
    up to its file closed, interleaved ``repeat`` times."""
    import can

    from firmware_protocol.database import NODES
    from ruvifist_hil.bench.health import HealthMonitor
    from ruvifist_hil.bench.logger import SessionRecorder
    writer_us, rec_us = [], []
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as d:
            writer = can.Logger(Path(d) / "w.log")
            t0 = time.process_time()
            for m in frames:
                writer.on_message_received(m)
            writer.stop()
            writer_us.append((time.process_time() - t0) / len(frames) * 1e6)
            rec = SessionRecorder(Path(d), HealthMonitor(NODES))
            t0 = time.process_time()
            for m in frames:
                rec.on_message_received(m)
            rec.close()
            rec_us.append((time.process_time() - t0) / len(frames) * 1e6)
    return writer_us, rec_us


def ab_runs(args, lines) -> int:
    """Old (``--ab-baseline``) and new code alternating, paced and kill -9 runs, same probe."""
    old, new = Arm("old", args.ab_baseline, probe=True), Arm("new", None, probe=True)
    core = None if not args.paced_pinned else sorted(os.sched_getaffinity(0))[0]
    results = {old.name: [], new.name: []}
    kills = {old.name: [], new.name: []}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for i in range(args.paced_runs):
            for arm in (old, new) if i % 2 == 0 else (new, old):
                p = run_ours(lines, tmp / f"{arm.name}{i}", core, args.rate, args.paced_s, arm)
                results[arm.name].append(p)
                print(f"  {arm.name} run {i + 1}: {paced_line(p)}", flush=True)
        for i in range(args.kills):
            for arm in (old, new) if i % 2 == 0 else (new, old):
                kills[arm.name].append(run_kill(lines, tmp / f"kill_{arm.name}{i}", core, args.rate,
                                                args.kill_after_s, arm))
                print(f"  {arm.name} kill -9 {i + 1}: last frame on disk {kills[arm.name][-1]:.0f} ms before "
                      f"the kill (load {os.getloadavg()[0]:.2f})", flush=True)
    print(f"A/B, paced {args.rate:.0f} frames/s for {args.paced_s:.0f} s, alternating:")
    for arm in (old, new):
        if results[arm.name]:
            print(f"  {arm.name}: {paced_summary(results[arm.name])}")
        if kills[arm.name]:
            print(f"  {arm.name}: kill -9 window median {statistics.median(kills[arm.name]):.0f} ms, max "
                  f"{max(kills[arm.name]):.0f} ms")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200_000)
    parser.add_argument("--repeat", type=int, default=5, help="saturated runs of each, medians reported (0: paced and kill runs only)")
    parser.add_argument("--rate", type=float, default=27_000.0, help="paced rate, frames/s")
    parser.add_argument("--paced-s", type=float, default=60.0, help="paced run length (0: none)")
    parser.add_argument("--paced-runs", type=int, default=5, help="paced runs, medians reported")
    parser.add_argument("--ab-baseline", type=Path, default=None,
                        help="a source tree of the old code (git worktree): paced and kill -9 runs only, "
                             "old and new alternating, both through the lag probe")
    parser.add_argument("--kills", type=int, default=3, help="kill -9 runs (0: none)")
    parser.add_argument("--kill-after-s", type=float, default=3.0, help="kill -9 this long into a paced run")
    parser.add_argument("--paced-pinned", action="store_true",
                        help="pin the paced and kill runs' logger to the clients' core too (default: the OS "
                             "schedules it, as on a lab PC; the saturated comparison is always pinned)")
    args = parser.parse_args()
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [0]
    client_core, server_core = cores[0], cores[-1]
    _pin(0, server_core)
    frames = running_traffic(args.frames)
    lines = render(frames)
    print(f"{len(frames)} frames of bench traffic over socketcand (TCP, localhost); clients on core "
          f"{client_core}, server on core {server_core}; load average {os.getloadavg()[0]:.2f}")
    if args.ab_baseline is not None:
        return ab_runs(args, lines)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        base, ours, base_cpu, our_cpu, runs, windows = [], [], [], [], [], []
        if args.repeat:   # each client's start-up and shut-down CPU, from a run of 200 frames
            few = lines[:200]
            base_start = run_baseline(few, tmp / "base_start", client_core)["cpu_s"]
            our_start = run_ours(few, tmp / "ours_start", client_core)["cpu_s"]
        for i in range(args.repeat):
            b = run_baseline(lines, tmp / f"base{i}", client_core)
            o = run_ours(lines, tmp / f"ours{i}", client_core)
            assert b["frames"] == len(frames), b
            assert o["frames"] == len(frames), o   # zero loss
            base.append(b["fps"])
            ours.append(o["fps"])
            n = len(frames) - 200
            base_cpu.append((b["cpu_s"] - base_start) / n * 1e6)
            our_cpu.append((o["cpu_s"] - our_start) / n * 1e6)
            print(f"  run {i + 1}: python-can {b['fps']:9.0f}  bench log {o['fps']:9.0f} frames/s  "
                  f"ratio {o['fps'] / b['fps']:.2f}  (0 lost); CPU {base_cpu[-1]:.1f} / {our_cpu[-1]:.1f} us/frame")
        if args.repeat:
            mb, mo = statistics.median(base), statistics.median(ours)
            print(f"saturated, median of {args.repeat}:")
            print(f"  python-can socketcand + Notifier + Logger(.log) : {mb:9.0f} frames/s")
            print(f"  ruvifist-hil bench log (CLI)                     : {mo:9.0f} frames/s")
            print(f"  ratio bench log / python-can                     : {mo / mb:9.2f}   (goal >= 0.5; "
                  f"median of the runs' own ratios {statistics.median(o / b for o, b in zip(ours, base)):.2f})")
            cb, co = statistics.median(base_cpu), statistics.median(our_cpu)
            print(f"  by CPU time (the clients' user + system time per frame, start-up taken off; less "
                  f"sensitive to other processes): python-can {cb:.1f} us/frame, bench log {co:.1f} us/frame, "
                  f"ratio {cb / co:.2f}")
        paced_core = client_core if args.paced_pinned else None
        if args.paced_s > 0 and args.paced_runs > 0:
            print(f"paced {args.rate:.0f} frames/s for {args.paced_s:.0f} s, {args.paced_runs} runs "
                  f"({'pinned' if args.paced_pinned else 'not pinned'}; lag of every 16th frame):")
            for i in range(args.paced_runs):
                runs.append(run_ours(lines, tmp / f"paced{i}", paced_core, args.rate, args.paced_s))
                print(f"  run {i + 1}: {paced_line(runs[-1])}", flush=True)
            print(f"  {paced_summary(runs)}")
        if args.kills > 0:
            load = os.getloadavg()[0]
            windows = [run_kill(lines, tmp / f"kill{i}", paced_core, args.rate, args.kill_after_s)
                       for i in range(args.kills)]
            print(f"kill -9 at {args.rate:.0f} frames/s, {args.kill_after_s:g} s into a paced run: last frame on disk "
                  + ", ".join(f"{w:.0f}" for w in windows) + f" ms before the kill (goal <= 100 ms; load "
                  f"{load:.2f}-{os.getloadavg()[0]:.2f})")
    rec_us = []
    if args.repeat:
        writer_us, rec_us = recorder_cost(frames[:100_000], args.repeat)
        print(f"recorder's own CPU cost, in-process, median of {args.repeat}: {statistics.median(rec_us):.1f} us/frame "
              f"(min {min(rec_us):.1f}; python-can's candump writer alone, included: {statistics.median(writer_us):.1f}, "
              f"min {min(writer_us):.1f}); goal <= 10 us")
    print(f"issue 16's goals (load average now {os.getloadavg()[0]:.2f}):")
    goals = []
    if args.repeat:
        ratio = statistics.median(ours) / statistics.median(base)
        goals.append((f"bench log / python-can, saturated, ratio of the medians of {args.repeat}", f"{ratio:.2f}",
                      ">= 0.5", ratio >= 0.5))
        cost = statistics.median(rec_us)
        goals.append(("recorder's own CPU cost, median", f"{cost:.1f} us/frame", "<= 10 us", cost <= 10.0))
    if runs:
        worst = max(p["max_lag_s"] for p in runs)
        goals.append((f"paced {args.rate:.0f} frames/s x {args.paced_s:.0f} s: max lag, median of {len(runs)} runs "
                      f"(worst run)", f"{_ms(statistics.median(p['max_lag_s'] for p in runs))} ms ({_ms(worst)} ms)",
                      "< 100 ms", statistics.median(p["max_lag_s"] for p in runs) < 0.1))
    lost = sum(p["sent"] - p["frames"] for p in runs)
    goals.append(("frames lost (saturated and paced runs)", str(lost), "0", lost == 0))
    if windows:
        goals.append((f"kill -9 window, worst of {len(windows)}", f"{max(windows):.0f} ms", "<= 100 ms",
                      max(windows) <= 100.0))
    for what, value, goal, met in goals:
        print(f"  {what:<72} {value:>18}  goal {goal:<9} {'met' if met else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
