"""The campaign file: how many soaks, and the ranges each one's conditions are drawn from.

::

    [campaign]
    mission = "example.toml"   # relative to this file
    runs = 40
    seed = 1                   # run i's seed and conditions come from (seed, i): replayable
    timeout_s = 900            # wall seconds one attempt may take (default: from the ranges)
    retries = 1                # a run that ends without a report is flown again this often
    cpus_per_run = 1           # Ray CPUs one soak holds (sitl, its agents and `ocu serve`)

    [soak]                     # any `ocu soak` option; a number is fixed, [MIN, MAX] is drawn
    minutes = 10               # uniformly per run (counts as whole numbers), a list of words is
    wind = [0.0, 8.0]          # a choice; gps_noise and battery_wh are the per-airframe
    kills = [0, 2]             # [MIN, MAX] the soak itself draws from
    launch = ["schedule", "random"]

Every figure is checked here, before anything flies; a run's draws are fixed by the campaign
seed and its index alone, so a campaign of 100 runs starts with the 10 of a campaign of 10.
"""

from __future__ import annotations

import difflib
import math
import random
import shlex
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)
from pydantic_core import ErrorDetails

from ocu.errors import ConfigError

Number = float | int
Drawn = Number | tuple[Number, Number]

#: `ocu soak` figures a campaign draws: name -> (lowest, highest, whole number)
FIGURES: dict[str, tuple[float, float, bool]] = {
    "minutes": (1e-3, math.inf, False),
    "speedup": (1e-3, math.inf, False),
    "wind": (0.0, math.inf, False),
    "gust": (0.0, math.inf, False),
    "loss": (0.0, 100.0, False),
    "kills": (0, 1000, True),
    "link_cuts": (0, 1000, True),
    "lossy_links": (0, 1000, True),
    "ocu_kills": (0, 1000, True),
    "spares": (0, 1000, True),
}
PAIRS = {"gps_noise": 0.0, "battery_wh": 1e-3}  #: [MIN, MAX] given to the soak, its lowest MIN
CHOICES = {"launch": ("schedule", "random")}
SWITCHES = ("signing", "rotation")
DEFAULTS: dict[str, Any] = {"minutes": 10.0, "speedup": 20.0}  #: the rest are `ocu soak`'s


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def _is_number(x: object) -> bool:
    """A finite TOML number (not a boolean, not a string)."""
    if isinstance(x, bool):
        return False
    return (isinstance(x, float) and math.isfinite(x)) or (isinstance(x, int) and abs(x) < 2**63)


