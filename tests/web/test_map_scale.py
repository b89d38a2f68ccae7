"""The operator's map with 1000 live drones in 200 cells (issue 15), in a real headless Chromium:
four sitl processes of 250 stand-in vehicles each (one MAVLink link each, told apart by
``?id_offset=``), every vehicle on its pad, streaming telemetry to a real ``ocu serve``.

The page draws a swarm this large on canvases, not one DOM marker per drone; this test checks
that it does (every drone drawn, no per-drone element, a bounded drone table, vertices draggable
once zoomed in) and measures how busy the page's main thread is while the stream runs: the
figure of issue 15 is under 30 %, written to ``artifacts/map_scale.json`` and checked here."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from ocu.config import load_mission
from ocu.demo import free_block, free_udp_ports
from ocu.planning.plan import build_plan
from tests.service.ocu_process import OcuProcess, wait_for
from tests.web.test_map_page import ARTIFACTS, CHROMIUM, DRIVER, pytestmark  # noqa: F401

webdriver = pytest.importorskip("selenium.webdriver")
from selenium.webdriver.chrome.service import Service  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
MISSION = ROOT / "configs" / "cells1000.toml"
PER_LINK = 250  #: vehicles per sitl process and MAVLink link (system ids are 8-bit)
BUSY_MAX = 0.30  #: the page's main thread busy at most this share of the time (issue 15)
FRAMES = 16  #: stream frames measured over (8 s at the page's 0.5 s period)


class Swarm:
    def __init__(self, ocu: OcuProcess, sitls: list[subprocess.Popen[bytes]], drones: int) -> None:
        self.ocu, self.sitls, self.drones = ocu, sitls, drones


@pytest.fixture(scope="module")
def swarm(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Swarm]:
    work = tmp_path_factory.mktemp("scale")
    plan = build_plan(load_mission(MISSION))
    pads = plan.pads_geodetic()
    k = plan.drones
    links = -(-k // PER_LINK)
    outs = free_udp_ports(links)
    base = free_block(10 * PER_LINK * links)
    sitls: list[subprocess.Popen[bytes]] = []
    bound = []
    ocu = None
    try:
        for j in range(links):
            first, count = j * PER_LINK, min(PER_LINK, k - j * PER_LINK)
            homes = pads[first : first + count, :2].tolist()
            vehicles = [{"sysid": i + 1, "home": [*homes[i], 0.0]} for i in range(count)]
            bound += [f'"{first + i}" = {1000 * j + i + 1}' for i in range(count)]
            cfg = work / f"sitl_{j}.json"
            cfg.write_text(json.dumps({"vehicle": vehicles}))
            log = (work / f"sitl_{j}.log").open("ab")
            sitls.append(
                subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "sitl",
                        "--config",
                        str(cfg),
                        "--base-port",
                        str(base + 10 * PER_LINK * j),
                        "--out",
                        f"127.0.0.1:{outs[j]}",
                    ],
                    stdout=log,
                    stderr=subprocess.STDOUT,
                )
            )
        config = work / "mission.toml"
        config.write_text(MISSION.read_text() + "\n[service.airframes]\n" + "\n".join(bound) + "\n")
        mavlink = [f"udpin:127.0.0.1:{outs[j]}?id_offset={1000 * j}" for j in range(links)]
        ocu = OcuProcess(config, work / "ocu.sqlite", mavlink=mavlink)
        ocu.start(timeout=90)
        wait_for(
            f"the OCU hears all {k} airframes",
            lambda: len(httpx.get(ocu.url + "/api/drones", timeout=10).json()["airframes"]) >= k,
            120,
            period=1.0,
        )
        yield Swarm(ocu, sitls, k)
    finally:
        if ocu is not None:
            ocu.stop()
        for p in sitls:
            p.terminate()
        for p in sitls:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture(scope="module")
def driver(swarm: Swarm, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    profile = tmp_path_factory.mktemp("chromium-scale")
    for arg in (
        "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-dev-shm-usage", f"--user-data-dir={profile}", "--window-size=1400,900",
    ):  # fmt: skip
        opts.add_argument(arg)
    d = webdriver.Chrome(options=opts, service=Service(DRIVER))
    d.set_page_load_timeout(60)
    d.set_script_timeout(30)
    try:
        d.get(swarm.ocu.url + "/")
        yield d
    finally:
        d.quit()


def _scale(driver: Any) -> dict[str, Any]:
    got: dict[str, Any] = (
        driver.execute_script(
            "return window.ocuMap && window.ocuMap.state.plan ? window.ocuMap.scale() : null"
        )
        or {}
    )
    return got


def _task_seconds(driver: Any) -> tuple[float, float]:
    """(main-thread task time, timestamp), both in seconds, from Chrome's own counters."""
    metrics = driver.execute_cdp_cmd("Performance.getMetrics", {})["metrics"]
    by = {m["name"]: m["value"] for m in metrics}
    return float(by["TaskDuration"]), float(by["Timestamp"])


