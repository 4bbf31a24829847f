"""The bench report: tables 7.1-7.4 / 9.1, the modulus chain (7.2)-(7.21), figure 7.4.

Tables are printed in the thesis's units (kg, deg); ``report.json`` carries both those and SI.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from ruvifist_hil.bench import pulley
from ruvifist_hil.bench.geometry import RigGeometry
from ruvifist_hil.bench.results import BenchTest

REPORT_JSON = "report.json"
REPORT_TEXT = "report.txt"
FIGURE_PNG = "opening_vs_torque.png"


def test_report(test: BenchTest, rig: RigGeometry) -> dict[str, Any]:
    """One test as a JSON-ready dict."""
    rows = []
    for step, fc_n in zip(test.steps, test.rope_forces_n(rig)):
        rows.append({
            "direction": step.direction,
            "fd_kg": rig.n_to_kg(step.disturbance_force_n),
            "fc_kg": rig.n_to_kg(fc_n),                         # (7.1)
            "opening_deg": math.degrees(step.opening_rad),
            "torque_nm": step.disturbance_force_n * rig.bd_m,
            "fd_n": step.disturbance_force_n, "fc_n": fc_n, "opening_rad": step.opening_rad,
            "start_s": step.start_s, "end_s": step.end_s,
            "mean_window_s": None if step.mean_window_s is None else list(step.mean_window_s),
        })
    out: dict[str, Any] = {"name": test.name, "rows": rows, "notes": list(test.notes)}
    loss = test.preload_loss_fraction()
    out["preload"] = {
        "before_kg": None if test.preload_before_n is None else rig.n_to_kg(test.preload_before_n),
        "after_kg": None if test.preload_after_n is None else rig.n_to_kg(test.preload_after_n),
        "loss_percent": None if loss is None else 100 * loss,   # table 7.4
    }
    loaded = any(st.direction != "rest" for st in test.steps)
    chain = test.modulus_chain(rig) if loaded and test.complete else None
    if not test.complete:
        out["modulus"] = None  # (the note that says why comes with the test)
    elif not loaded:
        out["modulus"] = None
        out["notes"].append("no load step with samples: no experimental modulus")
    elif chain is None:
        out["modulus"] = None
        out["notes"].append("the joint did not open: no strain, no experimental modulus")
    else:
        out["modulus"] = {
            "si": chain.as_dict(),
            "stress_mpa": chain.stress_pa / 1e6,
            "rotation_deg": math.degrees(chain.rotation_rad),
            "elongation_ex_mm": chain.elongation_ex_m * 1e3,
            "initial_length_mm": chain.initial_length_m * 1e3,
            "strain_ex": chain.strain_ex,
            "modulus_ex_gpa": chain.modulus_ex_pa / 1e9,
            "modulus_th_gpa": chain.modulus_th_pa / 1e9,
            "modulus_ratio_ex_to_th": chain.modulus_ex_pa / chain.modulus_th_pa,
            "strain_th": chain.strain_th,
            "elongation_th_mm": chain.elongation_th_m * 1e3,
        }
    return out


def build_report(tests: list[BenchTest], rig: RigGeometry, source: str) -> dict[str, Any]:
    """The whole report as a dict (what ``report.json`` holds)."""
    return {
        "source": source,
        "rig": {"bd_m": rig.bd_m, "bc_m": rig.bc_m, "fork_length_m": rig.fork_length_m,
                "centre_distance_m": rig.centre_distance_m, "rope_diameter_m": rig.rope_diameter_m,
                "rope_modulus_pa": rig.rope_modulus_pa, "g_m_s2": rig.g_m_s2},
        "tests": [test_report(t, rig) for t in tests],
    }


#: what each node of the bench measures (docs/can_bench.md)
NODE_ROLES = {1: "held joint", 2: "free joint", 3: "Fd load cell", 4: "tension load cell"}
_STOPPED = 4  # NodeState STOPPED (bench.dbc's NodeStateTable, CANopen's too)


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


def session_summary(health: dict[str, Any]) -> dict[str, Any]:
    """How the session went, in words, from its ``health.json``: how it ended, and each node's
    dropouts (measured in time, per stream) and faults; a fine node gets no line."""
    reason = health.get("reason") or "not closed (the logger was killed or is still running)"
    if health.get("running", False):
        reason = "not closed (the logger was killed or is still running)"
    lines = []
    not_stopped = []
    for key, n in sorted(health.get("nodes", {}).items(), key=lambda kv: int(kv[0])):
        node = int(key)
        said = []
        for stream in ("data", "heartbeat"):
            d = (n.get("dropouts") or {}).get(stream) or {}
            if d.get("dropouts"):
                listed = d.get("list") or []
                total = sum(x.get("duration_s") or 0.0 for x in listed)
                ongoing = any(x.get("ongoing") for x in listed)
                said.append(f"{stream} stopped {_plural(d['dropouts'], 'time')}"
                            + (f", {total:.2f} s in all" if listed else "")
                            + f" ({d.get('missing_frames', 0)} frames missing"
                            + (", still silent at the end)" if ongoing else ")"))
        for field, word in (("counter_gaps", "counter gap"), ("checksum_failures", "checksum failure"),
                            ("out_of_range", "value out of range"), ("wrong_dlc", "wrong DLC"),
                            ("babbling_episodes", "babbling episode")):
            if n.get(field):
                said.append(_plural(n[field], word).replace("value out of ranges", "values out of range"))
        if n.get("lost"):
            said.append("lost at the end")
        if n.get("node_state") != _STOPPED:
            not_stopped.append(node)
        if said:
            lines.append(f"node {node} ({NODE_ROLES.get(node, 'unknown role')}): {'; '.join(said)}")
    if not_stopped and "closed the connection" in reason:
        lines.append(f"node{'s' if len(not_stopped) > 1 else ''} {', '.join(map(str, not_stopped))} "
                     "had not reported STOPPED when the connection closed: the nodes or their "
                     "server stopped in the middle of the session")
    return {"end": reason, "frames": health.get("frames"), "nodes": lines}


def format_report(report: dict[str, Any]) -> str:
    """Plain-text tables in the thesis layout."""
    lines = [f"Bench report ({report['source']})", ""]
    for test in report["tests"]:
        lines.append(test["name"])
        lines.append(f"  {'Fd [kg]':>8} {'Fc [kg]':>8} {'opening [deg]':>14}  step")
        for r in test["rows"]:
            lines.append(f"  {r['fd_kg']:8.2f} {r['fc_kg']:8.2f} {r['opening_deg']:14.3f}  {r['direction']}")
        p = test["preload"]
        if p["before_kg"] is not None or p["after_kg"] is not None:
            fmt = lambda v: "   -  " if v is None else f"{v:6.2f}"
            loss = "-" if p["loss_percent"] is None else f"{p['loss_percent']:.1f} %"
            lines.append(f"  preload before {fmt(p['before_kg'])} kg, after {fmt(p['after_kg'])} kg, loss {loss}")
        m = test["modulus"]
        if m:
            lines.append(
                f"  sigma {m['stress_mpa']:.2f} MPa, beta {m['rotation_deg']:.3f} deg, "
                f"dL_ex {m['elongation_ex_mm']:.2f} mm, L0 {m['initial_length_mm']:.2f} mm, "
                f"eps_ex {m['strain_ex']:.5f}, E_ex {m['modulus_ex_gpa']:.2f} GPa "
                f"({100 * m['modulus_ratio_ex_to_th']:.0f} % of E_th {m['modulus_th_gpa']:.2f} GPa)")
        for note in test["notes"]:
            lines.append(f"  note: {note}")
        lines.append("")
    preloads = [t for t in report["tests"] if t["preload"]["loss_percent"] is not None]
    if preloads:
        lines.append("Preload of the rope (table 7.4)")
        lines.append(f"  {'':22} {'before [kg]':>11} {'after [kg]':>10} {'loss':>7}")
        for t in preloads:
            p = t["preload"]
            lines.append(f"  {t['name']:22} {p['before_kg']:11.2f} {p['after_kg']:10.2f} {p['loss_percent']:6.1f}%")
    session = report.get("session")
    if session:
        frames = "" if session["frames"] is None else f"{session['frames']} frames, "
        lines += ["", f"Session: {frames}ended: {session['end']}"]
        lines += [f"  {line}" for line in session["nodes"]] or ["  every node: no dropout, no fault"]
    return "\n".join(lines) + "\n"


def thesis_figure_7_4(rig: RigGeometry) -> list[tuple[str, list[float], list[float]]]:
    """The thesis's figure 7.4 as (label, torque N m, opening deg) per test: tables 7.1-7.3 (Fd
    in kg as printed, torque Fd g bd with this rig's g and bd)."""
    from ruvifist_hil.bench.thesis_data import TESTS

    return [(f"thesis {t.name} (table {t.table})", [fd * rig.g_m_s2 * rig.bd_m for fd, _, _ in t.rows],
             [opening for _, _, opening in t.rows]) for t in TESTS if t.table.startswith("7.")]


