"""Atomic persistence of the mission, fence, rally points and parameters (the vehicle's "EEPROM").

The fence and the rally points are stored as the mission is (:func:`save_mission`), in
``fence.json`` and ``rally.json`` next to ``mission.json``.

Files are written to a temporary file in the same directory, fsynced, then renamed over the
old one with :func:`os.replace`, and the directory is fsynced: after a crash or ``kill -9`` the
file is either the old or the new version, never a mix.

Mission items are stored bit-exact: each item is its fields packed with MISSION_ITEM_INT's own
types (float32 params and z, int32 x/y), as hex, so NaN yaw and every rounding survive a restart.
"""
from __future__ import annotations

import json
import os
import shutil
import struct
import tempfile
import time
from pathlib import Path
from typing import Any

from ruvifist_hil.mission.items import ITEM_LAYOUT, MissionItem, item_bits, item_from_bits

FORMAT_VERSION = 2
_FLOAT_FIELDS = ("param1", "param2", "param3", "param4", "z")
#: Field order and struct layout of an item in the mission file (MISSION_ITEM_INT's types).
ITEM_COLUMNS = MissionItem._fields
assert len(ITEM_COLUMNS) == 13


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` as JSON to ``path`` atomically (see :func:`atomic_write_text`)."""
    atomic_write_text(path, json.dumps(obj, indent=1, sort_keys=True, allow_nan=False))


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically (temp file, fsync, os.replace, dir fsync)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    try:
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass


class StateFileError(ValueError):
    """A state file exists but cannot be used; the message says which and why (and, after
    :func:`set_aside`, where the file went)."""


def read_json(path: str | os.PathLike) -> Any | None:
    """The JSON in ``path``, None if there is no such file.

    Raises
    ------
    StateFileError
        It exists but cannot be read or is not JSON (a torn write by another tool, a bad disk).
    """
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        raise StateFileError(f"{path} is unreadable ({exc})") from None


def _bad_name(path: Path) -> Path:
    """``NAME.bad-YYYYmmdd-HHMMSS`` next to ``path``, not yet taken (two in a second: -1, -2, ...)."""
    stem = f"{path.name}.bad-{time.strftime('%Y%m%d-%H%M%S')}"
    target, n = path.with_name(stem), 1
    while target.exists():
        target, n = path.with_name(f"{stem}-{n}"), n + 1
    return target


def keep_copy(path: Path) -> str | None:
    """Copy ``path`` to a :func:`_bad_name` (its name), or None if that failed."""
    target = _bad_name(path)
    try:
        shutil.copy2(path, target)
    except OSError:
        return None
    return target.name


def set_aside(path: Path, why: str) -> str:
    """Rename an unusable state file to ``NAME.bad-YYYYmmdd-HHMMSS`` so that it is not overwritten
    (the lab may want what was in it); returns what to tell the operator."""
    target = _bad_name(path)
    try:
        os.replace(path, target)
    except OSError as exc:
        return f"{why}; could not move it aside ({exc.strerror}), it will be overwritten"
    return f"{why}; kept as {target.name}, starting from defaults"


def f32_hex(value: float) -> str:
    """IEEE-754 single bits of ``value`` as 8 hex digits (NaN payload kept)."""
    return struct.pack(">f", value).hex()


def f32_from_hex(text: str) -> float:
    return struct.unpack(">f", bytes.fromhex(text))[0]


def item_to_json(item: MissionItem) -> dict:
    return {name: f32_hex(v) if name in _FLOAT_FIELDS else int(v) for name, v in item._asdict().items()}


def item_from_json(d: dict) -> MissionItem:
    return MissionItem(*[f32_from_hex(d[n]) if n in _FLOAT_FIELDS else int(d[n]) for n in ITEM_COLUMNS])


def save_mission(path: str | os.PathLike, items: tuple[MissionItem, ...], current: int) -> None:
    """Store the mission: one hex string per item, the little-endian packing :data:`ITEM_LAYOUT`
    of the fields in :data:`ITEM_COLUMNS` order (bit-exact, and fast for thousands of items)."""
    rows = [item_bits(i).hex() for i in items]
    text = json.dumps({"format": FORMAT_VERSION, "current": int(current), "layout": ITEM_LAYOUT,
                       "columns": list(ITEM_COLUMNS), "items": rows}, separators=(",", ":"))
    atomic_write_text(path, text)


def load_mission(path: str | os.PathLike) -> tuple[tuple[MissionItem, ...], int] | None:
    """(items, current) from ``path``; None if there is no such file.

    Raises
    ------
    StateFileError
        The file is unreadable, of another format, or its items are damaged.
    """
    d = read_json(path)
    if d is None:
        return None
    if (not isinstance(d, dict) or d.get("format") != FORMAT_VERSION or d.get("layout") != ITEM_LAYOUT
            or d.get("columns") != list(ITEM_COLUMNS)):
        raise StateFileError(f"{path} is not a mission file of format {FORMAT_VERSION} ({ITEM_LAYOUT})")
    try:
        items = tuple(item_from_bits(bytes.fromhex(row)) for row in d["items"])
        current = int(d.get("current", 0))
    except (KeyError, TypeError, ValueError, struct.error) as exc:
        raise StateFileError(f"{path} has damaged items ({exc})") from None
    if any(it.seq != i for i, it in enumerate(items)):
        raise StateFileError(f"{path} has items out of sequence")
    return items, (current if 0 <= current < max(len(items), 1) else 0)
