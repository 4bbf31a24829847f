"""The four test trajectories of thesis chapter 4 as QGroundControl ``.plan`` files, shipped with
the package so that ``ruvifist-hil demo`` and ``run`` work from any directory after
``pip install`` (written by ``tools/make_missions.py``).

A command's ``--mission`` takes a file, or one of these names: ``straight``, ``l_shape``,
``curve``, ``s_path``.
"""
from __future__ import annotations

from importlib import resources
from pathlib import Path

NAMES = ("straight", "l_shape", "curve", "s_path")


def packaged(name: str) -> Path:
    """The file of a packaged mission (the package is installed on disk, as pip does)."""
    if name not in NAMES:
        raise KeyError(name)
    return Path(str(resources.files(__name__) / f"{name}.plan"))


def resolve(text: str | Path) -> Path:
    """``--mission``: an existing file, else a packaged mission's name; else the path as given
    (so that loading it says what is wrong with it)."""
    path = Path(text)
    if not path.exists() and str(text) in NAMES:
        return packaged(str(text))
    return path