def plot_opening_vs_torque(report: dict[str, Any], path: Path, reference=None) -> None:
    """Figure 7.4: joint opening against the applied torque Fd bd, one line per test; with
    ``reference`` (:func:`thesis_figure_7_4`) the thesis's own tests beside them, dashed, hollow
    markers, in the colour of the session's test of the same number."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for test in report["tests"]:
        rows = test["rows"]
        ax.plot([r["torque_nm"] for r in rows], [r["opening_deg"] for r in rows], marker="o", label=test["name"])
    for k, (label, torque, opening) in enumerate(reference or ()):
        ax.plot(torque, opening, ls="--", lw=1, marker="o", mfc="none", color=f"C{k}", alpha=0.7,
                label=label)
    ax.set_xlabel("torque Fd·bd [N·m]")
    ax.set_ylabel("joint opening [deg]")
    ax.set_title("Joint opening under disturbance torque (cf. thesis fig. 7.4)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small" if reference else None)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


#: how much of the rest after a test its time plot shows (the preload after is read there)
AFTER_TEST_S = 1.5


def _window(step) -> tuple[float, float]:
    """The time span a step's means are taken over (its plateau if not known)."""
    return step.mean_window_s if step.mean_window_s is not None else (step.start_s, step.end_s)


def time_figure_name(index: int) -> str:
    """``test_1_vs_time.png``: test ``index`` (1-based) against time."""
    return f"test_{index}_vs_time.png"


