"""A disk that stalls delays the session files, not the receiving (issue 16: the paced lag)."""
from __future__ import annotations

import os
import threading
import time

import can

from firmware_protocol import encode
from ruvifist_hil.bench.logger import RAW_LOG, BenchLogger

FRAMES = 20_000   # ~0.9 MB of raw.log: far more than a pipe (64 KiB) holds


def _frames():
    payloads = [encode("LoadCellData_3", {"Force": 10.0 + c, "RawAdc": 100 + c, "TareState": 1, "Overload": 0},
                       counter=c) for c in range(16)]   # a load cell at 10-25 N, counter 0..15 in turn
    return [can.Message(arbitration_id=0x183, data=payloads[i % 16], is_extended_id=False,
                        timestamp=1000.0 + i * 1e-3) for i in range(FRAMES)]


def test_a_stalled_disk_does_not_stop_the_receive_thread(virtual_pair, tmp_path):
    """raw.log is a pipe that nobody reads: writes to it block, as on a stalled disk (writeback
    throttling, a slow USB stick, NFS). Every frame sent is still received and decoded while the
    writes wait, and once the "disk" takes writes again raw.log holds every frame, in order."""
    tx, rx = virtual_pair
    os.mkfifo(tmp_path / RAW_LOG)
    reader = os.open(tmp_path / RAW_LOG, os.O_RDONLY | os.O_NONBLOCK)   # so the logger can open it
    drained = bytearray()

    def drain():
        os.set_blocking(reader, True)
        while chunk := os.read(reader, 1 << 16):
            drained.extend(chunk)

    drainer = threading.Thread(target=drain, daemon=True)
    logger = BenchLogger(rx, tmp_path)
    try:
        logger.start()
        sent = _frames()
        for msg in sent:
            tx.send(msg)
        deadline = time.monotonic() + 60.0   # generous: the receive thread needs well under a second
        while logger.recorder.frames < FRAMES and time.monotonic() < deadline:
            time.sleep(0.01)
        received_while_stalled = logger.recorder.frames
        assert not drained
        assert received_while_stalled == FRAMES, "the receive thread waited on the stalled disk"
    finally:
        drainer.start()                      # the disk takes writes again
        logger.stop()                        # writes the rest, closes raw.log: the drain ends
        drainer.join(60)
        os.close(reader)
    assert not drainer.is_alive()
    copy = tmp_path / "raw_copy.log"
    copy.write_bytes(bytes(drained))
    with can.LogReader(copy) as log:
        logged = [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in log]
    assert logged == [(round(m.timestamp, 6), m.arbitration_id, bytes(m.data)) for m in sent]
