"""Output locations of the commands, checked before the work starts (not after a flight)."""
from __future__ import annotations

import os
from pathlib import Path


def writable_dir(path: Path) -> str | None:
    """None if ``path`` is a directory that can be written, or can be created as one (nothing is
    created here: a run refused for another reason leaves no empty folder); else why not, in
    words (``cannot write to out/x: out is a file, not a directory``)."""
    path = Path(path)
    for p in (path, *path.parents):  # the nearest part that exists decides
        if not p.exists():
            continue
        if not p.is_dir():
            return f"cannot write to {path}: {p} is a file, not a directory"
        if not os.access(p, os.W_OK | os.X_OK):
            return f"cannot write to {path}: {p} is not writable"
        return None
    return None
