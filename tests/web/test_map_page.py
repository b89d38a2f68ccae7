"""The operator's map (issue 7) in a real headless Chromium against a real demo-style stack:
sitl vehicles + one agent process each + a real ``ocu serve`` process, all on 127.0.0.1."""

from __future__ import annotations

import json
import shutil
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import quote

import httpx
import pytest

from ocu.config import load_mission
from ocu.demo import DemoStack
from ocu.soak.service import service_for
from tests.service.ocu_process import OcuProcess, wait_for

webdriver = pytest.importorskip("selenium.webdriver")
from selenium.webdriver.chrome.service import Service  # noqa: E402
from selenium.webdriver.common.action_chains import ActionChains  # noqa: E402
from selenium.webdriver.common.by import By  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "configs" / "example.toml"
ARTIFACTS = ROOT / "artifacts"
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
DRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"
SPEEDUP = 20.0
K, N = 4, 8

pytestmark = pytest.mark.skipif(
    not (Path(CHROMIUM).exists() and Path(DRIVER).exists()),
    reason="needs Debian chromium + chromium-driver (.ci/run installs them)",
)


class Page:
    def __init__(self, driver: Any, ocu: OcuProcess, demo: DemoStack) -> None:
        self.d, self.ocu, self.demo = driver, ocu, demo
        self.logs: list[dict[str, Any]] = []

    def api(self, path: str) -> Any:
        return httpx.get(self.ocu.url + path, timeout=5).json()

    def js(self, script: str, *args: Any) -> Any:
        return self.d.execute_script(script, *args)

    def kill(self, sysid: int) -> None:
        """Kill a stand-in vehicle in the air (sitl's control channel)."""
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.settimeout(2)
            s.sendto(
                json.dumps({"id": sysid, "cmd": "kill", "sysid": sysid}).encode(),
                ("127.0.0.1", self.demo.control_port),
            )
            assert json.loads(s.recv(65535))["ok"]

    def el(self, css: str) -> Any:
        return self.d.find_element(By.CSS_SELECTOR, css)

    def browser_log(self) -> list[dict[str, Any]]:
        new: list[dict[str, Any]] = self.d.get_log("browser")
        self.logs += new
        return new

    def positions(self) -> dict[int, tuple[float, float]]:
        """Drone positions as the page shows them (its drone table, fed by the stream)."""
        rows = self.js(
            "return [...document.querySelectorAll('#drones tbody tr')]"
            ".map(r => [r.dataset.drone, r.dataset.lat, r.dataset.lon])"
        )
        return {int(d): (float(lat), float(lon)) for d, lat, lon in rows if lat and lon}

    def all_moved(self, timeout: float, only: set[int] | None = None) -> bool:
        """Every one of the k drones is shown with a position, and changes it between two
        reads of the page. (Just after an OCU restart the page is live before the new OCU has
        heard every drone: wait for the positions, do not assume them.)"""
        wait_for("all k drones shown with a position", lambda: len(self.positions()) == K, timeout)
        first = {d: p for d, p in self.positions().items() if only is None or d in only}

        def moved() -> set[int]:
            now = self.positions()
            return {d for d in first if now.get(d) != first[d]}

        try:
            return bool(
                wait_for("all k drones moving on the page", lambda: moved() == set(first), timeout)
            )
        except AssertionError:
            still = sorted(set(first) - moved())
            states = {
                d["drone"]: ((d["airframe"] or {}).get("agent") or {}).get("state")
                for d in httpx.get(self.ocu.url + "/api/drones").json()["drones"]
            }
            events = [
                f"{e['kind']}: {e['message']}"
                for e in httpx.get(self.ocu.url + "/api/events?limit=300").json()
                if e.get("drone") in still
            ][-12:]
            raise AssertionError(
                f"drones {still} did not move on the page; states {states}; their events {events}"
            ) from None

    def vertex(self, j: int) -> Any:
        return self.el(f'.vtx[data-cell="0"][data-vertex="{j}"]')

    def to_pixel(self, lat: float, lon: float) -> tuple[float, float]:
        p = self.js(
            "const p = ocuMap.map.latLngToContainerPoint([arguments[0], arguments[1]]);"
            "return [p.x, p.y];",
            lat,
            lon,
        )
        return float(p[0]), float(p[1])

    def drag(self, el: Any, dx: float, dy: float) -> None:
        steps = 5
        chain = ActionChains(self.d).click_and_hold(el)
        for _ in range(steps):
            chain = chain.move_by_offset(round(dx / steps), round(dy / steps)).pause(0.05)
        chain.release().perform()

    def drag_vertex(self, j: int, dx: float, dy: float) -> tuple[str, str]:
        """Drag vertex j by (dx, dy) pixels and wait for the page's answer. Under load the map
        may redraw a marker between finding it and pressing on it (the drag then pans the map
        and nothing is sent), so an unanswered drag is tried again on a freshly found marker."""
        for attempt in range(3):
            self.js("document.getElementById('edit-msg').dataset.result = ''")
            self.drag(self.vertex(j), dx, dy)
            try:
                wait_for("edit answered", lambda: self.edit_result()[0], 8)
                return self.edit_result()
            except AssertionError:
                if attempt == 2:
                    raise
        raise AssertionError("unreachable")

    def edit_result(self) -> tuple[str, str]:
        msg = self.el("#edit-msg")
        return msg.get_attribute("data-result") or "", msg.text