def plot_test_vs_time(test: BenchTest, series, rig: RigGeometry, path: Path) -> bool:
    """One test against time, three panels: the applied load Fd [kg], the free joint's opening
    [deg] and the rope tension [kg]; what the tables average is shaded (each step's averaging
    window, lighter the rest of its plateau), with each step's mean opening marked at the middle
    of its window. False (nothing written) if the series do not cover the test."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from ruvifist_hil.bench.sessions import DISTURBANCE_NODE, FREE_JOINT_NODE, TENSION_NODE

    timed = [st for st in test.steps if st.start_s is not None and st.end_s is not None]
    if not timed:
        return False
    t0, t1 = timed[0].start_s, timed[-1].end_s + AFTER_TEST_S
    panels = [((DISTURBANCE_NODE, "force"), "load Fd [kg]", rig.n_to_kg),
              ((FREE_JOINT_NODE, "joint_angle"), f"opening, node {FREE_JOINT_NODE} [deg]", np.degrees),
              ((TENSION_NODE, "force"), f"rope tension, node {TENSION_NODE} [kg]", rig.n_to_kg)]
    fig, axes = plt.subplots(3, 1, figsize=(7, 6.5), sharex=True)
    for ax, (key, label, convert) in zip(axes, panels):
        s = series.get(key)
        if s is not None:
            i, j = np.searchsorted(s.t_s, [t0, t1])
            ax.plot(s.t_s[i:j] - t0, convert(np.asarray(s.value[i:j])), lw=0.8)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        for st in timed:
            color = "tab:orange" if st.direction != "rest" else "tab:green"
            a, b = _window(st)
            ax.axvspan(st.start_s - t0, st.end_s - t0, color=color, alpha=0.06, lw=0)  # the plateau
            ax.axvspan(a - t0, b - t0, color=color, alpha=0.18, lw=0)  # what is averaged
    axes[1].plot([0.5 * sum(_window(st)) - t0 for st in timed], [math.degrees(st.opening_rad) for st in timed],
                 "o", color="tab:red", ms=4, label="step mean (tables)")
    axes[1].legend(loc="upper left", fontsize=8)
    axes[-1].set_xlabel("time since the test's rest period began [s]")
    axes[0].set_title(f"{test.name}: load, joint opening and rope tension (shaded: what is averaged)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def write_report(tests: list[BenchTest], rig: RigGeometry, out_dir: str | Path, source: str,
                 plot: bool = True, series=None, health: dict | None = None,
                 compare_thesis: bool = False) -> dict[str, Any]:
    """Write ``report.json``, ``report.txt`` and the PNGs into ``out_dir``; return the report.

    With ``series`` (the session's samples, :mod:`~ruvifist_hil.bench.sessions`), each test
    also gets a plot against time (:func:`plot_test_vs_time`) next to figure 7.4.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    report = build_report(tests, rig, source)
    if health is not None:  # a session directory: how it went (health.json), in words
        report["session"] = session_summary(health)
    report["figures"] = []
    if plot and report["tests"]:
        reference = thesis_figure_7_4(rig) if compare_thesis else None
        plot_opening_vs_torque(report, out_dir / FIGURE_PNG, reference=reference)
        if reference:
            report["figure_7_4_compared_with"] = [label for label, _, _ in reference]
        report["figures"].append(FIGURE_PNG)
        if series is not None:
            for i, test in enumerate(tests, 1):
                if plot_test_vs_time(test, series, rig, out_dir / time_figure_name(i)):
                    report["figures"].append(time_figure_name(i))
    (out_dir / REPORT_JSON).write_text(json.dumps(report, indent=2))
    (out_dir / REPORT_TEXT).write_text(format_report(report))
    return report


def design_report(rig: RigGeometry) -> dict[str, Any]:
    """Chapter 6 and 8 numbers plus the check of every printed result (``bench design``)."""
    from ruvifist_hil.bench.thesis_check import check_printed_results, check_printed_tables

    design = pulley.design_numbers(rig)
    return {
        "design_si": design.as_dict(),
        "design": {
            "groove_depth_mm": design.groove_depth_m * 1e3,
            "groove_radius_mm": design.groove_radius_m * 1e3,
            "winding_radius_mm": design.winding_radius_m * 1e3,
            "alpha_rad": design.alpha_rad, "alpha_deg": math.degrees(design.alpha_rad),
            "embrace_angle_deg": math.degrees(design.embrace_angle_rad),
            "min_rope_length_mm": design.min_rope_length_m * 1e3,
            "rope_length_exact_mm": design.rope_length_exact_m * 1e3,
            "ratchet_rope_force_n": design.ratchet_rope_force_n,
            "ratchet_tooth_force_n": design.ratchet_tooth_force_n,
            "pawl_reaction_n": design.pawl_reaction_n,
            "ratchet_pitch_deg": math.degrees(design.ratchet_pitch_rad),
        },
        "printed_results": [c.__dict__ for c in check_printed_results(rig)],
        "printed_tables": [c.__dict__ for c in check_printed_tables(rig) if not c.follows],
    }


def format_design(d: dict[str, Any]) -> str:
    x = d["design"]
    lines = [
        "Pulley design (thesis ch. 6 and 8)",
        f"  groove depth h (6.1)        {x['groove_depth_mm']:.2f} mm",
        f"  groove radius r (6.2)       {x['groove_radius_mm']:.2f} mm",
        f"  winding radius RR (6.5)     {x['winding_radius_mm']:.2f} mm",
        f"  alpha (6.7)                 {x['alpha_rad']:.4f} rad = {x['alpha_deg']:.2f} deg",
        f"  embrace angle (6.3)         {x['embrace_angle_deg']:.2f} deg",
        f"  min rope length L (6.11)    {x['min_rope_length_mm']:.1f} mm (exact (6.8): {x['rope_length_exact_mm']:.1f} mm)",
        f"  ratchet rope force FR (8.1) {x['ratchet_rope_force_n']:.2f} N",
        f"  tooth force FD (8.3)        {x['ratchet_tooth_force_n']:.2f} N",
        f"  pawl reaction FL (8.6)      {x['pawl_reaction_n']:.2f} N",
        f"  ratchet pitch               {x['ratchet_pitch_deg']:.1f} deg",
        "",
        "Printed results of the thesis against their formulas",
    ]
    for c in d["printed_results"]:
        mark = "ok " if c["follows"] else "OFF"
        lines.append(f"  {mark} ({c['equation']}) {c['key']}: printed {c['printed']:g}, formula {c['computed']:.6g} {c['unit']}"
                     + (f"  -- {c['note']}" if c["note"] else ""))
    for c in d["printed_tables"]:
        lines.append(f"  OFF {c['key']}: printed {c['printed']:g}, formula {c['computed']:.4f} kg")
    return "\n".join(lines) + "\n"
