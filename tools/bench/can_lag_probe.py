"""Run `ruvifist-hil bench log` with the same receive-lag probe in any version of the code.

For A/B runs of bench_can_throughput.py (``--ab-baseline TREE``): the code on ``sys.path``
(PYTHONPATH=TREE for the old one) is run as the CLI, with its recorder's
``on_message_received`` wrapped by a probe that samples the lag (wall clock minus the frame's
socketcand stamp) of every 16th frame into 1 ms bins, identically in both versions; the bins go
to the JSON file named by the environment variable CAN_LAG_PROBE_OUT when the CLI returns.

Usage: CAN_LAG_PROBE_OUT=lag.json python can_lag_probe.py bench log --interface socketcand ...
"""
from __future__ import annotations

import json
import os
import sys
import time

EVERY = 16
BINS = 10_000


def main() -> int:
    from ruvifist_hil.bench import logger
    from ruvifist_hil.cli import main as cli_main

    histogram = [0] * (BINS + 1)
    state = {"n": 0, "max": None}
    receive = logger.SessionRecorder.on_message_received

    def probed(self, msg):
        receive(self, msg)
        state["n"] += 1
        if not state["n"] % EVERY and not msg.is_error_frame:
            lag = time.time() - msg.timestamp
            histogram[min(max(int(lag * 1000.0), 0), BINS)] += 1
            if state["max"] is None or lag > state["max"]:
                state["max"] = lag

    logger.SessionRecorder.on_message_received = probed
    try:
        return cli_main(sys.argv[1:])
    finally:
        with open(os.environ["CAN_LAG_PROBE_OUT"], "w") as f:
            json.dump({"every": EVERY, "histogram_ms": histogram, "max_s": state["max"], "frames": state["n"]}, f)


if __name__ == "__main__":
    sys.exit(main())
