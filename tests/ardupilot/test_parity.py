"""The stand-in (``python -m sitl``) against real ArduCopter 4.5.5 SITL, as a client sees them.

One ArduCopter instance and one stand-in vehicle, side by side at the same speed-up; the same
pymavlink client script (:func:`observe`) runs against each (in parallel, each on its own
thread) and returns what it saw; the tests assert the two observations agree. Where the
stand-in and ArduCopter differ as a client sees them, the stand-in is wrong.

The script, in order: what streams unasked; the EKF start-up (GPS fix, origin and home, "EKF3
IMU0 is using GPS", EKF_STATUS_REPORT flags, the SYS_STATUS pre-arm bit) with arming refused
until then; the mission protocol (read-back, errors, timeouts); mode numbers and COMMAND_ACK
results on the ground; routing to a component never heard of, then heard of; message
intervals per link and the REQUEST_DATA_STREAM groups; a GUIDED flight with each kind of
SET_POSITION_TARGET_GLOBAL_INT; RTL and LAND. Every wait is bounded by simulated time (the
vehicle's own clock) with a generous wall-clock backstop.
"""

from __future__ import annotations

import json
import math
import os
import select
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as M

from ocu import ardupilot

pytestmark = [
    pytest.mark.ardupilot,
    pytest.mark.skipif(
        ardupilot.binary() is None,
        reason="no ArduCopter SITL binary (set ARDUPILOT_SITL to an ArduCopter 4.5 SITL build)",
    ),
]

REPO = Path(__file__).resolve().parents[2]
SPEEDUP = 5.0
LAT0, LON0 = 47.3977, 8.5456
HOME_AMSL = ardupilot.HOME_AMSL_M
SYSID, AUTOPILOT, COMPANION = 1, 1, 191
GCS = (255, 190)
M_PER_DEG = 111_320.0
GUIDED, AUTO, LOITER, RTL, LAND, BRAKE, STABILIZE = 4, 3, 5, 6, 9, 17, 0
POS_ONLY, POSVEL, POSVELACC, VEL_ONLY = 0x0DF8, 0x0DC0, 0x0C00, 0x0DC7
NAV_WAYPOINT, NAV_LAND, NAV_TAKEOFF, NAV_RTL, DO_CHANGE_SPEED = 16, 21, 22, 20, 178
NOISE = {"BAD_DATA", "PARAM_VALUE"}  # ArduCopter's boot chatter and stray bytes
#: messages the stand-in can stream: what streams on a link is compared on these (TIMESYNC,
#: every 10 s, falls in a window or not)
BUILT = {
    "HEARTBEAT", "SYS_STATUS", "GPS_RAW_INT", "GLOBAL_POSITION_INT", "MISSION_CURRENT",
    "BATTERY_STATUS", "EXTENDED_SYS_STATE", "HOME_POSITION", "GPS_GLOBAL_ORIGIN", "ATTITUDE",
    "VFR_HUD", "LOCAL_POSITION_NED", "POSITION_TARGET_GLOBAL_INT", "SYSTEM_TIME", "WIND",
    "EKF_STATUS_REPORT",
}  # fmt: skip


# ------------------------------------------------------------------------------ the client
class Link:
    """One pymavlink MAVLink 2 connection (robust parsing: ArduCopter's TCP starts with text)
    that keeps the vehicle's clock: ``boot_s`` from every message with a boot time."""

    def __init__(self, url: str, sysid: int, compid: int) -> None:
        self.conn = mavutil.mavlink_connection(url, source_system=sysid, source_component=compid)
        mav = M.MAVLink(self.conn, srcSystem=sysid, srcComponent=compid)
        mav.robust_parsing = True
        self.conn.mav = mav
        self.mav = mav
        self.boot_s = 0.0
        self.heartbeats = 0  # from the autopilot: 1 Hz of simulated time
        self.texts: list[tuple[float, str]] = []
        self.seen: list[Any] = []
        self._hb_sent = 0.0

    def close(self) -> None:
        self.conn.close()

    def heartbeat(self) -> None:
        self.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self._hb_sent = time.monotonic()

    def poll(self, timeout: float = 0.05) -> Any:
        """The next message (None after ``timeout`` s); every one is kept in :attr:`seen`,
        stamped with the vehicle's boot time (``_boot``)."""
        if self.mav.srcComponent == GCS[1] and time.monotonic() - self._hb_sent > 1.0:
            self.heartbeat()
        msg = self.conn.recv_match(blocking=True, timeout=timeout)
        while msg is not None and msg.get_type() in NOISE:
            msg = self.conn.recv_match(blocking=False)
        if msg is None:
            return None
        kind = msg.get_type()
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms is not None and msg.get_srcComponent() == AUTOPILOT:
            self.boot_s = max(self.boot_s, boot_ms / 1000.0)
        if kind == "HEARTBEAT" and msg.get_srcComponent() == AUTOPILOT:
            self.heartbeats += 1
        if kind == "STATUSTEXT":
            self.texts.append((self.boot_s, str(msg.text)))
        msg._boot = self.boot_s
        self.seen.append(msg)
        return msg

    def drain(self) -> None:
        """Take everything already received (so :attr:`boot_s` is now)."""
        while self.poll(0.01) is not None:
            pass

    def kinds(self) -> set[str]:
        return {m.get_type() for m in self.seen}

    def wait(
        self, cond: Callable[[Any], bool] | None = None, *, sim_s: float, heartbeats: bool = False
    ) -> Any:
        """The first message matching ``cond`` within ``sim_s`` simulated seconds (counted in
        autopilot HEARTBEATs when ``heartbeats``, else on the vehicle's boot clock); with no
        ``cond``, waits the whole time and returns None."""
        start = self.heartbeats if heartbeats else self.boot_s
        deadline = time.monotonic() + sim_s / SPEEDUP * 6 + 15  # backstop for a busy machine
        while time.monotonic() < deadline:
            now = self.heartbeats if heartbeats else self.boot_s
            if now - start >= sim_s:
                return None
            msg = self.poll()
            if msg is not None and cond is not None and cond(msg):
                return msg
        raise AssertionError(f"the vehicle's clock stalled waiting {sim_s} s")

    def recv(self, kind: str | set[str], sim_s: float = 3.0, **fields: Any) -> Any:
        kinds = {kind} if isinstance(kind, str) else kind

        def match(m: Any) -> bool:
            return m.get_type() in kinds and all(getattr(m, k) == v for k, v in fields.items())

        return self.wait(match, sim_s=sim_s)

    def command(self, cmd: int, *params: float, comp: int = AUTOPILOT, sim_s: float = 3.0) -> Any:
        """COMMAND_LONG to (sysid, comp); its COMMAND_ACK (or None)."""
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        self.drain()  # no answer can be waiting yet; the clock must be current
        self.mav.command_long_send(SYSID, comp, cmd, 0, *p)
        return self.recv("COMMAND_ACK", sim_s, command=cmd)

    def result(self, cmd: int, *params: float, comp: int = AUTOPILOT) -> int | None:
        ack = self.command(cmd, *params, comp=comp)
        return None if ack is None else int(ack.result)

    def interval(self, msgid: int, us: float) -> int | None:
        return self.result(M.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, us)

    def heartbeat_of_autopilot(self, sim_s: float = 3.0) -> Any:
        return self.wait(
            lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == AUTOPILOT,
            sim_s=sim_s,
        )

    def mode_after(self, result: int | None) -> tuple[int | None, int]:
        hb = self.heartbeat_of_autopilot()
        return result, int(hb.custom_mode)

    def texts_since(self, t: float) -> list[str]:
        return [text for s, text in self.texts if s >= t]

    def param(self, name: str, sim_s: float = 3.0) -> float | None:
        """A parameter's value (PARAM_VALUE is boot chatter to :meth:`poll`: read here)."""
        self.mav.param_request_read_send(SYSID, AUTOPILOT, name.encode(), -1)
        deadline = time.monotonic() + sim_s / SPEEDUP * 6 + 15
        while time.monotonic() < deadline:
            m = self.conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
            if m is not None and m.param_id == name:
                return float(m.param_value)
        return None


