"""Link addresses: pymavlink-style connection strings parsed once into a typed value.

Accepted spellings (the subset of pymavlink's ``mavlink_connection`` the simulator serves)::

    udpin:HOST:PORT      listen on a UDP port; answer whoever sends to it
    udpout:HOST:PORT     send to a UDP port (where QGC / MAVProxy listen)
    tcpin:HOST:PORT      accept TCP clients on a port
    tcp:HOST:PORT        connect to a TCP server
    /dev/ttyUSB0,57600   serial device with baud rate (``serial:/dev/ttyUSB0,57600`` too)

An in-process loop link (:class:`Loop`, ``loop:NAME`` when printed; tests only) has no text
form: it is reachable only from the process that made it, so a command line cannot name one.

Anything else is a :class:`LinkUrlError`: an unknown scheme is never guessed at (pymavlink
treats any string containing ``:`` as UDP and executes paths ending in ``.elf``).

>>> parse_url("udpout:127.0.0.1:14550")
UdpOut(host='127.0.0.1', port=14550)
>>> str(parse_url("tcpin:0.0.0.0:5760"))
'tcpin:0.0.0.0:5760'
"""
from __future__ import annotations

from dataclasses import dataclass


class LinkUrlError(ValueError):
    """A connection string that does not name a supported transport."""


@dataclass(frozen=True)
class UdpIn:
    host: str
    port: int

    def __str__(self) -> str:
        return f"udpin:{self.host}:{self.port}"


@dataclass(frozen=True)
class UdpOut:
    host: str
    port: int

    def __str__(self) -> str:
        return f"udpout:{self.host}:{self.port}"


@dataclass(frozen=True)
class TcpIn:
    host: str
    port: int

    def __str__(self) -> str:
        return f"tcpin:{self.host}:{self.port}"


@dataclass(frozen=True)
class TcpOut:
    host: str
    port: int

    def __str__(self) -> str:
        return f"tcp:{self.host}:{self.port}"


@dataclass(frozen=True)
class Serial:
    device: str
    baud: int

    def __str__(self) -> str:
        return f"{self.device},{self.baud}"


@dataclass(frozen=True)
class Loop:
    """An in-process link without sockets (:class:`~ruvifist_hil.mavlink.transport.LoopTransport`):
    clients in the same process attach with ``link.transport.connect()``. ``name`` is a label."""

    name: str = "loop"

    def __str__(self) -> str:
        return f"loop:{self.name}"


LinkUrl = UdpIn | UdpOut | TcpIn | TcpOut | Serial | Loop

_NET = {"udpin": UdpIn, "udpout": UdpOut, "tcpin": TcpIn, "tcp": TcpOut}
_BAUDS = {9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 921600, 1000000, 1500000,
          2000000, 3000000}


def _host_port(scheme: str, rest: str, text: str) -> tuple[str, int]:
    host, sep, port_s = rest.rpartition(":")
    if rest.startswith("//"):
        raise LinkUrlError(f"{text!r}: write {scheme}:HOST:PORT (pymavlink spelling), "
                           f"not the MAVSDK {scheme}:// form")
    if not sep or not host or any(c.isspace() or c == "/" for c in host):
        raise LinkUrlError(f"{text!r}: expected {scheme}:HOST:PORT")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if not port_s.isdigit() or not 0 <= int(port_s) <= 65535:
        raise LinkUrlError(f"{text!r}: port {port_s!r} is not a number in 0..65535")
    port = int(port_s)
    if port == 0 and scheme in ("udpout", "tcp"):
        raise LinkUrlError(f"{text!r}: cannot send to port 0")
    return host, port


def parse_url(text: str) -> LinkUrl:
    """Parse a connection string into a typed link address.

    Parameters
    ----------
    text : str
        e.g. ``"udpout:127.0.0.1:14550"``, ``"tcpin:0.0.0.0:5760"``, ``"/dev/ttyUSB0,57600"``.

    Returns
    -------
    UdpIn | UdpOut | TcpIn | TcpOut | Serial

    Raises
    ------
    LinkUrlError
        Unknown scheme, missing or bad host/port, bad baud rate.
    """
    if not isinstance(text, str) or not text.strip():
        raise LinkUrlError(f"{text!r}: empty connection string")
    text = text.strip()
    scheme, sep, rest = text.partition(":")
    if sep and scheme in _NET:
        host, port = _host_port(scheme, rest, text)
        return _NET[scheme](host, port)
    if sep and scheme == "loop":
        raise LinkUrlError(f"{text!r}: a loop link exists only inside one process (tests build it "
                           "with ruvifist_hil.mavlink.url.Loop); use udpin:HOST:PORT or udpout:HOST:PORT")
    if sep and scheme == "serial":
        text_dev = rest
    elif text.startswith("/dev/") or (text.upper().startswith("COM") and "," in text):
        text_dev = text
    else:
        raise LinkUrlError(
            f"{text!r}: unknown link; use udpin:HOST:PORT, udpout:HOST:PORT, tcpin:HOST:PORT, "
            "tcp:HOST:PORT or a serial device like /dev/ttyUSB0,57600")
    device, comma, baud_s = text_dev.partition(",")
    if not device:
        raise LinkUrlError(f"{text!r}: missing serial device")
    if not comma:
        raise LinkUrlError(f"{text!r}: serial link needs a baud rate, e.g. {device},57600")
    if not baud_s.isdigit() or int(baud_s) not in _BAUDS:
        raise LinkUrlError(f"{text!r}: baud rate {baud_s!r} is not one of {sorted(_BAUDS)}")
    return Serial(device, int(baud_s))
