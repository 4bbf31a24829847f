"""Decoding compiled from the DBC: each frame's signal layout read from cantools, unpacked with
one ``int.from_bytes`` and shifts.

Why: cantools' ``Message.decode`` costs about 7 µs per frame in Python wrappers around
bitstruct (measured here, see docs/can_bench.md), most of the logger's per-frame budget. The
layout (start bit, length, sign, scale, offset) is cantools' own, taken from its parsed
``Message.signals``; the arithmetic is cantools' ``raw * scale + offset``
(``cantools.database.conversion``), so values are bit-for-bit equal to ``Message.decode(...,
decode_choices=False, scaling=True)``, which the tests check for every frame of the protocol on
random payloads (hypothesis). Frames this cannot express (big-endian, float or multiplexed
signals) get ``None`` from :func:`compile_unpacker`, and callers use cantools' decode for them.
"""
from __future__ import annotations

import struct
from collections.abc import Callable

import cantools


def compile_unpacker(message: cantools.database.can.Message,
                     names: list[str] | None = None) -> Callable[[bytes], tuple] | None:
    """A function ``payload -> tuple of physical values`` of the signals ``names`` (default:
    all, in ``message.signals`` order), or None if the layout needs cantools.

    The payload must have ``message.length`` bytes (the caller checks the DLC).
    """
    if message.is_multiplexed():
        return None
    fields = []
    signals = message.signals if names is None else [message.get_signal_by_name(n) for n in names]
    for s in signals:
        if s.byte_order != "little_endian" or s.is_float:
            return None
        mask = (1 << s.length) - 1
        sign = (1 << (s.length - 1)) if s.is_signed else 0
        conversion = s.conversion
        fields.append((s.start, mask, sign, 1 << s.length, conversion.scale, conversion.offset))
    aligned = _struct_format(signals, message.length)
    if aligned is not None:   # whole bytes of 8/16/32/64 bits: one struct.unpack does the bits
        lines = ["def unpack(data, _unpack=_struct.unpack):", "    " + ", ".join(f"r{i}" for i in range(len(fields)))
                 + ", = _unpack(data)"]
        out = [f"r{i} * {f[4]!r} + {f[5]!r}" for i, f in enumerate(fields)]
        lines.append("    return (" + ", ".join(out) + ",)")
        namespace: dict = {"_struct": struct.Struct(aligned)}
        exec("\n".join(lines), namespace)   # noqa: S102 (source built from the DBC's numbers only)
        unpack = namespace["unpack"]
        unpack.__doc__ = f"Unpack {message.name} ({', '.join(s.name for s in signals)})."
        return unpack
    lines = ["def unpack(data, _from=int.from_bytes):", "    v = _from(data, 'little')"]
    out = []
    for i, (start, mask, sign, wrap, scale, offset) in enumerate(fields):
        raw = f"((v >> {start}) & {mask})" if start else f"(v & {mask})"
        if sign:
            lines.append(f"    r{i} = {raw}")
            lines.append(f"    if r{i} & {sign}: r{i} -= {wrap}")
            raw = f"r{i}"
        # cantools: raw_value * scale + offset (kept literally, so floats round the same way)
        out.append(f"{raw} * {scale!r} + {offset!r}")
    lines.append("    return (" + ", ".join(out) + ",)")
    namespace: dict = {}
    exec("\n".join(lines), namespace)   # noqa: S102 (source built from the DBC's numbers only)
    unpack = namespace["unpack"]
    unpack.__doc__ = f"Unpack {message.name} ({', '.join(s.name for s in signals)})."
    return unpack


_STRUCT_CODES = {8: "b", 16: "h", 32: "i", 64: "q"}


def _struct_format(signals, length: int) -> str | None:
    """A little-endian struct format reading ``signals`` in order, if each is whole bytes of a
    struct width at a byte boundary and they do not overlap (else None)."""
    fmt, pos = "<", 0
    for s in signals:
        if s.start % 8 or s.length not in _STRUCT_CODES or s.start // 8 < pos:
            return None
        fmt += f"{s.start // 8 - pos}x" if s.start // 8 > pos else ""
        code = _STRUCT_CODES[s.length]
        fmt += code if s.is_signed else code.upper()
        pos = s.start // 8 + s.length // 8
    if pos > length:
        return None
    return fmt + (f"{length - pos}x" if length > pos else "")


def can_leave_range(signal) -> bool:
    """Whether a raw value of ``signal``'s bit width can decode outside its DBC range (so a
    receiver has to check it): Angle's int32 can, the 4-bit counter cannot."""
    if signal.minimum is None or signal.maximum is None:
        return False
    lo_raw, hi_raw = (-(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1) if signal.is_signed \
        else (0, (1 << signal.length) - 1)
    c = signal.conversion
    ends = (lo_raw * c.scale + c.offset, hi_raw * c.scale + c.offset)
    return min(ends) < signal.minimum or max(ends) > signal.maximum