def _hb(m: Any) -> tuple[int, int, int, int, int]:
    return (m.type, m.autopilot, m.base_mode, m.custom_mode, m.system_status)


def _item(
    seq: int, cmd: int, lat: float = 0.0, lon: float = 0.0, alt: float = 0.0, *, frame: int = 6,
    p: tuple[float, float, float, float] = (0, 0, 0, 0), current: int = 0, auto: int = 1,
    mission_type: int = 0,
) -> Any:  # fmt: skip
    return M.MAVLink_mission_item_int_message(
        SYSID, AUTOPILOT, seq, frame, cmd, current, auto, *p, round(lat * 1e7),
        round(lon * 1e7), alt, mission_type,
    )  # fmt: skip


def _ne(lat: float, lon: float) -> tuple[float, float]:
    """Metres north and east of the pad."""
    return (lat - LAT0) * M_PER_DEG, (lon - LON0) * M_PER_DEG * math.cos(math.radians(LAT0))


def _latlon(north: float, east: float) -> tuple[int, int]:
    lat = LAT0 + north / M_PER_DEG
    lon = LON0 + east / (M_PER_DEG * math.cos(math.radians(LAT0)))
    return round(lat * 1e7), round(lon * 1e7)


@dataclass
class Observation:
    """What one run of the client script saw (fields are filled phase by phase)."""

    unasked: set[str] = field(default_factory=set)
    startup: dict[str, Any] = field(default_factory=dict)
    mission: dict[str, Any] = field(default_factory=dict)
    ground: dict[str, Any] = field(default_factory=dict)
    routing: dict[str, Any] = field(default_factory=dict)
    streams: dict[str, Any] = field(default_factory=dict)
    flight: dict[str, Any] = field(default_factory=dict)


# ---------------------------------------------------------------------------- the script
def observe(gcs_url: str, companion_url: str) -> Observation:
    """Run the whole client script against the autopilot at ``gcs_url`` (a second link of the
    same vehicle at ``companion_url``, used from the routing phase on)."""
    obs = Observation()
    gcs = Link(gcs_url, *GCS)
    companion: Link | None = None
    try:
        gcs.heartbeat()
        _unasked(gcs, obs)
        _startup(gcs, obs)
        _mission(gcs, obs)
        _ground(gcs, obs)
        companion = Link(companion_url, SYSID, COMPANION)
        _routing(gcs, companion, obs)
        _streams(gcs, companion, obs)
        _flight(gcs, obs)
    finally:
        gcs.close()
        if companion is not None:
            companion.close()
    return obs


def _unasked(gcs: Link, obs: Observation) -> None:
    """What arrives in the first simulated seconds without asking for anything."""
    assert gcs.wait(lambda m: m.get_type() == "HEARTBEAT", sim_s=30, heartbeats=True)
    gcs.wait(sim_s=6, heartbeats=True)
    obs.unasked = {m.get_type() for m in gcs.seen}


