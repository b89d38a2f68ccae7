"""Service configuration: the ``[service]`` table of the mission file, overridable by ``OCU_*``
environment variables (pydantic-settings), e.g. ``OCU_PORT=9000``.

One file configures a deployment: ``[mission]`` (plan inputs, separation) and ``[service]``
(MAVLink connections, signing key file, API token, database path, bind address).
"""

from __future__ import annotations

import os
import secrets
import tomllib
from pathlib import Path
from typing import Any

from pydantic import Field, SecretStr, ValidationError, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from ocu.config import _first_error
from ocu.errors import ConfigError
from ocu.link.address import check_offsets, offsets, parse_link
from ocu.link.signing import read_signing_key


class ServiceSettings(BaseSettings):
    """How the OCU service runs."""

    model_config = SettingsConfigDict(env_prefix="OCU_", extra="forbid", frozen=True)

    host: str = Field(default="127.0.0.1", description="bind address; loopback unless told")
    allowed_hosts: list[str] = Field(
        default_factory=list,
        description="host names the web page and API answer to, besides the loopback names "
        "and the bind address (e.g. the laptop's name on a field network); '*' allows any "
        "(not advised: a DNS-rebinding page could then read the API)",
    )
    port: int = Field(default=8080, ge=0, le=65535)
    http_header_timeout_s: float = Field(
        default=10.0, gt=0.0, le=300.0,
        description="a client must send a whole request head (and its body) within this",
    )  # fmt: skip
    http_limit_concurrency: int = Field(
        default=200, ge=8, le=10_000,
        description="open connections or running requests past which a request gets 503",
    )  # fmt: skip
    max_streams: int = Field(
        default=32, ge=1, le=1000, description="live streams (/api/stream) open at once"
    )
    db_path: Path = Field(default=Path("ocu-state.sqlite"), description="SQLite state file")
    api_token: SecretStr | None = Field(default=None, description="token for changing requests")
    api_token_file: Path | None = Field(default=None, description="file holding the token")
    mavlink: list[str] = Field(
        default_factory=lambda: ["udpin:127.0.0.1:14550"],
        description="pymavlink connection strings (udpin:, udpout:, tcp:, serial device; "
        "memory:NAME is an in-process link for tests and tools); '?id_offset=N' after one "
        "gives its systems airframe ids N + sysid, for links with separate system ids (a swarm "
        "past 254 drones: see ocu/link/address.py)",
    )
    gcs_sysid: int = Field(default=255, ge=1, le=255)
    signing_key_file: Path | None = Field(default=None, description="32-byte MAVLink 2 key")
    heartbeat_hz: float = Field(default=1.0, gt=0.0, le=50.0)
    lost_after_s: float = Field(default=5.0, gt=0.0, description="silence before 'lost'")
    persistent: bool = Field(default=True, description="relaunch drones after recharge")
    airframes: dict[int, int] = Field(
        default_factory=dict,
        description="initial drone -> sysid bindings; default drone g flies sysid g + 1",
    )
    tlog: Path | None = Field(default=None, description="MAVProxy-format telemetry log")
    envelope: Path | None = Field(
        default=None,
        description="a measured corridor envelope (ocu envelope): every plan's corridor_m must "
        "cover the cross-track flown up to its wind_limit_mps, or it is refused",
    )
    time_scale: float = Field(
        default=1.0,
        gt=0.0,
        description="mission seconds per wall second: 1 for real drones; the sitl speed-up "
        "when flying the stand-in faster than real time (schedules, phases, gaps scale by it)",
    )
    recharger: str | None = Field(
        default=None,
        description="'sitl:HOST:PORT' recharges landed stand-in drones through the sitl "
        "control channel; unset: people recharge, the OCU relaunches at full battery",
    )

    @field_validator("mavlink")
    @classmethod
    def _known_schemes(cls, conns: list[str]) -> list[str]:
        for spec in conns:
            c, _ = parse_link(spec)
            if not (
                c.split(":", 1)[0] in {"udpin", "udpout", "udp", "tcp", "tcpin", "memory"}
                or c.startswith("/dev/")
            ):
                raise ValueError(
                    f"{c!r} is not a pymavlink connection string "
                    "(udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or a serial device)"
                )
        check_offsets(conns)
        return conns

    @model_validator(mode="after")
    def _recharger_on_one_link(self) -> ServiceSettings:
        if self.recharger and any(offsets(self.mavlink)):
            raise ValueError(
                "recharger 'sitl:...' drives one sitl process by system id, which links with "
                "?id_offset do not share: leave recharger unset with offset links"
            )
        return self

    def host_names(self) -> list[str]:
        """Every host name requests may carry: loopback, the bind address, ``allowed_hosts``."""
        bind = [] if self.host in ("0.0.0.0", "::", "") else [self.host]
        return sorted({"127.0.0.1", "localhost", "::1", *bind, *self.allowed_hosts})

    def token(self) -> str:
        """The API token: configured, read from its file, or made once and kept beside the db."""
        if self.api_token is not None:
            return self.api_token.get_secret_value()
        path = self.api_token_file or self.db_path.with_name(self.db_path.name + ".token")
        if path.exists():
            text = path.read_text(encoding="utf-8").strip()
            if not text:
                raise ConfigError(f"the API token file {path} is empty")
            return text
        if self.api_token_file is not None:
            raise ConfigError(f"the API token file {path} does not exist")
        path.parent.mkdir(parents=True, exist_ok=True)
        token = secrets.token_urlsafe(24)
        fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600)  # never world-readable
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(token + "\n")
        return token

    def signing_key(self) -> bytes | None:
        """The MAVLink 2 signing key of ``signing_key_file`` (see :func:`read_signing_key`)."""
        if self.signing_key_file is None:
            return None
        return read_signing_key(self.signing_key_file)


def load_service(path: Path | None, overrides: dict[str, Any] | None = None) -> ServiceSettings:
    """The ``[service]`` table of a mission file, then ``OCU_*`` variables, then overrides."""
    data: dict[str, Any] = {}
    if path is not None:
        try:
            data = dict(tomllib.loads(path.read_text(encoding="utf-8")).get("service", {}))
        except FileNotFoundError:
            raise ConfigError(f"configuration file {path} does not exist") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"configuration file {path} is not valid TOML: {exc}") from None
        for key in ("db_path", "api_token_file", "signing_key_file", "tlog"):
            if isinstance(data.get(key), str):
                data[key] = str((path.parent / data[key]).resolve())
    # precedence: file < OCU_* environment < explicit overrides (CLI flags)
    data = {k: v for k, v in data.items() if f"OCU_{k.upper()}" not in os.environ}
    data.update({k: v for k, v in (overrides or {}).items() if v is not None})
    try:
        return ServiceSettings(**data)
    except ValidationError as exc:
        raise ConfigError(f"invalid [service] settings: {_first_error(exc)}") from None
