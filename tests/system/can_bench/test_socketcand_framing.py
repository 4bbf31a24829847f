"""bench log's socketcand receive (bulk framing) gives the messages python-can's driver gives."""
from __future__ import annotations

import socket
import threading

import can
from hypothesis import given, settings, strategies as st

from ruvifist_hil.bench.socketcand_client import SocketcandBus, parse_frames
from ruvifist_hil.bench.socketcand_server import SocketcandServer

FIELDS = ("timestamp", "arbitration_id", "is_extended_id", "is_error_frame", "dlc", "data", "is_rx", "channel")


def _fields(msg: can.Message) -> tuple:
    return tuple(bytes(getattr(msg, f)) if f == "data" else getattr(msg, f) for f in FIELDS)


def _python_can(stream: str, channel: str = "can0") -> list[tuple]:
    """What python-can's socketcand driver makes of ``stream`` (its own receive, fed 1 KiB at a time)."""
    from collections import deque

    from can.interfaces.socketcand.socketcand import SocketCanDaemonBus

    a, b = socket.socketpair()
    try:
        bus = object.__new__(SocketCanDaemonBus)   # the driver without its TCP handshake
        bus._SocketCanDaemonBus__socket = b
        bus._SocketCanDaemonBus__message_buffer = deque()
        bus._SocketCanDaemonBus__receive_buffer = ""
        bus._SocketCanDaemonBus__tcp_tune = False
        bus.channel = channel
        writer = threading.Thread(target=lambda: (a.sendall(stream.encode()), a.shutdown(socket.SHUT_WR)))
        writer.start()
        out = []
        while True:
            msg, _ = SocketCanDaemonBus._recv_internal(bus, 5.0)
            if msg is None:
                break
            out.append(_fields(msg))
        writer.join()
        return out
    finally:
        a.close()
        b.close()


frame = st.builds(
    lambda ext, fid, secs, usecs, data: (f"< frame {fid & 0x1FFFFFFF:08X} " if ext else f"< frame {fid & 0x7FF:03X} ")
    + f"{secs}.{usecs:06d} {data.hex().upper()} >",
    st.booleans(), st.integers(0, 0x1FFFFFFF), st.integers(0, 2_000_000_000), st.integers(0, 999_999),
    st.binary(min_size=0, max_size=8))
error = st.builds(lambda fid: f"< error {fid:08X} 1734567890.000001  >", st.integers(0, 0x1FFFFFFF))


@settings(max_examples=150, deadline=None)
@given(st.lists(st.one_of(frame, frame, frame, error), min_size=1, max_size=40), st.data())
def test_bulk_framing_gives_python_cans_messages_field_for_field(messages, data):
    stream = "".join(messages)
    cut = data.draw(st.integers(0, len(stream)))    # a TCP read may end anywhere
    first, rest = parse_frames(stream[:cut], "can0")
    second, tail = parse_frames(rest + stream[cut:], "can0")
    assert tail == ""
    assert [_fields(m) for m in first + second] == _python_can(stream)


def test_the_bus_receives_over_tcp_what_the_server_sent_and_then_the_end_of_the_stream():
    """Real sockets: the project's socketcand server, SocketcandBus as bench log opens it."""
    from firmware_protocol import encode
    from ruvifist_hil.bench.socketcand_client import ConnectionClosed

    sent = [can.Message(arbitration_id=0x183, is_extended_id=False, timestamp=100.0 + i * 0.001, data=encode(
        "LoadCellData_3", {"Force": float(i % 50), "RawAdc": i, "TareState": 1, "Overload": 0}, counter=i % 16))
        for i in range(3000)]
    sent.append(can.Message(arbitration_id=0x00000183, is_extended_id=True, timestamp=104.0, data=b"\x01"))
    with SocketcandServer("127.0.0.1", 0, "can0") as server:
        bus = SocketcandBus(channel="can0", host="127.0.0.1", port=server.port)
        try:
            assert server.wait_for_clients(1, timeout_s=60)
            for msg in sent:
                server.send(msg)
            server.shutdown()
            received = []
            try:
                while len(received) <= len(sent):
                    msg = bus.recv(30.0)
                    assert msg is not None, "no frame and no end of the stream within 30 s"
                    received.append(msg)
            except ConnectionClosed:
                pass
        finally:
            bus.shutdown()
    assert [(m.arbitration_id, m.is_extended_id, bytes(m.data), round(m.timestamp, 6)) for m in received] == \
        [(m.arbitration_id, m.is_extended_id, bytes(m.data), round(m.timestamp, 6)) for m in sent]
