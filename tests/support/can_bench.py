"""Fixtures of the CAN bench tests: unique virtual channels, no leaked virtual buses, and real
`ruvifist-hil bench` processes that are always ended."""
from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import threading
import uuid

import can.interfaces.virtual as virtual
import pytest

_channel_numbers = itertools.count()


@pytest.fixture(autouse=True)
def check_unclosed_virtual_channel():
    """Fail a test that leaves a python-can virtual bus open (python-can's own conftest idea)."""
    before = set(virtual.channels)
    yield
    leaked = set(virtual.channels) - before
    assert not leaked, f"virtual CAN channels left open by the test: {sorted(map(str, leaked))}"


@pytest.fixture
def channel(request) -> str:
    """A virtual channel name no other test uses."""
    return f"bench-{os.getpid()}-{next(_channel_numbers)}-{request.node.name}"


@pytest.fixture
def virtual_pair(channel):
    """(emulator bus, logger bus) on one fresh virtual channel; both closed afterwards.

    The emulator's bus keeps the simulated timestamps (python-can applies
    ``preserve_timestamps`` on the sending side).
    """
    import can

    tx = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    try:
        rx = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
        try:
            yield tx, rx
        finally:
            rx.shutdown()
    finally:
        tx.shutdown()


@pytest.fixture(scope="session")
def session_runner():
    """The :func:`run_session` helper, as a fixture (test modules cannot import conftest)."""
    return run_session


def run_session(tx, rx, script, out_dir, speed=0, **logger_kwargs):
    """Play ``script`` (as fast as possible by default) and log it until every frame is recorded."""
    from ruvifist_hil.bench.emulator import BenchEmulator
    from ruvifist_hil.bench.logger import BenchLogger

    logger = BenchLogger(rx, out_dir, **logger_kwargs)
    try:
        logger.start()
        summary = BenchEmulator(tx, script, speed=speed).run()
        result = logger.run(duration_s=60, until=lambda: logger.recorder.frames >= summary.frames_sent)
    finally:
        logger.stop()
    return summary, result


# -- real processes ---------------------------------------------------------------------------
#: set (to a value unique per process) in the environment of every process a test starts; its
#: children inherit it, so what a command left running can be found whatever it is called
MARKER_VAR = "RUVIFIST_BENCH_TEST_PROCESS"


def bench_command(*args) -> list[str]:
    """``ruvifist-hil bench ARGS`` as a real process."""
    return [sys.executable, "-m", "ruvifist_hil.cli", "bench", *args]


def marked_pids(marker: str) -> list[int]:
    """Live processes whose environment carries ``MARKER_VAR=marker`` (zombies have none)."""
    tag = f"{MARKER_VAR}={marker}".encode()
    pids = []
    for entry in os.scandir("/proc"):
        if entry.name.isdigit():
            try:
                with open(f"/proc/{entry.name}/environ", "rb") as f:
                    if tag in f.read().split(b"\0"):
                        pids.append(int(entry.name))
            except OSError:   # gone meanwhile, or not ours
                pass
    return pids


class Lines:
    """The lines of a process's pipe, read by a thread; wait for one without sleeping blindly."""

    def __init__(self, stream):
        self.lines: list[str] = []
        self._new = threading.Condition()
        self._eof = False
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream) -> None:
        for line in stream:
            with self._new:
                self.lines.append(line.rstrip("\r\n"))
                self._new.notify_all()
        with self._new:
            self._eof = True
            self._new.notify_all()

    def wait_for(self, text: str, timeout: float = 60.0) -> str:
        """The first line containing ``text``; fails after ``timeout`` s or at end of output."""
        def found():
            return next((line for line in self.lines if text in line), None)
        with self._new:
            self._new.wait_for(lambda: found() is not None or self._eof, timeout)
            line = found()
        assert line is not None, f"no line with {text!r} within {timeout} s: {self.lines[-20:]}"
        return line

    def text(self, timeout: float = 60.0) -> str:
        """Everything, once the pipe is closed (the process exited)."""
        self._thread.join(timeout)
        return "\n".join(self.lines)


class BenchProcesses:
    """Starts processes in their own session, each with its own marker in the environment; the
    fixture kills every process group and every marked process at the end, even on failure."""

    def __init__(self):
        self.started: list[subprocess.Popen] = []

    def start(self, cmd, *, env=None, **kwargs) -> subprocess.Popen:
        marker = f"{os.getpid()}-{uuid.uuid4().hex}"
        env = dict(os.environ if env is None else env, PYTHONUNBUFFERED="1", **{MARKER_VAR: marker})
        kwargs.setdefault("stdin", subprocess.DEVNULL)
        proc = subprocess.Popen(cmd, env=env, text=True, start_new_session=True, **kwargs)
        proc.marker = marker
        self.started.append(proc)
        return proc

    def bench(self, *args, **kwargs) -> subprocess.Popen:
        """Start ``ruvifist-hil bench ARGS``."""
        return self.start(bench_command(*args), **kwargs)

    @staticmethod
    def lines(stream) -> Lines:
        return Lines(stream)

    def leftovers(self, proc) -> list[int]:
        """Processes still running that ``proc`` or its children started (proc itself reaped)."""
        return marked_pids(proc.marker)

    def stop_all(self) -> None:
        for proc in self.started:
            if proc.poll() is None:   # not reaped: its pid is still its group's id
                os.killpg(proc.pid, signal.SIGKILL)
            for pid in marked_pids(proc.marker):   # anything it started that left the group
                try:
                    os.kill(pid, signal.SIGKILL)
                except OSError:
                    pass
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                pass


@pytest.fixture
def processes():
    """A :class:`BenchProcesses`; everything it started is killed and reaped afterwards."""
    procs = BenchProcesses()
    try:
        yield procs
    finally:
        procs.stop_all()


@pytest.fixture
def emulator_thread():
    """A socketcand server in the test process playing the chapter 7 script in real time."""
    from ruvifist_hil.bench.emulator import BenchEmulator
    from ruvifist_hil.bench.script import load_script
    from ruvifist_hil.bench.socketcand_server import SocketcandServer

    stop = threading.Event()
    server = SocketcandServer("127.0.0.1", 0, "can0")

    def play():
        if server.wait_for_clients(1, timeout_s=120):
            BenchEmulator(server, load_script("thesis_ch7"), speed=1).run(stop)

    thread = threading.Thread(target=play, daemon=True)
    thread.start()
    try:
        yield server
    finally:
        stop.set()
        server.shutdown()
        thread.join(timeout=30)
