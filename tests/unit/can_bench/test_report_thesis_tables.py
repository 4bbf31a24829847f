"""Report and design numbers against values computed by hand from the thesis tables.

Hand computations use the printed inputs only: bd = 115 mm, bc = 45 mm, d = 4 mm, RR = 45 mm,
l = 570 mm, g = 9.81 m/s^2, E_th = 33.45 GPa, L0 = 2.5 (Ll/2 + 2 L_alpha).
"""
from __future__ import annotations

import json
import math

import pytest

from ruvifist_hil.bench import report as bench_report
from ruvifist_hil.bench.geometry import RigConfigError, load_rig
from ruvifist_hil.bench.results import from_printed
from ruvifist_hil.bench.thesis_check import check_printed_results, check_printed_tables
from ruvifist_hil.bench.thesis_data import TESTS

RIG = load_rig()
L0_MM = 2.5 * (2 * math.sqrt(45 ** 2 + 570 ** 2 / 4) + 2 * 45 * (90 / 570))   # (7.9)-(7.11)
AREA_MM2 = math.pi * 4 ** 2 / 4                                                # (7.5)


def hand_modulus_gpa(fd_max_kg, opening_max_deg, opening_rest_deg=0.272):
    stress_mpa = fd_max_kg * 115 / 45 * 9.81 / AREA_MM2                        # (7.1), (7.3)
    elongation_mm = 45 * math.radians(opening_max_deg - opening_rest_deg)      # (7.12), (7.13)
    return stress_mpa, elongation_mm, elongation_mm / L0_MM, stress_mpa / (elongation_mm / L0_MM) / 1e3


@pytest.fixture(scope="module")
def thesis_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("thesis_report")
    report = bench_report.write_report([from_printed(t, RIG) for t in TESTS], RIG, out, "thesis tables")
    return out, report


def test_fc_column_is_fd_times_bd_over_bc(thesis_report):
    _, report = thesis_report
    for test, printed in zip(report["tests"], TESTS):
        for row, (fd_kg, _fc, opening) in zip(test["rows"], printed.rows):
            assert row["fd_kg"] == pytest.approx(fd_kg)
            assert row["fc_kg"] == pytest.approx(fd_kg * 115 / 45)
            assert row["opening_deg"] == pytest.approx(opening)
            assert row["torque_nm"] == pytest.approx(fd_kg * 9.81 * 0.115)


def test_preload_table_7_4_losses():
    report = bench_report.build_report([from_printed(t, RIG) for t in TESTS], RIG, "thesis")
    losses = [t["preload"]["loss_percent"] for t in report["tests"]]
    assert losses[:3] == pytest.approx([100 * 2.8 / 6.0, 100 * 6.6 / 11.8, 100 * 3.6 / 14.2])
    assert losses[3] is None  # table 9.1: no preload measured
    assert report["tests"][0]["preload"]["before_kg"] == pytest.approx(6.0)
    assert report["tests"][2]["preload"]["after_kg"] == pytest.approx(10.6)


@pytest.mark.parametrize("index,fd_max,opening_max", [(0, 28.0, 10.083), (1, 29.0, 10.028),
                                                      (2, 27.5, 8.023), (3, 28.3, 19.257)])
def test_experimental_modulus_chain_per_test(thesis_report, index, fd_max, opening_max):
    _, report = thesis_report
    m = report["tests"][index]["modulus"]
    stress, elongation, strain, modulus = hand_modulus_gpa(fd_max, opening_max)
    assert m["stress_mpa"] == pytest.approx(stress)
    assert m["elongation_ex_mm"] == pytest.approx(elongation)
    assert m["initial_length_mm"] == pytest.approx(L0_MM)
    assert m["strain_ex"] == pytest.approx(strain)
    assert m["modulus_ex_gpa"] == pytest.approx(modulus)
    assert m["modulus_th_gpa"] == pytest.approx(33.45)
    assert m["strain_th"] == pytest.approx(stress / 33450)


