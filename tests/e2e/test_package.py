"""Installed as a package (a wheel, not this source tree), the commands work from any
directory: the missions, the vehicle, the T200 table, the DBC and the bench scripts ship inside."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from tests.e2e.conftest import ROOT


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The project built as a wheel and installed (without its dependencies, which this venv
    has) into a folder that PYTHONPATH puts before the source tree."""
    tmp = tmp_path_factory.mktemp("wheel")
    source = tmp / "source"  # a copy: setuptools stages in ./build, whose leftovers would ship
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(".git", ".venv", "build", "out", "*.egg-info",
                                                                "__pycache__", ".pytest_cache", ".hypothesis"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", str(source), "-w", str(tmp / "dist")],
                   check=True, capture_output=True, timeout=600)
    (wheel,) = (tmp / "dist").glob("ruvifist_hil-*.whl")
    target = tmp / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
                   check=True, capture_output=True, timeout=600)
    return target


def test_the_wheel_runs_the_demo_from_another_directory(runner, installed, tmp_path):
    env = {"PYTHONPATH": str(installed)}
    where = runner.start("--version", cwd=tmp_path, env=env)
    assert where.wait() == 0 and where.stdout.startswith("ruvifist-hil ")
    probe = subprocess.run([sys.executable, "-c", "import ruvifist_hil, sim; print(ruvifist_hil.__file__, sim.__file__)"],
                           cwd=tmp_path, env={**__import__("os").environ, **env}, capture_output=True, text=True)
    assert probe.stdout.split() and all(p.startswith(str(installed)) for p in probe.stdout.split())  # not the tree
    demo = runner.start("demo", "--out", "out", cwd=tmp_path, env=env)  # the packaged S-path
    assert demo.wait(600) == 0, demo.stderr
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["completed"] and metrics["waypoints_reached"]
    run = runner.start("run", "--mission", "l_shape", "--out", "run", "--no-plots", cwd=tmp_path, env=env)
    assert run.wait(300) == 0, run.stderr
    assert runner.leftovers() == []


def test_the_wheel_ships_every_data_file_the_commands_read(installed):
    """The EDS files of the CANopen mode and the missions in MAVProxy's format are in the wheel."""
    from ruvifist_hil.mission.plans import NAMES

    for name in NAMES:
        assert (installed / "ruvifist_hil" / "mission" / "plans" / f"{name}.waypoints").is_file()
    source_eds = sorted(p.name for p in (ROOT / "firmware_protocol" / "canopen").glob("*.eds"))
    assert source_eds and sorted(p.name for p in (installed / "firmware_protocol" / "canopen").glob("*.eds")) == source_eds
