"""The safe profile's rules: what correct mode sets always satisfies the rule it fixes, for any
mission, and ArduCopter 4.5.5's factory parameters (held by the stand-in) fail exactly on the
failsafes that start an RTL and on a fence below the legs."""

from __future__ import annotations

from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

from ocu.config import load_mission
from ocu.preflight.profile import Rule, safe_profile
from sitl._params import default_specs

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "example.toml"
BASE = load_mission(EXAMPLE)


@settings(max_examples=200, deadline=None)
@given(
    high=st.floats(20.0, 990.0), corridor=st.floats(0.0, 10.0), ceiling=st.floats(20.0, 1000.0),
    cruise=st.floats(0.5, 40.0), climb=st.floats(0.1, 20.0), descent=st.floats(0.1, 20.0),
)  # fmt: skip
def test_every_fix_satisfies_its_own_rule(
    high: float, corridor: float, ceiling: float, cruise: float, climb: float, descent: float
) -> None:
    config = BASE.model_copy(update={
        "high_m": high, "low_m": high / 2, "corridor_m": corridor, "ceiling_m": max(ceiling, high),
        "cruise_speed_mps": cruise, "climb_speed_mps": climb, "descent_speed_mps": descent,
    })  # fmt: skip
    for rule in safe_profile(config):
        if rule.fix is not None:
            assert rule.holds(rule.fix), (rule.name, rule.fix, rule.wants())
    alt = {r.name: r for r in safe_profile(config)}["FENCE_ALT_MAX"]
    assert not alt.holds(high + corridor - 0.01)  # a fence the high legs would breach


def test_factory_arducopter_fails_on_its_rtl_failsafes_and_low_fence() -> None:
    factory = {s.name: float(s.default) for s in default_specs()}
    failing = {
        r.name for r in safe_profile(BASE)
        if r.judged and (r.name not in factory or not r.holds(factory[r.name]))
    }  # fmt: skip
    assert failing == {
        "FS_THR_ENABLE", "FS_DR_ENABLE", "FENCE_ENABLE", "FENCE_TYPE", "FENCE_ACTION",
        "FENCE_ALT_MAX",
        "WPNAV_SPEED",  # 10 m/s: faster than the plan's 8, its rounds would drift off phase
    }  # fmt: skip


@given(st.sampled_from([1, 2, 3, 4, 5, 6]))
def test_no_failsafe_value_that_starts_an_rtl_passes(rtl: int) -> None:
    rules = {r.name: r for r in safe_profile(BASE)}
    # ArduCopter 4.5: FS_GCS/FS_THR 1, 3, 4, 6 and FS_DR/BATT_FS 2, 3, 4, 6 RTL or SmartRTL
    for name in ("FS_GCS_ENABLE", "FS_THR_ENABLE", "BATT_FS_LOW_ACT"):
        assert not rules[name].holds(rtl)
    if rtl >= 2:
        for name in ("FS_DR_ENABLE", "BATT_FS_CRT_ACT"):
            assert not rules[name].holds(rtl)
    assert not rules["FENCE_ACTION"].holds(1) and not rules["FENCE_ACTION"].holds(3)


def test_a_rule_says_what_it_wants() -> None:
    assert Rule("X", "", allowed=(0,)).wants() == "0"
    assert Rule("X", "", allowed=(0, 2)).wants() == "one of 0, 2"
    assert Rule("X", "", at_least=0.6, at_most=3).wants() == ">= 0.6 and <= 3"
    assert not Rule("X", "", at_least=1).holds(float("nan"))
