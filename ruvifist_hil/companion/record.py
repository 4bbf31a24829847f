"""What the controller flew: kept while flying, written at the end as the offline run's outputs
(CSV, plots, metrics.json).

A record is one row per mission step: t | plant state (13) | diagnostics (DIAG_NAMES) | PWM (8).
:class:`Record` keeps them in memory (tests, short runs); :class:`StreamRecord` appends them to a
binary file as they come, so that a run of hours flies in constant memory (``control --record``)
and a killed controller leaves the steps it flew on disk.

:func:`result_from_node` turns the rows into the layout of
:class:`~ruvifist_hil.offline.RunResult` so the same writers serve both. In HIL the controller
does not see the propellers: the thrust columns are the forces it commanded (diagnostics f1..f8)
and the currents are the T200 table's at those forces.
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ruvifist_hil import offline
from ruvifist_hil.control.controller import D, DIAG_NAMES

if TYPE_CHECKING:  # (the node imports this module)
    from ruvifist_hil.companion.node import CompanionNode

_ND = len(DIAG_NAMES)
ROW = 1 + 13 + _ND + 8  # t | x | diag | pwm
STREAM_FILE = "record.f64"


class Record:
    """Rows in memory; ``reached``: (seq, t) of each waypoint reached; ``wall_s``: the wall time
    from the first to the last step."""

    def __init__(self) -> None:
        self._rows: list[np.ndarray] = []
        self.reached: list[tuple[int, float]] = []
        #: (path, controller) of the mission these rows fly: the outputs are written with them
        #: even when the vehicle's mission was cleared or replaced after the flight
        self.flown: tuple | None = None
        self._wall0: float | None = None
        self._wall1: float | None = None

    def append(self, t: float, x, diag, pwm, now: float | None = None) -> None:
        self._write(np.concatenate(([t], x, diag, pwm)))
        if now is not None:
            if self._wall0 is None:
                self._wall0 = now
            self._wall1 = now

    def _write(self, row: np.ndarray) -> None:
        self._rows.append(row)

    def __len__(self) -> int:
        return len(self._rows)

    @property
    def wall_s(self) -> float | None:
        return None if self._wall0 is None else self._wall1 - self._wall0

    def rows(self) -> np.ndarray:
        return np.array(self._rows).reshape(-1, ROW)

    def close(self) -> None:
        pass


class StreamRecord(Record):
    """Rows appended to ``path`` (float64, native order, ROW columns) as they come: memory stays
    flat however long the run (~1 KB a step would be ~0.3 GB per hour at 100 Hz in memory).
    Flushed by the file's 1 MiB buffer; :meth:`rows` reads the file back for the outputs."""

    def __init__(self, path: Path) -> None:
        super().__init__()
        self.path = Path(path)
        self._f = None  # opened at the first row: a run that flies nothing leaves no file
        self._n = 0

    def _write(self, row: np.ndarray) -> None:
        if self._f is None:  # a new mission's record starts anew
            self._f = open(self.path, "wb", buffering=1 << 20)
        self._f.write(row.astype(np.float64, copy=False).tobytes())
        self._n += 1

    def __len__(self) -> int:
        return self._n

    def rows(self) -> np.ndarray:
        if self._f is None:
            return np.empty((0, ROW))
        if not self._f.closed:
            self._f.flush()
        return np.fromfile(self.path, dtype=np.float64).reshape(-1, ROW)

    def close(self) -> None:
        if self._f is not None and not self._f.closed:
            self._f.close()


def result_from_node(node: "CompanionNode", dt: float = 0.01) -> offline.RunResult | None:
    """A RunResult of the mission steps the node recorded (None if it recorded none)."""
    rec = node.record
    path, ctl = rec.flown if rec is not None and rec.flown is not None else (node.mission_path, node.mission_ctl)
    if rec is None or not len(rec) or path is None:
        return None
    flown = rec.rows()
    n = len(flown)
    rows = np.empty((n, offline.N_COLUMNS))
    rows[:, offline.COL_T] = flown[:, 0]
    rows[:, offline.COL_X:offline.COL_DIAG] = flown[:, 1:14]
    diag = flown[:, 14:14 + _ND]
    rows[:, offline.COL_DIAG:offline.COL_THRUST] = diag
    forces = diag[:, D["f1_n"]:D["f1_n"] + 8]
    rows[:, offline.COL_THRUST:offline.COL_PWM] = forces
    rows[:, offline.COL_PWM:] = flown[:, 14 + _ND:]
    del flown
    current = np.asarray(node.vehicle.t200.current_for_thrust_a(forces, node.vehicle.voltage_v))
    metrics = offline.metrics_of(rows, current, path, dt=dt,
                                 completed=bool(ctl is not None and ctl.complete),
                                 voltage_v=node.vehicle.voltage_v,
                                 reached=[(int(s), float(t)) for s, t in rec.reached],
                                 params=ctl.params if ctl is not None else {}, wall_s=rec.wall_s)
    if node.finished is not None:
        metrics["stop_reason"] = node.finished
    return offline.RunResult(metrics, rows, current, path)


def write_record(node: "CompanionNode", out_dir: Path, dt: float = 0.01) -> Path | None:
    """The outputs of what the node flew into ``out_dir``; the stream file is removed once they
    are written (None, and nothing written, if no mission step was flown)."""
    result = result_from_node(node, dt)
    rec = node.record
    if rec is not None:
        rec.close()
    out = offline.write_outputs(result, out_dir, title="HIL") if result is not None else None
    if isinstance(rec, StreamRecord):
        rec.path.unlink(missing_ok=True)
    return out