def _startup(gcs: Link, obs: Observation) -> None:
    """GUIDED before the fix; arm every 3 s until accepted; the EKF's flags and the pre-arm
    bit on the way. The vehicle's clock comes from SYSTEM_TIME from here on."""
    s = obs.startup
    s["guided"] = gcs.result(M.MAV_CMD_DO_SET_MODE, 1, GUIDED)
    for msgid in (M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
                  M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_GPS_RAW_INT):  # fmt: skip
        assert gcs.interval(msgid, 1_000_000) == M.MAV_RESULT_ACCEPTED
    assert gcs.recv("SYSTEM_TIME", 5) is not None
    arms: list[tuple[float, int]] = []
    first = len(gcs.seen)
    next_arm = 0.0
    deadline = gcs.boot_s + 90
    armed_at = math.inf
    while gcs.boot_s < min(deadline, armed_at + 3.0):  # and 3 s more after arming
        if gcs.boot_s >= next_arm and armed_at == math.inf:
            t = gcs.boot_s
            ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            arms.append((t, -1 if ack is None else int(ack.result)))
            next_arm = t + 3.0
            if arms[-1][1] == M.MAV_RESULT_ACCEPTED:
                armed_at = t
        gcs.poll()
    assert gcs.result(M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_ACCEPTED
    seen = gcs.seen[first:]

    def first_of(kind: str, cond: Callable[[Any], bool] = lambda m: True) -> Any:
        return next((m for m in seen if m.get_type() == kind and cond(m)), None)

    fix = first_of("GPS_RAW_INT", lambda m: m.fix_type >= 3)
    home = first_of("HOME_POSITION")
    origin = first_of("GPS_GLOBAL_ORIGIN")
    ready = first_of("STATUSTEXT", lambda m: "is using GPS" in m.text)
    # each attempt with the "Arm:" texts that followed it (ArduPilot sends them after the ack)
    ends = [t for t, _ in arms[1:]] + [math.inf]
    s["arms"] = [
        (t, result, sorted({x for b, x in gcs.texts if t <= b < end and x.startswith("Arm:")}))
        for (t, result), end in zip(arms, ends, strict=True)
    ]
    s["flags"] = [(m._boot, int(m.flags)) for m in seen if m.get_type() == "EKF_STATUS_REPORT"]
    s["health"] = [
        (m._boot, int(m.onboard_control_sensors_health))
        for m in seen
        if m.get_type() == "SYS_STATUS"
    ]
    s["fix"] = None if fix is None else fix.time_usec / 1e6
    s["home"] = None if home is None else home.time_usec / 1e6
    s["origin"] = None if origin is None else origin.time_usec / 1e6
    s["ready"] = None if ready is None else ready._boot
    s["gps"] = None if fix is None else (fix.fix_type, fix.satellites_visible, fix.eph, fix.epv)
    s["texts"] = [text for _, text in gcs.texts]


def _upload(gcs: Link, items: list[Any], mission_type: int = 0) -> tuple[Any, list[str]]:
    """Upload ``items``; the final MISSION_ACK and the request message types seen."""
    gcs.mav.mission_count_send(SYSID, AUTOPILOT, len(items), mission_type)
    kinds = []
    while True:
        msg = gcs.recv({"MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"}, 3)
        if msg is None or msg.get_type() == "MISSION_ACK":
            return msg, kinds
        kinds.append(msg.get_type())
        gcs.mav.send(items[msg.seq])


def _download(gcs: Link) -> tuple[int, list[Any]]:
    gcs.mav.mission_request_list_send(SYSID, AUTOPILOT, 0)
    count = gcs.recv("MISSION_COUNT", 3)
    assert count is not None
    items = []
    for seq in range(max(count.count, 1)):  # item 0 (home) even when the count is 0
        gcs.mav.mission_request_int_send(SYSID, AUTOPILOT, seq, 0)
        items.append(gcs.recv({"MISSION_ITEM_INT", "MISSION_ACK"}, 3))
    gcs.mav.mission_ack_send(SYSID, AUTOPILOT, M.MAV_MISSION_ACCEPTED, 0)
    return int(count.count), items


def _row(m: Any) -> tuple[Any, ...]:
    return (m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1, m.param2,
            m.param3, m.param4, m.x, m.y, round(m.z, 3))  # fmt: skip


def _ack_after(gcs: Link, send: Callable[[], None]) -> Any:
    send()
    msg = gcs.recv({"MISSION_ACK", "MISSION_REQUEST", "MISSION_REQUEST_INT"}, 2)
    if msg is None:
        return None
    return ("ACK", int(msg.type)) if msg.get_type() == "MISSION_ACK" else ("REQ", int(msg.seq))


def _mission(gcs: Link, obs: Observation) -> None:
    ms = obs.mission
    gcs.mav.command_long_send(SYSID, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 242, 0, 0, 0, 0, 0, 0)
    home = gcs.recv("HOME_POSITION", 3)
    ms["home"] = (home.latitude, home.longitude)
    count, items = _download(gcs)
    ms["fresh_count"] = count
    ms["fresh_item0"] = (items[0].frame, items[0].command, items[0].x, items[0].y)
    north = [_latlon(20.0 + 5 * k, 0.0) for k in range(6)]
    plan = [
        _item(0, NAV_WAYPOINT, 1.0, 2.0, 123.0, frame=0, p=(1, 2, 3, 4)),
        _item(1, NAV_TAKEOFF, alt=10.0, p=(1, 2, 3, 4)),
        _item(2, NAV_WAYPOINT, alt=12.0, p=(2.5, 3, 4, 5), current=1, auto=0),
        _item(3, DO_CHANGE_SPEED, frame=2, p=(1, 5, -1, 0)),
        _item(4, NAV_WAYPOINT, alt=15.0, frame=3, p=(0, 0, 0, math.nan)),
        _item(5, NAV_WAYPOINT, alt=HOME_AMSL + 15.0, frame=5),
        _item(6, NAV_WAYPOINT, alt=15.0, frame=11),
        _item(7, 17, alt=20.0, p=(1, 2, -3, 4)),  # LOITER_UNLIM
        _item(8, 19, alt=20.0, p=(5, 2, 3, 4)),  # LOITER_TIME
        _item(9, NAV_LAND, p=(0, 0, 0, 0)),
        _item(10, NAV_RTL, frame=2),
    ]
    for k, it in enumerate(plan[2:9]):
        it.x, it.y = north[k % len(north)]
    ack, kinds = _upload(gcs, plan)
    ms["upload"] = None if ack is None else int(ack.type)
    ms["request_kinds"] = sorted(set(kinds))
    count, items = _download(gcs)
    ms["count"] = count
    ms["item0_is_home"] = (items[0].x, items[0].y) == ms["home"] and items[0].frame == 0
    ms["rows"] = [_row(m) for m in items[1:]]
    # MISSION_COUNT 0 and MISSION_CLEAR_ALL: both leave nothing, not even item 0
    ms["count0"] = _ack_after(gcs, lambda: gcs.mav.mission_count_send(SYSID, 1, 0, 0))
    ms["after_count0"] = _download(gcs)[0]
    _upload(gcs, plan[:3])
    gcs.mav.mission_clear_all_send(SYSID, AUTOPILOT, 0)
    ms["clear"] = int(gcs.recv("MISSION_ACK", 3).type)
    ms["after_clear"] = _download(gcs)[0]
    ms["errors"] = _mission_errors(gcs, plan)


def _mission_errors(gcs: Link, plan: list[Any]) -> dict[str, Any]:
    e: dict[str, Any] = {}
    mav = gcs.mav
    good0 = _item(0, NAV_WAYPOINT, LAT0, LON0, 0, frame=0)
    good1 = _item(1, NAV_WAYPOINT, LAT0 + 2e-4, LON0, 12.0)
    cases = {
        "bad_lat": _item(1, NAV_WAYPOINT, 95.0, LON0, 5.0),
        "nan_alt": _item(1, NAV_WAYPOINT, LAT0, LON0, math.nan),
        "nan_p1": _item(1, NAV_WAYPOINT, LAT0, LON0, 5.0, p=(math.nan, 0, 0, 0)),
        "unsupported": _item(1, 31000, LAT0, LON0, 5.0),
        "frame_1": _item(1, NAV_WAYPOINT, LAT0, LON0, 5.0, frame=1),
        "command_0": _item(1, 0, LAT0, LON0, 5.0),
    }
    for name, bad in cases.items():
        assert _ack_after(gcs, lambda: mav.mission_count_send(SYSID, 1, 3, 0)) == ("REQ", 0)
        assert _ack_after(gcs, lambda: mav.send(good0)) == ("REQ", 1)
        e[name] = _ack_after(gcs, lambda bad=bad: mav.send(bad))
    # out of sequence and a duplicate: refused, the upload goes on
    _ack_after(gcs, lambda: mav.mission_count_send(SYSID, 1, 2, 0))
    e["out_of_sequence"] = _ack_after(gcs, lambda: mav.send(good1))
    e["first"] = _ack_after(gcs, lambda: mav.send(good0))
    e["duplicate"] = _ack_after(gcs, lambda: mav.send(good0))
    mav.mission_request_list_send(SYSID, AUTOPILOT, 0)
    e["list_while_receiving"] = int(gcs.recv("MISSION_ACK", 2).type)
    alien = M.MAVLink(gcs.conn, srcSystem=254, srcComponent=190)  # another source
    alien.mission_count_send(SYSID, AUTOPILOT, 2, 0)
    e["other_source"] = _ack_after(gcs, lambda: None)
    e["last"] = _ack_after(gcs, lambda: mav.send(good1))
    # past the end, no upload going on, too many
    e["request_past_end"] = _ack_after(gcs, lambda: mav.mission_request_int_send(SYSID, 1, 57, 0))
    e["item_without_upload"] = _ack_after(gcs, lambda: mav.send(good1))
    e["too_many"] = _ack_after(gcs, lambda: mav.mission_count_send(SYSID, 1, 9999, 0))
    for start, end in ((2, 1), (1, -1), (4, 6)):
        e[f"partial_{start}_{end}"] = _ack_after(
            gcs, lambda s=start, t=end: mav.mission_write_partial_list_send(SYSID, 1, s, t, 0)
        )
    # an abandoned upload: truncated at MISSION_COUNT, the items sent so far stored
    ack, _ = _upload(gcs, plan[:5])
    assert ack is not None and ack.type == 0
    _ack_after(gcs, lambda: mav.mission_count_send(SYSID, 1, 4, 0))
    _ack_after(gcs, lambda: mav.send(good0))
    changed = _item(1, NAV_TAKEOFF, alt=33.0)
    _ack_after(gcs, lambda: mav.send(changed))
    timeout = gcs.recv("MISSION_ACK", 15)
    e["timeout"] = None if timeout is None else int(timeout.type)
    count, items = _download(gcs)
    e["after_timeout"] = (count, [(m.command, round(m.z, 2)) for m in items[1:]])
    gcs.mav.mission_clear_all_send(SYSID, AUTOPILOT, 0)
    assert gcs.recv("MISSION_ACK", 3).type == 0
    return e


def _ground(gcs: Link, obs: Observation) -> None:
    g = obs.ground
    texts_from = gcs.boot_s
    g["unknown_mode"] = gcs.result(M.MAV_CMD_DO_SET_MODE, 1, 99)
    gcs.mav.set_mode_send(SYSID, 0, GUIDED)
    g["set_mode_no_custom"] = int(gcs.recv("COMMAND_ACK", 3, command=11).result)
    gcs.mav.set_mode_send(SYSID, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 99)
    g["set_mode_unknown"] = int(gcs.recv("COMMAND_ACK", 3, command=11).result)
    g["do_set_mode_no_custom"] = gcs.result(M.MAV_CMD_DO_SET_MODE, 0, GUIDED)
    g["user_1"] = gcs.result(31000)
    g["unknown_command"] = gcs.result(42)
    g["takeoff_disarmed"] = gcs.result(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10)
    g["set_servo"] = gcs.result(M.MAV_CMD_DO_SET_SERVO, 5, 1500)
    g["disarm_disarmed"] = gcs.result(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    g["request_unknown"] = gcs.result(M.MAV_CMD_REQUEST_MESSAGE, 9999)
    g["interval_unknown"] = gcs.interval(9999, 100_000)
    g["get_interval_unknown"] = gcs.result(M.MAV_CMD_GET_MESSAGE_INTERVAL, 9999)
    gcs.mav.command_long_send(SYSID, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, 0, 33, 0, 0, 0, 0, 0, 0)
    mi = gcs.recv("MESSAGE_INTERVAL", 3)
    g["interval_off"] = None if mi is None else int(mi.interval_us)
    gcs.mav.command_long_send(SYSID, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, 0, 0, 0, 0, 0, 0, 0, 0)
    mi = gcs.recv("MESSAGE_INTERVAL", 3)
    g["interval_heartbeat"] = None if mi is None else int(mi.interval_us)
    modes = {}
    for mode in (AUTO, RTL, LAND, BRAKE, LOITER, STABILIZE, GUIDED):
        result = gcs.result(M.MAV_CMD_DO_SET_MODE, 1, mode)
        hb = gcs.wait(
            lambda m, mode=mode: m.get_type() == "HEARTBEAT" and m.custom_mode == mode, sim_s=3
        )
        arm = None
        if mode in (AUTO, RTL, LAND, BRAKE):
            arm = gcs.result(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        modes[mode] = (result, None if hb is None else _hb(hb), arm)
    g["modes"] = modes
    g["mission_start"] = gcs.mode_after(gcs.result(M.MAV_CMD_MISSION_START))
    g["land_command"] = gcs.mode_after(gcs.result(M.MAV_CMD_NAV_LAND))
    g["rtl_command"] = gcs.mode_after(gcs.result(M.MAV_CMD_NAV_RETURN_TO_LAUNCH))
    g["guided"] = gcs.mode_after(gcs.result(M.MAV_CMD_DO_SET_MODE, 1, GUIDED))
    said = ("Arm:", "No such mode", "No ap_message", "Mode change")
    g["texts"] = sorted({t for t in gcs.texts_since(texts_from) if t.startswith(said)})


def _routing(gcs: Link, companion: Link, obs: Observation) -> None:
    """Messages for compid 191 before it has spoken (the autopilot handles them) and after
    (forwarded to its link, not handled)."""
    r = obs.routing
    r["mode_to_191"] = gcs.mode_after(gcs.result(M.MAV_CMD_DO_SET_MODE, 1, LOITER, comp=191))
    r["land_to_191"] = gcs.mode_after(gcs.result(M.MAV_CMD_NAV_LAND, comp=191))
    acks = [m for m in gcs.seen if m.get_type() == "COMMAND_ACK"][-1:]
    r["ack_source"] = [(m.get_srcSystem(), m.get_srcComponent()) for m in acks]
    mission = [_item(0, NAV_WAYPOINT, LAT0, LON0, 0, frame=0), _item(1, NAV_TAKEOFF, alt=10)]
    for it in mission:
        it.target_component = COMPANION
    gcs.mav.mission_count_send(SYSID, COMPANION, 2, 0)
    msg = gcs.recv({"MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"}, 3)
    r["mission_to_191"] = None if msg is None else (msg.get_type(), msg.get_srcComponent())
    while msg is not None and msg.get_type() != "MISSION_ACK":
        gcs.mav.send(mission[msg.seq])
        msg = gcs.recv({"MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"}, 3)
    r["mission_to_191_ack"] = None if msg is None else int(msg.type)
    gcs.mav.mission_request_list_send(SYSID, COMPANION, 0)
    count = gcs.recv("MISSION_COUNT", 3)
    r["count_from_191"] = None if count is None else int(count.count)
    r["start_to_191"] = gcs.mode_after(gcs.result(M.MAV_CMD_MISSION_START, comp=191))
    r["guided_to_191"] = gcs.mode_after(gcs.result(M.MAV_CMD_DO_SET_MODE, 1, GUIDED, comp=191))
    # the companion speaks: from now on, 191's traffic goes to its link
    companion.mav.heartbeat_send(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 4)
    hb = gcs.wait(
        lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == COMPANION, sim_s=5
    )
    r["companion_heartbeat_forwarded"] = hb is not None
    companion.seen.clear()
    gcs.mav.command_long_send(SYSID, COMPANION, M.MAV_CMD_DO_SET_MODE, 0, 1, LOITER, 0, 0, 0, 0, 0)
    fwd = companion.recv("COMMAND_LONG", 3)
    r["forwarded"] = None if fwd is None else (fwd.get_srcSystem(), fwd.get_srcComponent())
    r["forwarded_acked"] = gcs.recv("COMMAND_ACK", 2, command=M.MAV_CMD_DO_SET_MODE) is not None
    r["mode_after_forward"] = int(gcs.heartbeat_of_autopilot().custom_mode)
    gcs.mav.mission_count_send(SYSID, COMPANION, 2, 0)
    fwd = companion.recv("MISSION_COUNT", 3)
    r["mission_forwarded"] = fwd is not None
    r["mission_answered"] = gcs.recv({"MISSION_REQUEST", "MISSION_REQUEST_INT"}, 2) is not None
    ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, 148, comp=0)
    r["broadcast_comp_acked"] = ack is not None
    fwd = companion.recv("COMMAND_LONG", 3, target_component=0)
    r["broadcast_comp_forwarded"] = fwd is not None
    ack = companion.command(M.MAV_CMD_REQUEST_MESSAGE, 148, comp=COMPANION)
    r["to_itself"] = None if ack is None else int(ack.result)
    ack = companion.command(M.MAV_CMD_REQUEST_MESSAGE, 148)
    r["companion_to_autopilot"] = None if ack is None else int(ack.result)


def _streams(gcs: Link, companion: Link, obs: Observation) -> None:
    """Intervals per link; the REQUEST_DATA_STREAM groups (asked on the companion's link)."""
    st = obs.streams

    def both_for(sim_s: float) -> None:
        gcs.seen.clear()
        companion.drain()
        companion.seen.clear()
        gcs.wait(sim_s=sim_s)
        companion.drain()

    both_for(3)
    st["gcs_has"] = sorted(gcs.kinds() & BUILT)
    st["companion_has"] = sorted(companion.kinds() & BUILT)
    assert companion.interval(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 200_000) == 0
    both_for(2)
    st["gpi_on_companion"] = "GLOBAL_POSITION_INT" in companion.kinds()  # asked there
    st["gpi_on_gcs"] = "GLOBAL_POSITION_INT" in gcs.kinds()  # not asked there
    assert companion.interval(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, -1) == 0
    groups = {}
    for stream in (2, 6, 10, 11, 12):
        companion.mav.request_data_stream_send(SYSID, AUTOPILOT, stream, 4, 1)
        both_for(2.5)
        companion.mav.request_data_stream_send(SYSID, AUTOPILOT, stream, 0, 0)
        groups[stream] = sorted(companion.kinds() & BUILT)
        both_for(1.5)
    st["groups"] = groups
    both_for(2)
    st["after_stop"] = sorted(companion.kinds() & BUILT - {"HEARTBEAT"})


def _pos(gcs: Link) -> Any:
    return gcs.recv("GLOBAL_POSITION_INT", 3)


def _target(gcs: Link, mask: int, frame: int, north: float, east: float, alt: float,
            vel: tuple[float, float, float] = (0, 0, 0)) -> None:  # fmt: skip
    lat, lon = _latlon(north, east)
    gcs.mav.set_position_target_global_int_send(
        0, SYSID, AUTOPILOT, frame, mask, lat, lon, alt, *vel, 0, 0, 0, 0, 0
    )


def _track(gcs: Link, sim_s: float) -> tuple[list[Any], list[Any]]:
    """GLOBAL_POSITION_INT and POSITION_TARGET_GLOBAL_INT over ``sim_s`` simulated seconds."""
    gcs.seen.clear()
    gcs.wait(sim_s=sim_s)
    pos = [m for m in gcs.seen if m.get_type() == "GLOBAL_POSITION_INT"]
    tgt = [m for m in gcs.seen if m.get_type() == "POSITION_TARGET_GLOBAL_INT"]
    return pos, tgt


def _where(p: Any) -> tuple[float, float, float]:
    n, e = _ne(p.lat / 1e7, p.lon / 1e7)
    return n, e, p.relative_alt / 1000.0


def _flight(gcs: Link, obs: Observation) -> None:
    f = obs.flight
    assert gcs.interval(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 200_000) == 0
    assert gcs.interval(M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT, 500_000) == 0
    assert gcs.interval(M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1_000_000) == 0
    assert gcs.interval(M.MAVLINK_MSG_ID_BATTERY_STATUS, 500_000) == 0
    f["arm"] = gcs.result(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    hb = gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.base_mode & 128, sim_s=3)
    f["armed_on_ground"] = None if hb is None else _hb(hb)
    f["arm_again"] = gcs.result(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    climb = len(gcs.seen)
    f["takeoff"] = gcs.result(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10)
    top = gcs.wait(
        lambda m: m.get_type() == "GLOBAL_POSITION_INT" and m.relative_alt > 9_600, sim_s=40
    )
    assert top is not None, "never reached the takeoff altitude"
    f["flying"] = _hb(gcs.heartbeat_of_autopilot())
    ext = gcs.wait(lambda m: m.get_type() == "EXTENDED_SYS_STATE" and m.landed_state == 2, sim_s=10)
    f["extended_sys_state"] = None if ext is None else (ext.vtol_state, ext.landed_state)
    f["landed_states"] = sorted(
        {m.landed_state for m in gcs.seen[climb:] if m.get_type() == "EXTENDED_SYS_STATE"}
    )  # on the ground, taking off, in the air
    f["takeoff_flying"] = gcs.result(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 20)
    f["disarm_flying"] = gcs.result(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    _, tgt = _track(gcs, 2)
    f["target_after_takeoff"] = len(tgt)
    # position only, frame 6: no ack; POSITION_TARGET_GLOBAL_INT reports it; flown there
    _target(gcs, POS_ONLY, 6, 15.0, 0.0, 12.0)
    pos, tgt = _track(gcs, 14)
    f["acks_for_targets"] = [m.command for m in gcs.seen if m.get_type() == "COMMAND_ACK"]
    home_amsl = (pos[-1].alt - pos[-1].relative_alt) / 1000.0
    f["pos_target"] = [
        (m.coordinate_frame, m.type_mask, m.lat_int, m.lon_int, round(m.alt - home_amsl, 1))
        for m in tgt[-1:]
    ]
    f["pos_target_commanded"] = _latlon(15.0, 0.0)
    f["pos_arrived"] = _where(pos[-1])
    # position + velocity (one message): the target runs on at 2 m/s for GUID_TIMEOUT
    here = _where(pos[-1])
    _target(gcs, POSVEL, 6, here[0], here[1], 12.0, (2.0, 0.0, 0.0))
    pos, tgt = _track(gcs, 12)
    f["posvel_moved"] = _where(pos[-1])[0] - here[0]
    f["posvel_targets"] = len(tgt)
    f["posvel_final_speed"] = math.hypot(pos[-1].vx, pos[-1].vy) / 100.0
    # position + velocity + acceleration, velocity 0: flown to the position
    here = _where(pos[-1])
    _target(gcs, POSVELACC, 6, here[0], here[1] + 10.0, 12.0)
    pos, tgt = _track(gcs, 12)
    f["posvelacc_moved"] = _where(pos[-1])[1] - here[1]
    f["posvelacc_targets"] = len(tgt)
    # velocity only: 3 s at 2 m/s west, then a stop
    here = _where(pos[-1])
    _target(gcs, VEL_ONLY, 6, 0, 0, 0, (0.0, -2.0, 0.0))
    pos, tgt = _track(gcs, 10)
    f["vel_moved"] = _where(pos[-1])[1] - here[1]
    f["vel_final_speed"] = math.hypot(pos[-1].vx, pos[-1].vy) / 100.0
    # frame 11 (above terrain), position + velocity: refused
    here = _where(pos[-1])
    _target(gcs, POSVEL, 11, here[0], here[1], 12.0, (2.0, 0.0, 0.0))
    pos, tgt = _track(gcs, 4)
    end = _where(pos[-1])
    f["terrain_posvel_moved"] = math.hypot(end[0] - here[0], end[1] - here[1])
    # frame 11, position only: no terrain data in SITL, the vehicle sinks where it is
    _target(gcs, POS_ONLY, 11, here[0] + 20.0, here[1], 12.0)
    pos, tgt = _track(gcs, 3)
    end = _where(pos[-1])
    f["terrain_pos_horizontal"] = math.hypot(end[0] - here[0], end[1] - here[1])
    f["terrain_pos_sank"] = here[2] - end[2]
    f["terrain_pos_targets"] = len(tgt)
    _target(gcs, POS_ONLY, 6, here[0], here[1], 12.0)  # back up before it lands
    gcs.wait(lambda m: m.get_type() == "GLOBAL_POSITION_INT" and m.relative_alt > 11_500,
             sim_s=30)  # fmt: skip
    f["rtl"] = gcs.result(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    hb = gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == RTL, sim_s=3)
    f["rtl_heartbeat"] = None if hb is None else _hb(hb)
    f["land"] = gcs.result(M.MAV_CMD_DO_SET_MODE, 1, LAND)
    hb = gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == LAND, sim_s=3)
    f["land_heartbeat"] = None if hb is None else _hb(hb)
    hb = gcs.wait(
        lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == AUTOPILOT
        and not m.base_mode & 128, sim_s=60,
    )  # fmt: skip
    f["landed_heartbeat"] = None if hb is None else _hb(hb)
    f["landed_texts"] = [t for t in gcs.texts_since(0) if "Disarming" in t][-1:]
    # the battery as the monitor reports it through the flight: per cent and mAh drawn
    f["battery"] = [(int(m.battery_remaining), int(m.current_consumed))
                    for m in gcs.seen[climb:] if m.get_type() == "BATTERY_STATUS"]  # fmt: skip
    f["batt_capacity"] = gcs.param("BATT_CAPACITY")


# --------------------------------------------------------------------------- the fixtures
def _start_standin(workdir: Path) -> tuple[subprocess.Popen[bytes], dict[str, Any]]:
    log = (workdir / "sitl.log").open("wb")
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl", "--vehicles", "1", "--home",
         f"{LAT0},{LON0},{HOME_AMSL}", "--base-port", "0", "--speedup", f"{SPEEDUP:g}",
         "--control-port", "0"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=log,
    )  # fmt: skip
    log.close()
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], 30)
    assert ready, "the stand-in did not start"
    return proc, json.loads(proc.stdout.readline())


