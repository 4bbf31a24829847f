"""Option types shared by the commands (argparse ``type=`` callables: a wrong value is one line)."""
from __future__ import annotations

import argparse
import math


def positive_number(what: str):
    """An argparse type: a finite number above 0, else ``expected WHAT above 0``."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(f"expected {what} above 0, got {text!r}")
        return value
    return parse


#: A simulated time in s above 0 (``--t-max``).
simulated_seconds = positive_number("a simulated time in s")
#: A wall-clock time in s above 0 (``bench log --duration``, ``--silence-timeout``).
seconds = positive_number("a time in s")
