"""``ocu plan --export DIR``: GeoJSON, plan.json, QGroundControl ``.plan`` and ``QGC WPL 110``
missions per drone, and the PNG; plus the waypoint table they are built from.

The WPL files are read back with pymavlink's own loader, and every waypoint is checked against
the plan's vertex positions and against the flying rules written out by hand here.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import matplotlib.colors as mcolors
import matplotlib.image as mimage
import numpy as np
import pymap3d
import pytest
from pymavlink import mavutil, mavwp
from typer.testing import CliRunner

from ocu.cli import app
from ocu.config import load_mission
from ocu.planning.plan import build_plan
from ocu.planning.waypoint_table import waypoint_table

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "configs" / "example.toml"
SITE = (40.0, -74.0)
LOW, HIGH, Z_PAD = 30.0, 110.0, 0.0  # the example's altitudes

NAV_WAYPOINT, NAV_TAKEOFF, DO_JUMP = 16, 22, 177
FRAME_GLOBAL, FRAME_RELATIVE = 0, 3
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
# GeoJSON leg ends are written from the flat ENU plane: a point at altitude lies a few mm to
# cm off its vertex's lat/lon near the site (see the far-site xfail below), so allow ~10 cm
LEG_TOL = 1e-6


def run_ocu(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    exe = Path(sys.executable).parent / "ocu"
    return subprocess.run(
        [str(exe), *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
        env={**os.environ, "PYTHONHASHSEED": "0"},
    )


class Export:
    """One exported plan: its folder, the JSON summary and the mission's shape."""

    def __init__(self, folder: Path, stdout: str) -> None:
        self.dir = folder
        self.stdout = stdout
        self.doc: dict[str, Any] = json.loads((folder / "plan.json").read_text())
        cell = self.doc["cells"][0]
        self.k: int = cell["k"]
        self.n: int = cell["n"]
        self.low: float = cell["low_m"]
        self.high: float = cell["high_m"]
        self.vertices = np.array([[v["lat"], v["lon"]] for v in cell["vertices"]])
        self.pads = {p["drone"]: (p["lat"], p["lon"]) for p in self.doc["pads"]["positions"]}

    def geojson(self) -> dict[str, Any]:
        doc: dict[str, Any] = json.loads((self.dir / "plan.geojson").read_text())
        return doc

    def features(self, role: str) -> list[dict[str, Any]]:
        return [f for f in self.geojson()["features"] if f["properties"]["role"] == role]

    def vertex_of(self, lat: float, lon: float, tol: float = 1e-7) -> int:
        """The vertex at (lat, lon): it must be one of the plan's, to ``tol`` degrees."""
        d = np.abs(self.vertices - np.array([lat, lon])).max(axis=1)
        j = int(np.argmin(d))
        assert d[j] < tol, (lat, lon, d[j])
        return j


def load_wpl(path: Path) -> list[Any]:
    """Every item of a ``QGC WPL 110`` file, read by pymavlink's own loader (mavwp).

    mavwp builds its messages from mavutil's current dialect module but picks MAVLink 1 or 2
    from the MAVLINK20 variable at call time. If a test module set MAVLINK20 after mavutil was
    imported the two disagree and every load fails, so reselect the dialect to match first.
    """
    if ("v20" in mavutil.mavlink.__name__) != bool(mavutil.mavlink20()):
        mavutil.set_dialect(mavutil.current_dialect)
    loader = mavwp.MAVWPLoader()
    count = loader.load(str(path))
    assert count == loader.count()
    return [loader.wp(s) for s in range(count)]