@pytest.fixture(scope="module")
def page(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Page]:
    work = tmp_path_factory.mktemp("web")
    mission = load_mission(EXAMPLE)
    # batteries for the whole module: on a slow machine its minutes of wall time are an hour
    # simulated at x20, and a drone landed for energy no longer moves on the page (CI, once)
    demo = DemoStack(
        mission=mission, workdir=work, spares=1, speedup=SPEEDUP, battery_wh=[400.0]
    ).start()
    ocu = service_for(demo, EXAMPLE, work / "ocu.sqlite", lost_after_s=3.0)
    driver = None
    try:
        ocu.start()
        opts = webdriver.ChromeOptions()
        opts.binary_location = CHROMIUM
        for arg in (
            "--headless=new",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--disable-dev-shm-usage",
            f"--user-data-dir={work / 'chromium-profile'}",
            "--window-size=1400,900",
        ):
            opts.add_argument(arg)
        opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
        driver = webdriver.Chrome(options=opts, service=Service(DRIVER))
        driver.set_page_load_timeout(20)
        driver.set_script_timeout(10)
        wait_for(
            "5 airframes",
            lambda: len(httpx.get(ocu.url + "/api/drones").json()["airframes"]) == 5,
            20,
        )
        driver.get(ocu.url + "/")
        yield Page(driver, ocu, demo)
    finally:
        if driver is not None:
            driver.quit()
        ocu.stop()
        demo.stop()