def test_table_7_3_gives_the_thesis_modulus_13_3_gpa(thesis_report):
    _, report = thesis_report
    m = report["tests"][2]["modulus"]
    assert m["stress_mpa"] == pytest.approx(54.86, abs=0.01)        # (7.6)
    assert m["rotation_deg"] == pytest.approx(7.751)                # (7.12)
    assert m["elongation_ex_mm"] == pytest.approx(6.09, abs=0.01)   # (7.13) printed 6.1
    assert m["initial_length_mm"] == pytest.approx(1478.18, abs=0.01)  # (7.11) printed 1478.17
    assert m["strain_ex"] == pytest.approx(0.00412, abs=1e-5)       # (7.14) printed 0.0041
    # (7.15) printed 13.38 GPa divides by the rounded 0.0041; unrounded it is 13.32 GPa
    assert m["modulus_ex_gpa"] == pytest.approx(13.32, abs=0.01)


def test_design_numbers_of_chapters_6_and_8():
    d = bench_report.design_report(RIG)["design"]
    assert d["groove_depth_mm"] == pytest.approx(7.0)                          # (6.1)
    assert d["groove_radius_mm"] == pytest.approx(2.1)                         # (6.2)
    assert d["winding_radius_mm"] == pytest.approx(45.0)                       # (6.5)
    assert d["alpha_rad"] == pytest.approx(90 / 570)                           # (6.7)
    assert d["min_rope_length_mm"] == pytest.approx(2 * math.pi * 45 + 2 * 570 + 4 * 45 ** 2 / 570)  # (6.11)
    assert round(d["min_rope_length_mm"]) == 1437                              # (6.12)
    assert d["ratchet_rope_force_n"] == pytest.approx(392.4)                   # (8.1)
    assert d["ratchet_tooth_force_n"] == pytest.approx(392.4 * 45 / 33.61)     # (8.3) 525.38
    assert d["pawl_reaction_n"] == pytest.approx(392.4 * 45 / 33.61 * 10.09 / 10.07)  # (8.6) 526.42


def test_exactly_these_printed_thesis_values_do_not_follow_from_their_formulas():
    off = {c.equation: c for c in check_printed_results(RIG) if not c.follows}
    assert set(off) == {"7.20", "7.21", "7.22"}
    eps_th = 54.864 / 33450
    # (7.20): 2.91 mm only with L0 = 3 x 591.27 mm instead of (7.11)'s 2.5 x 591.27 mm
    assert off["7.20"].computed == pytest.approx(L0_MM * eps_th, rel=1e-4)
    assert 3 * 591.27 * eps_th == pytest.approx(2.91, abs=0.005)
    assert off["7.21"].computed == pytest.approx(L0_MM * (1 + eps_th), rel=1e-6)
    assert 3 * 591.27 + 2.91 == pytest.approx(1776.7, abs=0.05)
    # (7.22): asin(21.27/230) is 5.31 deg, not 4.99 deg
    assert off["7.22"].computed == pytest.approx(math.degrees(math.asin(21.27 / 230)))
    # (7.17) with the other FEM displacement does follow
    ex = next(c for c in check_printed_results(RIG) if c.equation == "7.17")
    assert ex.follows and ex.computed == pytest.approx(7.756, abs=1e-3)


def test_only_two_fc_entries_of_table_9_1_are_misrounded():
    off = [c.key for c in check_printed_tables(RIG) if not c.follows]
    assert off == ["table 9.1 row 3 Fc", "table 9.1 row 8 Fc"]


def test_report_files_are_written_and_json_matches_text(thesis_report):
    out, report = thesis_report
    on_disk = json.loads((out / bench_report.REPORT_JSON).read_text())
    assert on_disk["tests"][2]["modulus"]["modulus_ex_gpa"] == pytest.approx(report["tests"][2]["modulus"]["modulus_ex_gpa"])
    text = (out / bench_report.REPORT_TEXT).read_text()
    assert "70.28" in text and "8.023" in text and "25.4%" in text
    png = (out / bench_report.FIGURE_PNG).read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_rig_file_with_a_missing_or_negative_value_is_refused(tmp_path):
    text = __import__("ruvifist_hil.bench.geometry", fromlist=["x"]).DEFAULT_RIG_PATH.read_text()
    bad = tmp_path / "rig.yaml"
    bad.write_text(text.replace("rope_arm_mm: 45", "rope_arm_mm: -45"))
    with pytest.raises(RigConfigError, match="rope_arm_mm' must be a positive number"):
        load_rig(bad)
    bad.write_text(text.replace("  fork_length_mm: 230", ""))
    with pytest.raises(RigConfigError, match="missing 'geometry: fork_length_mm'"):
        load_rig(bad)
