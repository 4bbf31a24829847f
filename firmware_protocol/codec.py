"""Encode and decode bench frames by name, through cantools.

Bit packing and scaling are cantools' (``Message.encode(strict=True)`` / ``Message.decode``);
this module adds what the DBC cannot say: the counter and checksum of data frames, the node
behind a frame id, and errors a lab engineer can act on.

>>> data = encode("LoadCellData_3", {"Force": 89.27, "RawAdc": 123456, "TareState": 1,
...                                  "Overload": 0}, counter=15)
>>> frame = decode(0x183, data)
>>> frame.node_id, frame.counter, frame.checksum_ok, frame.signals["Force"]
(3, 15, True, 89.27)
>>> encode("EncoderData_2", {"Angle": 400.0, "AngularRate": 0.0, "ZeroSet": 1}, counter=0)
Traceback (most recent call last):
...
firmware_protocol.codec.SignalRangeError: EncoderData_2.Angle = 400.0 deg is outside the protocol range [-360, 360] deg (resolution 0.0001 deg); the value was not sent
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

import cantools

from firmware_protocol import e2e
from firmware_protocol.database import load_database

#: signals the codec fills in itself on data frames
_PROTECTION_SIGNALS = ("Checksum", "Counter")


class ProtocolError(ValueError):
    """A frame or value does not fit the bench protocol."""


class UnknownFrameError(ProtocolError):
    """The frame name or id is not in ``bench.dbc``."""


class FrameLengthError(ProtocolError):
    """A received frame has a different data length (DLC) than the DBC defines."""


class SignalRangeError(ProtocolError):
    """A value lies outside the range the DBC declares for its signal."""


class DecodedFrame(NamedTuple):
    """One received frame in engineering units (the protocol's units: deg, N, s, Hz).

    A named tuple rather than a frozen dataclass: it is built for every received frame, and
    a frozen dataclass's constructor is several times slower.

    Attributes
    ----------
    name, frame_id, node_id
        DBC frame name, 11-bit id and the node that sent it.
    signals : dict
        Signal name to physical value (enumerations as their integer codes).
    counter : int or None
        Rolling counter of a data frame, ``None`` for unprotected frames.
    checksum_ok : bool or None
        Whether the CRC matched, ``None`` for unprotected frames.
    out_of_range : tuple of str
        Signals whose decoded value lies outside the DBC range (the frame is still decoded).
    """

    name: str
    frame_id: int
    node_id: int
    signals: dict[str, float]
    counter: int | None = None
    checksum_ok: bool | None = None
    out_of_range: tuple[str, ...] = ()


@dataclass(frozen=True)
class _FrameSpec:
    message: cantools.database.can.Message
    node_id: int
    protected: bool
    ranges: tuple[tuple[str, float, float], ...]


def _specs() -> tuple[dict[int, _FrameSpec], dict[str, _FrameSpec]]:
    global _BY_ID, _BY_NAME
    if _BY_ID is None:
        by_id, by_name = {}, {}
        for message in load_database().messages:
            names = {s.name for s in message.signals}
            spec = _FrameSpec(
                message=message,
                node_id=int(message.name.rsplit("_", 1)[1]),
                protected=all(p in names for p in _PROTECTION_SIGNALS),
                ranges=tuple((s.name, s.minimum, s.maximum) for s in message.signals
                             if s.minimum is not None and s.maximum is not None),
            )
            by_id[message.frame_id] = spec
            by_name[message.name] = spec
        _BY_ID, _BY_NAME = by_id, by_name
    return _BY_ID, _BY_NAME


_BY_ID: dict[int, _FrameSpec] | None = None
_BY_NAME: dict[str, _FrameSpec] | None = None


def _format_number(x: float) -> str:
    return f"{x:g}"


def encode(frame: str, values: Mapping[str, float], *, counter: int | None = None) -> bytes:
    """Encode one frame from physical values, rejecting anything out of range.

    Parameters
    ----------
    frame : str
        DBC frame name, e.g. ``"EncoderData_2"`` or ``"Command_3"``.
    values : mapping
        Every signal of the frame except ``Counter`` and ``Checksum``, in the DBC's units.
    counter : int, optional
        Rolling counter 0..15; required for data frames, which also get their checksum here.

    Returns
    -------
    bytes
        The CAN payload, ``len == DLC``.

    Raises
    ------
    UnknownFrameError, SignalRangeError, ProtocolError
    """
    _, by_name = _specs()
    try:
        spec = by_name[frame]
    except KeyError:
        raise UnknownFrameError(
            f"no frame named {frame!r} in the bench protocol; known frames: "
            + ", ".join(sorted(by_name))
        ) from None
    message = spec.message
    values = dict(values)
    if spec.protected:
        if counter is None:
            raise ProtocolError(f"{frame} is a data frame: give its rolling counter (0..15)")
        if not isinstance(counter, int) or not 0 <= counter < e2e.COUNTER_MODULO:
            raise ProtocolError(f"{frame}: rolling counter must be an integer 0..15, got {counter!r}")
        values["Counter"] = counter
        values["Checksum"] = 0
    elif counter is not None:
        raise ProtocolError(f"{frame} carries no rolling counter; do not pass one")
    expected = {s.name for s in message.signals}
    missing = expected - values.keys()
    extra = values.keys() - expected
    if missing or extra:
        parts = []
        if missing:
            parts.append("missing " + ", ".join(sorted(missing)))
        if extra:
            parts.append("unknown " + ", ".join(sorted(extra)))
        raise ProtocolError(f"{frame}: {'; '.join(parts)} (signals are: "
                            + ", ".join(s.name for s in message.signals
                                        if s.name not in _PROTECTION_SIGNALS) + ")")
    for signal in message.signals:
        value = values[signal.name]
        unit = f" {signal.unit}" if signal.unit else ""
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise ProtocolError(f"{frame}.{signal.name} must be a number, got {value!r}") from None
        if not math.isfinite(number) or not signal.minimum <= number <= signal.maximum:
            raise SignalRangeError(
                f"{frame}.{signal.name} = {value!r}{unit} is outside the protocol range "
                f"[{_format_number(signal.minimum)}, {_format_number(signal.maximum)}]{unit} "
                f"(resolution {_format_number(signal.scale)}{unit}); the value was not sent"
            )
        if signal.choices and number not in signal.choices:
            names = ", ".join(f"{k} {v}" for k, v in sorted((int(k), str(v)) for k, v in signal.choices.items()))
            raise SignalRangeError(f"{frame}.{signal.name} = {value!r} is not one of the defined codes ({names})")
    try:
        data = message.encode(values, scaling=True, strict=True)
    except (cantools.database.EncodeError, ValueError, OverflowError) as exc:
        raise ProtocolError(f"{frame}: {exc}") from exc
    if spec.protected:
        data = bytearray(data)
        data[0] = e2e.checksum(message.frame_id, data)
        data = bytes(data)
    return data


def decode(frame_id: int, data: bytes) -> DecodedFrame:
    """Decode one received frame.

    A bad checksum or an out-of-range value is reported in the result (the logger counts
    them); an unknown id or a wrong data length raises.

    Raises
    ------
    UnknownFrameError
        ``frame_id`` is not in the protocol.
    FrameLengthError
        ``len(data)`` differs from the DLC in the DBC.
    """
    by_id, _ = _specs()
    spec = by_id.get(frame_id)
    if spec is None:
        raise UnknownFrameError(f"frame id 0x{frame_id:03X} is not part of the bench protocol")
    message = spec.message
    if len(data) != message.length:
        raise FrameLengthError(
            f"{message.name} (0x{frame_id:03X}) must carry {message.length} data bytes, "
            f"got {len(data)}"
        )
    signals = message.decode(data, decode_choices=False, scaling=True)
    out = tuple(name for name, lo, hi in spec.ranges if not lo <= signals[name] <= hi)
    if spec.protected:
        return DecodedFrame(
            message.name, frame_id, spec.node_id, signals, int(signals["Counter"]),
            data[0] == e2e.checksum(frame_id, data), out,
        )
    return DecodedFrame(message.name, frame_id, spec.node_id, signals, None, None, out)


def frame_names() -> list[str]:
    """All frame names of the protocol, in DBC order."""
    return [m.name for m in load_database().messages]


def encode_unchecked(frame: str, values: Mapping[str, float], *, counter: int | None = None,
                     corrupt_checksum: bool = False) -> bytes:
    """Encode without the range check, for fault injection by the bench emulator only.

    Values must still fit the signal's bit width (cantools packs them, ``strict=False``).
    With ``corrupt_checksum`` the CRC byte is inverted, so receivers must reject the frame.
    """
    _, by_name = _specs()
    spec = by_name[frame]
    values = dict(values)
    if spec.protected:
        values["Counter"] = counter
        values["Checksum"] = 0
    data = bytearray(spec.message.encode(values, scaling=True, strict=False))
    if spec.protected:
        data[0] = e2e.checksum(spec.message.frame_id, data) ^ (0xFF if corrupt_checksum else 0)
    return bytes(data)
