"""The live status line of `bench log` fits the terminal: nothing wraps at 80 columns or wider,
and the narrower the terminal the terser the line, not the less it says about the nodes."""
from __future__ import annotations

import io

import pytest

from ruvifist_hil.bench.status import NodeStatus, format_status, terminal_width

PLATEAU = "plateau 6: 28.00 kg for 1.0 s"


def nodes(*specs):
    roles = {1: "held_joint", 2: "free_joint", 3: "disturbance", 4: "rope_tension"}
    return [NodeStatus(n, roles[n], state, value, "deg" if n <= 2 else "N", faults)
            for n, (state, value, faults) in zip((1, 2, 3, 4), specs)]


#: (frames, nodes, progress) as a session shows them
STATES = {
    "healthy, holding a step": (123_456, nodes(("ok", 0.0123, 0), ("ok", 13.4567, 0), ("ok", 274.68, 0),
                                                ("ok", 1012.3, 0)), PLATEAU),
    "faults, a lost and a babbling node": (12_345_678, nodes(("LOST", -0.0049, 0), ("ok", 13.46, 3),
                                                             ("BABBLING", 274.7, 12), ("ok", None, 0)), "ramping"),
    "everything wrong at once": (987_654_321, nodes(("LOST", -359.9999, 1234), ("BABBLING", -359.9999, 99999),
                                                     ("LOST", -1999.999, 5678), ("BABBLING", 1999.999, 4321)),
                                 "plateau 12: 203.94 kg for 1234.5 s"),
    "no data yet": (0, nodes(("ok", None, 0), ("ok", None, 0), ("ok", None, 0), ("ok", None, 0)),
                    "no load cell data yet"),
}


@pytest.mark.parametrize("width", [80, 120])
@pytest.mark.parametrize("state", list(STATES))
def test_the_status_line_never_reaches_the_last_column(width, state):
    frames, node_states, progress = STATES[state]
    line = format_status(frames, node_states, progress, width)
    assert "\n" not in line and len(line) < width, line


@pytest.mark.parametrize("width", [80, 120, 250])
def test_a_healthy_session_shows_every_reading_and_the_whole_step_progress(width):
    frames, node_states, progress = STATES["healthy, holding a step"]
    line = format_status(frames, node_states, progress, width)
    for text in ("n1 ", "0.01", "n2 ", "13.4", "n3 ", "274.", "n4 ", "1012.", PLATEAU):
        assert text in line, (width, line)
    if width >= 120:
        assert "frames 123456" in line and line.count(" ok ") == 4
    if width >= 250:  # room for the roles too
        assert "free_joint" in line and "faults 0" in line


def test_at_80_columns_a_node_in_trouble_is_still_named():
    frames, node_states, progress = STATES["faults, a lost and a babbling node"]
    line = format_status(frames, node_states, progress, 80)
    assert "n1 LOST" in line and "n3 BABBLING" in line and "n4 -" in line
    assert "!3" in line and "!12" in line      # the fault counts, tersely


def test_the_width_comes_from_columns_then_the_terminal_else_80(monkeypatch):
    monkeypatch.setenv("COLUMNS", "132")
    assert terminal_width(io.StringIO()) == 132
    monkeypatch.delenv("COLUMNS")
    assert terminal_width(io.StringIO()) == 80     # not a terminal
    monkeypatch.setenv("COLUMNS", "40")
    assert terminal_width(io.StringIO()) == 40      # narrower than 80: still no wrapping


# -- the live view (a terminal at least 73 columns wide) -----------------------------------
from ruvifist_hil.bench.status import LIVE_VIEW_WIDTH, NodeLive, format_live_view, redraw  # noqa: E402

LIVE = [NodeLive(1, "held joint", "ok", 100.0, 0.2712, "deg", 0, 0),
        NodeLive(2, "free joint", "LOST", 0.0, -359.9999, "deg", 999_999_999, 2),
        NodeLive(3, "Fd", "BABBLING", 2000.4, -1999.999, "N", 12, 99_999_999),
        NodeLive(4, "tension", "-", None, None, "N", 0, 0)]


def test_the_live_view_fits_80_columns_and_shows_every_nodes_rate_reading_and_faults():
    lines = format_live_view(98_765.4, 27_012.3, 0.0042, LIVE, "plateau 12: 203.94 kg for 1234.5 s")
    assert all(len(line) <= LIVE_VIEW_WIDTH < 80 for line in lines), [len(x) for x in lines]
    header, _, n1, n2, n3, n4, step = lines
    assert "27,012 frames/s" in header and "lag 4 ms" in header
    assert n1.split()[:5] == ["n1", "held", "joint", "ok", "100"] and "0.271 deg" in n1
    assert "LOST" in n2 and "-360.000 deg" in n2
    assert "BABBLING" in n3 and "2000" in n3 and "-2000.0 N" in n3 and "-203.94 kg" in n3   # Fd in N and kg
    assert n4.split()[:5] == ["n4", "tension", "-", "-", "-"]                  # never heard from
    assert step == "step: plateau 12: 203.94 kg for 1234.5 s"


def test_the_live_view_hides_a_lag_that_is_not_wall_clock():
    """Frames stamped with simulated time (the emulator at --speed 0) give no lag figure."""
    assert "lag" not in format_live_view(1.0, 10.0, -1e6, LIVE, "ramping")[0]
    assert "lag" not in format_live_view(1.0, None, None, LIVE, "ramping")[0]


def test_the_live_view_is_redrawn_in_place():
    first = redraw(0, ["a", "b", "c"])
    assert first == "a\nb\nc\n"                         # nothing to move over yet
    assert redraw(3, ["x", "y"]) == "\x1b[3F\x1b[Jx\ny\n"   # up 3 lines, erase, draw
