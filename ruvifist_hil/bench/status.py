"""The live status line of ``bench log``: each node's state and latest reading, the test step.

The line fits the terminal: the most detailed of four renderings that leaves the last column
free (so no terminal wraps it), from the roles and fault counts of every node on a wide
terminal down to, at 80 columns, the readings alone, with a node's state and fault count
only when it is not fine ("n2 LOST 13.46deg !3": lost, its last reading, 3 faults so far);
narrower than that, the line is cut.
The width is $COLUMNS, else the size of the terminal the line goes to, else 80.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

DEFAULT_WIDTH = 80


@dataclass(frozen=True)
class NodeStatus:
    node_id: int
    role: str
    state: str               # "ok", "LOST" or "BABBLING"
    value: float | None      # latest reading; None before the first
    unit: str                # "deg" or "N"
    faults: int              # counter gaps + checksum failures + out of range + wrong DLC


def terminal_width(stream) -> int:
    """Columns of the terminal ``stream`` writes to ($COLUMNS first; 80 if not a terminal)."""
    columns = os.environ.get("COLUMNS", "")
    if columns.isdigit() and int(columns) > 0:
        return int(columns)
    try:
        return os.get_terminal_size(stream.fileno()).columns or DEFAULT_WIDTH
    except (AttributeError, OSError, ValueError):
        return DEFAULT_WIDTH


def _value(n: NodeStatus, precise: bool, unit_sep: str = " ") -> str:
    if n.value is None:
        return "-"
    decimals = 3 if precise else (2 if n.unit == "deg" else 1)
    return f"{n.value:.{decimals}f}{unit_sep}{n.unit}"


def _detailed(frames: int, nodes, progress: str) -> str:
    parts = [f"n{n.node_id} {n.role} {n.state} {_value(n, True)} faults {n.faults}" for n in nodes]
    return " | ".join([f"frames {frames}", *parts, progress])


def _medium(frames: int, nodes, progress: str, show_ok: bool) -> str:
    parts = []
    for n in nodes:
        state = f" {n.state}" if show_ok or n.state != "ok" else ""
        parts.append(f"n{n.node_id}{state} {_value(n, False)}" + (f" !{n.faults}" if n.faults else ""))
    return " | ".join([f"frames {frames}", *parts, progress])


def _terse(nodes, progress: str) -> str:
    parts = []
    for n in nodes:
        state = f" {n.state}" if n.state != "ok" else ""
        value = "-" if n.value is None else _value(n, False, unit_sep="")
        parts.append(f"n{n.node_id}{state} {value}" + (f" !{n.faults}" if n.faults else ""))
    return "  ".join([*parts, progress])


def format_status(frames: int, nodes: list[NodeStatus], progress: str, width: int) -> str:
    """The status line for a terminal ``width`` columns wide (always shorter than that)."""
    limit = max(width - 1, 1)
    for line in (_detailed(frames, nodes, progress), _medium(frames, nodes, progress, True),
                 _medium(frames, nodes, progress, False), _terse(nodes, progress)):
        if len(line) <= limit:
            return line
    return line[:limit - 3] + "..." if limit > 3 else line[:limit]


class LiveStep:
    """Progress of the test step for the status line: holding a plateau or ramping."""

    def __init__(self, tolerance_n: float = 2.0, hold_s: float = 0.6):
        self.tolerance_n, self.hold_s = tolerance_n, hold_s
        self.ref_n: float | None = None
        self.since_s = 0.0
        self.steps = 0
        self.counted = False

    def update(self, t_s: float, force_n: float) -> str:
        if self.ref_n is None or abs(force_n - self.ref_n) > max(self.tolerance_n, 0.02 * abs(self.ref_n)):
            self.ref_n, self.since_s, self.counted = force_n, t_s, False
            return "ramping"
        if t_s - self.since_s >= self.hold_s:
            if not self.counted:
                self.steps += 1
                self.counted = True
            return f"plateau {self.steps}: {force_n / 9.81:.2f} kg for {t_s - self.since_s:.1f} s"
        return "settling"


# -- the live view: a block of lines redrawn in place on a terminal --------------------------
#: the view's widest line (visible characters); a terminal narrower than this + 1 gets the line
LIVE_VIEW_WIDTH = 72
KG_PER_N = 1 / 9.80665


@dataclass(frozen=True)
class NodeLive:
    """One node's row of the live view."""

    node_id: int
    label: str               # what it measures: "held joint", "free joint", "Fd", "tension"
    state: str               # "ok", "LOST", "BABBLING", "STOPPED", "-" (never heard)
    rate_hz: float | None    # data frames per second over the last refresh
    value: float | None      # latest reading (deg or N)
    unit: str                # "deg" or "N"
    faults: int              # counter gaps + checksum failures + out of range + wrong DLC
    dropouts: int            # data + heartbeat dropouts


def _reading(n: NodeLive) -> str:
    if n.value is None:
        return "-"
    if n.unit == "deg":
        return f"{n.value:9.3f} deg"
    return f"{n.value:8.1f} N {n.value * KG_PER_N:7.2f} kg"


def format_live_view(elapsed_s: float, frames_per_s: float | None, lag_s: float | None,
                     nodes: list[NodeLive], step: str) -> list[str]:
    """The live view's lines, each at most ``LIVE_VIEW_WIDTH`` characters (fits 80 columns):
    a header (time, receive rate, lag), one row per node (state, data rate, latest reading
    - joint opening in deg, Fd and rope tension in N and kg -, faults, dropouts), the test step.

    ``lag_s`` is shown only when it is plausible (frames stamped with the wall clock).
    """
    rate = "-" if frames_per_s is None else f"{frames_per_s:,.0f}"
    lag = f"  lag {lag_s * 1000:,.0f} ms" if lag_s is not None and 0 <= lag_s < 60 else ""
    lines = [f"bench log {elapsed_s:7.1f} s  {rate} frames/s{lag}",
             f"{'node':<4} {'measures':<10} {'state':<8} {'rate Hz':>7}  {'latest reading':<22} {'faults':>6} {'drops':>5}"]
    for n in nodes:
        hz = "-" if n.rate_hz is None else f"{n.rate_hz:.0f}"
        lines.append(f"n{n.node_id:<3} {n.label[:10]:<10} {n.state[:8]:<8} {hz:>7}  {_reading(n):<22} "
                     f"{min(n.faults, 999999):>6} {min(n.dropouts, 99999):>5}")
    lines.append(f"step: {step}"[:LIVE_VIEW_WIDTH])
    return [line[:LIVE_VIEW_WIDTH] for line in lines]


def redraw(previous_lines: int, lines: list[str]) -> str:
    """Text that replaces the block of ``previous_lines`` lines last drawn with ``lines``
    (ANSI: cursor up to its first line, erase to the end of the screen)."""
    up = f"\x1b[{previous_lines}F\x1b[J" if previous_lines else ""
    return up + "\n".join(lines) + "\n"