class SoakRanges(_Model):
    """The ``[soak]`` table."""

    minutes: Drawn = DEFAULTS["minutes"]
    speedup: Drawn = DEFAULTS["speedup"]
    wind: Drawn | None = None
    gust: Drawn | None = None
    loss: Drawn | None = None
    kills: Drawn | None = None
    link_cuts: Drawn | None = None
    lossy_links: Drawn | None = None
    ocu_kills: Drawn | None = None
    spares: Drawn | None = None
    gps_noise: tuple[float, float] | None = None
    battery_wh: tuple[float, float] | None = None
    launch: str | tuple[str, ...] | None = None
    signing: bool | None = None
    rotation: bool | None = None

    @field_validator(*FIGURES, mode="before")
    @classmethod
    def _drawn_shape(cls, value: Any, info: Any) -> Any:
        if value is None or _is_number(value):
            return value
        if isinstance(value, list | tuple) and len(value) == 2 and all(map(_is_number, value)):
            return value
        kind = "a whole number" if FIGURES[info.field_name][2] else "a finite number"
        raise ValueError(f"is {kind} or a [MIN, MAX] pair of them, got {value!r}")

    @field_validator(*PAIRS, mode="before")
    @classmethod
    def _pair_shape(cls, value: Any) -> Any:
        if value is None or (
            isinstance(value, list | tuple) and len(value) == 2 and all(map(_is_number, value))
        ):
            return value
        raise ValueError(f"is the per-airframe [MIN, MAX] pair of numbers, got {value!r}")

    @field_validator("launch", mode="before")
    @classmethod
    def _launch_shape(cls, value: Any) -> Any:
        if value is None or isinstance(value, str):
            return value
        if isinstance(value, list | tuple) and all(isinstance(w, str) for w in value):
            return value
        raise ValueError(f"is 'schedule' or 'random' (or a list of them), got {value!r}")

    @field_validator(*FIGURES, mode="after")
    @classmethod
    def _in_bounds(cls, value: Drawn | None, info: Any) -> Drawn | None:
        if value is None:
            return None
        lo, hi, whole = FIGURES[info.field_name]
        ends = value if isinstance(value, tuple) else (value, value)
        if ends[0] > ends[1]:
            raise ValueError(f"[MIN, MAX] needs MIN <= MAX, got {list(ends)}")
        for x in ends:
            if whole and float(x) != int(x):
                raise ValueError(f"a count is a whole number, got {x}")
            if not lo <= x <= hi:
                bound = f"at least {lo:g}" if hi == math.inf else f"within {lo:g}..{hi:g}"
                raise ValueError(f"must be {bound}, got {x}")
        return value

    @field_validator(*PAIRS, mode="after")
    @classmethod
    def _pair(cls, value: tuple[float, float] | None, info: Any) -> tuple[float, float] | None:
        if value is not None and not PAIRS[info.field_name] <= value[0] <= value[1]:
            least = "0 <= MIN" if PAIRS[info.field_name] == 0 else "0 < MIN"
            raise ValueError(
                f"is the per-airframe [MIN, MAX] with {least} <= MAX, got {list(value)}"
            )
        return value

    @field_validator("launch", mode="after")
    @classmethod
    def _launch(cls, value: str | tuple[str, ...] | None) -> str | tuple[str, ...] | None:
        words = (value,) if isinstance(value, str) else value or ()
        if isinstance(value, tuple) and not value:
            raise ValueError("a choice needs at least one of 'schedule', 'random'")
        for w in words:
            if w not in CHOICES["launch"]:
                raise ValueError(f"is 'schedule' or 'random' (or a list of them), got {w!r}")
        return value

    @model_validator(mode="after")
    def _a_spare_per_kill(self) -> SoakRanges:
        """`ocu soak` refuses fewer spares than kills: no run may draw that."""
        if self.spares is None:
            return self
        kills = self.kills if self.kills is not None else 1  # `ocu soak --kills`'s default
        most = max(kills) if isinstance(kills, tuple) else kills
        least = min(self.spares) if isinstance(self.spares, tuple) else self.spares
        if least < most:
            raise ValueError(
                f"spares (at least {least:g}) must be at least kills (up to {most:g}"
                f"{'' if self.kills is not None else ', `ocu soak` default'}): every loss "
                "needs a spare to replace it; raise spares' MIN or lower kills' MAX"
            )
        return self


class CampaignTable(_Model):
    """The ``[campaign]`` table."""

    mission: Path
    runs: int = Field(ge=1, le=100_000)
    seed: int = 1
    timeout_s: float | None = Field(default=None, gt=0)
    retries: int = Field(default=1, ge=0, le=10)
    cpus_per_run: float = Field(default=1.0, gt=0)


class CampaignFile(_Model):
    campaign: CampaignTable
    soak: SoakRanges = SoakRanges()


@dataclass(frozen=True)
class Campaign:
    """A checked campaign file."""

    path: Path
    mission: Path  #: absolute
    runs: int
    seed: int
    timeout_s: float  #: per attempt
    retries: int
    cpus_per_run: float
    ranges: SoakRanges

    def draw(self, index: int) -> RunSpec:
        """Run ``index``'s seed and conditions (a function of the campaign seed and index)."""
        rng = random.Random(f"circulant-swarm campaign {self.seed} run {index}")
        options: dict[str, Any] = {"seed": rng.randrange(1, 2**31)}
        for name, value in self.ranges.model_dump(exclude_none=True).items():
            if name in FIGURES:
                whole = FIGURES[name][2]
                if isinstance(value, tuple):
                    lo, hi = value
                    # to 3 decimals, but never rounded out of the range
                    value = (
                        rng.randint(int(lo), int(hi))
                        if whole
                        else min(max(round(rng.uniform(lo, hi), 3), lo), hi)
                    )
                options[name] = int(value) if whole else float(value)
            elif name == "launch":
                options[name] = value if isinstance(value, str) else rng.choice(value)
            else:
                options[name] = value
        for name, default in DEFAULTS.items():
            options.setdefault(name, default)
        return RunSpec(index=index, mission=self.mission, options=options)


