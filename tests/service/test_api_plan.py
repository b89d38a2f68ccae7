"""REST API over a real ``ocu serve`` process: plan, edits, token, validation, restart."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.service.ocu_process import OcuProcess

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "example.toml"


@pytest.fixture
def ocu(tmp_path: Path) -> Iterator[OcuProcess]:
    proc = OcuProcess(EXAMPLE, tmp_path / "state.sqlite").start()
    yield proc
    proc.stop()


def _vertex(doc: dict, j: int) -> tuple[float, float]:  # type: ignore[type-arg]
    v = doc["cells"][0]["vertices"][j]
    return float(v["lat"]), float(v["lon"])


def test_plan_is_served_with_its_certificate(ocu: OcuProcess) -> None:
    doc = httpx.get(ocu.url + "/api/plan").json()
    assert doc["k"] == 4 and doc["n"] == 8
    assert doc["clearance"]["ok"] is True
    assert doc["clearance"]["min_m"] == pytest.approx(13.49, abs=0.01)
    assert doc["cycles"][0]["waypoints"] == ["0^1", "1^2", "4^1", "5^2"]
    table = httpx.get(ocu.url + "/api/plan/waypoints").json()
    assert [t["name"] for t in table[:3]] == ["home", "c0 0^1", "c0 0^2"]
    assert len(table) == 1 + 2 * 8 + 4
    gj = httpx.get(ocu.url + "/api/plan/geojson").json()
    assert gj["type"] == "FeatureCollection"
    assert httpx.get(ocu.url + "/openapi.json").json()["info"]["title"] == "circulant-swarm OCU"


def test_changing_requests_need_the_token(ocu: OcuProcess) -> None:
    lat, lon = _vertex(httpx.get(ocu.url + "/api/plan").json(), 1)
    url = ocu.url + "/api/plan/cells/0/vertices/1"
    r = httpx.post(url, json={"lat": lat, "lon": lon})
    assert r.status_code == 401 and "token" in r.json()["detail"]
    r = httpx.post(url, json={"lat": lat, "lon": lon}, headers={"Authorization": "Bearer nope"})
    assert r.status_code == 401 and "wrong" in r.json()["detail"]
    assert httpx.get(ocu.url + "/api/plan").json()["edits"] == []


def test_malformed_bodies_are_422_with_reasons(ocu: OcuProcess) -> None:
    url = ocu.url + "/api/plan/cells/0/vertices/1"
    for body in ({"lat": "north"}, {"lat": 95.0, "lon": 0.0}, {"lat": 1.0, "lon": 2.0, "x": 1}):
        r = httpx.post(url, json=body, headers=ocu.auth())
        assert r.status_code == 422
        assert r.json()["detail"][0]["msg"]
    r = httpx.post(
        ocu.url + "/api/plan/cells/0/vertices/99",
        json={"lat": 40.0, "lon": -74.0},
        headers=ocu.auth(),
    )
    assert r.status_code == 404 and "vertex 99 does not exist" in r.json()["detail"]


def test_edit_accepted_and_rejected_then_survive_a_restart(ocu: OcuProcess) -> None:
    doc = httpx.get(ocu.url + "/api/plan").json()
    lat, lon = _vertex(doc, 2)
    url = ocu.url + "/api/plan/cells/0/vertices/2"
    ok = httpx.post(url, json={"lat": lat + 2e-5, "lon": lon}, headers=ocu.auth())
    assert ok.status_code == 200, ok.text
    assert ok.json()["accepted"] is True
    new_min = ok.json()["clearance"]["min_m"]
    # pull vertex 2 to the centre of the circle: convexity breaks, 409 with the reason
    c = doc["cells"][0]["center"]
    bad = httpx.post(url, json={"lat": c["lat"], "lon": c["lon"]}, headers=ocu.auth())
    assert bad.status_code == 409
    assert "convex" in bad.json()["reason"]
    assert bad.json()["clearance"]["min_m"] is not None  # what it would have had
    after = httpx.get(ocu.url + "/api/plan").json()
    assert _vertex(after, 2) == pytest.approx((lat + 2e-5, lon), abs=1e-9)
    assert after["clearance"]["min_m"] == pytest.approx(new_min)
    kinds = [e["kind"] for e in httpx.get(ocu.url + "/api/events").json()]
    assert "edit" in kinds and "edit_rejected" in kinds
    # a crash loses nothing: SIGKILL, restart on the same database file
    ocu.kill()
    ocu.start()
    again = httpx.get(ocu.url + "/api/plan").json()
    assert _vertex(again, 2) == pytest.approx((lat + 2e-5, lon), abs=1e-9)
    assert again["clearance"]["min_m"] == pytest.approx(new_min)
    assert len(again["edits"]) == 1
    # the log pages from its very first event (after=0), or opens on the newest (no after)
    first = httpx.get(ocu.url + "/api/events", params={"after": 0, "limit": 2}).json()
    assert [e["id"] for e in first] == [1, 2] and first[0]["kind"] == "plan"
    newest = httpx.get(ocu.url + "/api/events", params={"limit": 2}).json()
    every = httpx.get(ocu.url + "/api/events", params={"after": 0, "limit": 5000}).json()
    assert [e["id"] for e in newest] == [e["id"] for e in every[-2:]] and len(every) > 4
    rest = httpx.get(ocu.url + "/api/events", params={"after": 2, "limit": 5000}).json()
    assert [e["id"] for e in first + rest] == [e["id"] for e in every]


def test_live_stream_sends_drones_and_events(ocu: OcuProcess) -> None:
    seen: dict[str, int] = {}
    lat, lon = _vertex(httpx.get(ocu.url + "/api/plan").json(), 3)
    with httpx.stream("GET", ocu.url + "/api/stream?period=0.2", timeout=10) as r:
        assert r.headers["content-type"].startswith("text/event-stream")
        moved = False
        for line in r.iter_lines():
            if line.startswith("event: "):
                kind = line.removeprefix("event: ")
                seen[kind] = seen.get(kind, 0) + 1
                if kind == "drones" and not moved:  # cause an event while we listen
                    httpx.post(
                        ocu.url + "/api/plan/cells/0/vertices/3",
                        json={"lat": lat + 1e-5, "lon": lon},
                        headers=ocu.auth(),
                    )
                    moved = True
            if line.startswith("data: ") and '"kind": "edit"' in line:
                break
    assert seen.get("drones", 0) >= 1 and seen.get("event", 0) >= 1


def test_new_plan_only_when_it_passes(ocu: OcuProcess) -> None:
    doc = httpx.get(ocu.url + "/api/plan").json()
    cfg = {
        "k": 3,
        "n": 6,
        "site": {"lat": 40.0, "lon": -74.0},
        "area": {"center": {"lat": 40.004, "lon": -74.0}, "radius_m": 250.0},
        "low_m": 30.0,
        "high_m": 110.0,
    }
    assert httpx.post(ocu.url + "/api/plan", json=cfg).status_code == 401
    r = httpx.post(ocu.url + "/api/plan", json=cfg, headers=ocu.auth())
    assert r.status_code == 200, r.text
    assert r.json()["k"] == 3 and r.json()["plan_id"] == doc["plan_id"] + 1
    failing = {**cfg, "k": 10, "n": 20}
    r = httpx.post(ocu.url + "/api/plan", json=failing, headers=ocu.auth())
    assert r.status_code == 422 and "fails its certificate" in r.json()["detail"]
    assert httpx.get(ocu.url + "/api/plan").json()["k"] == 3
    bad = {**cfg, "n": 7}
    r = httpx.post(ocu.url + "/api/plan", json=bad, headers=ocu.auth())
    assert r.status_code == 422 and "divide" in r.text


def test_a_plan_beyond_what_can_be_flown_is_refused_and_the_service_stays_whole(
    ocu: OcuProcess,
) -> None:
    """A radius of 1e9 m became the live plan (vertex 0 on another continent), and then
    /api/drones and /api/safety answered 500; k = 10^4 took 2.7 GB and no answer in 90 s."""
    before = httpx.get(ocu.url + "/api/plan").json()
    cfg = {
        "k": 4, "n": 8, "site": {"lat": 40.0, "lon": -74.0}, "low_m": 30.0, "high_m": 110.0,
        "area": {"center": {"lat": 40.004, "lon": -74.0}, "radius_m": 250.0},
    }  # fmt: skip
    for change, code, says in (
        ({"area": {**cfg["area"], "radius_m": 1e9}}, 422, "no drone flies that far"),
        ({"k": 10_000, "n": 20_000}, 422, "the most drones one plan holds"),
        ({"site": {"lat": -40.0, "lon": 100.0}}, 422, "beyond reach_m"),
    ):
        r = httpx.post(ocu.url + "/api/plan", json={**cfg, **change}, headers=ocu.auth())
        assert r.status_code == code and says in r.text, r.text
    assert httpx.get(ocu.url + "/api/plan").json()["plan_id"] == before["plan_id"]
    for path in ("/api/drones", "/api/safety", "/api/coverage"):
        assert httpx.get(ocu.url + path).status_code == 200, path


def _listening(port: int) -> set[str]:
    """Local addresses (hex, as /proc/net/tcp writes them) listening on ``port``."""
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            addr, _, p = local.partition(":")
            if state == "0A" and int(p, 16) == port:  # 0A: LISTEN
                out.add(addr)
    return out


def test_the_service_listens_on_loopback_only(ocu: OcuProcess) -> None:
    assert _listening(ocu.port) == {"0100007F"}  # 127.0.0.1, nothing else


def test_every_changing_route_refuses_a_request_without_the_token(ocu: OcuProcess) -> None:
    """Read from the OpenAPI schema, so a route added later is covered too."""
    schema = httpx.get(ocu.url + "/openapi.json").json()
    changing = [
        (method, path)
        for path, ops in schema["paths"].items()
        for method in ops
        if method.upper() not in ("GET", "HEAD", "OPTIONS") and path != "/api/session"
    ]  # the page's login checks the token itself, and its logout only ends the caller's session
    assert len(changing) >= 7  # the plan, the edit and five commands
    r = httpx.post(ocu.url + "/api/session", json={"token": "not-the-token"})
    assert r.status_code == 401 and "set-cookie" not in r.headers
    before = httpx.get(ocu.url + "/api/events", params={"after": 0, "limit": 5000}).json()
    for method, path in changing:
        url = ocu.url + path.replace("{cell}", "0").replace("{vertex}", "1")
        for headers in ({}, {"Authorization": "Bearer not-the-token"}):
            r = httpx.request(method.upper(), url, json={}, headers=headers)
            assert r.status_code == 401, (method, path, r.status_code, r.text)
            assert r.json()["detail"]
    after = httpx.get(ocu.url + "/api/events", params={"after": 0, "limit": 5000}).json()
    assert after == before  # nothing happened


def _strict_json(text: str) -> object:
    """JSON as the standard has it: NaN and Infinity are not JSON."""

    def refuse(name: str) -> object:
        raise ValueError(f"{name} is not JSON")

    return json.loads(text, parse_constant=refuse)


def test_non_finite_numbers_are_422_with_a_valid_json_body(ocu: OcuProcess) -> None:
    """NaN or Infinity in an edit (Python clients send them) was a 500 whose body was not JSON."""
    url = ocu.url + "/api/plan/cells/0/vertices/1"
    headers = {**ocu.auth(), "Content-Type": "application/json"}
    for raw in ('{"lat": NaN, "lon": 1.0}', '{"lat": 40.0, "lon": Infinity}', '{"lat": -Infinity}'):
        r = httpx.post(url, content=raw, headers=headers)
        assert r.status_code == 422, (raw, r.status_code, r.text)
        body = _strict_json(r.text)
        assert isinstance(body, dict) and body["detail"][0]["msg"], body
    assert httpx.get(ocu.url + "/api/plan").json()["edits"] == []  # nothing changed


def test_a_polygon_over_rest_is_geojson_never_a_server_path(
    ocu: OcuProcess, tmp_path: Path
) -> None:
    """A REST plan whose area polygon is a path used to make the server open that file."""
    secret = tmp_path / "secret.geojson"
    secret.write_text(
        '{"type": "Polygon", "coordinates": [[[-74, 40], [-74, 40.01], [-73.99, 40]]]}'
    )
    cfg = {
        "k": 3, "n": 6, "site": {"lat": 40.0, "lon": -74.0}, "low_m": 30.0, "high_m": 110.0,
        "area": {"polygon_geojson": str(secret)},
    }  # fmt: skip
    before = httpx.get(ocu.url + "/api/plan").json()["plan_id"]
    r = httpx.post(ocu.url + "/api/plan", json=cfg, headers=ocu.auth())
    assert r.status_code == 422 and "not a path" in r.json()["detail"], r.text
    assert httpx.get(ocu.url + "/api/plan").json()["plan_id"] == before


def test_the_token_is_checked_before_the_body_and_bodies_are_capped(ocu: OcuProcess) -> None:
    """A client without the token gets 401 before its body is read; with the token, a body
    over the cap is 413, whether it declares its length or streams in chunks."""
    url = ocu.url + "/api/plan"
    big = b'{"k": 3, "pad": "' + b"x" * (3 << 20) + b'"}'
    r = httpx.post(url, content=big, headers={"Content-Type": "application/json"})
    assert r.status_code == 401 and "token" in r.json()["detail"]
    headers = {**ocu.auth(), "Content-Type": "application/json"}
    r = httpx.post(url, content=big, headers=headers)
    assert r.status_code == 413 and "larger than" in r.json()["detail"]

    def chunks() -> Iterator[bytes]:
        for _ in range(48):
            yield b"x" * 65536

    r = httpx.post(url, content=chunks(), headers=headers)  # no Content-Length: chunked
    assert r.status_code == 413
    assert httpx.get(ocu.url + "/api/health").json()["status"] == "ok"  # still serving
    small = httpx.post(url, json={"k": "three"}, headers=ocu.auth())  # under the cap: parsed
    assert small.status_code == 422
