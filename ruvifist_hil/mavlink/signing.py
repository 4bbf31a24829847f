"""MAVLink 2 message signing (https://mavlink.io/en/guide/message_signing.html).

Policy with a key configured (``--signing-key FILE``):

* every message the vehicle sends is signed;
* incoming frames with a *bad* signature (wrong key, replayed or stale timestamp) are treated
  as unsigned (pymavlink checks the SHA-256/48 signature and the per-stream timestamps);
* **writes** must be signed: commands, SET_MODE, mission uploads / clear / set current,
  PARAM_SET, MANUAL_CONTROL, and on the controller link HIL_ACTUATOR_CONTROLS and
  MISSION_ITEM_REACHED. Unsigned writes are refused with the protocol's error (COMMAND_ACK
  ``MAV_RESULT_DENIED``, MISSION_ACK ``MAV_MISSION_DENIED``, the unchanged PARAM_VALUE) and a
  STATUSTEXT; the others are dropped;
* **reads** stay open unsigned (heartbeats, telemetry, mission download, parameter reads), so a
  ground station without the key can watch but not change anything.

Without a key nothing is signed and signed frames from others are accepted (their signature
is not checked); SETUP_SIGNING is never accepted over a link.

The key file holds the 32-byte secret either raw, as 64 hex digits, or as a passphrase whose
SHA-256 is the key (what MAVProxy's ``signing setup PASSPHRASE`` does).
"""
from __future__ import annotations

import hashlib
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

HANDLES: frozenset[int] = frozenset()  # a policy over other services' messages

#: 1 January 2015 GMT, the epoch of signing timestamps (units of 10 µs).
SIGNING_EPOCH_S = 1420070400

WRITE_MESSAGES = frozenset({
    mavlink.MAVLINK_MSG_ID_COMMAND_LONG, mavlink.MAVLINK_MSG_ID_COMMAND_INT,
    mavlink.MAVLINK_MSG_ID_SET_MODE,
    mavlink.MAVLINK_MSG_ID_MISSION_COUNT, mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT,
    mavlink.MAVLINK_MSG_ID_MISSION_ITEM, mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL,
    mavlink.MAVLINK_MSG_ID_MISSION_SET_CURRENT, mavlink.MAVLINK_MSG_ID_PARAM_SET,
    mavlink.MAVLINK_MSG_ID_MANUAL_CONTROL, mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS,
    mavlink.MAVLINK_MSG_ID_MISSION_ITEM_REACHED, mavlink.MAVLINK_MSG_ID_SETUP_SIGNING,
})


class SigningKeyError(ValueError):
    """The key file is missing or unusable."""


def load_key(path: str | Path) -> bytes:
    """The 32-byte secret key in ``path`` (raw, 64 hex digits, or a passphrase)."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"cannot read signing key {path}: {exc.strerror}") from None
    if len(data) == 32:
        return data
    text = data.decode("utf-8", "replace").strip()
    if not text:
        raise SigningKeyError(f"signing key file {path} is empty")
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return hashlib.sha256(text.encode("utf-8")).digest()


def signing_timestamp(now_unix_s: float | None = None) -> int:
    """Signing timestamp (10 µs since 2015-01-01) for the wall-clock time."""
    t = time.time() if now_unix_s is None else now_unix_s
    return int((t - SIGNING_EPOCH_S) * 100_000)


def configure(key: bytes, link_id: int = 0):
    """A ``configure_codec`` callback for :class:`~ruvifist_hil.mavlink.link.Link`."""

    def apply(mav: mavlink.MAVLink) -> None:
        mav.signing.secret_key = key
        mav.signing.link_id = link_id & 0xFF
        mav.signing.timestamp = signing_timestamp()
        mav.signing.sign_outgoing = True
        # let unsigned / badly signed frames through as unsigned: the policy decides per message
        mav.signing.allow_unsigned_callback = lambda _mav, _msg_id: True

    return apply


def is_authorised(msg, key_configured: bool) -> bool:
    """True if ``msg`` may act on the vehicle under the policy above."""
    if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_SETUP_SIGNING:
        return False
    if not key_configured or msg.get_msgId() not in WRITE_MESSAGES:
        return True
    return bool(getattr(msg, "_signed", False))