def test_page_loads_with_the_plan_and_no_console_errors(page: Page) -> None:
    wait_for("stream live", lambda: page.el("#conn").get_attribute("data-state") == "live", 10)
    wait_for(
        "k drones on the map", lambda: len(page.d.find_elements(By.CSS_SELECTOR, ".drone")) == K, 10
    )
    assert page.js("return typeof L !== 'undefined' && L.version") == "1.9.4"  # the vendored copy
    assert len(page.d.find_elements(By.CSS_SELECTOR, ".vtx")) == N
    assert sorted(int(e.text) for e in page.d.find_elements(By.CSS_SELECTOR, ".vtx")) == list(
        range(N)
    )
    plan = page.api("/api/plan")
    cert = page.el("#cert")
    assert cert.get_attribute("data-ok") == "true" and "PASS" in cert.text
    assert f"{plan['clearance']['min_m']:.2f}" in cert.text
    assert page.d.find_elements(By.ID, "cert-marker"), "no marker where the minimum clearance is"
    assert page.d.find_elements(By.CSS_SELECTOR, ".site"), "no maintenance site"
    assert page.d.find_elements(By.CSS_SELECTOR, ".leaflet-control-scale"), "no scale bar"
    assert page.d.find_elements(By.CSS_SELECTOR, ".grid-label"), "no lat/lon grid"
    # arcs coloured by the drone that flies them: each drone's a1/a2 legs in its own colour
    colours = page.js(
        "return [...Array(arguments[0]).keys()].map(d => [...new Set("
        "[...document.querySelectorAll('path.leg-d' + d + '.leg-a1, path.leg-d' + d + '.leg-a2')]"
        ".map(p => p.getAttribute('stroke')))])",
        K,
    )
    assert all(len(c) == 1 for c in colours), colours
    assert len({c[0] for c in colours}) == K, colours
    flown = page.d.find_elements(By.CSS_SELECTOR, "path.leg-a1, path.leg-a2")
    assert len(flown) == 2 * N
    wait_for("events listed", lambda: page.d.find_elements(By.CSS_SELECTOR, "#events li"), 5)
    # each airframe's preflight: the stand-in's factory (ArduCopter) failsafes were set
    wait_for("every preflight shown", lambda: page.js(
        "return [...document.querySelectorAll('#drones tbody td.pf')].map(c => c.textContent)"
    ) == ["set"] * K, 30)  # fmt: skip
    assert "FS_THR_ENABLE 1 → 0" in page.el("#drones tbody td.pf").get_attribute("title")
    # this demo's MAVLink is unsigned: the page says what that means, in plain sight
    warning = page.el("#link-warning")
    wait_for("the unsigned-link warning", lambda: warning.is_displayed(), 5)
    assert "unauthenticated" in warning.text and "signing_key_file" in warning.text
    errors = [e for e in page.browser_log() if e["level"] in ("SEVERE", "WARNING")]
    assert errors == [], errors


def _in_new_tab(page: Page, path: str) -> str:
    """Open ``path`` in a new tab (the map keeps running in its own); return the map's tab."""
    home = page.d.current_window_handle
    page.d.switch_to.new_window("tab")
    page.d.get(page.ocu.url + path)
    return str(home)


def _back_to(page: Page, home: str) -> None:
    page.d.close()
    page.d.switch_to.window(home)


def test_a_crafted_link_puts_no_markup_and_no_script_on_the_page(page: Page) -> None:
    """Leaflet renders a tile layer's attribution as HTML: ?attribution=<img onerror=...> ran
    script on the OCU's origin. It is text now, and the policy refuses inline script anyway."""
    evil = '<img id="evil" src="x" onerror="window.pwned=1">'
    home = _in_new_tab(
        page, "/?tiles=/static/none/{z}/{x}/{y}.png&attribution=" + quote(evil, safe="")
    )
    try:
        wait_for("the map", lambda: page.d.find_elements(By.CSS_SELECTOR, ".vtx"), 10)
        credit = page.el(".leaflet-control-attribution")
        wait_for("the attribution", lambda: evil in credit.text, 5)  # shown as the text it is
        assert not page.d.find_elements(By.ID, "evil")
        assert page.js("return window.pwned") is None
        # script injected into the DOM by other means is refused by the policy
        page.js(
            "const s = document.createElement('script');"
            "s.textContent = 'window.inlined = 1'; document.body.appendChild(s);"
        )
        assert page.js("return window.inlined") is None
        refused = [e for e in page.browser_log() if "Content Security Policy" in e["message"]]
        assert refused, "the policy did not refuse the inline script"
    finally:
        _back_to(page, home)


def test_the_api_docs_render_from_the_package(page: Page) -> None:
    """/docs came from a CDN: blank on a laptop without internet, and foreign script beside
    the page's session. The vendored Swagger UI renders every operation, within the policy."""
    page.browser_log()  # drain
    home = _in_new_tab(page, "/docs")
    try:
        wait_for(
            "the operations listed",
            lambda: len(page.d.find_elements(By.CSS_SELECTOR, ".opblock")) >= 10,
            20,
        )
        assert "/api/commands/land-now" in page.el("#swagger-ui").text
        refused = [e for e in page.browser_log() if "Content Security Policy" in e["message"]]
        assert refused == [], refused
    finally:
        _back_to(page, home)


