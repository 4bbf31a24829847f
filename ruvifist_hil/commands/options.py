"""Option types shared by the commands (argparse ``type=`` callables: a wrong value is one line)."""
from __future__ import annotations

import argparse
import math


def simulated_seconds(text: str) -> float:
    """A simulated time in s above 0 (``--t-max``)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a simulated time in s above 0, got {text!r}")
    return value
