"""From a logged session to bench tests: load steps found as plateaus of the force signal.

The thesis procedure (7.1): preload measured at rest, load steps applied and held, load
removed, preload measured again, rope re-tensioned before the next test. In the log that is:

* a *step* is a plateau of the disturbance force Fd (load cell node 3) lasting at least
  ``min_plateau_s``; its opening is the mean free-joint encoder angle (node 2) over the
  plateau's central part;
* a *rest* plateau has |Fd| below ``rest_force_n``; a test runs from one rest plateau through
  its loaded plateaus to the next rest plateau;
* the preload after a test is the rope tension (node 4) at the start of the following rest
  plateau, the preload before the next test the tension at its end (after re-tensioning).
"""
from __future__ import annotations

import csv
import logging
import math
from bisect import bisect_left, bisect_right
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ruvifist_hil.bench.results import BenchTest, LoadStep

log = logging.getLogger(__name__)

SAMPLES_FILE = "samples.csv"
EVENTS_FILE = "events.jsonl"
SAMPLE_COLUMNS = ("timestamp", "node", "quantity", "value", "unit")

#: which node plays which part in the analysis (firmware_protocol.database.NODES)
DISTURBANCE_NODE, FREE_JOINT_NODE, TENSION_NODE = 3, 2, 4


class SessionError(ValueError):
    """The session directory does not hold what a report needs."""


@dataclass(frozen=True)
class Series:
    t_s: np.ndarray
    value: np.ndarray

    def mean_between(self, t0: float, t1: float) -> float | None:
        i, j = bisect_left(self.t_s, t0), bisect_right(self.t_s, t1)
        return float(np.mean(self.value[i:j])) if j > i else None


#: the series a report needs
REPORT_SERIES = frozenset({(DISTURBANCE_NODE, "force"), (FREE_JOINT_NODE, "joint_angle"), (TENSION_NODE, "force")})


def read_samples(path: str | Path, wanted=None) -> dict[tuple[int, str], Series]:
    """Read a decoded-samples CSV into one time series per (node, quantity), in SI units.

    Degrees become radians here (the CSV keeps the protocol's units, stated per row).
    A last line cut short by a crash is skipped. ``wanted`` limits the (node, quantity) pairs
    kept, so that hours of log fit in memory (8 bytes per value).
    """
    from array import array

    path = Path(path)
    columns: dict[tuple[int, str], tuple[array, array]] = {}
    try:
        handle = path.open(newline="")
    except OSError as exc:
        raise SessionError(f"cannot read {path}: {exc.strerror}") from None
    with handle:
        reader = csv.reader(handle)
        header = next(reader, None)
        if header is None or tuple(header) != SAMPLE_COLUMNS:
            raise SessionError(f"{path} is not a bench samples file (expected header {','.join(SAMPLE_COLUMNS)})")
        for row in reader:
            if len(row) != 5:
                continue  # torn last line of a killed logger
            try:
                t, node, value = float(row[0]), int(row[1]), float(row[3])
            except ValueError:
                continue
            key = (node, row[2])
            if wanted is not None and key not in wanted:
                continue
            if row[4] in ("deg", "deg/s"):
                value = math.radians(value)
            ts, vs = columns.setdefault(key, (array("d"), array("d")))
            ts.append(t)
            vs.append(value)
    return {k: Series(np.frombuffer(ts), np.frombuffer(vs)) for k, (ts, vs) in columns.items()}


@dataclass(frozen=True)
class Plateau:
    start_s: float
    end_s: float
    force_n: float


def find_plateaus(series: Series, min_duration_s: float = 0.6, tolerance_n: float = 2.0,
                  relative_tolerance: float = 0.02) -> list[Plateau]:
    """Maximal runs where the force stays within a band (``tolerance_n`` or a fraction of it)."""
    t, f = series.t_s, series.value
    plateaus = []
    i, n = 0, len(f)
    while i < n:
        lo = hi = f[i]
        j = i + 1
        while j < n:
            lo2, hi2 = min(lo, f[j]), max(hi, f[j])
            if hi2 - lo2 > max(tolerance_n, relative_tolerance * abs(0.5 * (lo2 + hi2))):
                break
            lo, hi = lo2, hi2
            j += 1
        if t[j - 1] - t[i] >= min_duration_s:
            trim = 0.1 * (t[j - 1] - t[i])
            mid = (t >= t[i] + trim) & (t <= t[j - 1] - trim)
            plateaus.append(Plateau(float(t[i]), float(t[j - 1]), float(np.mean(f[mid]))))
        i = j
    return plateaus


