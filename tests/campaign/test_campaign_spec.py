"""The campaign file's draws: inside their ranges, replayable, and what `ocu soak` parses."""

from __future__ import annotations

import json
import math
import shlex
import shutil
from pathlib import Path
from typing import Any

import typer
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ocu.cli
from ocu.campaign.spec import FIGURES, PAIRS, Campaign, load_campaign

MISSION = Path(__file__).resolve().parents[2] / "configs" / "example.toml"
SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)

Soak = dict[str, Any]  # a [soak] table as Python values


def toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)  # "1e-05", "0.1", "3.0": every one a TOML float
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(v)


def write_campaign(
    path: Path, soak: Soak, *, runs: int = 5, seed: int = 1, mission: str | None = None, **more: Any
) -> Path:
    lines = ["[campaign]", f"mission = {json.dumps(mission or str(MISSION))}"]
    lines += [f"runs = {runs}", f"seed = {seed}"]
    lines += [f"{k} = {toml_value(v)}" for k, v in more.items()]
    lines += ["", "[soak]", *(f"{k} = {toml_value(v)}" for k, v in soak.items())]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def soak_click_command() -> Any:
    """`ocu soak` as its click command (typer carries its own click: typed loosely)."""
    group: Any = typer.main.get_command(ocu.cli.app)
    return group.commands["soak"]


SOAK = soak_click_command()


# --- strategies: a valid [soak] table ----------------------------------------------------------


