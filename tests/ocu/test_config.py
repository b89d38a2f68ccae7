"""Mission configuration: ``load_mission``, ``MissionConfig``, ``LatLon.parse`` and the CLI path.

A bad mission must be refused with a message that names the field and says how to fix it, the
same way from a TOML file, from overrides and from ``ocu plan`` flags.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from pydantic import ValidationError
from typer.testing import CliRunner

from ocu.cli import app
from ocu.config import LatLon, MissionConfig, load_mission
from ocu.errors import ConfigError, OcuError

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "configs" / "example.toml"

FULL: dict[str, Any] = {  # the example mission as overrides, no file
    "k": 4,
    "n": 8,
    "site": {"lat": 40.0, "lon": -74.0},
    "area.center": {"lat": 40.004, "lon": -74.0},
    "area.radius_m": 250.0,
    "low_m": 30.0,
    "high_m": 110.0,
}


def refused(path: Path | None = None, **overrides: Any) -> str:
    """The ConfigError message for a mission that must be refused."""
    values = {k.replace("__", "."): v for k, v in overrides.items()}
    with pytest.raises(ConfigError) as info:
        load_mission(path, values if path else {**FULL, **values})
    return str(info.value)


def example_with(tmp_path: Path, old: str, new: str) -> Path:
    text = EXAMPLE.read_text(encoding="utf-8")
    assert old in text, old
    path = tmp_path / "mission.toml"
    path.write_text(text.replace(old, new), encoding="utf-8")
    return path


def cli_error(args: list[str]) -> OcuError:
    """The error ``ocu plan ARGS`` stops with (in process; ``main`` prints it and exits 2)."""
    res = CliRunner().invoke(app, ["plan", *args])
    assert isinstance(res.exception, OcuError), (res.exit_code, res.exception, res.stdout)
    return res.exception


# -- the example file ------------------------------------------------------------------------------
def test_example_file_loads_with_every_field() -> None:
    cfg = load_mission(EXAMPLE)
    assert isinstance(cfg, MissionConfig)
    assert (cfg.k, cfg.n) == (4, 8)
    assert (cfg.low_m, cfg.high_m, cfg.ceiling_m) == (30.0, 110.0, 120.0)
    assert cfg.site == LatLon(lat=40.0, lon=-74.0)
    assert cfg.area.center == LatLon(lat=40.004, lon=-74.0) and cfg.area.radius_m == 250.0
    assert cfg.area.polygon_geojson is None
    assert (cfg.pads.layout, cfg.pads.offset_m, cfg.pads.altitude_m) == ("radial", 20.0, 0.0)
    assert (cfg.cruise_speed_mps, cfg.climb_speed_mps, cfg.descent_speed_mps) == (8.0, 2.5, 1.5)
    assert cfg.requirement_m == pytest.approx(5.0 + 2 * 2.0)  # separation + 2 x corridor


def test_overrides_replace_file_values_and_none_keeps_them() -> None:
    cfg = load_mission(
        EXAMPLE,
        {"k": 5, "n": 10, "area.radius_m": 300.0, "pads.layout": "site", "low_m": None},
    )
    assert (cfg.k, cfg.n, cfg.area.radius_m, cfg.pads.layout) == (5, 10, 300.0, "site")
    assert cfg.low_m == 30.0  # None means "not given on the command line"
    assert cfg.area.center == LatLon(lat=40.004, lon=-74.0)  # siblings of an override stay


def test_overrides_alone_make_the_same_mission_as_the_file() -> None:
    assert load_mission(None, FULL) == load_mission(EXAMPLE)


def test_a_file_without_the_mission_table_is_read_the_same(tmp_path: Path) -> None:
    flat = EXAMPLE.read_text(encoding="utf-8").replace("[mission]\n", "")
    flat = flat.replace("[mission.", "[")
    path = tmp_path / "flat.toml"
    path.write_text(flat, encoding="utf-8")
    assert load_mission(path) == load_mission(EXAMPLE)


def test_a_relative_polygon_path_is_read_beside_the_mission_file(tmp_path: Path) -> None:
    folder = tmp_path / "missions"
    folder.mkdir()
    ring = [[-74.003, 40.002], [-73.997, 40.002], [-73.997, 40.008], [-74.003, 40.008]]
    poly = {"type": "Polygon", "coordinates": [[*ring, ring[0]]]}
    (folder / "area.geojson").write_text(json.dumps(poly), encoding="utf-8")
    text = EXAMPLE.read_text(encoding="utf-8")
    text = text.replace("center = { lat = 40.0040, lon = -74.0000 }\nradius_m = 250.0", "")
    text = text.replace("[mission.area]", '[mission.area]\npolygon_geojson = "area.geojson"')
    mission = folder / "mission.toml"
    mission.write_text(text, encoding="utf-8")
    cfg = load_mission(mission)
    assert cfg.area.polygon_geojson == (folder / "area.geojson").resolve()
    # the CLI, run from another folder, finds it too
    res = CliRunner().invoke(app, ["plan", "-c", str(mission), "--json"])
    assert res.exit_code == 0, res.exception
    assert 250.0 < json.loads(res.stdout)["radius_m"] < 260.0  # half the narrow side, ~256 m


def test_mission_config_is_immutable() -> None:
    cfg = load_mission(EXAMPLE)
    with pytest.raises(ValidationError):
        cfg.k = 5  # type: ignore[misc]


# -- the method's constraints ----------------------------------------------------------------------
@pytest.mark.parametrize("k", [2, 1, 0, -3])
def test_fewer_than_three_drones_is_refused(k: int) -> None:
    msg = refused(k=k, n=8)
    assert re.search(r"\bk\b", msg) and "greater than or equal to 3" in msg, msg


@pytest.mark.parametrize(("k", "n"), [(3, 8), (4, 6), (5, 7), (4, 10), (6, 20), (7, 50), (3, 7)])
def test_k_not_dividing_n_suggests_multiples_of_k_that_work(k: int, n: int) -> None:
    msg = refused(k=k, n=n)
    assert f"k = {k} must divide n = {n}" in msg, msg
    hint = msg.split("try n =", 1)
    assert len(hint) == 2, msg
    suggested = [int(x) for x in re.findall(r"\d+", hint[1])]
    assert suggested, msg
    below, above = (n // k) * k, (n // k + 1) * k
    for s in suggested:
        assert s % k == 0 and s > k and s in (below, above), (s, msg)
        assert load_mission(None, {**FULL, "k": k, "n": s}).n == s  # the hint is accepted
    assert above in suggested  # the next multiple always works


@pytest.mark.parametrize(("k", "n"), [(4, 4), (5, 3), (3, 0), (6, -6)])
def test_n_not_above_k_is_refused_with_a_working_hint(k: int, n: int) -> None:
    msg = refused(k=k, n=n)
    assert f"n = {n} must be greater than k = {k}" in msg, msg
    m = re.search(r"try n = (\d+)", msg)
    assert m is not None, msg
    assert load_mission(None, {**FULL, "k": k, "n": int(m.group(1))}).n == int(m.group(1))


@pytest.mark.parametrize(("low", "high"), [(110.0, 110.0), (50.0, 40.0)])
def test_low_must_be_below_high(low: float, high: float) -> None:
    msg = refused(low_m=low, high_m=high)
    assert f"low_m = {low}" in msg and f"high_m = {high}" in msg and "below" in msg, msg


def test_low_must_be_above_the_ground() -> None:
    msg = refused(low_m=0.0)
    assert "low_m = 0.0" in msg and "above the ground" in msg, msg


def test_high_above_the_ceiling_is_refused() -> None:
    msg = refused(high_m=130.0)
    assert "high_m = 130.0" in msg and "ceiling_m = 120.0" in msg, msg


def test_pad_above_the_low_altitude_is_refused(tmp_path: Path) -> None:
    path = example_with(tmp_path, "altitude_m = 0.0", "altitude_m = 30.5")
    msg = refused(path)
    assert str(path) in msg and "30.5" in msg and "low_m = 30.0" in msg, msg
    assert "pads.altitude_m" in msg  # names the field to fix
    # Z = L is allowed: the takeoff leg then has zero length
    assert load_mission(example_with(tmp_path, "altitude_m = 0.0", "altitude_m = 30.0"))


@pytest.mark.parametrize(
    ("field", "value"),
    [("low_m", math.nan), ("high_m", math.inf), ("area.radius_m", -math.inf), ("k", math.nan)],
)
def test_non_finite_overrides_are_refused_by_name(field: str, value: float) -> None:
    msg = refused(EXAMPLE, **{field: value})
    assert field in msg and "finite" in msg, msg


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("low_m = 30.0", "low_m = nan", "low_m"),
        ("radius_m = 250.0", "radius_m = inf", "area.radius_m"),
        ("separation_m = 5.0", "separation_m = -inf", "separation_m"),
    ],
)
def test_non_finite_file_values_are_refused_by_name(
    tmp_path: Path, old: str, new: str, field: str
) -> None:
    msg = refused(example_with(tmp_path, old, new))
    assert f"{field}: Input should be a finite number" in msg, msg


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("separation_m", 0.0),
        ("corridor_m", -1.0),
        ("cruise_speed_mps", 0.0),
        ("area.radius_m", -5.0),
        ("ceiling_m", 0.0),
    ],
)
def test_out_of_range_numbers_name_their_field(field: str, value: float) -> None:
    msg = refused(EXAMPLE, **{field: value})
    assert msg.startswith(f"invalid mission in {EXAMPLE}: {field}: Input should be"), msg


def test_a_misspelt_field_is_named_with_what_is_missing(tmp_path: Path) -> None:
    msg = refused(example_with(tmp_path, "high_m = 110.0", "hieght_m = 110.0"))
    assert "hieght_m: Extra inputs are not permitted" in msg, msg
    assert "high_m: Field required" in msg, msg


def test_an_empty_file_lists_every_required_field(tmp_path: Path) -> None:
    path = tmp_path / "empty.toml"
    path.write_text("", encoding="utf-8")
    msg = refused(path)
    for field in ("k", "n", "site", "area", "low_m", "high_m"):
        assert f"{field}: Field required" in msg, msg


def test_the_area_needs_exactly_one_shape() -> None:
    both = refused(area__polygon_geojson="area.geojson")
    assert "either center + radius_m or polygon_geojson, not both" in both, both
    with pytest.raises(ConfigError) as info:
        load_mission(None, {k: v for k, v in FULL.items() if k != "area.radius_m"})
    assert "center and radius_m" in str(info.value)


def test_a_missing_file_and_malformed_toml_are_named(tmp_path: Path) -> None:
    missing = refused(tmp_path / "nope.toml")
    assert missing == f"mission file {tmp_path / 'nope.toml'} does not exist"
    bad = tmp_path / "bad.toml"
    bad.write_text('[mission]\nk = 4\nn = "8\n', encoding="utf-8")
    msg = refused(bad)
    assert msg.startswith(f"mission file {bad} is not valid TOML") and "line 3" in msg, msg


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "odd.toml"
    path.write_text(text, encoding="utf-8")
    return path


SITE_AND_AREA = (
    "[mission.site]\nlat = 40.0\nlon = -74.0\n"
    "[mission.area]\ncenter = { lat = 40.004, lon = -74.0 }\nradius_m = 250.0\n"
)
ODD_SHAPES = [  # valid TOML whose tables have the wrong type
    ("mission-is-a-number", "mission = 5\n", {}),
    ("area-is-a-number", "[mission]\nk = 4\nn = 8\nlow_m = 30.0\nhigh_m = 110.0\narea = 5\n", {}),
    (
        "pads-is-a-string-with-a-pads-flag",
        "[mission]\nk = 4\nn = 8\nlow_m = 30.0\nhigh_m = 110.0\npads = 'x'\n" + SITE_AND_AREA,
        {"pads.layout": "site"},
    ),
]


@pytest.mark.parametrize(("case", "text", "overrides"), ODD_SHAPES, ids=[c[0] for c in ODD_SHAPES])
def test_a_table_of_the_wrong_type_is_a_config_error(
    tmp_path: Path, case: str, text: str, overrides: dict[str, Any]
) -> None:
    with pytest.raises(ConfigError) as info:
        load_mission(_write(tmp_path, text), overrides)
    assert "mission" in str(info.value) or "area" in str(info.value) or "pads" in str(info.value)


def test_a_table_of_the_wrong_type_exits_2_without_a_traceback(tmp_path: Path) -> None:
    path = _write(tmp_path, ODD_SHAPES[1][1])
    exe = Path(sys.executable).parent / "ocu"
    res = subprocess.run(
        [str(exe), "plan", "-c", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
        env={**os.environ, "PYTHONHASHSEED": "0"},
    )
    assert "Traceback" not in res.stderr
    assert res.returncode == 2 and res.stderr.startswith("error: ")


# -- LatLon.parse ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("text", "lat", "lon"),
    [
        ("40.2,-74.05", 40.2, -74.05),
        (" 40.2 , -74.05 ", 40.2, -74.05),
        ("90,180", 90.0, 180.0),
        ("-90,-180", -90.0, -180.0),
        ("1e1,2", 10.0, 2.0),
    ],
)
def test_latlon_parse_accepts_degrees(text: str, lat: float, lon: float) -> None:
    assert LatLon.parse(text) == LatLon(lat=lat, lon=lon)


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("40.2", "is not LAT,LON (example: 40.2,-74.05)"),
        ("1,2,3", "is not LAT,LON (example: 40.2,-74.05)"),
        ("", "is not LAT,LON"),
        ("north,west", "is not LAT,LON with numbers"),
        ("90.0001,0", "lat: Input should be less than or equal to 90"),
        ("-90.5,0", "lat: Input should be greater than or equal to -90"),
        ("0,180.5", "lon: Input should be less than or equal to 180"),
        ("0,-181", "lon: Input should be greater than or equal to -180"),
        ("nan,0", "lat: Input should be a finite number"),
        ("0,inf", "lon: Input should be a finite number"),
    ],
)
def test_latlon_parse_refuses_with_the_reason(text: str, says: str) -> None:
    with pytest.raises(ConfigError) as info:
        LatLon.parse(text)
    assert says in str(info.value), str(info.value)
    assert repr(text) in str(info.value)  # quotes what the operator typed


def test_latlon_rejects_out_of_range_in_a_file(tmp_path: Path) -> None:
    msg = refused(example_with(tmp_path, "lat = 40.0000", "lat = 95.0"))
    assert "site.lat: Input should be less than or equal to 90" in msg, msg


# -- the same rules through the CLI ----------------------------------------------------------------
@pytest.mark.parametrize(
    ("flags", "overrides"),
    [
        (["--k", "3", "--n", "8"], {"k": 3, "n": 8}),
        (["--k", "4", "--n", "4"], {"n": 4}),
        (["--low", "120"], {"low_m": 120.0}),
        (["--high", "125"], {"high_m": 125.0}),
        (["--radius", "nan"], {"area.radius_m": math.nan}),
        (["--pads", "stacked"], {"pads.layout": "stacked"}),
        (["--speed", "0"], {"cruise_speed_mps": 0.0}),
    ],
)
def test_cli_flags_are_validated_like_the_loader(
    flags: list[str], overrides: dict[str, Any]
) -> None:
    err = cli_error(["-c", str(EXAMPLE), *flags])
    assert isinstance(err, ConfigError)
    assert str(err) == refused(EXAMPLE, **{k.replace(".", "__"): v for k, v in overrides.items()})


@pytest.mark.parametrize(
    ("flag", "value", "says"),
    [
        ("--site", "91,-74", "--site: '91,-74': lat: Input should be less than or equal to 90"),
        ("--center", "40,-181", "--center: '40,-181': lon: Input should be greater than or equal"),
        ("--center", "40.004", "--center: '40.004' is not LAT,LON"),
        ("--site", "nan,-74", "--site: 'nan,-74': lat: Input should be a finite number"),
    ],
)
def test_cli_lat_lon_errors_name_the_flag(flag: str, value: str, says: str) -> None:
    err = cli_error(["-c", str(EXAMPLE), flag, value])
    assert str(err).startswith(says), str(err)


def test_cli_without_a_mission_says_what_to_give() -> None:
    err = cli_error(["--low", "30"])
    assert "give --config FILE or the mission as flags" in str(err)
    partial = cli_error(["--k", "4", "--n", "8"])
    for field in ("site", "area", "low_m", "high_m"):
        assert f"{field}: Field required" in str(partial), str(partial)


def test_polygon_flag_replaces_the_files_circle(tmp_path: Path) -> None:
    ring = [[-74.003, 40.002], [-73.997, 40.002], [-73.997, 40.008], [-74.003, 40.008]]
    poly = tmp_path / "area.geojson"
    poly.write_text(json.dumps({"type": "Polygon", "coordinates": [[*ring, ring[0]]]}))
    res = CliRunner().invoke(app, ["plan", "-c", str(EXAMPLE), "--polygon", str(poly), "--json"])
    assert res.exception is None, res.exception
    assert 250.0 < json.loads(res.stdout)["radius_m"] < 260.0


# -- bounds: what can be flown and checked --------------------------------------------------------
@pytest.mark.parametrize(
    ("overrides", "says"),
    [
        ({"k": 100_000_000, "n": 200_000_000}, "k = 100000000 is more than 1000, the most"),
        ({"k": 4, "n": 4000}, "n = 4000 is more than 2000, the most vertices"),
        ({"area.radius_m": 1e9}, "radius_m = 1e+09 is more than 20000 m"),
        ({"cruise_speed_mps": 500.0}, "cruise_speed_mps: Input should be less than or equal"),
        ({"high_m": 5000.0, "ceiling_m": 9000.0}, "less than or equal to 1000"),
    ],
)
def test_fields_beyond_what_can_be_flown_or_checked_are_refused_saying_why(
    overrides: dict[str, Any], says: str
) -> None:
    """k = 10^8 took 3 GB before it was refused, a radius of 1e9 m became the live plan."""
    assert says in refused(EXAMPLE, **{k.replace(".", "__"): v for k, v in overrides.items()})


def test_the_largest_mission_allowed_is_checked_quickly_enough_to_stay_allowed() -> None:
    """K_MAX and N_MAX are what the certificate checks in about a second; they must build."""
    from ocu.config import K_MAX, N_MAX
    from ocu.planning.plan import build_plan

    cfg = load_mission(EXAMPLE, {"k": K_MAX, "n": N_MAX, "separation_m": 1e-4, "corridor_m": 0.0})
    assert build_plan(cfg).drones == K_MAX


@pytest.mark.parametrize("site", ["-40,100", "40.1,-74"])
def test_a_site_farther_than_the_drones_reach_is_refused(site: str) -> None:
    """`--site -40,100 --center 40,-74` (the other side of the Earth) planned happily. The
    distance said is the site to the area's far edge (WGS-84 geodesic + radius, within 0.5 %)."""
    from pymap3d.vincenty import vdist

    msg = str(cli_error(["-c", str(EXAMPLE), "--site", site, "--center", "40.004,-74"]))
    assert "beyond reach_m = 5000 m" in msg, msg
    said = re.search(r"reaches ([\d.]+) km from the maintenance site", msg)
    assert said, msg
    lat, lon = (float(x) for x in site.split(","))
    geodesic_m, _ = vdist(lat, lon, 40.004, -74.0)
    assert float(said[1]) * 1000 == pytest.approx(float(geodesic_m) + 250.0, rel=5e-3)


def test_a_polygon_reaching_beyond_the_site_reach_is_refused(tmp_path: Path) -> None:
    from ocu.planning.plan import build_plan

    far = {"type": "Polygon", "coordinates": [[[-74, 40], [-73.9, 40], [-73.9, 40.1], [-74, 40]]]}
    cfg = MissionConfig.model_validate(
        {"k": 4, "n": 8, "site": {"lat": 40.0, "lon": -74.0}, "low_m": 30.0, "high_m": 110.0,
         "area": {"polygon_geojson": far}}
    )  # fmt: skip
    with pytest.raises(OcuError, match=r"reaches 1[45]\.\d km from the maintenance site"):
        build_plan(cfg)