@dataclass(frozen=True)
class RunSpec:
    """One soak of the campaign: its mission and ``ocu soak`` options."""

    index: int
    mission: Path
    options: dict[str, Any]

    @property
    def seed(self) -> int:
        return int(self.options["seed"])

    def soak_args(self, workdir: Path | None = None) -> list[str]:
        """``ocu soak``'s arguments for this run (with ``--workdir`` when given)."""
        args = ["soak", "--config", str(self.mission)]
        if workdir is not None:
            args += ["--workdir", str(workdir)]
        for name, value in self.options.items():
            flag = "--" + name.replace("_", "-")
            if isinstance(value, bool):
                args.append(flag if value else "--no-" + name.replace("_", "-"))
            elif isinstance(value, tuple | list):
                args += [flag, *(repr(float(x)) for x in value)]  # exactly: no :g rounding
            elif isinstance(value, float):
                args += [flag, repr(value)]
            else:
                args += [flag, str(value)]
        return args

    def replay(self) -> str:
        """The command that flies this run again, exactly as drawn."""
        return shlex.join(["ocu", *self.soak_args()])


def expected_wall_s(ranges: SoakRanges) -> float:
    """A soak's longest flight time at its slowest asked speedup, wall seconds."""
    minutes = ranges.minutes if isinstance(ranges.minutes, tuple) else (ranges.minutes,)
    speedup = ranges.speedup if isinstance(ranges.speedup, tuple) else (ranges.speedup,)
    return 60.0 * float(max(minutes)) / float(min(speedup))


def load_campaign(path: Path) -> Campaign:
    """Read and check a campaign file: a :class:`ConfigError` saying what is wrong, and where."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"campaign file {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"campaign file {path} cannot be read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"campaign file {path} is not valid TOML: {exc}") from None
    try:
        spec = CampaignFile.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{path}: {_say(exc.errors()[0])} (see configs/campaign.toml)") from None
    c = spec.campaign
    mission = c.mission if c.mission.is_absolute() else (path.parent / c.mission)
    mission = mission.resolve()
    if not mission.is_file():
        raise ConfigError(
            f"{path}: campaign.mission {mission} does not exist (a mission TOML, absolute or "
            "relative to the campaign file)"
        )
    # bounded: three times the longest flight, plus start-up and the report, per attempt
    timeout = c.timeout_s or 3.0 * expected_wall_s(spec.soak) + 300.0
    return Campaign(
        path=path, mission=mission, runs=c.runs, seed=c.seed, timeout_s=timeout,
        retries=c.retries, cpus_per_run=c.cpus_per_run, ranges=spec.soak,
    )  # fmt: skip


_TABLES: dict[str, type[_Model]] = {"campaign": CampaignTable, "soak": SoakRanges}


def _say(error: ErrorDetails) -> str:
    """One validation error as ``table.key: what is wrong``."""
    # table and key only: deeper parts are list indices or pydantic's union branches
    loc = [str(x) for x in error["loc"] if not isinstance(x, int)][:2]
    where = ".".join(loc)
    if error["type"] == "missing":
        if len(loc) == 1:
            return f"the [{loc[0]}] table is missing"
        return f"{where} is missing: [{loc[0]}] needs {loc[1]}"
    if error["type"] == "extra_forbidden":
        table = _TABLES.get(loc[0]) if len(loc) == 2 else None
        known = list(table.model_fields) if table is not None else list(_TABLES)
        near = difflib.get_close_matches(loc[-1], known, n=1)
        hint = f"did you mean {near[0]!r}? " if near else ""
        inside = f"[{loc[0]}]" if len(loc) == 2 else "a campaign file"
        return f"{where}: unknown key ({hint}{inside} takes {', '.join(known)})"
    if error["type"] in ("model_type", "model_attributes_type", "dict_type"):
        return f"{where or 'the file'}: is a table ([{where}]), got {error['input']!r}"
    msg = error["msg"].removeprefix("Value error, ")
    return f"{where or 'the file'}: {msg}"
