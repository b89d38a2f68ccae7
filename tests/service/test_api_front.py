"""The front door of a real ``ocu serve`` process: host names, security headers, the page's
session cookie, the API docs served from the package, and the limits on hostile connections."""

from __future__ import annotations

import gzip
import json
import re
import socket
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.service.ocu_process import OcuProcess, wait_for

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "example.toml"
HEADER_TIMEOUT_S = 1.0
MAX_STREAMS = 3


@pytest.fixture(scope="module")
def ocu(tmp_path_factory: pytest.TempPathFactory) -> Iterator[OcuProcess]:
    env = {
        "OCU_HTTP_HEADER_TIMEOUT_S": str(HEADER_TIMEOUT_S),
        "OCU_MAX_STREAMS": str(MAX_STREAMS),
        "OCU_ALLOWED_HOSTS": '["ocu.field.lan"]',
    }
    proc = OcuProcess(EXAMPLE, tmp_path_factory.mktemp("front") / "state.sqlite", env=env)
    yield proc.start()
    proc.stop()


def test_only_the_configured_host_names_are_answered(ocu: OcuProcess) -> None:
    """A DNS-rebinding page reaches 127.0.0.1 under its own name: it gets nothing."""
    for host in ("evil.example", "evil.example:80", "127.0.0.1.evil.example"):
        r = httpx.get(ocu.url + "/api/plan", headers={"Host": host})
        assert r.status_code == 400, (host, r.text)
        assert "allowed_hosts" in r.json()["detail"] and "k" not in r.json()
    for host in (f"127.0.0.1:{ocu.port}", f"localhost:{ocu.port}", "ocu.field.lan", "[::1]:1"):
        assert httpx.get(ocu.url + "/api/plan", headers={"Host": host}).status_code == 200, host


def test_every_answer_carries_a_policy_without_inline_script(ocu: OcuProcess) -> None:
    for path in ("/", "/api/health", "/docs", "/static/app.js", "/api/nope"):
        r = httpx.get(ocu.url + path)
        csp = r.headers.get("content-security-policy", "")
        directives = dict(d.strip().split(" ", 1) for d in csp.split(";") if d.strip())
        assert directives.get("script-src") == "'self'", (path, csp)
        assert "unsafe" not in csp and directives.get("frame-ancestors") == "'none'", csp
        assert r.headers["x-content-type-options"] == "nosniff"


def test_the_page_session_is_an_httponly_cookie_that_counts_only_from_the_page(
    ocu: OcuProcess,
) -> None:
    r = httpx.post(ocu.url + "/api/session", json={"token": ocu.token})
    assert r.status_code == 204, r.text
    cookie = r.headers["set-cookie"]
    assert re.search(r"(?i)httponly", cookie) and re.search(r"(?i)samesite=strict", cookie)
    value = r.cookies["ocu_session"]
    assert value and ocu.token not in cookie  # the cookie is not the token
    own = {"Cookie": f"ocu_session={value}", "Origin": ocu.url}
    url = ocu.url + "/api/commands/land-now"
    assert httpx.post(url, json={}, headers=own).status_code == 200  # no drone flies: nothing
    assert httpx.get(ocu.url + "/api/session", headers=own).json()["authenticated"] is True
    for origin in (None, "http://127.0.0.1:3000", "null"):  # another local page, or none
        headers = {"Cookie": f"ocu_session={value}"} | ({"Origin": origin} if origin else {})
        r = httpx.post(url, json={}, headers=headers)
        assert r.status_code == 401 and "Origin" in r.json()["detail"], (origin, r.text)
    forged = {"Cookie": "ocu_session=" + "0" * 64, "Origin": ocu.url}
    assert httpx.post(url, json={}, headers=forged).status_code == 401
    r = httpx.delete(ocu.url + "/api/session")
    assert r.status_code == 204 and 'ocu_session=""' in r.headers["set-cookie"]


def test_the_api_docs_load_nothing_from_another_origin(ocu: OcuProcess) -> None:
    """A field laptop has no internet, and no other origin's script may run beside the page."""
    html = httpx.get(ocu.url + "/docs").text
    refs = re.findall(r'(?:src|href)="([^"]+)"', html)
    assert refs and all(u.startswith("/static/") for u in refs), refs
    for u in refs:
        assert httpx.get(ocu.url + u).status_code == 200, u
    assert "SwaggerUIBundle" in httpx.get(ocu.url + "/static/docs.js").text
    assert "<script>" not in html  # inline script would be refused by the policy anyway
    assert httpx.get(ocu.url + "/redoc").status_code == 404  # ReDoc came from a CDN


