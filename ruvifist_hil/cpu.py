"""Pinning a process to one CPU (``--cpu N`` of ``sim`` and ``control``).

A lockstep sim and its controller poll for each other's answer (see
:func:`ruvifist_hil.mavlink.transport.wait_readable`). When the scheduler puts both on the same
core they take turns instead of running side by side: measured on the 2-core CI VM, 2500-2700
steps/s instead of 5700-6100 (235 without yielding in the poll loop). The demo therefore gives
each its own CPU when it has two; on a lab machine pick cores that nothing else is busy on.
"""
from __future__ import annotations

import os


def usable_cpus() -> list[int]:
    """CPUs this process may run on (all of them where affinity is not supported)."""
    try:
        return sorted(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return list(range(os.cpu_count() or 1))


def pin_to_cpu(cpu: int) -> None:
    """Run this process on CPU ``cpu`` only.

    Raises
    ------
    ValueError
        ``cpu`` is not one this process may use (the message names those it may).
    """
    cpus = usable_cpus()
    if cpu not in cpus:
        raise ValueError(f"CPU {cpu} is not available to this process (available: "
                         f"{', '.join(map(str, cpus))})")
    try:
        os.sched_setaffinity(0, {cpu})
    except AttributeError:  # pragma: no cover - not Linux: run unpinned, and say so
        import warnings

        warnings.warn(f"--cpu {cpu}: this OS cannot pin a process to a CPU; running unpinned")


def add_cpu_option(parser) -> None:
    parser.add_argument("--cpu", type=int, metavar="N",
                        help="run on CPU N only (lockstep: give the sim and the controller a core each)")


def apply_cpu_option(args, prog: str) -> bool:
    """Pin as ``--cpu`` asks; False (after printing why) if it cannot."""
    if args.cpu is None:
        return True
    try:
        pin_to_cpu(args.cpu)
    except (ValueError, OSError) as exc:
        import sys

        print(f"ruvifist-hil {prog}: --cpu {args.cpu}: {exc}", file=sys.stderr)
        return False
    return True