def tests_from_series(series: dict[tuple[int, str], Series], rest_force_n: float = 9.81,
                      min_plateau_s: float = 0.6, preload_window_s: float = 0.3,
                      log_closed: bool = True, g_m_s2: float = 9.81) -> list[BenchTest]:
    """Split a session into bench tests (see the module docstring). ``log_closed=False``: the
    logger did not close the session (killed), so a test the log ends in is incomplete;
    ``g_m_s2``: the rig's standard gravity, for loads in kg in the notes."""
    try:
        force = series[(DISTURBANCE_NODE, "force")]
        angle = series[(FREE_JOINT_NODE, "joint_angle")]
    except KeyError as exc:
        raise SessionError(f"the session has no samples of node {exc.args[0][0]} {exc.args[0][1]}: "
                           "was that node connected and publishing?") from None
    tension = series.get((TENSION_NODE, "force"))
    plateaus = find_plateaus(force, min_plateau_s)
    # merge consecutive rest plateaus (re-tensioning can break one rest into several)
    merged: list[Plateau] = []
    for p in plateaus:
        if merged and abs(p.force_n) < rest_force_n and abs(merged[-1].force_n) < rest_force_n:
            merged[-1] = Plateau(merged[-1].start_s, p.end_s, 0.5 * (merged[-1].force_n + p.force_n))
        else:
            merged.append(p)

    origin = float(force.t_s[0]) if len(force.t_s) else 0.0

    def step(p: Plateau, direction: str, notes: list[str]) -> LoadStep | None:
        """The step's means; None (and a note) if the free-joint encoder has no samples in it."""
        trim = 0.1 * (p.end_s - p.start_s)
        if direction == "rest":  # opening and tension at rest: the end, after any re-tensioning
            t0, t1 = max(p.start_s, p.end_s - preload_window_s), p.end_s
        else:
            t0, t1 = p.start_s + trim, p.end_s - trim
        opening = angle.mean_between(t0, t1)
        if opening is None:  # the node dropped out (its loss and return are in events.jsonl)
            what = "the rest before the test" if direction == "rest" else f"the {p.force_n / g_m_s2:.1f} kg step"
            notes.append(f"no free-joint encoder (node {FREE_JOINT_NODE}) samples during {what}, "
                         f"{t0 - origin:.1f}-{t1 - origin:.1f} s into the session: left out")
            return None
        return LoadStep(p.force_n, opening, direction, p.start_s, p.end_s,
                        tension.mean_between(t0, t1) if tension is not None else None, (t0, t1))

    def tension_at(t0: float, t1: float) -> float | None:
        return tension.mean_between(t0, t1) if tension is not None else None

    tests: list[BenchTest] = []
    k = 0
    while k < len(merged):
        if abs(merged[k].force_n) >= rest_force_n:
            k += 1  # a load applied before any rest: no preload reference, skip it
            continue
        rest = merged[k]
        loaded = []
        m = k + 1
        while m < len(merged) and abs(merged[m].force_n) >= rest_force_n:
            loaded.append(merged[m])
            m += 1
        if not loaded:
            break
        notes: list[str] = []
        steps = []
        at_rest = step(rest, "rest", notes)
        if at_rest is None:  # no reference opening: the load steps cannot be evaluated either
            notes.append("without the opening at rest this test has no result")
        else:
            steps.append(at_rest)
            previous = 0.0
            for p in loaded:
                st = step(p, "unloading" if p.force_n < previous - 2.0 else "loading", notes)
                previous = p.force_n
                if st is not None:
                    steps.append(st)
        after = None
        complete = True
        if m < len(merged):
            nxt = merged[m]
            after = tension_at(nxt.start_s, min(nxt.end_s, nxt.start_s + preload_window_s))
        elif log_closed:  # stopped by the operator before the load came off: the steps are whole
            notes.append("the log ends before the load was removed: no preload after the test")
        else:
            complete = False
            notes.append("the log ends during this test and the session was not closed: the test may "
                         "be incomplete, so no modulus")
        before = tension_at(max(rest.start_s, rest.end_s - preload_window_s), rest.end_s)
        tests.append(BenchTest(f"test {len(tests) + 1}", tuple(steps), before, after, tuple(notes), complete))
        k = m
    return tests


def tests_from_session(directory: str | Path, **kwargs) -> list[BenchTest]:
    """Read ``samples.csv`` of a session directory (live or finished) and find its tests."""
    path = Path(directory) / SAMPLES_FILE
    if not path.exists():
        raise SessionError(f"{directory} has no {SAMPLES_FILE}: is it a 'bench log' output directory?")
    closed = session_closed(directory)
    tests = tests_from_series(read_samples(path, REPORT_SERIES), log_closed=closed, **kwargs)
    if tests and not closed:
        last = tests[-1]
        tests[-1] = replace(last, notes=last.notes + (
            "the session was not closed (no session_end in events.jsonl: the logger was killed, lost "
            "its disk, or is still running)",))
    return tests


def session_closed(directory: str | Path) -> bool:
    """True if the logger wrote its session_end event (it stopped, not killed)."""
    try:
        with open(Path(directory) / EVENTS_FILE, encoding="utf-8") as f:
            return any('"session_end"' in line for line in f)
    except OSError:
        return False


