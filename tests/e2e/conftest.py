"""End-to-end tests of the commands as an operator runs them: real processes, real signals, real
sockets. Every process a test starts carries an environment variable with a value unique to
the test (children inherit it), so "no process left" is checked by what processes inherit, not
by their names; whatever is left is killed at the end, also when the test fails."""
from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "ruvifist_hil" / "mission" / "plans"
TAG = "RUVIFIST_TEST_TAG"
START_S = 120.0  # a fresh machine compiles the numba kernels at the first start


def tagged_pids(tag: str) -> list[int]:
    """Processes whose environment holds ``TAG=tag``."""
    needle = f"{TAG}={tag}".encode()
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/environ", "rb") as fh:
                env = fh.read().split(b"\0")
            with open(f"/proc/{entry}/stat", "rb") as fh:
                state = fh.read().rsplit(b")", 1)[1].split()[0]
        except OSError:
            continue
        if needle in env and state != b"Z":  # (a zombie has exited; its parent has not reaped it)
            pids.append(int(entry))
    return pids


class Proc:
    """A command run as a process, its output lines collected by reader threads."""

    def __init__(self, args: list[str], env: dict, cwd: Path | None = None) -> None:
        self.popen = subprocess.Popen([sys.executable, "-m", "ruvifist_hil.cli", *args], env=env, cwd=cwd,
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                      start_new_session=True)
        self.lines: queue.Queue = queue.Queue()
        self.out: list[str] = []
        self.err: list[str] = []
        self._readers = [threading.Thread(target=self._read, args=(s, k, d), daemon=True)
                         for s, k, d in ((self.popen.stdout, "out", self.out), (self.popen.stderr, "err", self.err))]
        for t in self._readers:
            t.start()

    def _read(self, stream, kind: str, sink: list) -> None:
        for line in stream:
            sink.append(line)
            self.lines.put((kind, line))

    def wait_for(self, text: str, timeout_s: float = START_S) -> str:
        """The first output line (stdout or stderr) containing ``text``."""
        deadline = time.monotonic() + timeout_s
        for line in self.out + self.err:
            if text in line:
                return line
        while time.monotonic() < deadline:
            try:
                _, line = self.lines.get(timeout=0.2)
            except queue.Empty:
                if self.popen.poll() is not None and self.lines.empty():
                    break
                continue
            if text in line:
                return line
        raise AssertionError(f"no line with {text!r} (exit {self.popen.poll()}); stdout:\n{''.join(self.out)}"
                             f"\nstderr:\n{''.join(self.err)}")

    def signal(self, sig: int) -> None:
        self.popen.send_signal(sig)  # the process itself, as a shell's kill or a terminal's Ctrl-C

    def wait(self, timeout_s: float = 60.0) -> int:
        code = self.popen.wait(timeout_s)
        for t in self._readers:
            t.join(5.0)
        return code

    @property
    def stdout(self) -> str:
        return "".join(self.out)

    @property
    def stderr(self) -> str:
        return "".join(self.err)


class Runner:
    """Starts commands tagged for one test; ``leftovers()`` lists what is still running."""

    def __init__(self) -> None:
        self.tag = uuid.uuid4().hex
        self.procs: list[Proc] = []

    def start(self, *args: str, cwd: Path | None = None, env: dict | None = None) -> Proc:
        full = dict(os.environ, **(env or {}), **{TAG: self.tag, "PYTHONUNBUFFERED": "1"})
        proc = Proc([str(a) for a in args], full, cwd)
        self.procs.append(proc)
        return proc

    def leftovers(self, settle_s: float = 10.0) -> list[int]:
        """Tagged processes still alive after up to ``settle_s`` (a process that was told to stop
        gets that long to go)."""
        deadline = time.monotonic() + settle_s
        while True:
            left = tagged_pids(self.tag)
            if not left or time.monotonic() > deadline:
                return left
            time.sleep(0.1)

    def cleanup(self) -> None:
        for pid in tagged_pids(self.tag):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        for p in self.procs:
            try:
                p.popen.kill()
                p.wait(10)
            except (OSError, subprocess.TimeoutExpired):
                pass


@pytest.fixture
def runner():
    r = Runner()
    try:
        yield r
    finally:
        r.cleanup()
