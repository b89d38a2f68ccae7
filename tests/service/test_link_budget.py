"""The OCU fits its telemetry requests to a radio's budget, measured on the stand-in's radio
model (sitl/_radio.py): the drones behind one radio, the OCU on the radio's side of it (the
shared GCS port), real UDP, real link hub, fleet and telemetry rates ticking as in the service.

Figures are read in simulated time from the stand-in itself (its radio's air time, the
positions the hub heard per simulated second), so a busy machine does not move them."""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.fleet.fleet import Fleet
from ocu.link.hub import LinkHub
from ocu.service.events import EventLog
from ocu.service.telemetry import STATUS_STREAMS, STATUS_WANTS, TelemetryRates
from ocu.store import Database
from sitl import Swarm
from tests.service.ocu_process import wait_for

HOME = "47.397742,8.545594,488"
FAST = {"gps_fix_delay": 1.0, "ekf_origin_delay": 1.5, "ekf_delay": 2.0}
POS = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT


class Ground:
    """The OCU's telemetry side: hub on the shared port, fleet, rates ticking every 0.25 s."""

    def __init__(self, port: int, budget: float, db: Path) -> None:
        self.hub = LinkHub([f"udpout:127.0.0.1:{port}?budget={budget:g}"]).start()
        self.fleet = Fleet(lost_after_s=1e9)
        self.hub.add_listener(self.fleet.handle)
        self.positions: Counter[int] = Counter()
        self.hub.add_listener(self._count)
        self.db = Database(db)
        self.events = EventLog(self.db)
        self.rates = TelemetryRates(
            hub=self.hub, fleet=self.fleet, streams=STATUS_STREAMS, wants=STATUS_WANTS,
            events=self.events, agent_report_s=None,  # (no agents on these airframes)
        )  # fmt: skip
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._tick, daemon=True)
        self._thread.start()

    def _count(self, msg: Any, sysid: int) -> None:
        if msg.get_msgId() == POS:
            self.positions[sysid] += 1

    def _tick(self) -> None:
        while not self._stop.wait(0.25):
            self.rates.tick()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.hub.close()
        self.db.close()


@contextmanager
def behind_one_radio(
    vehicles: int, bytes_per_s: float, budget: float, db: Path
) -> Iterator[tuple[Swarm, Ground]]:
    radio = f"bytes_per_s={bytes_per_s:g},latency_ms=20,jitter_ms=5,queue_bytes=2048"
    sw = Swarm(
        vehicles=vehicles, home=HOME, base_port=0, shared_gcs_port=0, radio=radio,
        config={"defaults": FAST},
    )  # fmt: skip
    with sw:
        assert sw.shared_gcs_port is not None
        g = Ground(sw.shared_gcs_port, budget, db)
        try:
            wait_for("every airframe heard", lambda: len(g.fleet.airframes) >= vehicles, 30.0)
            yield sw, g
        finally:
            g.close()


def _window(sw: Swarm, g: Ground, sim_s: float) -> tuple[float, dict[int, float]]:
    """Air-time load of the radio and positions per simulated second per airframe, over
    ``sim_s`` simulated seconds."""
    t0, air0, pos0 = sw.sim_time(), sw.radios()[0]["air_s"], Counter(g.positions)
    wait_for("simulated time", lambda: sw.sim_time() >= t0 + sim_s, 60.0 + 10 * sim_s)
    t1, air1, pos1 = sw.sim_time(), sw.radios()[0]["air_s"], Counter(g.positions)
    span = t1 - t0
    return (air1 - air0) / span, {s: (pos1[s] - pos0[s]) / span for s in g.fleet.airframes}


def settled(sw: Swarm, g: Ground) -> None:
    """Until the rates asked while the swarm was still being heard are replaced (asks lost in
    a full queue are found and made again: :data:`ocu.service.telemetry.CHECK_S`): a window
    of 4 simulated seconds with no packet dropped and every position stream at <= 3 Hz."""
    deadline = time.monotonic() + 90.0
    while time.monotonic() < deadline:
        drops = sw.radios()[0]["queue_drops"]
        _, rates = _window(sw, g, 4.0)
        if sw.radios()[0]["queue_drops"] == drops and max(rates.values()) <= 3.0:
            return
    raise AssertionError(f"the radio's rates never settled: {sw.radios()}")


def test_a_swarm_behind_one_radio_fits_its_budget_with_positions_at_2_hz(tmp_path: Path) -> None:
    # 8 airframes on 2 000 B/s: the wanted rates (~650 B/s each) would need 2.6 radios
    with behind_one_radio(8, 2000.0, 2000.0, tmp_path / "ocu.sqlite") as (sw, g):
        wait_for(
            "the plan for 8", lambda: (g.rates.links()[0]["plan"] or {}).get("airframes") == 8, 10.0
        )
        (link,) = g.rates.links()
        plan = link["plan"]
        assert plan["fits"], link
        assert 2.0 <= plan["rates_hz"]["GLOBAL_POSITION_INT"] < 4.0, plan
        settled(sw, g)
        drops = sw.radios()[0]["queue_drops"]
        load, rates = _window(sw, g, 6.0)
        assert load < 0.8, f"the radio is {load:.0%} busy with the OCU's rates (plan: {plan})"
        slow = {s: r for s, r in rates.items() if r < 1.8}  # (2 Hz, less a sample's edge)
        assert not slow, f"positions below 2 Hz: {slow}"
        radio = sw.radios()[0]
        assert radio["queue_drops"] == drops, f"the radio dropped packets at these rates: {radio}"
        (link,) = g.rates.links()
        assert not link["saturated"] and link["budget_bps"] == 2000.0
        assert 0.0 < link["load"] < 0.8, link  # the OCU's own measure of the same link


def test_a_link_that_cannot_carry_its_airframes_raises_the_link_alarm(tmp_path: Path) -> None:
    # 6 airframes on 500 B/s: positions alone at 2 Hz are 480 B/s
    with behind_one_radio(6, 500.0, 500.0, tmp_path / "ocu.sqlite") as (_sw, g):
        wait_for("the link alarm", lambda: g.rates.links()[0]["saturated"], 20.0)
        (link,) = g.rates.links()
        assert not link["plan"]["fits"] and link["plan"]["max_airframes"] < 6, link
        alarms = [e for e in g.events.recent(limit=50) if e.kind == "link"]
        assert alarms and alarms[0].level == "alarm", alarms
        text = alarms[0].message
        assert "saturated" in text and "at most" in text and "fewer drones" in text, text
        # the slowest rates are asked anyway: the safety monitor's 2 Hz first
        assert link["plan"]["rates_hz"]["GLOBAL_POSITION_INT"] == 2.0
