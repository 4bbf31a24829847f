"""Test scripts for the emulator: loads, cycles, re-tensioning and faults, as YAML.

Example (the packaged ``scripts/thesis_ch7.yaml`` reproduces tables 7.1-7.4)::

    pulley: beta            # beta (ch. 7) or final (ch. 9): rig model parameters
    hold_s: 1.0             # each load step is held this long
    ramp_s: 0.3             # and reached by a linear ramp of this duration
    rest_s: 1.2             # no-load period before, between and after tests
    tests:
      - preload_kg: 6.0
        loads_kg: [4.5, 9.5, 14, 18.5, 23, 28]
        cycles: 1           # >1 repeats loading and unloading without re-tensioning
        slip_loss_per_kg: 0.0122   # optional: this test's preload loss rate (rig_model)
    faults:
      - {at_s: 3.0, node: 1, kind: dropout, duration_s: 1.0}

Fault kinds: dropout (duration_s; ``stream: data`` or ``heartbeat`` stops only that stream,
the default ``all`` silences the node), counter_gap (frames skipped), bad_checksum, out_of_range,
wrong_dlc (frames affected), babbling (duration_s, rate_hz), nmt_stop (duration_s; CANopen mode:
the node enters STOPPED by itself, its heartbeat says so and it sends no PDOs, then goes back to
OPERATIONAL).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import yaml

from firmware_protocol.database import NODES
from ruvifist_hil.bench.rig_model import BETA_PULLEY, FINAL_PULLEY, G, RigModelParams

PULLEYS = {"beta": BETA_PULLEY, "final": FINAL_PULLEY}
FAULT_KINDS = ("dropout", "counter_gap", "bad_checksum", "out_of_range", "wrong_dlc", "babbling", "nmt_stop")
DROPOUT_STREAMS = ("all", "data", "heartbeat")
SCRIPTS_DIR = Path(__file__).with_name("scripts")


class ScriptError(ValueError):
    """The test script is not something the emulator can run."""


@dataclass(frozen=True)
class TestSpec:
    preload_n: float
    loads_n: tuple[float, ...]
    cycles: int = 1
    slip_loss_per_n: float | None = None   # overrides the pulley's lambda for this test


@dataclass(frozen=True)
class Fault:
    at_s: float
    node_id: int
    kind: str
    frames: int = 1
    duration_s: float = 0.0
    rate_hz: float = 2000.0
    stream: str = "all"      # dropout: "all" (the node goes silent), "data" or "heartbeat" only


@dataclass(frozen=True)
class Script:
    tests: tuple[TestSpec, ...]
    faults: tuple[Fault, ...] = ()
    params: RigModelParams = BETA_PULLEY
    hold_s: float = 1.0
    ramp_s: float = 0.3
    rest_s: float = 1.2
    angle_noise_deg: float = 0.002
    force_noise_n: float = 0.05
    seed: int = 1
    name: str = "script"

    def profile(self) -> list[tuple[float, float, float | None]]:
        """Breakpoints (t_s, Fd_n, retension_to_n or None) of the piecewise-linear load."""
        points: list[tuple[float, float, float | None]] = []
        t = 0.0
        for spec in self.tests:
            points.append((t, 0.0, None))
            t += self.rest_s / 2
            points.append((t, 0.0, spec.preload_n))   # operator re-tensions mid-rest
            t += self.rest_s / 2
            for _ in range(spec.cycles):
                sequence = list(spec.loads_n) + list(reversed(spec.loads_n[:-1])) if spec.cycles > 1 else list(spec.loads_n)
                for f in sequence:
                    points.append((t, points[-1][1], None))
                    t += self.ramp_s
                    points.append((t, f, None))
                    t += self.hold_s
                points.append((t, points[-1][1], None))
                t += self.ramp_s
                points.append((t, 0.0, None))
                if spec.cycles > 1:
                    t += self.hold_s
        points.append((t, 0.0, None))
        t += self.rest_s
        points.append((t, 0.0, None))
        return points

    @property
    def duration_s(self) -> float:
        return self.profile()[-1][0]


def _number(tree: dict, key: str, where: str, default=None, minimum: float = 0.0) -> float:
    if key not in tree:
        if default is None:
            raise ScriptError(f"{where}: '{key}' is required")
        return default
    try:
        value = float(tree[key])
    except (TypeError, ValueError):
        raise ScriptError(f"{where}: '{key}' must be a number, got {tree[key]!r}") from None
    if not math.isfinite(value):  # a hold of .nan would never end, .inf cycles never stop
        raise ScriptError(f"{where}: '{key}' must be a finite number, got {value:g}")
    if value < minimum:
        raise ScriptError(f"{where}: '{key}' must be >= {minimum:g}, got {value:g}")
    return value


def parse_script(tree: dict, name: str = "script") -> Script:
    """Validate a script tree (as loaded from YAML) into a :class:`Script` in SI units."""
    if not isinstance(tree, dict):
        raise ScriptError(f"{name}: a script is a mapping with 'tests' (and optional 'faults')")
    pulley = tree.get("pulley", "beta")
    if pulley not in PULLEYS:
        raise ScriptError(f"{name}: pulley must be one of {', '.join(PULLEYS)}, got {pulley!r}")
    tests = []
    raw_tests = tree.get("tests")
    if not isinstance(raw_tests, list) or not raw_tests:
        raise ScriptError(f"{name}: 'tests' must be a non-empty list of tests")
    for i, t in enumerate(raw_tests):
        where = f"{name}: test {i + 1}"
        if not isinstance(t, dict):
            raise ScriptError(f"{where}: expected a mapping with preload_kg and loads_kg")
        loads = t.get("loads_kg")
        if not isinstance(loads, list) or not loads:
            raise ScriptError(f"{where}: 'loads_kg' must be a non-empty list of disturbance forces in kg")
        try:
            loads_n = tuple(float(x) * G for x in loads)
        except (TypeError, ValueError):
            raise ScriptError(f"{where}: 'loads_kg' must hold numbers, got {loads!r}") from None
        if any(f <= 0 or f > 200 * G for f in loads_n):
            raise ScriptError(f"{where}: loads must be within 0..200 kg (the load cell range), got {loads!r}")
        slip = t.get("slip_loss_per_kg")
        tests.append(TestSpec(_number(t, "preload_kg", where, 0.0) * G, loads_n,
                              int(_number(t, "cycles", where, 1, minimum=1)),
                              None if slip is None else _number(t, "slip_loss_per_kg", where) / G))
    faults = []
    for i, f in enumerate(tree.get("faults") or []):
        where = f"{name}: fault {i + 1}"
        if not isinstance(f, dict):
            raise ScriptError(f"{where}: expected a mapping with at_s, node, kind")
        kind = f.get("kind")
        if kind not in FAULT_KINDS:
            raise ScriptError(f"{where}: kind must be one of {', '.join(FAULT_KINDS)}, got {kind!r}")
        node = f.get("node")
        if node not in NODES:
            raise ScriptError(f"{where}: node must be one of {sorted(NODES)}, got {node!r}")
        frames = int(_number(f, "frames", where, 1, minimum=1))
        if kind == "counter_gap" and frames > 14:
            raise ScriptError(f"{where}: a counter gap can skip at most 14 frames (4-bit counter)")
        duration = _number(f, "duration_s", where, 0.0 if kind not in ("dropout", "babbling", "nmt_stop") else None)
        stream = f.get("stream", "all")
        if stream not in DROPOUT_STREAMS or (stream != "all" and kind != "dropout"):
            raise ScriptError(f"{where}: 'stream' is for dropouts only, one of {', '.join(DROPOUT_STREAMS)}; "
                              f"got {stream!r}")
        faults.append(Fault(_number(f, "at_s", where), node, kind, frames, duration,
                            _number(f, "rate_hz", where, 2000.0, minimum=1.0), stream))
    return Script(
        tests=tuple(tests), faults=tuple(sorted(faults, key=lambda x: x.at_s)), params=PULLEYS[pulley],
        hold_s=_number(tree, "hold_s", name, 1.0), ramp_s=_number(tree, "ramp_s", name, 0.3),
        rest_s=_number(tree, "rest_s", name, 1.2),
        angle_noise_deg=_number(tree, "angle_noise_deg", name, 0.002),
        force_noise_n=_number(tree, "force_noise_n", name, 0.05),
        seed=int(_number(tree, "seed", name, 1)), name=str(tree.get("name", name)),
    )


def load_script(path: str | Path) -> Script:
    """Read a YAML test script; a bare name picks a packaged script (``thesis_ch7``)."""
    path = Path(path)
    if not path.exists() and (SCRIPTS_DIR / f"{path}.yaml").exists():
        path = SCRIPTS_DIR / f"{path}.yaml"
    try:
        tree = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ScriptError(f"cannot read test script {path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ScriptError(f"{path} is not valid YAML: {exc}") from None
    return parse_script(tree, path.name)
