"""Shared factories for planning tests: missions as dictionaries of overrides."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from ocu.config import MissionConfig, load_mission
from ocu.planning.plan import Plan, build_plan

BASE: dict[str, Any] = {
    "k": 4,
    "n": 8,
    "site": {"lat": 40.0, "lon": -74.0},
    "area.center": {"lat": 40.004, "lon": -74.0},
    "area.radius_m": 250.0,
    "low_m": 30.0,
    "high_m": 110.0,
}

MakeConfig = Callable[..., MissionConfig]
MakePlan = Callable[..., Plan]


def _config(**overrides: Any) -> MissionConfig:
    values = {**BASE, **{k.replace("__", "."): v for k, v in overrides.items()}}
    return load_mission(None, values)


@pytest.fixture
def make_config() -> MakeConfig:
    """``make_config(k=3, n=6, area__radius_m=200)``: dotted keys spelled with ``__``."""
    return _config


@pytest.fixture
def make_plan() -> MakePlan:
    def make(**overrides: Any) -> Plan:
        return build_plan(_config(**overrides))

    return make
