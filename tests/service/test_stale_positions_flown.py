"""Two drones flown head-on past each other behind one slow radio: positions reach the OCU at
its budget's ~2 Hz through 20 ms of latency, and the live monitor still raises the separation
alarm for the moment they were truly closer than the separation (it widens its check by how
far the older position's drone could have flown since: ocu/safety/monitor.py).

Real parts: the stand-in in this process (its radio model, its ground truth recording), the
OCU's link hub, fleet and telemetry rates on the radio's shared port, the plan's monitor. The
drones are flown from their companion links, as an agent would."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as M

from ocu.config import load_mission
from ocu.fleet.fleet import Fleet
from ocu.link.hub import LinkHub
from ocu.planning.plan import build_plan
from ocu.safety.monitor import Alarm, Monitor
from ocu.service.telemetry import STATUS_STREAMS, STATUS_WANTS, TelemetryRates
from sitl import Swarm
from sitl._geo import offset_latlon
from sitl._record import COLUMNS
from tests.service.ocu_process import wait_for

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "example.toml"
SITE = (40.0, -74.0)
FAST = {"gps_fix_delay": 1.0, "ekf_origin_delay": 1.5, "ekf_delay": 2.0}
APART_M, ABREAST_M, ALT_M = 240.0, 4.2, 20.0  # they pass 4.2 m abreast: below the 5 m
SPEEDUP = 2.0


def _fly(url: str, sysid: int, target: tuple[float, float]) -> None:
    """GUIDED, arm, take off to ALT_M, then fly to ``target`` (from the companion link)."""
    m: Any = mavutil.mavlink_connection(url, source_system=sysid, source_component=191)
    try:
        m.mav.heartbeat_send(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert m.wait_heartbeat(timeout=10) is not None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            m.mav.set_mode_send(sysid, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
            m.mav.command_long_send(
                sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
            )
            ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0)
            if (
                ack is not None
                and ack.command == M.MAV_CMD_COMPONENT_ARM_DISARM
                and ack.result == 0
            ):
                break
        else:
            raise AssertionError(f"vehicle {sysid} would not arm")
        m.mav.command_long_send(sysid, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, ALT_M)
        m.mav.command_long_send(
            sysid, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
            100_000, 0, 0, 0, 0, 0,
        )  # fmt: skip
        while time.monotonic() < deadline:
            pos = m.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=1.0)
            if pos is not None and pos.relative_alt > (ALT_M - 0.3) * 1000:
                break
        else:
            raise AssertionError(f"vehicle {sysid} did not climb to {ALT_M} m")
        lat, lon = target
        for _ in range(3):  # (UDP on loopback: said three times, heard once is enough)
            m.mav.set_position_target_global_int_send(
                0, sysid, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b0000_1111_1111_1000,
                round(lat * 1e7), round(lon * 1e7), ALT_M, 0, 0, 0, 0, 0, 0, 0, 0,
            )  # fmt: skip
    finally:
        m.close()


def test_a_head_on_pass_behind_a_slow_radio_raises_the_separation_alarm(tmp_path: Path) -> None:
    plan = build_plan(load_mission(EXAMPLE))
    assert plan.config.separation_m == 5.0
    west = offset_latlon(*SITE, 0.0, -APART_M / 2)
    east = offset_latlon(*SITE, ABREAST_M, APART_M / 2)
    record = tmp_path / "truth.rec"
    sw = Swarm(
        home=SITE, base_port=0, shared_gcs_port=0, speedup=SPEEDUP, record=record,
        record_every=0.05, radio="bytes_per_s=600,latency_ms=20,jitter_ms=5",
        config={"defaults": {**FAST, "speed_h": 10.0},
                "vehicle": [{"home": [*west, 0.0]}, {"home": [*east, 0.0]}]},
    )  # fmt: skip
    alarms: list[Alarm] = []
    heard: dict[int, list[float]] = {1: [], 2: []}
    with sw:
        assert sw.shared_gcs_port is not None
        hub = LinkHub([f"udpout:127.0.0.1:{sw.shared_gcs_port}?budget=600"]).start()
        fleet = Fleet(lost_after_s=1e9)
        hub.add_listener(fleet.handle)
        monitor = Monitor(plan, time_scale=SPEEDUP)
        lock = threading.Lock()

        def on_position(msg: Any, sysid: int) -> None:
            if msg.get_type() != "GLOBAL_POSITION_INT" or msg.relative_alt < 5000:
                return
            now = time.time()
            with lock:
                heard[sysid].append(now)
                alarms.extend(monitor.update(
                    sysid, msg.lat * 1e-7, msg.lon * 1e-7, msg.relative_alt * 1e-3,
                    velocity=(msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01), now=now,
                ))  # fmt: skip

        hub.add_listener(on_position)
        rates = TelemetryRates(hub=hub, fleet=fleet, streams=STATUS_STREAMS, wants=STATUS_WANTS,
                               agent_report_s=None, time_scale=SPEEDUP)  # fmt: skip
        stop = threading.Event()
        ticker = threading.Thread(
            target=lambda: [rates.tick() for _ in iter(lambda: stop.wait(0.25), True)]
        )
        ticker.start()
        try:
            wait_for("both airframes", lambda: len(fleet.airframes) == 2, 20.0)
            wait_for(
                "the plan for 2",
                lambda: (rates.links()[0]["plan"] or {}).get("airframes") == 2,
                10.0,
            )
            pos_hz = rates.links()[0]["plan"]["rates_hz"]["GLOBAL_POSITION_INT"]
            assert 2.0 <= pos_hz < 2.5, rates.links()
            flights = [
                threading.Thread(target=_fly, args=(v.companion_url, v.sysid, goal))
                for v, goal in zip(
                    sw.vehicles,
                    (offset_latlon(*east, 0, 60), offset_latlon(*west, 0, -60)),
                    strict=True,
                )
            ]
            for f in flights:
                f.start()
            for f in flights:
                f.join(90.0)
            t_passed = time.monotonic() + 120.0
            while time.monotonic() < t_passed:  # until they have passed each other
                a, b = (sw.state(s) for s in (1, 2))
                if a["lon"] > b["lon"] + 0.0003:
                    break
                time.sleep(0.2)
            else:
                raise AssertionError("the drones never passed each other")
        finally:
            stop.set()
            ticker.join(5.0)
            hub.close()
    rows = np.fromfile(record, dtype="<f8").reshape(-1, len(COLUMNS))
    one, two = rows[rows[:, 2] == 1], rows[rows[:, 2] == 2]
    n = min(len(one), len(two))  # (sampled together, on simulated time)
    north = (one[:n, 3] - two[:n, 3]) * 111_320.0
    east = (one[:n, 4] - two[:n, 4]) * 111_320.0 * math.cos(math.radians(SITE[0]))
    closest = float(np.min(np.sqrt(north**2 + east**2 + (one[:n, 5] - two[:n, 5]) ** 2)))
    assert closest < plan.config.separation_m, f"they truly passed {closest:.2f} m apart"
    raised = [a for a in alarms if a.kind == "separation" and a.raised]
    assert raised, (
        f"no separation alarm, yet they passed {closest:.2f} m apart; positions heard: "
        f"{[len(v) for v in heard.values()]}"
    )
