"""The agent's mission server never stores a table that mixes two uploads where it can tell.

MAVLink missions carry no transfer id, so an item of an earlier (failed, abandoned) upload that
the link delayed looks exactly like the item of the current one. What the server can see, and
refuses, over real UDP against a ``python -m firmware_rules`` process:

- the same seq arriving twice with different content within one upload (a stale item was
  taken for the requested one, or the other way round): the upload ends with MAV_MISSION_ERROR
  and the table in force stays;
- items from anyone but the uploader of the current transfer: ignored;
- a new MISSION_COUNT starts clean: the previous upload's final ACK is never repeated for
  it (a late duplicate of the old last item no longer earns "ACCEPTED").
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from agent_bench import SYSID, Bench
from agent_helpers import AgentProc, agent_process, free_base, plan_and_table, wait_until
from agent_helpers import table_items as _table_items
from agent_ocu import AGENT
from pymavlink.dialects.v20 import ardupilotmega as M

_, TABLE = plan_and_table()
MOVED = 5  # seq 5 = 2^1 (vertex 2, low): the item the two uploads disagree on


def _items(shift: int = 0) -> list[Any]:
    """The table as MISSION_ITEM_INT, seq MOVED (and the last item) moved ``shift`` degE7 north."""
    items = _table_items(TABLE, SYSID)
    for seq in (MOVED, len(items) - 1):
        items[seq].x += shift
    return items


def _keys(items: list[Any]) -> list[tuple[int, int, int, float]]:
    return [(int(m.seq), int(m.x), int(m.y), float(m.z)) for m in items]


OLD, FIRST, SECOND = _items(), _items(+90), _items(-90)  # in force; abandoned; current


@pytest.fixture
def bench(tmp_path: Path) -> Iterator[tuple[Bench, AgentProc, Any]]:
    port = free_base(1)
    with agent_process(f"udpin:127.0.0.1:{port}", tmp_path, "agent", "--id", "0") as agent:
        b = Bench(port)
        try:
            assert wait_until(lambda: b.since(0, "HEARTBEAT"), 10.0), "the agent never answered"
            gcs = b.codec(255, 190, None)
            assert b.upload(gcs, OLD) == M.MAV_MISSION_ACCEPTED
            yield b, agent, gcs
        finally:
            b.close()


def _abandon_first(b: Bench, gcs: Any) -> None:
    """The uploader starts FIRST, gets two items in, and gives up (its link went bad)."""
    mark = b.mark()
    b.send(gcs, M.MAVLink_mission_count_message(SYSID, AGENT, len(FIRST), 0))
    for seq in (0, 1):
        assert b.expect("MISSION_REQUEST_INT", mark, 1.0, lambda r, s=seq: r.seq == s)
        b.send(gcs, FIRST[seq])
    assert b.expect("MISSION_REQUEST_INT", mark, 1.0, lambda r: r.seq == 2)  # unanswered


@pytest.mark.parametrize("stale_first", [True, False], ids=["stale-then-fresh", "fresh-then-stale"])
def test_a_stale_item_of_an_abandoned_upload_ends_the_upload_and_keeps_the_table(
    bench: tuple[Bench, AgentProc, Any], stale_first: bool
) -> None:
    b, _, gcs = bench
    _abandon_first(b, gcs)
    stranger = b.codec(250, 190, None)
    mark = b.mark()

    def answer(seq: int) -> list[Any]:
        if seq == 3:  # another GCS's item for the requested seq: not the uploader's, ignored
            b.send(stranger, FIRST[3])
        if seq != MOVED:
            return [SECOND[seq]]
        # FIRST's item for this seq, delayed by the link, arrives next to the fresh one
        return [FIRST[seq], SECOND[seq]] if stale_first else [SECOND[seq], FIRST[seq]]

    result = b.upload(gcs, SECOND, answer)
    assert result == M.MAV_MISSION_ERROR, "a table mixing two uploads was stored"
    said = b.expect("STATUSTEXT", mark, 1.0, lambda t: "mix" in t.text)
    assert said is not None and said.severity == M.MAV_SEVERITY_WARNING
    assert b.download(gcs) == _keys(OLD)  # the table in force is untouched
    # the uploader starts again, cleanly: the new upload is whole
    assert b.upload(gcs, SECOND) == M.MAV_MISSION_ACCEPTED
    assert b.download(gcs) == _keys(SECOND)


def test_the_stranger_and_repeated_identical_items_do_not_disturb_an_upload(
    bench: tuple[Bench, AgentProc, Any],
) -> None:
    b, _, gcs = bench
    stranger = b.codec(250, 190, None)

    def answer(seq: int) -> list[Any]:
        b.send(stranger, FIRST[seq])  # someone else answers first, every time
        return [SECOND[seq], SECOND[seq]]  # the link duplicates ours

    assert b.upload(gcs, SECOND, answer) == M.MAV_MISSION_ACCEPTED
    assert b.download(gcs) == _keys(SECOND)


def test_a_new_count_starts_clean_the_old_final_ack_is_not_repeated(
    bench: tuple[Bench, AgentProc, Any],
) -> None:
    b, _, gcs = bench
    last = OLD[-1]
    mark = b.mark()
    b.send(gcs, last)  # the final ACK of OLD was lost: the last item again gets it again
    ack = b.expect("MISSION_ACK", mark, 1.0)
    assert ack is not None and ack.type == M.MAV_MISSION_ACCEPTED
    # a new upload begins, and the uploader falls silent: it is cancelled after 1.5 s
    mark = b.mark()
    b.send(gcs, M.MAVLink_mission_count_message(SYSID, AGENT, len(SECOND), 0))
    ack = b.expect("MISSION_ACK", mark, 3.0)
    assert ack is not None and ack.type == M.MAV_MISSION_OPERATION_CANCELLED
    # now OLD's last item, delayed, arrives: the new transfer's uploader must not hear that
    # its upload was ACCEPTED (it was not: the agent still holds OLD)
    mark = b.mark()
    b.send(gcs, last)
    assert b.expect("MISSION_ACK", mark, 0.7) is None
    assert b.download(gcs) == _keys(OLD)


def test_a_different_last_item_after_the_upload_ended_is_not_acknowledged(
    bench: tuple[Bench, AgentProc, Any],
) -> None:
    """Undetectable in time: FIRST's last item, delayed, completes SECOND and is stored. When
    SECOND's own last item then arrives, the agent says the table may be mixed (the OCU's
    read-back finds which) and does not confirm the upload again."""
    b, _, gcs = bench
    _abandon_first(b, gcs)
    end = len(SECOND) - 1
    mark = b.mark()
    result = b.upload(gcs, SECOND, lambda s: [FIRST[s]] if s == end else [SECOND[s]])
    assert result == M.MAV_MISSION_ACCEPTED  # the server could not know yet
    b.send(gcs, SECOND[end])
    said = b.expect("STATUSTEXT", mark, 1.0, lambda t: "mix" in t.text)
    assert said is not None
    acks = [a for a in b.since(mark, "MISSION_ACK") if a.get_srcComponent() == AGENT]
    assert [a.type for a in acks] == [M.MAV_MISSION_ACCEPTED]  # once, not twice
    back = b.download(gcs)
    assert back is not None and back[end] == _keys(FIRST)[end] and back != _keys(SECOND)
