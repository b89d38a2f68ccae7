"""COMMAND_LONG with its COMMAND_ACK, and PARAM_SET with its PARAM_VALUE echo."""

from __future__ import annotations

import math
import struct

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.errors import CommandError
from ocu.link.hub import LinkHub


def command_long(
    hub: LinkHub,
    sysid: int,
    compid: int,
    command: int,
    params: tuple[float, ...] = (),
    *,
    timeout: float = 1.0,
    retries: int = 3,
) -> int:
    """Send a command and return the MAV_RESULT of its COMMAND_ACK (retries on silence)."""
    p = (list(params) + [0.0] * 7)[:7]
    w = hub.waiter(sysid, compid, "COMMAND_ACK")
    try:
        for confirmation in range(retries + 1):
            hub.send(hub.encode("command_long", sysid, compid, command, confirmation, *p), sysid)
            ack = hub.next(w, timeout, lambda m: m.command == command)
            if ack is not None:
                if ack.result == mavlink.MAV_RESULT_IN_PROGRESS:
                    ack = hub.next(
                        w,
                        timeout * 5,
                        lambda m: (
                            m.command == command and m.result != mavlink.MAV_RESULT_IN_PROGRESS
                        ),
                    )
                    if ack is None:
                        continue
                return int(ack.result)
        raise CommandError(
            f"system {sysid} component {compid} did not acknowledge command "
            f"{command} after {retries + 1} tries"
        )
    finally:
        hub.drop(w)


def result_name(result: int) -> str:
    return str(mavlink.enums["MAV_RESULT"][result].name)


def set_param(
    hub: LinkHub,
    sysid: int,
    compid: int,
    name: str,
    value: float,
    *,
    timeout: float = 1.0,
    retries: int = 3,
) -> None:
    """PARAM_SET, confirmed by the PARAM_VALUE echo carrying the new value."""
    w = hub.waiter(sysid, compid, "PARAM_VALUE")
    try:
        for _ in range(retries + 1):
            hub.send(
                hub.encode(
                    "param_set",
                    sysid,
                    compid,
                    name.encode(),
                    float(value),
                    mavlink.MAV_PARAM_TYPE_REAL32,
                ),
                sysid,
            )
            echo = hub.next(w, timeout, lambda m: _name(m.param_id) == name)
            if echo is not None:
                got = float(echo.param_value)
                if echo.param_type == mavlink.MAV_PARAM_TYPE_INT32:
                    got = float(struct.unpack("<i", struct.pack("<f", echo.param_value))[0])
                if math.isclose(got, float(value), rel_tol=1e-6, abs_tol=1e-6):
                    return
                raise CommandError(
                    f"system {sysid} component {compid} kept {name} = {got}, not {value}"
                )
        raise CommandError(f"system {sysid} component {compid} did not confirm {name}")
    finally:
        hub.drop(w)


def _name(raw: object) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode(errors="replace")
    return str(raw).rstrip("\x00")
