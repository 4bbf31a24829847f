"""Regenerate the firmware's C code from ``bench.dbc`` with cantools.

``python -m firmware_protocol.generate_c [OUTPUT_DIR]`` runs exactly::

    python -m cantools generate_c_source bench.dbc --use-round -o OUTPUT_DIR

``--use-round`` makes the C ``*_encode()`` helpers round like Python's cantools encoder (the
default truncates, so 0.00019 deg would become 1 bit in C but 2 in Python). The committed
``generated/`` files are the golden output; a test regenerates and diffs them.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from firmware_protocol.database import DBC_PATH

GENERATED_DIR: Path = Path(__file__).with_name("generated")
#: the cantools flags the golden files were made with
CANTOOLS_FLAGS: tuple[str, ...] = ("--use-round",)


def generate(output_dir: Path = GENERATED_DIR) -> tuple[Path, Path]:
    """Run cantools' C generator on the DBC and return the (header, source) paths."""
    output_dir = Path(output_dir)
    subprocess.run(
        [sys.executable, "-m", "cantools", "generate_c_source", str(DBC_PATH),
         *CANTOOLS_FLAGS, "-o", str(output_dir)],
        check=True, capture_output=True, text=True,
    )
    stem = DBC_PATH.stem
    return output_dir / f"{stem}.h", output_dir / f"{stem}.c"


if __name__ == "__main__":
    for path in generate(Path(sys.argv[1]) if len(sys.argv) > 1 else GENERATED_DIR):
        print(path)
