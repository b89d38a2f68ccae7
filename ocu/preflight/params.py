"""Reading and setting an ArduPilot autopilot's parameters over the hub, by name.

ArduPilot answers PARAM_REQUEST_READ from a short queue: 51 requests sent at once to
ArduCopter 4.5.5 SITL got 19 answers. So at most ``WINDOW`` requests are outstanding (half that
queue), and a name not answered within ``TIMEOUT_S`` is asked again, up to ``TRIES`` times; a
name never answered is absent (an unknown name gets no answer at all). Values are ArduPilot's:
the value itself as a float, whatever the parameter's type. ArduCopter takes any value
PARAM_SET gives (it keeps ``FS_EKF_ACTION`` = 99), so a set counts only once a fresh read gives
the value back. The sets of one airframe go out together and are read back together: a check
costs a few round trips, not one per parameter.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Iterable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.errors import CommandError
from ocu.link.hub import LinkHub

AUTOPILOT = mavlink.MAV_COMP_ID_AUTOPILOT1
WINDOW = 10  #: requests outstanding at once
TIMEOUT_S = 1.0  #: wall seconds before a request is sent again
TRIES = 3


def param_name(raw: object) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode(errors="replace")
    return str(raw).split("\x00", 1)[0]


def same(a: float, b: float) -> bool:
    """Equal as the autopilot stores them (float32)."""
    f32 = struct.Struct("<f")
    return math.isclose(f32.unpack(f32.pack(a))[0], f32.unpack(f32.pack(b))[0], abs_tol=1e-6)


def read_params(
    hub: LinkHub, sysid: int, names: Iterable[str], *, compid: int = AUTOPILOT
) -> dict[str, tuple[float, int]]:
    """``name -> (value, MAV_PARAM_TYPE)`` of every name the autopilot answered."""
    todo = list(dict.fromkeys(names))
    got: dict[str, tuple[float, int]] = {}
    tries = dict.fromkeys(todo, 0)
    asked: dict[str, float] = {}  # name -> when its outstanding request went out
    w = hub.waiter(sysid, compid, "PARAM_VALUE")
    try:
        while todo or asked:
            now = time.monotonic()
            for name in [n for n, t in asked.items() if now - t > TIMEOUT_S]:
                del asked[name]
                if tries[name] < TRIES:
                    todo.insert(0, name)  # asked again before the rest
            while todo and len(asked) < WINDOW:
                name = todo.pop(0)
                tries[name] += 1
                asked[name] = now
                hub.send(hub.encode("param_request_read", sysid, compid, name.encode(), -1), sysid)
            if not asked:
                break
            msg = hub.next(w, 0.05)
            name = param_name(msg.param_id) if msg is not None else ""
            if msg is not None and name in tries:
                got[name] = (float(msg.param_value), int(msg.param_type))
                asked.pop(name, None)
                if name in todo:
                    todo.remove(name)
    finally:
        hub.drop(w)
    return got


def write_params(
    hub: LinkHub, sysid: int, wanted: dict[str, tuple[float, int]], *, compid: int = AUTOPILOT
) -> dict[str, float]:
    """PARAM_SET each ``name -> (value, MAV_PARAM_TYPE)`` at once (again for those whose echo
    does not come), then read them all back: returns the values the autopilot holds afterwards
    (raises CommandError for any it never says)."""
    todo = dict(wanted)
    w = hub.waiter(sysid, compid, "PARAM_VALUE")
    try:
        for _ in range(TRIES):
            for name, (value, ptype) in todo.items():
                msg = hub.encode("param_set", sysid, compid, name.encode(), float(value), ptype)
                hub.send(msg, sysid)
            deadline = time.monotonic() + TIMEOUT_S
            while todo and time.monotonic() < deadline:
                echo = hub.next(w, 0.05)
                if echo is not None:
                    todo.pop(param_name(echo.param_id), None)
            if not todo:
                break
    finally:
        hub.drop(w)
    back = read_params(hub, sysid, wanted, compid=compid)
    missing = sorted(set(wanted) - set(back))
    if missing:
        raise CommandError(
            f"airframe {sysid} did not answer a read of {', '.join(missing)} after setting it"
        )
    return {name: value for name, (value, _) in back.items()}
