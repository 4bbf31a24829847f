"""The controller's transport drops unused HIL frames from a datagram and nothing else."""
import math

from pymavlink.dialects.v20 import common as mavlink

from ruvifist_hil.companion.process import SkipUnused
from ruvifist_hil.mavlink.transport import Chunk, Transport

NAN = [math.nan] * 21


class Canned(Transport):
    def __init__(self, chunks):
        self.chunks = chunks

    def read(self):
        out, self.chunks = self.chunks, []
        return out

    def filenos(self):
        return []

    def write(self, data, peer=None):
        pass

    def peers(self):
        return []

    def close(self):
        pass


def frames(signed=False):
    mav = mavlink.MAVLink(None, 1, 1)
    if signed:
        mav.signing.secret_key = bytes(32)
        mav.signing.link_id = 0
        mav.signing.sign_outgoing = True
    odo = mavlink.MAVLink_odometry_message(10_000, 1, 12, 1.0, 2.0, 3.0, [1.0, 0, 0, 0], 0.5, 0, 0, 0, 0, 0.1,
                                           NAN, NAN, 0, 0, 100).pack(mav)
    hsq = mavlink.MAVLink_hil_state_quaternion_message(10_000, [1.0, 0, 0, 0], 0, 0, 0, 1, 2, 3, 0, 0, 0, 0, 0, 0,
                                                       0, 0).pack(mav)
    sen = mavlink.MAVLink_hil_sensor_message(10_000, 0, 0, -9.8, 0, 0, 0, 0.2, 0, 0.4, 1013, 0, 0, 15, 0x1FFF,
                                             0).pack(mav)
    hb = mavlink.MAVLink_heartbeat_message(12, 0, 0, 0, 3, 3).pack(mav)
    return odo, hsq, sen, hb


def parse(data):
    return [m.get_type() for m in mavlink.MAVLink(None, 255, 0).parse_buffer(data) or []]


def test_a_step_datagram_keeps_odometry_and_drops_the_hil_frames():
    odo, hsq, sen, hb = frames()
    t = SkipUnused(Canned([Chunk("sim", odo + hsq + sen, True), Chunk("sim", hsq, True),
                           Chunk("sim", hb, True)]))
    out = t.read()
    assert [parse(c.data) for c in out] == [["ODOMETRY"], ["HEARTBEAT"]]  # the lone HSQ vanished


def test_signed_frames_garbage_and_streams_pass_untouched():
    odo, hsq, sen, _ = frames(signed=True)
    garbage = b"\x00\x01junk" + frames()[1]
    chunks = [Chunk("s", odo + hsq + sen, True), Chunk("g", garbage, True), Chunk("t", frames()[1], False)]
    out = SkipUnused(Canned(list(chunks))).read()
    assert [c.data for c in out] == [c.data for c in chunks]
