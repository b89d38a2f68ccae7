"""The agent's report as changes (firmware_rules/_report.py Reporter): whatever the agent's
status does, what an OCU has heard is the status now — every whole number at once, every energy
figure within half a per cent or at most FLOAT_EVERY_S late — and every value is heard again at
least every REFRESH_S, at a quarter of the bytes of the whole report every second."""

from __future__ import annotations

import dataclasses
import math

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as M

from firmware_rules._report import FLOAT_EVERY_S, FLOAT_STEP, REFRESH_S, Reporter, Status, report
from firmware_rules._state import AgentState

BASE = Status(
    sysid=3, swarm_id=1, state=AgentState.FLYING, leg_from=2, leg_to=5, leg_rule=2,
    leg_kind="cycle", rounds=0, table_items=21, table_crc=0xDEADBEEF, table_pending=False,
    stop_pending=False, energy_left=0.9, round_cost=0.1, back_cost=0.05, need=0.4, reason="",
)  # fmt: skip
FLOATS = {"E_LEFT": "energy_left", "E_ROUND": "round_cost", "E_BACK": "back_cost", "E_NEED": "need"}

change = st.one_of(
    st.tuples(st.just("leg"), st.integers(1, 20), st.integers(1, 20), st.integers(0, 5)),
    st.tuples(st.just("rounds"), st.integers(0, 50)),
    st.tuples(st.just("pending"), st.booleans(), st.booleans()),
    st.tuples(st.just("state"), st.sampled_from(list(AgentState))),
    st.tuples(
        st.just("energy"),
        st.sampled_from(sorted(FLOATS)),
        st.one_of(st.none(), st.floats(-0.02, 0.02)),
    ),
    st.tuples(st.just("none")),
)


def _apply(s: Status, c: tuple[object, ...]) -> Status:
    kind = c[0]
    if kind == "leg":
        return dataclasses.replace(s, leg_from=c[1], leg_to=c[2], leg_rule=c[3])  # type: ignore[arg-type]
    if kind == "rounds":
        return dataclasses.replace(s, rounds=c[1])  # type: ignore[arg-type]
    if kind == "pending":
        return dataclasses.replace(s, table_pending=c[1], stop_pending=c[2])  # type: ignore[arg-type]
    if kind == "state":
        return dataclasses.replace(s, state=c[1])  # type: ignore[arg-type]
    if kind == "energy":
        field = FLOATS[str(c[1])]
        old = getattr(s, field)
        new = None if c[2] is None else (0.5 if old is None else old) + float(c[2])  # type: ignore[arg-type]
        return dataclasses.replace(s, **{field: new})
    return s


def _heard(
    msgs: list[object], heard: dict[str, object], when: dict[str, float], now: float
) -> None:
    for m in msgs:
        kind = m.get_type()  # type: ignore[attr-defined]
        if kind == "MISSION_CURRENT":
            key, value = kind, (m.seq, m.total, m.mission_state, m.mission_mode)  # type: ignore[attr-defined]
        elif kind.startswith("NAMED_VALUE"):
            name = m.name  # type: ignore[attr-defined]
            key, value = (name if isinstance(name, str) else name.decode()), m.value  # type: ignore[attr-defined]
        else:
            continue
        heard[key], when[key] = value, now


def _whole(s: Status) -> dict[str, object]:
    out: dict[str, object] = {}
    _heard(list(report(s, 0)), out, {}, 0.0)
    return out


@settings(max_examples=200, deadline=None)
@given(steps=st.lists(st.tuples(st.floats(0.05, 1.5), change), min_size=1, max_size=80))
def test_what_the_ocu_heard_is_the_status_now(
    steps: list[tuple[float, tuple[object, ...]]],
) -> None:
    rep = Reporter()
    s, now = BASE, 100.0
    heard: dict[str, object] = {}
    when: dict[str, float] = {}
    for dt, c in steps:
        now += dt
        s = _apply(s, c)
        msgs = rep.report(s, 0, now)
        assert msgs[0].get_type() == "HEARTBEAT" and msgs[0].custom_mode == int(s.state)
        _heard(msgs, heard, when, now)
        truth = _whole(s)
        assert set(heard) == set(truth)
        for key, value in truth.items():
            assert now - when[key] <= REFRESH_S, f"{key} not heard for {now - when[key]:.1f} s"
            if key not in FLOATS:
                assert heard[key] == value, key
                continue
            got, want = float(heard[key]), float(value)  # type: ignore[arg-type]
            if math.isnan(got) or math.isnan(want):
                assert math.isnan(got) and math.isnan(want), (key, got, want)
            elif got != want:
                assert abs(got - want) < FLOAT_STEP + 1e-6, (key, got, want)
                assert now - when[key] < FLOAT_EVERY_S + 1e-9, (key, got, want)


def test_a_drone_in_flight_sends_a_quarter_of_the_whole_report() -> None:
    """A minute of flight: a new leg every 10 s, energy falling all the time."""
    rep = Reporter()
    s, sent, whole = BASE, 0, 0
    for t in range(60):
        s = dataclasses.replace(s, energy_left=0.9 - t / 2000, back_cost=0.05 + (t % 7) / 3000)
        if t % 10 == 0:
            s = dataclasses.replace(s, leg_from=s.leg_to, leg_to=(s.leg_to + 3) % 21)
        mav = M.MAVLink(None, 3, 191)
        sent += sum(len(m.pack(mav)) for m in rep.report(s, t * 1000, float(t)))
        whole += sum(len(m.pack(mav)) for m in report(s, t * 1000))
    assert sent < whole / 3, (sent / 60, whole / 60)


def test_asked_for_it_the_whole_report_goes_at_once() -> None:
    rep = Reporter()
    rep.report(BASE, 0, 0.0)
    assert [m.get_type() for m in rep.report(BASE, 0, 1.0)] == ["HEARTBEAT"]
    assert len(rep.report(BASE, 0, 2.0, whole=True)) == len(report(BASE, 0)) == 14
