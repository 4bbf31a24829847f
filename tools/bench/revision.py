"""Another revision of this repository, checked out for an A/B benchmark (``ab_*.py``).

:func:`checkout` adds a detached git worktree in a temporary directory and removes it again,
also after Ctrl-C, SIGTERM or SIGHUP (routed as Ctrl-C by :mod:`ruvifist_hil.signals`);
:func:`run_main` turns such a stop into one line and the shell's exit status.
"""
from __future__ import annotations

import contextlib
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from ruvifist_hil import signals  # noqa: E402


@contextlib.contextmanager
def checkout(rev: str):
    """The source tree of ``rev`` (a Path), for the duration of the ``with``."""
    signals.install()  # SIGTERM and SIGHUP as Ctrl-C: the finally below runs
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "base"
        try:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), rev],
                           check=True, capture_output=True)
            yield tree
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], capture_output=True)
            subprocess.run(["git", "-C", str(ROOT), "worktree", "prune"], capture_output=True)


def run_main(main, script: str) -> None:
    """``sys.exit(main())``; a stop signal ends it with one line (the worktree and the processes
    are gone by then) and 128 + N."""
    try:
        sys.exit(main())
    except signals.Interrupted as exc:
        print(f"{Path(script).name}: interrupted ({exc}): stopped, nothing left behind", file=sys.stderr)
        sys.exit(signals.exit_status(exc.signum))
