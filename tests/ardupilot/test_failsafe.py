"""The autopilot's own failsafes in the air, on real ArduCopter 4.5.5 SITL and on the stand-in,
after the OCU's preflight: the actions the safe profile chooses are what the autopilot does.

- Ground link lost: an airframe set up to RTL on it (``FS_GCS_ENABLE`` 1, common in the field)
  is corrected to 0, and when the OCU goes silent the drone flies on (its agent flies the
  certified cycle without the OCU). Then ``FS_GCS_ENABLE`` 5 (land) shows the silence was a
  ground-link loss to the autopilot: it lands at once.
- Battery critical: with ``BATT_FS_CRT_ACT`` 1, which the profile allows, the drone lands where
  it is, straight down, and disarms. The critical level is made by raising ``BATT_CRT_VOLT``
  above the battery's voltage, the same parameter on both.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from ocu.config import load_mission
from ocu.fleet.fleet import Fleet
from ocu.link.hub import LinkHub
from ocu.planning.plan import Plan, build_plan
from ocu.preflight.check import Preflight, Verdict
from ocu.preflight.fence import Fences
from ocu.preflight.profile import safe_profile
from ocu.service.events import EventLog
from tests.ardupilot.conftest import Autopilot, ground_station, one_autopilot
from tests.ardupilot.gcs import GUIDED, Gcs

REPO = Path(__file__).resolve().parents[2]
PLAN: Plan = build_plan(load_mission(REPO / "configs" / "example.toml"))
PAD = (float(PLAN.pads_geodetic()[0, 0]), float(PLAN.pads_geodetic()[0, 1]))


@pytest.fixture(params=["arducopter", "stand-in"])
def autopilot(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Autopilot]:
    with one_autopilot(request.param, PAD, tmp_path) as ap:
        yield ap


@pytest.fixture
def flying(
    request: pytest.FixtureRequest, autopilot: Autopilot, tmp_path: Path
) -> Iterator[tuple[LinkHub, Gcs, Verdict]]:
    """The OCU's preflight (correct) and fence, then the drone 15 m up in GUIDED. What the
    airframe came with (the test's parameter) is set first, through the other link."""
    with ground_station(autopilot, tmp_path / "fs.sqlite") as (hub, fleet, events):
        gcs = Gcs(autopilot.other)  # (ArduCopter listens once the OCU's link is up)
        try:
            gcs.mode()
            yield hub, gcs, _preflight_then_take_off(hub, fleet, events, gcs, request.param)
        finally:
            gcs.close()


def _preflight_then_take_off(
    hub: LinkHub, fleet: Fleet, events: EventLog, gcs: Gcs, preset: dict[str, float]
) -> Verdict:
    for name, value in preset.items():
        gcs.set_param(name, value)
    pf = Preflight(hub=hub, fleet=fleet, events=events, rules=safe_profile(PLAN.config),
                   mode="correct", plan=PLAN)  # fmt: skip
    try:
        verdict = pf.require(1)
    finally:
        pf.close()
    Fences(hub=hub, plan=PLAN).upload(1, 0)
    gcs.take_off(15.0)
    return verdict


def _sim_seconds(gcs: Gcs) -> float:
    return float(gcs.wait("the time", lambda m: m.get_type() == "GLOBAL_POSITION_INT")
                 .time_boot_ms) / 1000.0  # fmt: skip


@pytest.mark.parametrize("flying", [{"FS_GCS_ENABLE": 1.0}], indirect=True)
def test_a_lost_ground_link_leaves_the_drone_flying(
    flying: tuple[LinkHub, Gcs, Verdict],
) -> None:
    hub, gcs, verdict = flying
    assert {c["name"]: c["to"] for c in verdict.changed}["FS_GCS_ENABLE"] == 0
    hub.close()  # the OCU (SYSID_MYGCS 255) falls silent
    start = _sim_seconds(gcs)
    while _sim_seconds(gcs) < start + 15.0:  # three FS_GCS_TIMEOUTs
        hb: Any = gcs.mode()
        assert hb.custom_mode == GUIDED and hb.base_mode & 128, "the autopilot left GUIDED"
    assert "GCS Failsafe" not in gcs.texts
    gcs.set_param("FS_GCS_ENABLE", 5)  # what it would have done: land (or RTL, with 1)
    gcs.lands_straight_down()
    assert "GCS Failsafe" in gcs.texts


@pytest.mark.parametrize("flying", [{"BATT_FS_CRT_ACT": 1.0}], indirect=True)
def test_a_critical_battery_lands_the_drone_where_it_is(
    flying: tuple[LinkHub, Gcs, Verdict],
) -> None:
    _, gcs, verdict = flying
    assert verdict.may_launch and verdict.values["BATT_FS_CRT_ACT"] == 1  # the profile allows it
    gcs.set_param("BATT_CRT_VOLT", 30.0)  # above the battery: critical after BATT_LOW_TIMER
    gcs.lands_straight_down()
    assert any(t.startswith("Battery 1 is critical") for t in gcs.texts), gcs.texts[-8:]
