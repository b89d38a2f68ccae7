"""MAVLink 2 signing of the agent's link: the key, the timestamps, and the check of what comes in.

- **Key.** 32 bytes shared by the OCU, the vehicles and the agents. A key file holding 64 hex
  digits is the key itself; anything else is a passphrase whose SHA-256 is the key (the rule of
  ``sitl``, the OCU and MAVProxy).
- **Out.** Every frame is signed with link id :data:`LINK_ID` and a timestamp in 10 µs units
  since 2015-01-01, taken from the wall clock before each send and never going backwards (a
  restarted agent starts above anything it sent before, without storing a thing).
- **In.** Only correctly signed frames are accepted: unsigned ones are refused (no exception,
  not even RADIO_STATUS: the agent has no radio of its own), and so are frames whose id the
  dialect does not know, since pymavlink skips the signature check for those.
- The check is pymavlink's with its order fixed: the signature is verified *before* a stream's
  timestamp is recorded, so a forged frame with a far-future timestamp cannot lock the real
  sender of that (link, system, component) stream out. A stream is new for at most a minute
  behind our own timestamp; after that each frame must be newer than the last (no replay).

This is the one implementation the OCU uses too (``ocu.link.signing``). ``sitl`` may import
nothing of ours, so it keeps twins: ``sitl/_config.py`` ``signing_key_from_text`` (of
:func:`key_from_text`) and ``sitl/_link.py`` ``_verified`` (of :func:`_verified`); change them
together.
"""

from __future__ import annotations

import hashlib
import hmac
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from firmware_rules._errors import AgentConfigError

EPOCH = 1_420_070_400  # 2015-01-01T00:00:00Z, the MAVLink 2 signing time base
LINK_ID = 0
KEY_BYTES = 32
NEW_STREAM_WINDOW = 6_000_000  # one minute in signing units, as the spec and pymavlink use


def signing_now() -> int:
    """The signing timestamp of the wall clock now: 10 µs units since 2015-01-01."""
    return int((time.time() - EPOCH) * 100_000)


def key_from_text(text: bytes) -> bytes:
    """64 hex digits are the key itself; anything else is a passphrase hashed with SHA-256."""
    stripped = text.strip()
    if len(stripped) == 2 * KEY_BYTES:
        try:
            return bytes.fromhex(stripped.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    if not stripped:
        raise AgentConfigError("the signing key is empty")
    return hashlib.sha256(stripped).digest()


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte key from a key file (see :func:`key_from_text`)."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise AgentConfigError(f"cannot read the signing key {p}: {exc.strerror}") from None
    if not raw.strip():
        raise AgentConfigError(f"the signing key file {p} is empty")
    return key_from_text(raw)


def _refuse_unsigned(_mav: Any, _msg_id: int) -> bool:
    return False


def _verified(mav: Any, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """Is this signed frame genuine and new? Records its timestamp only if it is."""
    signing = mav.signing
    digest = hashlib.sha256(bytes(signing.secret_key) + bytes(msgbuf[:-6])).digest()[:6]
    if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
        return False
    stamp = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
    stream = (msgbuf[-13], src_system, src_component)
    last = signing.stream_timestamps.get(stream)
    if last is not None and stamp <= last:
        return False  # a replay, or a frame older than one already accepted
    if last is None and stamp + NEW_STREAM_WINDOW < signing.timestamp:
        return False  # a new stream more than a minute in the past
    signing.stream_timestamps[stream] = stamp
    signing.timestamp = max(int(signing.timestamp), stamp)
    return True


def enable_signing(
    mav: Any, key: bytes, *, link_id: int = LINK_ID, timestamp: int = 0,
    allow_unsigned: Callable[[Any, int], bool] = _refuse_unsigned,
) -> None:  # fmt: skip
    """Make the pymavlink codec ``mav`` sign all it sends and accept only signed input.

    ``timestamp``: a floor for the outgoing timestamp (one persisted before a restart);
    ``allow_unsigned(mav, msg_id)``: unsigned ids the parser lets through (default none)."""
    if len(key) != KEY_BYTES:
        raise AgentConfigError(f"the signing key must be {KEY_BYTES} bytes, got {len(key)}")
    signing = mav.signing
    signing.secret_key = bytes(key)
    signing.link_id = link_id
    signing.sign_outgoing = True
    signing.timestamp = max(int(signing.timestamp or 0), signing_now(), timestamp)
    signing.allow_unsigned_callback = allow_unsigned
    check_signatures(mav)


def check_signatures(mav: Any) -> None:
    """Replace pymavlink's signature check of ``mav`` by :func:`_verified` (the same rule,
    with the signature checked before a stream's timestamp is recorded). The OCU uses it too."""
    mav.check_signature = lambda buf, s, c: _verified(mav, buf, s, c)


def advance(mav: Any) -> None:
    """Before a send: the timestamp follows the wall clock, and never goes back."""
    signing = mav.signing
    signing.timestamp = max(int(signing.timestamp), signing_now())
