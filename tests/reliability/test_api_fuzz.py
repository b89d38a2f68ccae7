"""Bad input on the REST API: schemathesis fuzzes every operation of the OpenAPI schema of a
real ``ocu serve`` process, with and without the token, with valid-by-schema (positive) and
schema-violating (negative) data. No request may cause a server error, and every refusal (4xx)
must say why (a JSON body with a non-empty ``detail``).

schemathesis's pytest plugin does not run under pytest 9, so this drives its Python API:
each operation's case strategy under a hypothesis ``@given``.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis.errors import Unsatisfiable
from schemathesis import GenerationMode

from tests.service.ocu_process import OcuProcess

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "example.toml"
EXAMPLES_PER_OPERATION = 20


@pytest.fixture(scope="module")
def ocu_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[OcuProcess]:
    db = tmp_path_factory.mktemp("fuzz") / "ocu.sqlite"
    proc = OcuProcess(EXAMPLE, db).start()
    try:
        yield proc
    finally:
        proc.stop()


def operations(server: OcuProcess) -> list[Any]:
    schema = schemathesis.openapi.from_url(server.url + "/openapi.json")
    ops = []
    for result in schema.exclude(path="/api/stream").get_all_operations():  # streams forever
        ops.append(result.ok())
    return ops


def problem(response: Any, what: str) -> str | None:
    """Why a response breaks the rules (no 5xx but a command's documented 502 "not carried
    out", which names the drones; a 4xx carries a JSON reason), or None."""
    code = response.status_code
    if code == 502 and "/api/commands/" in what:
        body = json.loads(response.text)
        return None if body.get("failed") and body.get("detail") else f"{what}: bare 502"
    if code >= 500:
        return f"{what}: server error {code}: {response.text[:300]}"
    if 400 <= code < 500:
        try:
            body = json.loads(response.text)
        except ValueError:
            return f"{what}: {code} without a JSON body: {response.text[:200]!r}"
        if not isinstance(body, dict) or not body.get("detail"):
            return f"{what}: {code} without a reason: {body!r}"
    return None


class Tally:
    def __init__(self) -> None:
        self.calls = 0
        self.codes: dict[int, int] = {}
        self.problems: list[str] = []
        self.unsatisfiable: list[str] = []


def fuzz_operation(op: Any, mode: GenerationMode, auth: dict[str, str], tally: Tally) -> None:
    """Run ``EXAMPLES_PER_OPERATION`` generated requests, each without and with the token."""

    @given(case=op.as_strategy(generation_mode=mode))
    @settings(
        max_examples=EXAMPLES_PER_OPERATION,
        deadline=None,
        suppress_health_check=list(HealthCheck),
        derandomize=True,
        database=None,
    )
    def fuzz(case: Any) -> None:
        for label, headers in (("no token", {}), ("token", auth)):
            response = case.call(headers=headers, timeout=15)
            tally.calls += 1
            tally.codes[response.status_code] = tally.codes.get(response.status_code, 0) + 1
            request = f"{case.path_parameters} {case.query} {str(case.body)[:200]}"
            why = problem(response, f"{op.label} ({label}) {request}")
            if why is not None:
                tally.problems.append(why)

    try:
        fuzz()
    except Unsatisfiable:
        # an operation without parameters or body has no schema-violating request to make
        assert mode is GenerationMode.NEGATIVE, f"no valid request for {op.label}"
        tally.unsatisfiable.append(op.label)


@pytest.mark.parametrize("mode", [GenerationMode.POSITIVE, GenerationMode.NEGATIVE])
def test_no_server_errors_and_every_refusal_has_a_reason(
    ocu_server: OcuProcess, mode: GenerationMode
) -> None:
    ops = operations(ocu_server)
    labels = {op.label for op in ops}
    assert "GET /api/stream" not in labels
    assert "POST /api/plan" in labels and "POST /api/commands/launch" in labels
    tally = Tally()
    for op in ops:
        fuzz_operation(op, mode, ocu_server.auth(), tally)
    assert httpx.get(ocu_server.url + "/api/health", timeout=5).status_code == 200
    assert tally.calls >= 2 * len(ops)
    assert not tally.problems, "\n".join(tally.problems[:20])
    print(f"{mode.value}: {tally.calls} calls over {len(ops)} operations, codes {tally.codes}")


@pytest.mark.parametrize("after", [2**63, 2**64, 245999897266914769390016504885495726080])
def test_event_cursor_beyond_sqlite_integers_is_refused_not_crashed(
    ocu_server: OcuProcess, after: int
) -> None:
    """Found by the fuzzer: ``after`` past SQLite's 64-bit integers was a 500 (driver overflow)."""
    response = httpx.get(ocu_server.url + "/api/events", params={"after": after}, timeout=5)
    assert response.status_code == 422
    assert response.json()["detail"]
    last = httpx.get(ocu_server.url + "/api/events", params={"after": 2**63 - 1}, timeout=5)
    assert last.status_code == 200 and last.json() == []
