"""The report: the sensitivity measure, the progress line, and the page of a real campaign."""
from __future__ import annotations

import io

import numpy as np

from ruvifist_hil import cli
from ruvifist_hil.campaign.progress import Progress, format_line
from ruvifist_hil.campaign.report import correlation_ratio


def test_eta2_is_one_for_a_factor_that_decides_and_near_chance_for_one_that_does_not():
    rng = np.random.default_rng(1)
    x = rng.uniform(0, 1, 2000)
    noise = rng.uniform(0, 1, 2000)
    success = (np.abs(x - 0.5) < 0.25).astype(float)  # not monotone: a rank correlation misses it
    eta2, bins = correlation_ratio(x, success)  # 10 equal-count bins
    assert eta2 > 0.6 and bins == 10
    eta2_grid, bins = correlation_ratio(np.round(x * 4) / 4, success)  # a 5-value grid: own bins
    assert bins == 5 and eta2_grid > 0.3
    eta2_noise, bins = correlation_ratio(noise, success)
    assert eta2_noise < 3 * (bins - 1) / (len(x) - 1)


def test_the_progress_line_says_done_total_rate_eta_and_failures():
    assert format_line(50, 200, 3, 10.0) == "50/200 cases (25%), 10.0 cases/s, ETA 15 s, 3 failed"
    assert format_line(0, 200, 0, None) == "0/200 cases (0%), rate -, ETA -, 0 failed"
    t = [0.0]
    out = io.StringIO()
    p = Progress(100, done=20, failures=1, stream=out, interval_s=0.0, clock=lambda: t[0])
    t[0] = 4.0
    p.update(40, 2)  # 40 new cases in 4 s: 10/s, 40 to go
    p.close()
    assert out.getvalue().splitlines() == ["60/100 cases (60%), 10.0 cases/s, ETA 4 s, 3 failed"]


def test_the_report_of_a_campaign_is_one_page_with_its_plots_and_rerun_commands(reference_run):
    assert cli.main(["sweep", str(reference_run), "--report"]) == 0
    page = (reference_run / "report" / "report.html").read_text()
    for png in ("envelope.png", "distributions.png", "sensitivity.png"):
        assert (reference_run / "report" / png).stat().st_size > 10_000
    assert page.count("data:image/png;base64,") == 3  # self-contained
    assert f"ruvifist-hil sweep {reference_run} --rerun c0000" in page
    assert "current_speed_mps" in page and "Sensitivity of success" in page
    assert "Current envelope" in page and "Every case succeeded up to" in page


def test_the_envelope_in_words_is_per_direction_the_speed_up_to_which_every_case_succeeded():
    """Operator trial 7: the page said the overall success rate; the envelope was only a colour
    map. Per direction: the largest grid speed with every case at it and below a success."""
    import pandas as pd

    from ruvifist_hil.campaign.report import envelope_table

    rows = []
    for direction, ok_at in ((0.0, {0.0: [1, 1], 0.1: [1, 1], 0.2: [1, 0]}),
                             (90.0, {0.0: [1, 1], 0.1: [0, 1], 0.2: [1, 1]}),  # not monotone
                             (180.0, {0.0: [0, 1], 0.1: [0, 0], 0.2: [0, 0]})):
        for speed, oks in ok_at.items():
            rows += [{"current_speed_mps": speed, "current_direction_deg": direction, "success": bool(o)}
                     for o in oks]
    env = envelope_table(pd.DataFrame(rows))
    assert env == [
        {"direction_deg": 0.0, "all_succeed_up_to_mps": 0.1, "above": [(0.2, 0.5)]},
        {"direction_deg": 90.0, "all_succeed_up_to_mps": 0.0, "above": [(0.1, 0.5), (0.2, 1.0)]},
        {"direction_deg": 180.0, "all_succeed_up_to_mps": None, "above": [(0.0, 0.5), (0.1, 0.0), (0.2, 0.0)]},
    ]


def test_the_progress_line_redrawn_on_a_terminal_leaves_nothing_of_a_longer_one():
    class Tty(io.StringIO):
        def isatty(self):
            return True

    def screen(text: str) -> list[str]:  # what a terminal shows: a carriage return overwrites
        lines = []
        for line in text.split("\n"):
            shown = ""
            for piece in line.split("\r"):
                shown = piece + shown[len(piece):]
            lines.append(shown.rstrip())
        return lines

    t = [0.0]
    tty = Tty()
    p = Progress(100, stream=tty, clock=lambda: t[0])
    t[0] = 600.0
    p.update(1, 0)   # 1/100 cases (1%), 0.0 cases/s, ETA 16 h 30 min, 0 failed
    t[0] = 601.0
    p.update(99, 0)  # 100/100 cases (100%), 99.0 cases/s, ETA 0 s, 0 failed: 3 characters less
    p.close()
    assert screen(tty.getvalue())[0] == format_line(100, 100, 0, 99.0)


def test_the_rate_and_eta_leave_out_the_start_up_once_chunks_come_in():
    """Operator trial 7: the first chunk after 160 s of cluster start-up and compile made the
    rate 0.1 cases/s and the ETA 58 min for a campaign that took 4.5 min."""
    t = [0.0]
    out = io.StringIO()
    p = Progress(252, stream=out, interval_s=0.0, clock=lambda: t[0])
    t[0] = 160.0
    p.update(16, 0)   # start-up and compile: the rate since the start is all there is
    t[0] = 170.0
    p.update(80, 0)   # 80 cases in the 10 s since the first chunk: 8/s, 156 to go
    assert out.getvalue().splitlines() == ["16/252 cases (6%), 0.1 cases/s, ETA 39 min 20 s, 0 failed",
                                           "96/252 cases (38%), 8.0 cases/s, ETA 20 s, 0 failed"]