def _reboot_standin(control_port: int) -> None:
    """Boot the stand-in's vehicle now (kill, revive): ArduCopter SITL starts simulating when
    its first client connects, the stand-in when its process starts."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(5)
        for cmd in ("kill", "revive"):
            sock.sendto(
                json.dumps({"cmd": cmd, "sysid": SYSID}).encode(), ("127.0.0.1", control_port)
            )
            assert json.loads(sock.recv(65536))["ok"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Observation]]:
    """The client script against ArduCopter ("ardupilot") and the stand-in ("sitl"), in
    parallel (a thread each)."""
    work = tmp_path_factory.mktemp("parity")
    idx = ardupilot.free_instances(1, start=20)
    inst = ardupilot.start_instances([(LAT0, LON0)], work, speedup=SPEEDUP, first_instance=idx)
    proc, rec = _start_standin(work)
    try:
        ap = inst[0]
        sitl_urls = (f"udpout:127.0.0.1:{rec['gcs_port']}",
                     f"udpout:127.0.0.1:{rec['companion_port']}")  # fmt: skip
        with ThreadPoolExecutor(2) as pool:
            futures = {
                "ardupilot": pool.submit(_observe_when_up, ap.url(0), ap.url(1)),
                "sitl": pool.submit(
                    _observe_when_up, *sitl_urls, lambda: _reboot_standin(rec["control_port"])
                ),
            }
            yield {name: fut.result(timeout=300) for name, fut in futures.items()}
    finally:
        ardupilot.stop_instances(inst)
        proc.terminate()
        proc.wait(10)


def _observe_when_up(
    gcs_url: str, companion_url: str, boot: Callable[[], None] | None = None
) -> Observation:
    threading.current_thread().name = gcs_url
    if boot is not None:
        boot()
    deadline = time.monotonic() + 30  # ArduCopter's TCP ports open a moment after its start
    while True:
        try:
            return observe(gcs_url, companion_url)
        except ConnectionRefusedError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


# ------------------------------------------------------------------------------ the tests
ALLOWED_UNASKED = {"HEARTBEAT", "STATUSTEXT", "TIMESYNC"}
PREARM = M.MAV_SYS_STATUS_PREARM_CHECK
EKF_STARTING, EKF_USING_GPS = 167, 831  # ArduCopter's EKF_STATUS_REPORT flags


def _both(runs: dict[str, Observation]) -> tuple[Observation, Observation]:
    return runs["ardupilot"], runs["sitl"]


def test_only_heartbeats_stream_until_asked(runs: dict[str, Observation]) -> None:
    for name, obs in runs.items():
        assert "HEARTBEAT" in obs.unasked, name
        assert obs.unasked <= ALLOWED_UNASKED, (name, obs.unasked - ALLOWED_UNASKED)


def test_ekf_start_up_gps_fix_home_then_gps_use(runs: dict[str, Observation]) -> None:
    ap, sitl = (obs.startup for obs in _both(runs))
    for name, s in (("ardupilot", ap), ("sitl", sitl)):
        assert s["guided"] == M.MAV_RESULT_ACCEPTED, name  # GUIDED before the fix: fine
        assert s["fix"] is not None and s["home"] is not None and s["ready"] is not None, name
        assert s["fix"] <= s["home"] < s["ready"], name
        assert s["origin"] == pytest.approx(s["home"]), name
        texts = s["texts"]
        for text in ("EKF3 IMU0 origin set", "EKF3 IMU0 is using GPS",
                     "PreArm: Need Position Estimate"):  # fmt: skip
            assert text in texts, (name, text)
    for stage in ("fix", "home", "ready"):
        assert sitl[stage] == pytest.approx(ap[stage], abs=3.0), stage
    assert sitl["gps"] == ap["gps"]  # fix type, satellites, eph, epv


def test_ekf_flags_and_prearm_bit_turn_with_gps_use(runs: dict[str, Observation]) -> None:
    ap, sitl = (obs.startup for obs in _both(runs))
    for name, s in (("ardupilot", ap), ("sitl", sitl)):
        ready = s["ready"]
        before = [f for t, f in s["flags"] if t < ready - 1.1]
        after = [f for t, f in s["flags"] if t > ready + 1.1]
        assert before and after, name
        assert set(before) == {EKF_STARTING} and set(after) == {EKF_USING_GPS}, name
        assert all(not f & M.EKF_POS_HORIZ_ABS and f & M.EKF_CONST_POS_MODE for f in before)
        health_before = [h for t, h in s["health"] if t < ready - 1.1]
        health_after = [h for t, h in s["health"] if t > ready + 1.1]
        assert not any(h & PREARM for h in health_before), name
        assert health_after and all(h & PREARM for h in health_after), name

    def stages(s: dict[str, Any]) -> tuple[set[int], set[int]]:  # home known; GPS used
        home, ready = s["home"] + 3.0, s["ready"]
        return (
            {h for t, h in s["health"] if home < t < ready - 1.1},
            {h for t, h in s["health"] if t > ready + 1.1},
        )

    assert stages(sitl) == stages(ap)  # the same sensor bits


def test_arming_refused_until_the_ekf_uses_gps(runs: dict[str, Observation]) -> None:
    for name, s in (("ardupilot", runs["ardupilot"].startup), ("sitl", runs["sitl"].startup)):
        home, ready = s["home"], s["ready"]
        for t, result, texts in s["arms"]:
            if t < ready - 1.1:
                assert result == M.MAV_RESULT_FAILED, (name, t)
            if s["fix"] + 1 < t < home - 1:
                assert "Arm: AHRS: waiting for home" in texts, (name, t, texts)
            if home + 1 < t < ready - 1.1:
                assert "Arm: Need Position Estimate" in texts, (name, t, texts)
        last_t, last, _ = s["arms"][-1]
        assert last == M.MAV_RESULT_ACCEPTED and last_t > ready - 1.1, name


def test_mission_protocol(runs: dict[str, Observation]) -> None:
    ap, sitl = (obs.mission for obs in _both(runs))
    for name, ms in (("ardupilot", ap), ("sitl", sitl)):
        assert ms["fresh_item0"] == (0, NAV_WAYPOINT, *ms["home"]), name  # item 0 is home
        assert ms["item0_is_home"], name
    skip = {"home", "fresh_item0"}
    assert {k: v for k, v in sitl.items() if k not in skip} == {
        k: v for k, v in ap.items() if k not in skip
    }


def test_mode_numbers_and_command_results_on_the_ground(runs: dict[str, Observation]) -> None:
    ap, sitl = (obs.ground for obs in _both(runs))
    assert sitl == ap
    assert "Arm: RTL mode not armable" in ap["texts"]


def test_routing_of_a_component_never_heard_then_heard(runs: dict[str, Observation]) -> None:
    ap, sitl = (obs.routing for obs in _both(runs))
    assert sitl == ap
    assert ap["mode_to_191"] == (M.MAV_RESULT_ACCEPTED, LOITER)  # handled by the autopilot
    assert ap["forwarded"] == GCS and not ap["forwarded_acked"]  # then forwarded, unhandled


def test_message_intervals_per_link_and_stream_groups(runs: dict[str, Observation]) -> None:
    ap, sitl = (obs.streams for obs in _both(runs))
    assert sitl == ap
    assert ap["gpi_on_companion"] and not ap["gpi_on_gcs"]


def test_guided_flight_and_position_targets(runs: dict[str, Observation]) -> None:
    ap, sitl = (obs.flight for obs in _both(runs))
    exact = (
        "arm", "armed_on_ground", "arm_again", "takeoff", "flying", "extended_sys_state",
        "landed_states",
        "takeoff_flying", "disarm_flying", "target_after_takeoff", "acks_for_targets",
        "rtl", "rtl_heartbeat", "land", "land_heartbeat", "landed_heartbeat", "landed_texts",
    )  # fmt: skip
    assert {k: sitl[k] for k in exact} == {k: ap[k] for k in exact}
    for name, f in (("ardupilot", ap), ("sitl", sitl)):
        ((frame, mask, lat, lon, rel_alt),) = f["pos_target"]
        want_lat, want_lon = f["pos_target_commanded"]
        assert (frame, mask) == (M.MAV_FRAME_GLOBAL, 0xFDF8), name
        assert abs(lat - want_lat) <= 2 and abs(lon - want_lon) <= 2, name
        assert rel_alt == pytest.approx(12.0, abs=0.15), name
        n, e, alt = f["pos_arrived"]
        assert math.hypot(n - 15.0, e) < 0.5 and alt == pytest.approx(12.0, abs=0.3), name
        for key in ("posvel_targets", "posvelacc_targets", "terrain_pos_targets"):
            assert f[key] <= 1, (name, key)  # none, but one sent just before the change
        assert f["posvel_final_speed"] < 0.2 and f["vel_final_speed"] < 0.2, name
        assert f["terrain_posvel_moved"] < 0.5, name  # refused
        assert f["terrain_pos_horizontal"] < 1.0 and f["terrain_pos_sank"] > 1.5, name
    for name, f in (("ardupilot", ap), ("sitl", sitl)):
        # per cent left is the charge drawn against BATT_CAPACITY, rounded down (mAh arrive
        # as whole numbers: the per cent may sit on either side of that rounding)
        capacity, samples = f["batt_capacity"], f["battery"]
        assert capacity and capacity > 0 and len(samples) > 10, (name, capacity, len(samples))
        assert samples[-1][1] > samples[0][1] and samples[-1][0] < 100, (name, samples[-1])
        for pct, mah in samples:
            lo = math.floor(100.0 * (1.0 - (mah + 1) / capacity))
            hi = math.floor(100.0 * (1.0 - max(mah - 1, 0) / capacity))
            assert lo <= pct <= hi, (name, pct, mah, capacity)
    for key, tol in (("posvel_moved", 0.5), ("posvelacc_moved", 0.5), ("vel_moved", 0.5),
                     ("terrain_pos_sank", 1.0)):  # fmt: skip
        assert sitl[key] == pytest.approx(ap[key], abs=tol), key
