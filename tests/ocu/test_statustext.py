"""A long agent text survives the radio: the agent sends it in MAVLink 2 STATUSTEXT chunks
(one id, chunk_seq 0, 1, ...) and the OCU puts it together again; it was cut at 50 bytes."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as M

from firmware_rules._report import MAX_CHUNKS, TEXT_BYTES, statustext
from ocu.fleet.agent_link import AgentDecoder
from ocu.fleet.airframe import Airframe

ascii_text = st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=400)


def _over_the_wire(msgs: list[M.MAVLink_message]) -> list[M.MAVLink_message]:
    sender = M.MAVLink(None, srcSystem=4, srcComponent=191)
    receiver = M.MAVLink(None)
    out = []
    for m in msgs:
        out += receiver.parse_buffer(m.pack(sender)) or []
    return out


@settings(max_examples=80, deadline=None)
@given(text=ascii_text, text_id=st.integers(1, 0xFFFF))
def test_a_long_text_arrives_whole(text: str, text_id: int) -> None:
    heard: list[tuple[int, str]] = []
    decoder = AgentDecoder(said=lambda af, sev, t: heard.append((sev, t)))
    af = Airframe(sysid=4, first_seen=0.0)
    msgs = statustext(M.MAV_SEVERITY_WARNING, 2, text, text_id)
    for m in _over_the_wire(msgs):
        decoder(af, m, 1.0)
    body = f"swarm 2: {text}"
    limit = TEXT_BYTES * MAX_CHUNKS - 1
    want = body if len(body) <= limit else body[: limit - 3] + "..."
    assert heard == [(M.MAV_SEVERITY_WARNING, want)]
    assert len(msgs) <= MAX_CHUNKS + 1 and all(len(m.text) <= TEXT_BYTES for m in msgs)


def test_a_lost_chunk_still_says_what_came() -> None:
    heard: list[str] = []
    decoder = AgentDecoder(said=lambda af, sev, t: heard.append(t))
    af = Airframe(sysid=4, first_seen=0.0)
    first = statustext(M.MAV_SEVERITY_INFO, 1, "a" * 120, 7)
    second = statustext(M.MAV_SEVERITY_INFO, 1, "b" * 70, 8)
    for m in _over_the_wire([first[0], *second]):  # the rest of the first text never came
        decoder(af, m, 1.0)
    assert heard[0].startswith("swarm 1: aaa") and heard[0].endswith("[...]")
    assert heard[1] == "swarm 1: " + "b" * 70
