"""The OCU's MAVLink 2 signing configuration: one value for every link (after
skybrush-server's ``MAVLinkSigningConfiguration``).

The key rule, the timestamps and the check of what comes in are ``firmware_rules``' (its
``_signing`` module, also the agent's), not re-implemented here. What the OCU adds: the
outgoing timestamp starts above the one it persisted before a restart, each link has its own
link id, and an unsigned RADIO_STATUS (a local radio cannot sign; the spec lets it through the
parser) is counted and dropped by the endpoint, never delivered.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules import AgentConfigError, enable_signing, load_signing_key
from ocu.errors import ConfigError


def _radio_status_only(_mav: Any, msg_id: int) -> bool:
    return bool(msg_id == mavlink.MAVLINK_MSG_ID_RADIO_STATUS)


def read_signing_key(path: Path) -> bytes:
    """A key file by the rule sitl, the agent and MAVProxy use: 64 hex digits are the 32-byte
    key itself, anything else is a passphrase whose SHA-256 is the key."""
    try:
        return load_signing_key(path)
    except AgentConfigError as exc:
        raise ConfigError(str(exc)) from None


@dataclass(frozen=True)
class Signing:
    """Sign every link with ``key`` (None: unsigned), outgoing timestamps at least
    ``timestamp`` (10 µs units since 2015-01-01)."""

    key: bytes | None = field(default=None, repr=False)
    timestamp: int = 0

    @property
    def enabled(self) -> bool:
        return self.key is not None

    def apply(self, mav: Any, *, link_id: int) -> None:
        """Sign all ``mav`` sends; take only signed input (and unsigned RADIO_STATUS, which
        the endpoint drops)."""
        if self.key is None:
            return
        try:
            enable_signing(
                mav, self.key, link_id=link_id, timestamp=self.timestamp,
                allow_unsigned=_radio_status_only,
            )  # fmt: skip
        except AgentConfigError as exc:
            raise ConfigError(str(exc)) from None