def drone_cycle(i: int, k: int, n: int) -> list[tuple[int, int]]:
    """The flying rules by hand: i^1 (i+1)^2 (i+k)^1 (i+k+1)^2 ... (vertex, level)."""
    out = []
    for s in range(n // k):
        out += [((i + s * k) % n, 1), ((i + s * k + 1) % n, 2)]
    return out


@pytest.fixture(scope="module")
def example(tmp_path_factory: pytest.TempPathFactory) -> Export:
    """The example mission exported by the real console script."""
    folder = tmp_path_factory.mktemp("example") / "out"
    res = run_ocu(["plan", "-c", str(EXAMPLE), "--export", str(folder)], cwd=folder.parent)
    assert res.returncode == 0, res.stderr
    return Export(folder, res.stdout)


@pytest.fixture(scope="module")
def k3n9(tmp_path_factory: pytest.TempPathFactory) -> Export:
    """G_9(1, 2) at another bearing, exported in process."""
    folder = tmp_path_factory.mktemp("k3n9") / "out"
    args = ["plan", "-c", str(EXAMPLE), "--k", "3", "--n", "9", "--bearing", "40"]
    res = CliRunner().invoke(app, [*args, "--json", "--export", str(folder)])
    assert res.exit_code == 0, res.exception
    return Export(folder, res.stdout)


@pytest.fixture(params=["example", "k3n9"])
def exported(request: pytest.FixtureRequest) -> Export:
    out: Export = request.getfixturevalue(request.param)
    return out


# -- the folder ------------------------------------------------------------------------------------
def test_export_writes_exactly_the_documented_files(exported: Export) -> None:
    expected = {"plan.geojson", "plan.json", "plan.png"}
    for g in range(exported.k):
        expected |= {f"drone_{g}.plan", f"drone_{g}.waypoints"}
    assert {p.name for p in exported.dir.iterdir()} == expected


def test_text_run_reports_what_it_wrote(example: Export) -> None:
    written = len(list(example.dir.iterdir()))
    assert f"wrote {written} files to {example.dir}" in " ".join(example.stdout.split())


def test_json_run_keeps_stdout_pure_json_equal_to_plan_json(k3n9: Export) -> None:
    assert json.loads(k3n9.stdout) == k3n9.doc


def test_failing_plan_writes_no_mission_files_and_says_so(tmp_path: Path) -> None:
    out = tmp_path / "out"
    res = run_ocu(
        ["plan", "-c", str(EXAMPLE), "--k", "10", "--n", "20", "--export", str(out)], tmp_path
    )
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    assert f"not exporting to {out}: the plan fails its certificate" in res.stderr
    assert res.stderr.strip().splitlines()[-1].startswith("error: FAIL")
    assert not out.exists() or not any(out.iterdir())


def test_export_onto_a_file_is_a_clean_error(tmp_path: Path) -> None:
    target = tmp_path / "taken"
    target.write_text("not a folder")
    res = run_ocu(["plan", "-c", str(EXAMPLE), "--export", str(target)], tmp_path)
    assert "Traceback" not in res.stderr
    assert res.returncode == 2
    assert res.stderr.strip().splitlines()[-1].startswith("error: ")


# -- plan.geojson ----------------------------------------------------------------------------------
def test_geojson_holds_every_role(exported: Export) -> None:
    gj = exported.geojson()
    assert gj["type"] == "FeatureCollection"
    roles = [f["properties"]["role"] for f in gj["features"]]
    k, n = exported.k, exported.n
    assert roles.count("area") == 1 and roles.count("maintenance_site") == 1
    assert roles.count("vertex") == n and roles.count("pad") == k
    assert roles.count("min_clearance") == 1
    assert roles.count("leg") == 2 * n + 2 * k  # a1 + a2, and a takeoff + a transit per drone
    assert set(roles) == {"area", "maintenance_site", "vertex", "leg", "pad", "min_clearance"}


def test_geojson_points_are_lon_lat_alt(exported: Export) -> None:
    (site,) = exported.features("maintenance_site")
    assert site["geometry"] == {"type": "Point", "coordinates": [SITE[1], SITE[0], 0.0]}
    for f in exported.features("vertex"):
        j = f["properties"]["vertex"]
        lon, lat = f["geometry"]["coordinates"]
        assert (lat, lon) == pytest.approx(tuple(exported.vertices[j]), abs=1e-8)
        # low by drone j mod k, high by drone (j - 1) mod k: two distinct drones
        assert f["properties"]["low_drone"] == j % exported.k
        assert f["properties"]["high_drone"] == (j - 1) % exported.k
    for f in exported.features("pad"):
        lon, lat, alt = f["geometry"]["coordinates"]
        assert (lat, lon) == pytest.approx(exported.pads[f["properties"]["drone"]], abs=1e-8)
        assert alt == pytest.approx(Z_PAD, abs=0.1)


def test_geojson_legs_are_the_arcs_of_the_circulant(exported: Export) -> None:
    k, n = exported.k, exported.n
    seen: dict[str, set[int]] = {"a1": set(), "a2": set()}
    per_drone = dict.fromkeys(range(k), 0)
    for f in exported.features("leg"):
        p = f["properties"]
        if p["kind"] not in seen:
            continue
        (lon0, lat0, alt0), (lon1, lat1, alt1) = f["geometry"]["coordinates"]
        tail, head = (
            exported.vertex_of(lat0, lon0, LEG_TOL),
            exported.vertex_of(lat1, lon1, LEG_TOL),
        )
        if p["kind"] == "a1":  # j^1 -> (j+1)^2, climbing, flown by drone j mod k
            assert head == (tail + 1) % n and p["drone"] == tail % k
            assert (alt0, alt1) == pytest.approx((exported.low, exported.high), abs=0.1)
            assert p["label"] == f"{tail}^1->{head}^2"
        else:  # j^2 -> (j+k-1)^1, descending, flown by drone (j-1) mod k
            assert head == (tail + k - 1) % n and p["drone"] == (tail - 1) % k
            assert (alt0, alt1) == pytest.approx((exported.high, exported.low), abs=0.1)
            assert p["label"] == f"{tail}^2->{head}^1"
        assert tail not in seen[p["kind"]]
        seen[p["kind"]].add(tail)
        per_drone[p["drone"]] += 1
    assert seen == {"a1": set(range(n)), "a2": set(range(n))}  # all 2n arcs, once each
    assert set(per_drone.values()) == {2 * n // k}  # equal cycles


def test_geojson_access_legs_join_each_pad_to_its_first_waypoint(exported: Export) -> None:
    legs = [
        f for f in exported.features("leg") if f["properties"]["kind"] in ("takeoff", "transit")
    ]
    for g in range(exported.k):
        mine = {
            f["properties"]["kind"]: f["geometry"]["coordinates"]
            for f in legs
            if f["properties"]["drone"] == g
        }
        assert set(mine) == {"takeoff", "transit"}
        pad_lat, pad_lon = exported.pads[g]
        (lo0, la0, z0), (lo1, la1, z1) = mine["takeoff"]
        assert (la0, lo0, la1, lo1) == pytest.approx((pad_lat, pad_lon) * 2, abs=LEG_TOL)
        assert (z0, z1) == pytest.approx((Z_PAD, exported.low), abs=0.1)  # straight up
        (lo0, la0, z0), (lo1, la1, z1) = mine["transit"]
        assert (la0, lo0) == pytest.approx((pad_lat, pad_lon), abs=LEG_TOL)
        assert exported.vertex_of(la1, lo1, LEG_TOL) == g  # to g^1, level at L
        assert (z0, z1) == pytest.approx((exported.low, exported.low), abs=0.1)


def test_geojson_marks_the_minimum_clearance_pair(exported: Export) -> None:
    (mark,) = exported.features("min_clearance")
    c = exported.doc["clearance"]
    assert mark["properties"]["distance_m"] == pytest.approx(c["min_m"])
    assert mark["properties"]["legs"] == c["closest"]["legs"]
    assert mark["properties"]["ok"] is True
    (lon0, lat0, alt0), (lon1, lat1, alt1) = mark["geometry"]["coordinates"]
    a = pymap3d.geodetic2enu(lat0, lon0, alt0, *SITE, 0.0)
    b = pymap3d.geodetic2enu(lat1, lon1, alt1, *SITE, 0.0)
    assert math.dist(a, b) == pytest.approx(c["min_m"], abs=5e-3)  # 1e-9 deg, 1 mm rounding


def test_geojson_area_is_the_circle_the_plan_sits_on(exported: Export) -> None:
    (area,) = exported.features("area")
    assert area["geometry"]["type"] == "Polygon"
    ring = area["geometry"]["coordinates"][0]
    assert ring[0] == ring[-1] and len(ring) > 16
    ctr = exported.doc["cells"][0]["center"]
    c = np.array(pymap3d.geodetic2enu(ctr["lat"], ctr["lon"], 0.0, *SITE, 0.0)[:2])
    for lon, lat in ring:
        e, n, _ = pymap3d.geodetic2enu(lat, lon, 0.0, *SITE, 0.0)
        assert math.dist((e, n), c) == pytest.approx(exported.doc["radius_m"], abs=0.05)


def test_geojson_altitudes_are_relative_to_home_far_from_the_site(tmp_path: Path) -> None:
    out = tmp_path / "far"
    args = ["plan", "-c", str(EXAMPLE), "--center", "40.09,-74.0", "--reach", "12000"]
    args += ["--export", str(out)]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.exception
    gj = json.loads((out / "plan.geojson").read_text())
    for f in gj["features"]:
        p = f["properties"]
        if p["role"] == "leg" and p["kind"] in ("a1", "a2"):
            alts = [pt[2] for pt in f["geometry"]["coordinates"]]
            want = [LOW, HIGH] if p["kind"] == "a1" else [HIGH, LOW]
            assert alts == pytest.approx(want, abs=0.5), (p["label"], alts)
        if p["role"] == "pad":
            assert f["geometry"]["coordinates"][2] == pytest.approx(Z_PAD, abs=0.5)


# -- QGC WPL 110 -----------------------------------------------------------------------------------
def test_drone_0_of_g8_flies_the_worked_sequence(example: Export) -> None:
    assert drone_cycle(0, 4, 8) == [(0, 1), (1, 2), (4, 1), (5, 2)]
    cycle = load_wpl(example.dir / "drone_0.waypoints")[2:-1]
    got = [(example.vertex_of(w.x, w.y), 1 if w.z == LOW else 2) for w in cycle]
    assert got == [(0, 1), (1, 2), (4, 1), (5, 2)]
    assert [w.z for w in cycle] == [LOW, HIGH, LOW, HIGH]


def test_wpl_files_load_in_pymavlink_as_looping_missions(exported: Export) -> None:
    k, n = exported.k, exported.n
    for g in range(k):
        path = exported.dir / f"drone_{g}.waypoints"
        assert path.read_text().splitlines()[0] == "QGC WPL 110"
        wps = load_wpl(path)
        assert len(wps) == 2 * n // k + 3
        assert [w.seq for w in wps] == list(range(len(wps)))
        home, takeoff, *cycle, jump = wps
        # seq 0 is home (ArduPilot), current = 1; no other item is current
        assert (home.current, home.command, home.frame) == (1, NAV_WAYPOINT, FRAME_GLOBAL)
        assert (home.x, home.y, home.z) == pytest.approx((*SITE, 0.0))
        assert all(w.current == 0 for w in wps[1:])
        # takeoff at the drone's own pad, to L above home
        assert (takeoff.command, takeoff.frame) == (NAV_TAKEOFF, FRAME_RELATIVE)
        assert (takeoff.x, takeoff.y) == pytest.approx(exported.pads[g], abs=1e-7)
        assert takeoff.z == pytest.approx(exported.low)
        # the cycle by the flying rules, at the plan's vertex positions, L for ^1 and H for ^2
        want = drone_cycle(g, k, n)
        assert len(cycle) == len(want)
        for w, (j, level) in zip(cycle, want, strict=True):
            assert (w.command, w.frame) == (NAV_WAYPOINT, FRAME_RELATIVE)
            assert (w.x, w.y) == pytest.approx(tuple(exported.vertices[j]), abs=1e-7)
            assert w.z == pytest.approx(exported.low if level == 1 else exported.high)
        # DO_JUMP back to the first cycle waypoint, forever
        assert jump.command == DO_JUMP
        assert (jump.param1, jump.param2) == (2.0, -1.0)
        assert wps[int(jump.param1)] is cycle[0]


def test_the_exported_missions_fly_every_arc_exactly_once(exported: Export) -> None:
    k, n = exported.k, exported.n
    arcs: list[tuple[tuple[int, int], tuple[int, int]]] = []
    for g in range(k):
        route = [
            (exported.vertex_of(w.x, w.y), 1 if w.z == exported.low else 2)
            for w in load_wpl(exported.dir / f"drone_{g}.waypoints")[2:-1]
        ]
        assert route[0] == (g, 1)  # starts, and loops back to, g^1
        arcs += list(zip(route, route[1:] + route[:1], strict=True))
    for (a, la), (b, lb) in arcs:  # a1 climbs one step, a2 descends k - 1 steps
        assert (la, lb, b) in ((1, 2, (a + 1) % n), (2, 1, (a + k - 1) % n)), (a, la, b, lb)
    assert len(arcs) == len(set(arcs)) == 2 * n
    waypoints = [w for arc in arcs for w in arc[:1]]
    assert sorted(waypoints) == sorted((j, lv) for j in range(n) for lv in (1, 2))


# -- QGroundControl .plan --------------------------------------------------------------------------
def test_qgc_plan_matches_the_wpl_and_jumps_by_do_jump_id(exported: Export) -> None:
    for g in range(exported.k):
        doc = json.loads((exported.dir / f"drone_{g}.plan").read_text())
        assert doc["fileType"] == "Plan"
        mission = doc["mission"]
        assert mission["plannedHomePosition"] == pytest.approx([*SITE, 0.0])
        assert mission["cruiseSpeed"] == exported.doc["round"]["cruise_speed_mps"]
        items = mission["items"]
        assert [it["doJumpId"] for it in items] == list(range(1, len(items) + 1))
        wpl = load_wpl(exported.dir / f"drone_{g}.waypoints")[1:]  # home is no .plan item
        assert [it["command"] for it in items] == [w.command for w in wpl]
        for it, w in zip(items[:-1], wpl[:-1], strict=True):
            assert it["type"] == "SimpleItem" and it["frame"] == w.frame
            lat, lon, alt = it["params"][4:7]
            assert (lat, lon, alt) == pytest.approx((w.x, w.y, w.z), abs=1e-7)
            assert it["Altitude"] == pytest.approx(alt)
        jump = items[-1]
        assert jump["command"] == DO_JUMP
        first = items[1]  # the first cycle waypoint g^1, right after the takeoff
        assert first["command"] == NAV_WAYPOINT
        assert tuple(first["params"][4:6]) == pytest.approx(tuple(exported.vertices[g]))
        assert jump["params"][0] == first["doJumpId"] and jump["params"][1] == -1


# -- plan.png --------------------------------------------------------------------------------------
def test_png_is_a_real_plot_coloured_by_drone(exported: Export) -> None:
    path = exported.dir / "plan.png"
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 20_000
    img = mimage.imread(path)
    assert img.shape[0] >= 400 and img.shape[1] >= 400
    hsv = mcolors.rgb_to_hsv(img[..., :3])
    vivid = hsv[..., 1] > 0.4
    hues = np.bincount((hsv[..., 0][vivid] * 36).astype(int) % 36, minlength=36)
    assert int((hues >= 150).sum()) >= exported.k  # one colour per drone at least
    rgb = img[..., :3]
    red = (rgb[..., 0] > 0.9) & (rgb[..., 1] < 0.1) & (rgb[..., 2] < 0.1)
    assert int(red.sum()) > 50  # the minimum-clearance pair is marked


# -- the waypoint table the missions come from -----------------------------------------------------
def test_waypoint_table_follows_the_documented_order() -> None:
    plan = build_plan(load_mission(EXAMPLE))
    table = waypoint_table(plan)
    k, n = 4, 8
    assert len(table) == 1 + 2 * n + k
    assert [it.seq for it in table.items] == list(range(len(table)))
    home = table.items[0]
    assert (home.seq, home.name, home.lat, home.lon, home.alt) == (0, "home", *SITE, 0.0)
    latlon = plan.vertex_latlon(0)
    for j in range(n):
        lo, hi = table.items[1 + 2 * j], table.items[2 + 2 * j]
        assert table.low_seq(j) == 1 + 2 * j and table.high_seq(j) == 2 + 2 * j
        assert (lo.name, lo.alt, hi.name, hi.alt) == (f"c0 {j}^1", LOW, f"c0 {j}^2", HIGH)
        assert (lo.lat, lo.lon) == (hi.lat, hi.lon) == pytest.approx(tuple(latlon[j]), abs=1e-12)
    pads = plan.pads_geodetic()
    for g in range(k):
        pad = table.items[1 + 2 * n + g]
        assert table.pad_seq(g) == 1 + 2 * n + g
        assert (pad.name, pad.alt) == (f"pad {g}", Z_PAD)
        assert (pad.lat, pad.lon) == pytest.approx(tuple(pads[g, :2]), abs=1e-12)
    # the table is identical for every drone: nothing in it depends on a swarm ID
    assert waypoint_table(plan) == table