def test_launch_button_launches_and_k_drones_move(page: Page) -> None:
    page.el("#token").send_keys(page.ocu.token)
    page.el("#token-save").click()
    wait_for("token accepted", lambda: page.el("#token-state").text == "token set", 5)
    # the page keeps no token: an HttpOnly session cookie that no script can read
    assert page.js("return localStorage.getItem('ocu.token')") is None
    assert "ocu_session" not in page.js("return document.cookie")
    assert page.ocu.token not in page.js("return document.documentElement.outerHTML")
    assert [c["httpOnly"] for c in page.d.get_cookies() if c["name"] == "ocu_session"] == [True]
    page.el("#btn-launch-all").click()
    wait_for("launch ok", lambda: page.el("#cmd-msg").get_attribute("data-result") == "ok", 10)
    assert page.all_moved(timeout=30)
    states = {
        d["drone"]: (d["airframe"]["agent"] or {}).get("state")
        for d in page.api("/api/drones")["drones"]
    }
    assert all(s not in (None, "idle") for s in states.values()), states

    # once on their cycles, the table shows when each drone's ID next lands to change airframe
    # (the recharge rotation's forecast, as /api/rotation has it). The forecast moves as the
    # agents measure their first rounds, so the page and the API are compared at one moment:
    # the table must come to agree with the API's figure of the same instant, not any past one.
    def swap_cells() -> list[list[str]]:
        cells: list[list[str]] = page.js(
            "return [...document.querySelectorAll('#drones tbody td.swap')]"
            ".filter(c => c.textContent.endsWith('′')).map(c => [c.closest('tr').dataset.drone,"
            " c.textContent, c.title])"
        )
        return cells

    def agreeing() -> tuple[str, str, float] | None:
        cells = swap_cells()
        if not cells:
            return None
        forecast = {d["drone"]: d for d in page.api("/api/rotation")["drones"]}
        drone, text, title = cells[0]
        departs = forecast[int(drone)]["departs_in_s"]
        if departs is None:
            return None
        minutes = float(text.rstrip("′"))
        return (text, title, departs) if abs(minutes - departs / 60.0) <= 1.0 else None

    wait_for("the swap forecast in the table", swap_cells, 60)
    text, title, departs = wait_for("the table's forecast agrees with /api/rotation", agreeing, 30)
    assert "lands" in title and "min" in title, title
    assert f"in {float(text.rstrip('′')):.0f} min" in title, (text, title, departs)
    ARTIFACTS.mkdir(exist_ok=True)
    time.sleep(1.0)
    page.d.save_screenshot(str(ARTIFACTS / "web-map.png"))


def test_drag_keeping_the_certificate_is_accepted(page: Page) -> None:
    before = page.api("/api/plan")["cells"][0]["vertices"][2]
    result, text = page.drag_vertex(2, -10, 0)  # vertex 2 is the westmost: a little further out
    assert result == "accepted", text
    after = page.api("/api/plan")
    v2 = after["cells"][0]["vertices"][2]
    assert v2["lon"] < before["lon"] - 1e-6  # the server has the moved vertex
    assert after["clearance"]["ok"]
    shown = f"{after['clearance']['min_m']:.2f}"
    assert shown in text and shown in page.el("#cert").text  # the new clearance is shown
    # against where the old place is drawn now: a drag tried again (drag_vertex) may have
    # panned the map first
    ox, oy = page.to_pixel(before["lat"], before["lon"])
    nx, ny = page.to_pixel(v2["lat"], v2["lon"])
    assert nx == pytest.approx(ox - 10, abs=3) and ny == pytest.approx(oy, abs=3)