def series_from_raw_log(path: str | Path) -> dict[tuple[int, str], Series]:
    """Decode a python-can log file of any format (.log, .asc, .blf, .trc, ...) into series.

    Frames that fail their checksum or carry out-of-range values are skipped, as the live
    logger does.
    """
    import can

    from firmware_protocol import codec
    from firmware_protocol.database import DATA_BASE_ID, NODES, NodeKind

    columns: dict[tuple[int, str], tuple[list[float], list[float]]] = {}
    try:
        reader = can.LogReader(path)
    except OSError as exc:
        raise SessionError(f"cannot read CAN log {path}: {exc.strerror or exc}") from None
    except Exception as exc:  # the format's parser: BLFParseError, ValueError, ...
        raise SessionError(f"cannot read CAN log {path}: not a log python-can reads "
                           f"({type(exc).__name__}: {exc})") from None
    with reader:
        frames = 0
        messages = iter(reader)
        while True:
            try:
                msg = next(messages)
            except StopIteration:
                break
            except Exception as exc:  # python-can readers raise what their format's parser raises
                if frames == 0:
                    raise SessionError(f"cannot read CAN log {path}: not a log python-can reads "
                                       f"({type(exc).__name__}: {exc})") from None
                log.warning("CAN log %s is cut short after %d frames (%s: %s): reporting what it has",
                            path, frames, type(exc).__name__, exc)
                break
            frames += 1
            node_id = msg.arbitration_id - DATA_BASE_ID
            if msg.is_error_frame or msg.is_extended_id or node_id not in NODES:
                continue
            try:
                frame = codec.decode(msg.arbitration_id, bytes(msg.data))
            except codec.ProtocolError:
                continue
            if not frame.checksum_ok or frame.out_of_range:
                continue
            if NODES[node_id].kind is NodeKind.ENCODER:
                items = (("joint_angle", math.radians(frame.signals["Angle"])),)
            else:
                items = (("force", frame.signals["Force"]),)
            for quantity, value in items:
                ts, vs = columns.setdefault((node_id, quantity), ([], []))
                ts.append(msg.timestamp)
                vs.append(value)
    return {k: Series(np.asarray(ts), np.asarray(vs)) for k, (ts, vs) in columns.items()}


@dataclass(frozen=True)
class Mark:
    """An operator's mark: ``t_s`` on the frames' clock; "preload..." or "rest..." labels mark
    a no-load reading (preload before/after), anything else a load step being held."""

    t_s: float
    label: str = ""

    @property
    def is_rest(self) -> bool:
        return self.label.strip().lower().startswith(("rest", "preload"))


def read_marks(path: str | Path) -> list[Mark]:
    """The ``mark`` events of an events.jsonl (a torn last line is skipped)."""
    import json

    marks = []
    try:
        lines = Path(path).read_text().splitlines()
    except OSError:
        return []
    for line in lines:
        try:
            e = json.loads(line)
        except ValueError:
            continue
        if e.get("type") == "mark" and e.get("t") is not None:
            marks.append(Mark(float(e["t"]), str(e.get("label", ""))))
    return marks


def tests_from_marks(series: dict[tuple[int, str], Series], marks: list[Mark],
                     window_s: float = 0.5) -> list[BenchTest]:
    """Tests from operator marks: each step is the mean over ``window_s`` before its mark.

    A test runs from a rest mark (preload before) through load marks to the next rest mark
    (preload after); consecutive rest marks keep the last one as the next test's "before".
    """
    try:
        force = series[(DISTURBANCE_NODE, "force")]
        angle = series[(FREE_JOINT_NODE, "joint_angle")]
    except KeyError as exc:
        raise SessionError(f"the session has no samples of node {exc.args[0][0]} {exc.args[0][1]}") from None
    tension = series.get((TENSION_NODE, "force"))

    def step(mark: Mark, direction: str) -> LoadStep:
        t0, t1 = mark.t_s - window_s, mark.t_s
        fd, opening = force.mean_between(t0, t1), angle.mean_between(t0, t1)
        if fd is None or opening is None:
            raise SessionError(f"no samples in the {window_s:g} s before the mark at {mark.t_s:.2f} s")
        return LoadStep(fd, opening, direction, t0, t1, tension.mean_between(t0, t1) if tension else None, (t0, t1))

    tests: list[BenchTest] = []
    rest: Mark | None = None
    loads: list[Mark] = []
    for mark in sorted(marks, key=lambda m: m.t_s):
        if not mark.is_rest:
            loads.append(mark)
            continue
        if rest is not None and loads:
            steps = [step(rest, "rest")]
            previous = 0.0
            for m in loads:
                s = step(m, "loading")
                if s.disturbance_force_n < previous - 2.0:
                    s = replace(s, direction="unloading")
                steps.append(s)
                previous = s.disturbance_force_n
            tests.append(BenchTest(f"test {len(tests) + 1}", tuple(steps), steps[0].rope_tension_n,
                                   step(mark, "rest").rope_tension_n))
        rest, loads = mark, []
    return tests