def _closed(s: socket.socket) -> bool:
    """Has the server closed ``s`` (what it sent before is read and dropped)?"""
    try:
        while data := s.recv(4096):
            del data
        return True
    except TimeoutError:
        return False
    except ConnectionResetError:
        return True


def test_idle_and_half_sent_connections_are_closed(ocu: OcuProcess) -> None:
    """Connections that never finish a request head used to stay open forever (400 of them,
    never closed, were found by the probe)."""
    socks = []
    try:
        for i in range(150):
            s = socket.create_connection(("127.0.0.1", ocu.port), timeout=5)
            if i % 3 == 1:
                s.sendall(b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\n")  # no end of head
            elif i % 3 == 2:
                s.sendall(b"POST /api/plan HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 99")
            s.settimeout(0.01)
            socks.append(s)
        still = set(range(len(socks)))

        def all_closed() -> bool:
            still.difference_update([i for i in still if _closed(socks[i])])
            return not still

        wait_for("the server to close every one", all_closed, 60)
        assert httpx.get(ocu.url + "/api/health", timeout=10).status_code == 200
    finally:
        for s in socks:
            s.close()


def test_a_body_that_does_not_come_is_a_408(ocu: OcuProcess) -> None:
    with socket.create_connection(("127.0.0.1", ocu.port), timeout=30) as s:
        s.sendall(
            b"POST /api/plan HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
            + f"Authorization: Bearer {ocu.token}\r\nContent-Length: 50\r\n\r\n{{".encode()
        )
        answer = b""
        while chunk := s.recv(4096):  # the server closes after its answer
            answer += chunk
    assert answer.startswith(b"HTTP/1.1 408"), answer
    assert b"did not arrive" in answer


def test_live_streams_are_capped_and_a_closed_one_frees_its_place(ocu: OcuProcess) -> None:
    with httpx.Client(timeout=10) as client:
        streams = [
            client.stream("GET", ocu.url + "/api/stream?period=0.1") for _ in range(MAX_STREAMS)
        ]
        opened = [s.__enter__() for s in streams]
        try:
            assert all(r.status_code == 200 for r in opened)
            for r in opened:
                next(r.iter_lines())  # each is really streaming
            extra = httpx.get(ocu.url + "/api/stream", timeout=10)
            assert extra.status_code == 503 and "max_streams" in extra.json()["detail"]
        finally:
            for s in streams:
                s.__exit__(None, None, None)

    def one_more() -> bool:
        with httpx.stream("GET", ocu.url + "/api/stream", timeout=10) as r:
            return r.status_code == 200

    wait_for("a place free again", one_more, 20)


def test_large_documents_go_gzip_encoded_to_a_client_that_takes_gzip(ocu: OcuProcess) -> None:
    """The plan (and, with a swarm, the drones document) is sent compressed to a browser, the
    same bytes to everyone, and as it is to a client that does not take gzip."""
    with socket.create_connection(("127.0.0.1", ocu.port), timeout=5) as s:
        for encoding in ("gzip, deflate, br", "identity", "gzip;q=0"):
            s.sendall(
                f"GET /api/plan HTTP/1.1\r\nHost: 127.0.0.1\r\nAccept-Encoding: {encoding}\r\n"
                "\r\n".encode()
            )
            head, body = _read_response(s)
            assert head.get("vary") == "Accept-Encoding", head
            plan = gzip.decompress(body) if head.get("content-encoding") == "gzip" else body
            assert json.loads(plan)["k"] > 0
            gzipped = head.get("content-encoding") == "gzip"
            assert gzipped == (encoding.startswith("gzip,")), (encoding, head)
            if gzipped:
                assert len(body) < len(plan) / 2


def _read_response(s: socket.socket) -> tuple[dict[str, str], bytes]:
    """One HTTP/1.1 answer with a Content-Length, as it came over the socket (no decoding)."""
    data = b""
    while b"\r\n\r\n" not in data:
        data += s.recv(65536)
    raw, _, body = data.partition(b"\r\n\r\n")
    lines = raw.decode().split("\r\n")
    head = {k.lower(): v.strip() for k, _, v in (line.partition(":") for line in lines[1:])}
    while len(body) < int(head["content-length"]):
        body += s.recv(65536)
    return head, body
