"""The ``ruvifist-hil`` command: one entry point, one module per subcommand.

Each subcommand lives in its own module exposing ``register(subparsers)``, which adds a parser
and sets ``func`` to a callable taking the parsed arguments and returning an exit code. Modules
are imported lazily so that ``ruvifist-hil bench ...`` does not pay for the plant's JIT, and a
subcommand whose module is not present yet is simply not listed.

Exit status, for every subcommand: 0 done, 1 the run failed (mission not completed, a link
that cannot be opened), 2 bad input (a wrong option, mission file, YAML), 128 + N ended by
signal N (Ctrl-C 130, SIGHUP 129, SIGTERM 143), after the outputs were written
(:mod:`ruvifist_hil.signals`).
"""
from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys

from ruvifist_hil import signals

#: subcommand name -> module providing ``register(subparsers)``
SUBCOMMANDS: dict[str, str] = {
    "demo": "ruvifist_hil.commands.demo",
    "run": "ruvifist_hil.commands.run",
    "sim": "ruvifist_hil.commands.sim",
    "control": "ruvifist_hil.commands.control",
    "sweep": "ruvifist_hil.commands.sweep",
    "bench": "ruvifist_hil.bench.cli",
}


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("ruvifist-hil")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "(not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ruvifist-hil",
        description="Hardware-in-the-loop bridge for the RUVIFIST AUV.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module_name in SUBCOMMANDS.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name and module_name.startswith(exc.name):
                continue  # subcommand not built yet
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    name = " ".join(filter(None, (args.command, getattr(args, "bench_command", None))))  # "bench log"
    previous = signals.install()
    try:
        signals.die_with_parent()  # a child of the demo ends with it
        code = int(args.func(args) or 0)
    except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM or SIGHUP reached a command without a loop to stop
        signum = getattr(exc, "signum", None) or signals.received() or signal.SIGINT
        print(f"\nruvifist-hil {name}: interrupted by {signals.name(signum)}", file=sys.stderr)
        return signals.exit_status(signum)
    except BrokenPipeError:  # `ruvifist-hil ... | head`: the reader is gone; end quietly, as `cat` does
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE
    except OSError as exc:  # the machine said no (disk full, a path that is a file): words, not a traceback
        where = f": {exc.filename}" if exc.filename else ""
        print(f"ruvifist-hil {name}: {exc.strerror or exc}{where}", file=sys.stderr)
        return 1
    finally:
        signals.restore(previous)
    signum = signals.received()
    return signals.exit_status(signum) if signum is not None else code


if __name__ == "__main__":
    sys.exit(main())
