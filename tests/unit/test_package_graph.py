"""The package graph goes one way: the plant (``sim``) and the CAN protocol
(``firmware_protocol``) are pure - they import nothing of the project's processes, no MAVLink,
no sockets, no CAN driver, no clock - so they can be used, tested and reasoned about alone."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
#: what a pure package must not import (the transport, the processes, the clock)
IMPURE = {"ruvifist_hil", "pymavlink", "socket", "select", "serial", "can", "time", "asyncio", "threading",
          "subprocess"}


def imported_modules(path: Path) -> set[str]:
    """Top-level names of every module a file imports, at any depth (function-level too)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


#: the C generator is a build tool of the protocol, not part of it: it runs the code generator
ALLOWED = {"firmware_protocol/generate_c.py": {"subprocess"}}


@pytest.mark.parametrize("package", ["sim", "firmware_protocol"])
def test_a_pure_package_imports_nothing_impure(package):
    files = sorted((ROOT / package).rglob("*.py"))
    assert files
    bad = {}
    for f in files:
        name = f.relative_to(ROOT).as_posix()
        bad[name] = sorted((imported_modules(f) & IMPURE) - ALLOWED.get(name, set()))
    assert {f: b for f, b in bad.items() if b} == {}


def test_the_checker_sees_function_level_imports(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("def g():\n    import socket\n    from ruvifist_hil.mavlink import link\n")
    assert imported_modules(f) == {"socket", "ruvifist_hil"}
