"""A long agent text survives the radio: the agent sends it in MAVLink 2 STATUSTEXT chunks
(one id, chunk_seq 0, 1, ...) and the OCU puts it together again; it was cut at 50 bytes."""

from __future__ import annotations

from hypothesis import example, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as M

from firmware_rules._report import MAX_CHUNKS, TEXT_BYTES, statustext
from ocu.bus import AgentSaid, Bus
from ocu.fleet.agent_link import CHUNK_WAIT_S, AgentDecoder
from ocu.fleet.airframe import Airframe

any_text = st.text(max_size=400)


def _over_the_wire(msgs: list[M.MAVLink_message]) -> list[M.MAVLink_message]:
    sender = M.MAVLink(None, srcSystem=4, srcComponent=191)
    receiver = M.MAVLink(None)
    out = []
    for m in msgs:
        out += receiver.parse_buffer(m.pack(sender)) or []
    return out


def _decoder() -> tuple[AgentDecoder, Airframe, list[tuple[int, str]]]:
    heard: list[tuple[int, str]] = []
    bus = Bus()
    bus.subscribe(AgentSaid, lambda e: heard.append((e.severity, e.text)))
    decoder = AgentDecoder(bus)
    return decoder, Airframe(sysid=4, first_seen=0.0), heard


@settings(max_examples=80, deadline=None)
@given(text=any_text, text_id=st.integers(1, 0xFFFF), twice=st.booleans())
@example(text="0" * 42, text_id=5, twice=True)  # the last chunk heard again made "[...] 0"
def test_a_long_text_arrives_whole_once(text: str, text_id: int, twice: bool) -> None:
    """Any text (non-ASCII becomes '?'); a chunked one heard on two links at once (every
    chunk twice) still makes one event, not fragments."""
    decoder, af, heard = _decoder()
    msgs = statustext(M.MAV_SEVERITY_WARNING, 2, text, text_id)
    wire = _over_the_wire(msgs)
    for m in wire:
        for _ in range(2 if twice and len(msgs) > 1 else 1):
            decoder(af, m, 1.0)
    body = "".join(c if " " <= c <= "~" else "?" for c in f"swarm 2: {text}")
    limit = TEXT_BYTES * MAX_CHUNKS - 1
    want = body if len(body) <= limit else body[: limit - 3] + "..."
    assert heard == [(M.MAV_SEVERITY_WARNING, want)]
    assert len(msgs) <= MAX_CHUNKS and all(len(m.text) <= TEXT_BYTES for m in msgs)


def test_a_lost_chunk_still_says_what_came_with_its_own_severity() -> None:
    decoder, af, heard = _decoder()
    first = statustext(M.MAV_SEVERITY_ERROR, 1, "a" * 120, 7)
    second = statustext(M.MAV_SEVERITY_INFO, 1, "b" * 70, 8)
    for m in _over_the_wire([first[0], *second]):  # the rest of the first text never came
        decoder(af, m, 1.0)
    (sev0, t0), (sev1, t1) = heard
    assert sev0 == M.MAV_SEVERITY_ERROR and t0.startswith("swarm 1: aaa") and t0.endswith("[...]")
    assert sev1 == M.MAV_SEVERITY_INFO and t1 == "swarm 1: " + "b" * 70


def test_a_text_whose_last_chunk_is_lost_is_shown_soon_after() -> None:
    decoder, af, heard = _decoder()
    head = statustext(M.MAV_SEVERITY_ERROR, 1, "launch aborted: " + "x" * 80, 9)[0]
    (m,) = _over_the_wire([head])
    decoder(af, m, 10.0)
    assert heard == []
    hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, 3, 3)
    (beat,) = _over_the_wire([hb])
    decoder(af, beat, 10.0 + CHUNK_WAIT_S / 2)
    assert heard == []  # still waiting for the rest
    decoder(af, beat, 10.0 + CHUNK_WAIT_S + 0.1)  # the agent's next heartbeat: show it
    assert len(heard) == 1 and "launch aborted" in heard[0][1] and heard[0][1].endswith("[...]")