def test_a_thousand_drones_are_drawn_on_a_canvas_and_the_page_stays_idle(
    swarm: Swarm, driver: Any
) -> None:
    wait_for(
        "every drone drawn", lambda: _scale(driver).get("drawn") == swarm.drones, 120, period=0.5
    )
    got = _scale(driver)
    assert got["large"] and got["markers"] == 0  # no DOM marker per drone
    assert got["dots"] == sum(
        c["n"] for c in httpx.get(swarm.ocu.url + "/api/plan").json()["cells"]
    )
    assert 0 < got["rows"] <= 100  # the table: the drones in trouble, then those in view
    elements = driver.execute_script("return document.querySelectorAll('#map *').length")
    assert elements < 600, elements  # (one element per drone or vertex would be thousands)

    driver.execute_cdp_cmd("Performance.enable", {"timeDomain": "timeTicks"})
    frames0 = got["frames"]
    busy0, at0 = _task_seconds(driver)
    wall0 = time.monotonic()
    wait_for(
        f"{FRAMES} stream frames drawn",
        lambda: _scale(driver)["frames"] - frames0 >= FRAMES,
        120,
        period=0.5,
    )
    busy1, at1 = _task_seconds(driver)
    frames = _scale(driver)["frames"] - frames0
    share = (busy1 - busy0) / (at1 - at0)
    figure = {
        "drones": swarm.drones, "frames": frames, "seconds": round(at1 - at0, 2),
        "wall_s": round(time.monotonic() - wall0, 2), "main_thread_busy": round(share, 3),
        "per_frame_ms": round(1e3 * (busy1 - busy0) / max(frames, 1), 1),
    }  # fmt: skip
    ARTIFACTS.mkdir(exist_ok=True)
    (ARTIFACTS / "map_scale.json").write_text(json.dumps(figure, indent=1) + "\n")
    print("map at scale:", figure)
    assert _scale(driver)["drawn"] == swarm.drones
    assert share < BUSY_MAX, figure


def test_zoomed_in_the_vertices_in_view_are_draggable(swarm: Swarm, driver: Any) -> None:
    plan = httpx.get(swarm.ocu.url + "/api/plan").json()
    v = plan["cells"][7]["vertices"][0]
    driver.execute_script(
        "window.ocuMap.map.setView([arguments[0], arguments[1]], 18)", v["lat"], v["lon"]
    )
    wait_for("editable vertices in view", lambda: 0 < _scale(driver)["editable"] <= 150, 10)
    assert driver.execute_script(
        'return !!document.querySelector(\'.vtx[data-cell="7"][data-vertex="0"]\')'
    )
    # zoomed in, few drones are in view: each is drawn with its label, the rest are not drawn
    assert _scale(driver)["drawn"] < swarm.drones
    driver.execute_script("window.ocuMap.map.setZoom(12)")
    wait_for(
        "no editable vertex at the whole swarm's zoom", lambda: _scale(driver)["editable"] == 0, 10
    )