def _float_in(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(min_value=lo, max_value=min(hi, 1e6), allow_nan=False, allow_infinity=False)


@st.composite
def figure(draw: st.DrawFn, name: str) -> Any:
    lo, hi, whole = FIGURES[name]
    if whole:
        one: st.SearchStrategy[Any] = st.integers(int(lo), int(hi))
    else:
        one = _float_in(lo, hi) | st.integers(math.ceil(lo), int(min(hi, 1e6)))
    if draw(st.booleans()):
        return draw(one)
    a, b = draw(one), draw(one)
    return [min(a, b), max(a, b)]


@st.composite
def pair(draw: st.DrawFn, name: str) -> list[float]:
    a, b = draw(_float_in(PAIRS[name], 1e4)), draw(_float_in(PAIRS[name], 1e4))
    return [min(a, b), max(a, b)]


LAUNCH = st.sampled_from(["schedule", "random"])


@st.composite
def soak_tables(draw: st.DrawFn) -> Soak:
    soak: Soak = {}
    for name in FIGURES:
        if name != "spares" and draw(st.booleans()):
            soak[name] = draw(figure(name))
    if draw(st.booleans()):
        # `ocu soak` refuses fewer spares than kills (its --kills is 1 when not given)
        kills = soak.get("kills", 1)
        least = max(kills) if isinstance(kills, list) else kills
        a, b = sorted(draw(st.integers(least, 1000)) for _ in range(2))
        soak["spares"] = a if draw(st.booleans()) else [a, b]
    for name in PAIRS:
        if draw(st.booleans()):
            soak[name] = draw(pair(name))
    if draw(st.booleans()):
        soak["launch"] = draw(LAUNCH | st.lists(LAUNCH, min_size=1, max_size=3))
    for name in ("signing", "rotation"):
        if draw(st.booleans()):
            soak[name] = draw(st.booleans())
    return soak


def _ends(value: Any) -> tuple[float, float]:
    return (value[0], value[1]) if isinstance(value, list) else (value, value)


def check_draw_in_ranges(options: dict[str, Any], soak: Soak) -> None:
    assert isinstance(options["seed"], int) and 1 <= options["seed"] < 2**31
    for name, (_lo, _hi, whole) in FIGURES.items():
        if name not in soak:
            if name in ("minutes", "speedup"):  # the campaign's own defaults
                assert options[name] == {"minutes": 10.0, "speedup": 20.0}[name]
            else:  # left to `ocu soak`'s default
                assert name not in options
            continue
        lo, hi = _ends(soak[name])
        got = options[name]
        if whole:
            assert type(got) is int, (name, got)
        else:
            assert type(got) is float, (name, got)
        assert lo <= got <= hi, (name, got, soak[name])
    for name in PAIRS:
        if name in soak:
            assert options[name] == tuple(float(x) for x in soak[name])
        else:
            assert name not in options
    if "launch" in soak:
        choices = [soak["launch"]] if isinstance(soak["launch"], str) else soak["launch"]
        assert options["launch"] in choices
    else:
        assert "launch" not in options
    for name in ("signing", "rotation"):
        assert options.get(name) == soak.get(name)


# --- properties --------------------------------------------------------------------------------


@SETTINGS
@given(soak=soak_tables(), seed=st.integers(-(2**40), 2**40), index=st.integers(0, 10_000))
def test_every_draw_lies_within_its_range(
    tmp_path: Path, soak: Soak, seed: int, index: int
) -> None:
    c = load_campaign(write_campaign(tmp_path / "c.toml", soak, seed=seed))
    check_draw_in_ranges(c.draw(index).options, soak)
    check_draw_in_ranges(c.draw(0).options, soak)


def test_ranges_with_more_decimals_than_a_draw_keeps_are_still_respected(tmp_path: Path) -> None:
    # a draw is rounded to 3 decimals; it must not be rounded out of a narrow range
    soak = {"wind": [0.12345, 0.12349], "minutes": [1.0004, 1.0006], "loss": [99.9999, 100.0]}
    c = load_campaign(write_campaign(tmp_path / "c.toml", soak, runs=50))
    for i in range(50):
        check_draw_in_ranges(c.draw(i).options, soak)


@SETTINGS
@given(soak=soak_tables(), seed=st.integers(-1000, 1000), runs=st.integers(1, 30))
def test_draws_depend_on_the_campaign_seed_and_index_alone(
    tmp_path: Path, soak: Soak, seed: int, runs: int
) -> None:
    a = load_campaign(write_campaign(tmp_path / "a.toml", soak, seed=seed, runs=runs))
    again = load_campaign(write_campaign(tmp_path / "a.toml", soak, seed=seed, runs=runs))
    # more runs, another timeout, retries and CPUs, another file: the same first draws
    (tmp_path / "elsewhere").mkdir(exist_ok=True)
    longer = load_campaign(
        write_campaign(
            tmp_path / "elsewhere" / "b.toml", soak, seed=seed, runs=runs + 70,
            timeout_s=123.0, retries=3, cpus_per_run=2.5,
        )
    )  # fmt: skip
    for i in range(runs):
        assert a.draw(i) == again.draw(i) == longer.draw(i)
        assert a.draw(i).replay() == longer.draw(i).replay()
    # and a draw does not depend on which draws were made before it
    assert longer.draw(runs + 5) == load_campaign(tmp_path / "elsewhere" / "b.toml").draw(runs + 5)


def test_another_campaign_seed_draws_other_conditions(tmp_path: Path) -> None:
    soak = {"wind": [0.0, 8.0], "kills": [0, 1000]}
    one = load_campaign(write_campaign(tmp_path / "a.toml", soak, seed=1))
    two = load_campaign(write_campaign(tmp_path / "b.toml", soak, seed=2))
    assert [one.draw(i).seed for i in range(20)] != [two.draw(i).seed for i in range(20)]
    assert [one.draw(i).options["wind"] for i in range(20)] != [
        two.draw(i).options["wind"] for i in range(20)
    ]


@settings(
    max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(seed=st.integers(-(2**40), 2**40))
def test_different_runs_get_different_seeds(tmp_path: Path, seed: int) -> None:
    c = load_campaign(write_campaign(tmp_path / "c.toml", {}, seed=seed, runs=500))
    seeds = [c.draw(i).seed for i in range(c.runs)]
    assert len(set(seeds)) == len(seeds)


def test_a_range_actually_varies_across_runs(tmp_path: Path) -> None:
    soak = {"wind": [0.0, 8.0], "kills": [0, 2], "launch": ["schedule", "random"]}
    c = load_campaign(write_campaign(tmp_path / "c.toml", soak, runs=60))
    draws = [c.draw(i).options for i in range(c.runs)]
    assert len({d["wind"] for d in draws}) > 50
    assert {d["kills"] for d in draws} == {0, 1, 2}
    assert {d["launch"] for d in draws} == {"schedule", "random"}


def _parsed(args: list[str]) -> dict[str, Any]:
    assert args[0] == "soak"
    ctx = SOAK.make_context("soak", args[1:], resilient_parsing=False)
    return dict(ctx.params)


@SETTINGS
@given(soak=soak_tables(), seed=st.integers(-1000, 1000), index=st.integers(0, 1000))
def test_soak_args_parse_with_ocu_soak_into_the_drawn_options(
    tmp_path: Path, soak: Soak, seed: int, index: int
) -> None:
    c = load_campaign(write_campaign(tmp_path / "c.toml", soak, seed=seed))
    spec = c.draw(index)
    params = _parsed(spec.soak_args())
    assert Path(params["config"]) == MISSION
    for name, value in spec.options.items():
        assert name in params, name
        got = params[name]
        assert got == value and type(got) is type(value), (name, got, value)
    workdir = tmp_path / "runs" / "0001"
    with_workdir = _parsed(spec.soak_args(workdir))
    assert Path(with_workdir["workdir"]) == workdir
    assert {k: with_workdir[k] for k in spec.options} == {k: params[k] for k in spec.options}


@SETTINGS
@given(soak=soak_tables(), index=st.integers(0, 1000))
def test_replay_is_the_ocu_soak_command_of_the_run(tmp_path: Path, soak: Soak, index: int) -> None:
    c = load_campaign(write_campaign(tmp_path / "c.toml", soak))
    spec = c.draw(index)
    words = shlex.split(spec.replay())
    assert words[:4] == ["ocu", "soak", "--config", str(MISSION)]
    assert words[1:] == spec.soak_args()
    assert _parsed(words[1:])["seed"] == spec.seed


def test_a_relative_mission_is_resolved_against_the_campaign_file(tmp_path: Path) -> None:
    (tmp_path / "missions").mkdir()
    shutil.copy(MISSION, tmp_path / "missions" / "m.toml")
    (tmp_path / "campaigns").mkdir()
    c: Campaign = load_campaign(
        write_campaign(tmp_path / "campaigns" / "c.toml", {"wind": 3}, mission="../missions/m.toml")
    )
    want = (tmp_path / "missions" / "m.toml").resolve()
    assert c.mission == want and c.mission.is_absolute()
    assert c.draw(0).replay().startswith(f"ocu soak --config {shlex.quote(str(want))} ")


def test_the_example_campaign_loads_and_draws_its_stated_ranges() -> None:
    path = Path(__file__).resolve().parents[2] / "configs" / "campaign.toml"
    c = load_campaign(path)
    assert c.runs == 40 and c.mission == MISSION
    # the default timeout: three times the longest flight at the slowest speedup, plus 300 s
    assert c.timeout_s == 3 * 60 * 10 / 20 + 300
    for i in range(c.runs):
        o = c.draw(i).options
        assert 0.0 <= o["wind"] <= 8.0 and 10.0 <= o["loss"] <= 40.0
        assert o["kills"] in (0, 1) and o["link_cuts"] in range(4)
        assert o["gps_noise"] == (0.1, 0.4)