def test_drag_breaking_convexity_is_rejected_and_snaps_back(page: Page) -> None:
    plan = page.api("/api/plan")
    v2, centre = plan["cells"][0]["vertices"][2], plan["cells"][0]["center"]
    x, y = page.to_pixel(v2["lat"], v2["lon"])
    cx, cy = page.to_pixel(centre["lat"], centre["lon"])
    result, text = page.drag_vertex(2, cx - x, cy - y)
    assert result == "rejected" and "convex" in text, text
    assert page.api("/api/plan")["cells"][0]["vertices"][2] == v2  # the server kept the plan
    box = page.vertex(2).rect
    mx, my = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    map_box = page.el("#map").rect
    # the marker is back where its place is drawn now (a retried drag may have panned the map)
    x, y = page.to_pixel(v2["lat"], v2["lon"])
    assert mx - map_box["x"] == pytest.approx(x, abs=3) and my - map_box["y"] == pytest.approx(
        y, abs=3
    )


def test_lost_drone_is_shown_and_replaced_with_the_spare(page: Page) -> None:
    page.kill(2)
    lost_row = '#drones tbody tr.lost[data-drone="1"]'
    wait_for(
        "drone 1 shown lost", lambda: page.js(f"return !!document.querySelector('{lost_row}')"), 15
    )
    assert page.d.find_elements(By.CSS_SELECTOR, '.drone.lost[data-drone="1"]')
    wait_for(
        "spare offered",
        lambda: (
            page.js(
                "return [...document.querySelectorAll('#replace-sysid option')].map(o => o.value)"
            )
            == ["5"]
        ),
        5,
    )
    page.js("document.getElementById('replace-drone').value = '1'")
    page.js("document.getElementById('cmd-msg').dataset.result = ''")
    page.el("#btn-replace").click()
    wait_for("replace ok", lambda: page.el("#cmd-msg").get_attribute("data-result") == "ok", 10)
    wait_for(
        "drone 1 on airframe 5, not lost",
        lambda: page.js(
            "const r = document.querySelector('#drones tbody tr[data-drone=\"1\"]');"
            "return r && !r.classList.contains('lost') && r.cells[1].textContent === '5'"
        ),
        20,
    )


def test_page_survives_an_ocu_restart(page: Page) -> None:
    page.browser_log()  # drain
    page.ocu.kill()
    wait_for(
        "stream down", lambda: page.el("#conn").get_attribute("data-state") == "reconnecting", 10
    )
    time.sleep(1.0)
    page.ocu.start()
    wait_for(
        "stream live again", lambda: page.el("#conn").get_attribute("data-state") == "live", 15
    )

    # every drone is shown moving: the spare of the test before flies drone 1 from where it
    # stood (the site; it was once put in LAND by its fence mid-transit, which
    # tests/service/test_off_pad_launch.py now guards)
    def flying() -> set[int]:
        return {
            d["drone"] for d in httpx.get(page.ocu.url + "/api/drones").json()["drones"]
            if ((d["airframe"] or {}).get("agent") or {}).get("state") == "flying"
        }  # fmt: skip

    wait_for("the restarted OCU hears its drones flying", lambda: len(flying()) == K, 20)
    in_air = flying()
    assert page.all_moved(timeout=15, only=in_air)
    # only the refused connections while the OCU was down; no script errors
    script_errors = [e for e in page.browser_log() + page.logs if e.get("source") == "javascript"]
    assert script_errors == [], script_errors


def test_a_land_now_not_carried_out_is_never_shown_as_ok(page: Page) -> None:
    """The API answered 200 "failed: ..." for a LAND NOW no drone acknowledged, and the page
    showed a green "LAND NOW: ok". A drone whose link is gone cannot carry it out: 502, red."""
    page.kill(3)
    wait_for(
        "drone 2 shown lost",
        lambda: page.js(
            "return !!document.querySelector('#drones tbody tr.lost[data-drone=\"2\"]')"
        ),
        15,
    )
    page.js("document.getElementById('cmd-msg').dataset.result = ''")
    page.el("#btn-land-now").click()
    msg = page.el("#cmd-msg")
    wait_for("LAND NOW answered", lambda: msg.get_attribute("data-result"), 30)
    assert msg.get_attribute("data-result") == "failed", msg.text
    assert "NOT carried out" in msg.text and "drones [2]" in msg.text and ": ok" not in msg.text
    assert "bad" in msg.get_attribute("class")
