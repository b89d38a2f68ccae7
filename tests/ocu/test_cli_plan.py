"""``ocu plan``: the console script as a real process, and in-process through ``ocu.cli.app``.

Every figure of ``--json`` is checked against an independent computation: DESIGN.md's closed
form for the tightest a2/a2 crossing, a brute-force segment-distance search over legs rebuilt
from the printed vertices, and a re-simulation of the launch schedule for the revisit gaps.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import sys
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pymap3d
import pytest
from typer.testing import CliRunner

from firmware_rules import Track, TrackLimits
from firmware_rules._geo import Position
from firmware_rules._geo import offset as geo_offset
from ocu.cli import app, main
from ocu.errors import CertificateError

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "configs" / "example.toml"
SITE = (40.0, -74.0)  # the example's maintenance site
# the example's speeds (climb and descent have no CLI flag)
CRUISE, CLIMB, DESCENT = 8.0, 2.5, 1.5
ACCEL, JERK = 2.5, 1.0  # m/s/s, m/s/s/s: the mission's defaults (ArduCopter's)
Z_PAD = 0.0  # the example's pad altitude

Args = list[str]


# -- running the command -------------------------------------------------------------------------
def _ocu_exe() -> str:
    beside = Path(sys.executable).parent / "ocu"
    if beside.exists():
        return str(beside)
    found = shutil.which("ocu")
    assert found, "the console script `ocu` is not installed in this environment"
    return found


def run_ocu(args: Args, cwd: Path, hash_seed: str = "0") -> subprocess.CompletedProcess[str]:
    """``ocu ARGS`` as a real process (the installed console script).

    The hash seed is pinned so that two runs of a test see the same process behaviour; see
    :func:`test_same_input_gives_the_same_report_in_every_process` for why that matters.
    """
    env = {**os.environ, "PYTHONHASHSEED": hash_seed}
    return subprocess.run(
        [_ocu_exe(), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


def plan_json(args: Args, *, expect_ok: bool | None = True) -> dict[str, Any]:
    """``ocu plan ARGS --json`` in process; the parsed JSON document.

    ``expect_ok``: True the plan must pass, False it must fail its certificate, None either.
    """
    res = CliRunner().invoke(app, ["plan", *args, "--json"])
    if res.exception is not None and not isinstance(res.exception, CertificateError):
        raise res.exception
    if expect_ok is not None:
        assert (res.exit_code == 0) is expect_ok, (res.exception, res.stdout[-300:])
    doc: dict[str, Any] = json.loads(res.stdout)
    return doc


def flags(k: int, n: int, radius: float, low: float, high: float, *extra: str) -> Args:
    """A mission given entirely as flags, site south of the area, tiny requirement."""
    return [
        "--k",
        str(k),
        "--n",
        str(n),
        "--site",
        f"{SITE[0]},{SITE[1]}",
        "--center",
        "40.01,-74.0",
        "--radius",
        str(radius),
        "--low",
        str(low),
        "--high",
        str(high),
        "--separation",
        "0.1",
        "--corridor",
        "0",
        *extra,
    ]


# -- independent geometry ----------------------------------------------------------------------
def closed_form(k: int, n: int, radius: float, gap: float) -> float:
    """DESIGN.md: exact distance of the two a2 legs of adjacent vertices crossing in plan view."""
    m = k - 1
    delta = gap * math.tan(math.pi / n) / math.tan(math.pi * m / n)
    width = 2.0 * radius * math.sin(math.pi / n) * math.cos(math.pi * m / n)
    return float((delta**-2 + width**-2) ** -0.5)


def _point_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    len2 = (ab * ab).sum(-1)
    safe = np.where(len2 > 0, len2, 1.0)
    t = np.clip(np.where(len2 > 0, ((p - a) * ab).sum(-1) / safe, 0.0), 0.0, 1.0)
    return np.asarray(np.linalg.norm(a + t[..., None] * ab - p, axis=-1))


def segment_distance(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Exact minimum distance of segment pairs (arrays (..., 3)).

    The minimum of the convex quadratic over [0,1]^2 is the interior critical point (if inside)
    or lies on an edge of the square, i.e. is an endpoint-to-segment distance.
    """
    cands = [
        _point_segment(p0, q0, q1),
        _point_segment(p1, q0, q1),
        _point_segment(q0, p0, p1),
        _point_segment(q1, p0, p1),
    ]
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, b = (d1 * d1).sum(-1), (d2 * d2).sum(-1), (d1 * d2).sum(-1)
    c, f = (d1 * r).sum(-1), (d2 * r).sum(-1)
    den = a * e - b * b
    ok = den > 1e-12 * np.maximum(a * e, 1e-300)
    safe = np.where(ok, den, 1.0)
    s, t = (b * f - c * e) / safe, (a * f - b * c) / safe
    inside = ok & (s >= 0) & (s <= 1) & (t >= 0) & (t <= 1)
    gap = np.linalg.norm(p0 + s[..., None] * d1 - q0 - t[..., None] * d2, axis=-1)
    cands.append(np.where(inside, gap, np.inf))
    return np.asarray(np.min(np.stack(cands), axis=0))


Site = tuple[float, float]


def to_enu(lat: Any, lon: Any, alt: Any = 0.0, site: Site = SITE) -> np.ndarray:
    """Geodetic -> ENU metres at the maintenance site (where the OCU puts its frame)."""
    e, n, u = pymap3d.geodetic2enu(lat, lon, alt, site[0], site[1], 0.0)
    return np.stack(np.broadcast_arrays(e, n, u), axis=-1)


def ground_enu(lat: Any, lon: Any, site: Site = SITE) -> np.ndarray:
    """East, north of the point of the ENU plane (up = 0) seen at (lat, lon).

    The OCU plans on the flat ENU plane; a point of it far from the site lies slightly above
    the ellipsoid, so find that height first (one Newton step is exact to far below a um).
    """
    h = -to_enu(lat, lon, 0.0, site)[..., 2]
    return to_enu(lat, lon, h, site)[..., :2]


def vertices_enu(doc: dict[str, Any], site: Site = SITE) -> np.ndarray:
    vs = doc["cells"][0]["vertices"]
    assert [v["vertex"] for v in vs] == list(range(len(vs)))
    return ground_enu([v["lat"] for v in vs], [v["lon"] for v in vs], site)


Legs = tuple[np.ndarray, np.ndarray, np.ndarray]  # p0, p1, owner


def circulation_legs(doc: dict[str, Any], site: Site = SITE) -> Legs:
    """a1 j^1 -> (j+1)^2 flown by j mod k; a2 j^2 -> (j+k-1)^1 flown by (j-1) mod k."""
    c = doc["cells"][0]
    k, n, low, high = c["k"], c["n"], c["low_m"], c["high_m"]
    xy = vertices_enu(doc, site)
    p0, p1, owner = [], [], []
    for j in range(n):
        p0.append([*xy[j], low])
        p1.append([*xy[(j + 1) % n], high])
        owner.append(j % k)
        p0.append([*xy[j], high])
        p1.append([*xy[(j + k - 1) % n], low])
        owner.append((j - 1) % k)
    return np.array(p0), np.array(p1), np.array(owner)


def access_legs(doc: dict[str, Any], site: Site = SITE) -> Legs:
    """Per drone i: straight up from its pad to L, then level at L to its first waypoint i^1."""
    low = doc["cells"][0]["low_m"]
    xy = vertices_enu(doc, site)
    p0, p1, owner = [], [], []
    for pad in doc["pads"]["positions"]:
        g = pad["drone"]
        pxy = to_enu(pad["lat"], pad["lon"], pad["alt_m"], site)[:2]
        z_pad = Z_PAD
        p0 += [[*pxy, z_pad], [*pxy, low]]
        p1 += [[*pxy, low], [*xy[g], low]]
        owner += [g, g]
    return np.array(p0), np.array(p1), np.array(owner)


def min_between_drones(legs: Legs) -> float:
    p0, p1, owner = legs
    i, j = np.triu_indices(len(owner), 1)
    keep = owner[i] != owner[j]
    return float(segment_distance(p0[i[keep]], p1[i[keep]], p0[j[keep]], p1[j[keep]]).min())


def join(*parts: Legs) -> Legs:
    return (
        np.concatenate([p[0] for p in parts]),
        np.concatenate([p[1] for p in parts]),
        np.concatenate([p[2] for p in parts]),
    )


def leg_seconds(p: np.ndarray, q: np.ndarray, cruise: float = CRUISE) -> float:
    """The leg as the agent flies it: its own reference from rest to rest (ArduCopter's
    default WPNAV_ACCEL and WPNAV_JERK), the slope's binding speed between."""
    d = q - p
    start = Position(40.0, -74.0, float(p[2]))
    end = geo_offset(start, north=float(d[1]), east=float(d[0]), up=float(d[2]))
    limits = TrackLimits(speed_h=cruise, speed_up=CLIMB, speed_dn=DESCENT, accel=ACCEL, jerk=JERK)
    return Track(start, end, limits).duration()


def drone_cycle(i: int, k: int, n: int) -> list[tuple[int, int]]:
    """i^1 (i+1)^2 (i+k)^1 (i+k+1)^2 ... as (vertex, level)."""
    out = []
    for s in range(n // k):
        out += [((i + s * k) % n, 1), ((i + s * k + 1) % n, 2)]
    return out


def simulate_revisit(
    doc: dict[str, Any], start: dict[int, float], site: Site = SITE
) -> tuple[np.ndarray, float]:
    """Worst gap at every vertex when drone i reaches i^1 at ``start[i]``; and the round time."""
    c = doc["cells"][0]
    k, n, low, high = c["k"], c["n"], c["low_m"], c["high_m"]
    cruise = doc["round"]["cruise_speed_mps"]
    xy = vertices_enu(doc, site)

    def point(w: tuple[int, int]) -> np.ndarray:
        return np.array([*xy[w[0]], low if w[1] == 1 else high])

    low_pass, high_pass = np.zeros(n), np.zeros(n)
    rounds = []
    for i in range(k):
        route = drone_cycle(i, k, n)
        t = start[i]
        for a, b in zip(route, route[1:] + route[:1], strict=True):
            (low_pass if a[1] == 1 else high_pass)[a[0]] = t
            t += leg_seconds(point(a), point(b), cruise)
        rounds.append(t - start[i])
    period = float(np.mean(rounds))
    assert np.ptp(rounds) < 1e-9 * period  # evenly spaced: every drone's round is the same
    g = np.mod(high_pass - low_pass, period)
    return np.maximum(g, period - g), period


# -- the real process ----------------------------------------------------------------------------
def test_example_prints_a_passing_summary(tmp_path: Path) -> None:
    text = run_ocu(["plan", "--config", str(EXAMPLE)], cwd=tmp_path)
    assert text.returncode == 0, text.stderr
    assert text.stderr == ""
    doc = json.loads(run_ocu(["plan", "-c", str(EXAMPLE), "--json"], cwd=tmp_path).stdout)
    words = " ".join(text.stdout.split())  # rich wraps at 80 columns
    for needle in (
        "k = 4 drones, n = 8 vertices, G_8(1, 3)",
        "radius 250.0 m",
        f"round: {doc['round']['length_m']:.0f} m, {doc['round']['time_s']:.0f} s",
        f"worst {doc['revisit']['worst_s']:.0f} s",
        f"launched together it would be {doc['revisit']['synchronized_worst_s']:.0f} s",
        f"all legs {doc['clearance']['min_m']:.3f} m",
        f"a1/a2 legs {doc['clearance']['circulation_min_m']:.3f} m",
        "PASS: minimum clearance 13.49 m",
        "tightest: {} / {}".format(*doc["clearance"]["closest"]["legs"]),
    ):
        assert needle in words, needle


def test_json_has_the_documented_fields_and_the_closed_form(tmp_path: Path) -> None:
    res = run_ocu(["plan", "-c", str(EXAMPLE), "--json"], cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)  # one JSON object and nothing else on stdout
    c = doc["clearance"]
    assert c["ok"] is True
    assert c["requirement_m"] == pytest.approx(9.0)
    assert c["circulation_min_m"] == pytest.approx(closed_form(4, 8, 250.0, 80.0), rel=1e-6)
    assert c["min_m"] == pytest.approx(c["circulation_min_m"])  # radial pads stay clear
    assert c["closest"]["distance_m"] == pytest.approx(c["min_m"])
    assert len(c["closest"]["legs"]) == 2
    assert doc["round"]["time_s"] > 0
    assert len(doc["revisit"]["per_vertex_s"]) == 8
    assert doc["revisit"]["worst_s"] == pytest.approx(max(doc["revisit"]["per_vertex_s"]))
    assert doc["revisit"]["synchronized_worst_s"] > doc["revisit"]["worst_s"]
    assert sorted(s["drone"] for s in doc["schedule"]) == [0, 1, 2, 3]


def test_flags_alone_make_the_same_plan_as_the_file(tmp_path: Path) -> None:
    by_flags = run_ocu(
        [
            "plan",
            *("--k", "4", "--n", "8", "--site", "40.0,-74.0", "--center", "40.004,-74.0"),
            *("--radius", "250", "--low", "30", "--high", "110", "--json"),
        ],
        cwd=tmp_path,
    )
    assert by_flags.returncode == 0, by_flags.stderr
    by_file = run_ocu(["plan", "-c", str(EXAMPLE), "--json"], cwd=tmp_path)
    assert json.loads(by_flags.stdout) == json.loads(by_file.stdout)


def test_failing_certificate_exits_2_with_one_error_line(tmp_path: Path) -> None:
    res = run_ocu(["plan", "-c", str(EXAMPLE), "--k", "10", "--n", "20", "--json"], cwd=tmp_path)
    assert res.returncode == 2
    assert "Traceback" not in res.stderr + res.stdout
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("error: FAIL: minimum clearance 1.980 m")
    assert "below 9.00 m" in lines[0] and "--advise" in lines[0]
    doc = json.loads(res.stdout)  # the figures are still printed for the operator
    for leg in doc["clearance"]["closest"]["legs"]:  # the error names the tightest pair
        assert leg in lines[0] and leg.startswith("a2 "), (leg, lines[0])
    assert doc["clearance"]["ok"] is False
    assert doc["clearance"]["min_m"] == pytest.approx(closed_form(10, 20, 250.0, 80.0), rel=1e-6)
    assert doc["clearance"]["min_m"] < doc["clearance"]["requirement_m"]
    assert "impossible for k = 10" in doc["advice"]["words"]  # a failing plan is advised


BAD_INPUT: list[tuple[str, Callable[[Path], Args], str]] = [
    ("k<3", lambda d: ["-c", str(EXAMPLE), "--k", "2"], "k: Input should be greater than or"),
    ("k-not-dividing-n", lambda d: ["-c", str(EXAMPLE), "--k", "3", "--n", "8"], "must divide"),
    ("n<=k", lambda d: ["-c", str(EXAMPLE), "--k", "4", "--n", "4"], "must be greater than k"),
    ("L==H", lambda d: ["-c", str(EXAMPLE), "--low", "110"], "must be below high_m"),
    ("L>H", lambda d: ["-c", str(EXAMPLE), "--low", "50", "--high", "40"], "must be below"),
    ("Z>L", lambda d: ["-c", str(_toml(d, "altitude_m = 0.0", "altitude_m = 31.0"))], "pad"),
    ("nan-radius", lambda d: ["-c", str(EXAMPLE), "--radius", "nan"], "not a finite number"),
    ("nan-low", lambda d: ["-c", str(EXAMPLE), "--low", "nan"], "low_m = nan"),
    ("nan-in-toml", lambda d: ["-c", str(_toml(d, "high_m = 110.0", "high_m = nan"))], "high_m"),
    ("nan-site", lambda d: ["-c", str(EXAMPLE), "--site", "nan,-74"], "--site"),
    ("lat>90", lambda d: ["-c", str(EXAMPLE), "--site", "90.5,-74"], "lat"),
    ("lon<-180", lambda d: ["-c", str(EXAMPLE), "--center", "40,-180.5"], "lon"),
    ("not-lat-lon", lambda d: ["-c", str(EXAMPLE), "--center", "40.0"], "LAT,LON"),
    ("bow-tie", lambda d: [*_no_area(), "--polygon", str(_bowtie(d))], "not valid"),
    ("no-polygon", lambda d: [*_no_area(), "--polygon", str(d / "none.geojson")], "not exist"),
    ("no-config", lambda d: ["-c", str(d / "none.toml")], "does not exist"),
    ("bad-toml", lambda d: ["-c", str(_write(d / "bad.toml", "[mission\nk = 4\n"))], "TOML"),
    ("nothing", lambda d: [], "give --config FILE"),
]


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def _toml(d: Path, old: str, new: str) -> Path:
    text = EXAMPLE.read_text(encoding="utf-8")
    assert old in text
    return _write(d / "mission.toml", text.replace(old, new))


def _bowtie(d: Path) -> Path:
    ring = [[-74.0, 40.0], [-73.99, 40.01], [-73.99, 40.0], [-74.0, 40.01], [-74.0, 40.0]]
    return _write(d / "bowtie.geojson", json.dumps({"type": "Polygon", "coordinates": [ring]}))


def _no_area() -> Args:
    return ["--k", "4", "--n", "8", "--site", "40,-74", "--low", "30", "--high", "110"]


# the real process for one case of each kind; every case through the entry point in process
AS_PROCESS = ("k-not-dividing-n", "nan-radius", "lat>90", "bow-tie", "no-config", "bad-toml")


@pytest.fixture(scope="module")
def bad_input_runs(
    tmp_path_factory: pytest.TempPathFactory,
) -> dict[str, subprocess.CompletedProcess[str]]:
    """The AS_PROCESS cases run as real processes, two at a time (they are independent)."""
    jobs = []
    for case, make, _ in BAD_INPUT:
        if case in AS_PROCESS:
            folder = tmp_path_factory.mktemp("bad")
            jobs.append((case, ["plan", *make(folder)], folder))
    with ThreadPoolExecutor(max_workers=2) as pool:
        done = {case: pool.submit(run_ocu, args, folder) for case, args, folder in jobs}
        return {case: job.result() for case, job in done.items()}


def _assert_one_clear_error(code: object, stdout: str, stderr: str, says: str) -> None:
    assert code == 2, (stdout[-500:], stderr)
    assert "Traceback" not in stderr + stdout
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("error: ")
    assert says in lines[0], lines[0]


@pytest.mark.parametrize(
    ("case", "says"),
    [(c[0], c[2]) for c in BAD_INPUT if c[0] in AS_PROCESS],
    ids=[c[0] for c in BAD_INPUT if c[0] in AS_PROCESS],
)
def test_bad_input_process_exits_2_with_one_clear_line(
    bad_input_runs: dict[str, subprocess.CompletedProcess[str]], case: str, says: str
) -> None:
    res = bad_input_runs[case]
    _assert_one_clear_error(res.returncode, res.stdout, res.stderr, says)


@pytest.mark.parametrize(("case", "make", "says"), BAD_INPUT, ids=[c[0] for c in BAD_INPUT])
def test_bad_input_entry_point_exits_2_with_one_clear_line(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    case: str,
    make: Callable[[Path], Args],
    says: str,
) -> None:
    """The console script's own function, ``ocu.cli:main``, with the case as its argv."""
    monkeypatch.setattr(sys, "argv", ["ocu", "plan", *make(tmp_path)])
    with pytest.raises(SystemExit) as stop:
        main()
    out = capsys.readouterr()
    _assert_one_clear_error(stop.value.code, out.out, out.err, says)


# -- clearance figures against independent computations ------------------------------------------
A2_TIGHTEST = [  # (k, n, R, L, H) where two adjacent a2 legs are the tightest pair
    (3, 6, 250.0, 30.0, 110.0),
    (3, 6, 600.0, 10.0, 120.0),
    (4, 8, 250.0, 30.0, 110.0),
    (4, 8, 50.0, 30.0, 100.0),
    (5, 10, 100.0, 20.0, 60.0),
    (5, 10, 600.0, 10.0, 120.0),
    (6, 12, 250.0, 30.0, 110.0),
    (4, 12, 100.0, 20.0, 60.0),
    (8, 16, 600.0, 10.0, 120.0),
]


@pytest.mark.parametrize(("k", "n", "radius", "low", "high"), A2_TIGHTEST)
def test_circulation_minimum_matches_the_closed_form(
    k: int, n: int, radius: float, low: float, high: float
) -> None:
    doc = plan_json(flags(k, n, radius, low, high))
    c = doc["clearance"]
    gap = high - low
    assert c["circulation_min_m"] == pytest.approx(closed_form(k, n, radius, gap), rel=1e-6)
    assert c["circulation_min_m"] < gap / (k - 1)
    # the pair named is two a2 legs leaving adjacent vertices, flown by the two drones the
    # flying rules give them: a2 j^2 -> (j+k-1)^1 belongs to drone (j-1) mod k
    legs = [re.fullmatch(r"a2 (\d+)\^2->(\d+)\^1 \(drone (\d+)\)", s) for s in c["closest"]["legs"]]
    assert all(legs), c["closest"]["legs"]
    tails = []
    for m in legs:
        assert m is not None
        tail, head, drone = (int(x) for x in m.groups())
        assert head == (tail + k - 1) % n and drone == (tail - 1) % k
        tails.append(tail)
    assert (tails[1] - tails[0]) % n in (1, n - 1)


@pytest.mark.parametrize(
    ("k", "n", "radius", "low", "high"),
    [
        (3, 12, 250.0, 30.0, 110.0),
        (3, 9, 50.0, 30.0, 100.0),
        (4, 12, 50.0, 30.0, 100.0),
        (4, 40, 250.0, 30.0, 110.0),
        (6, 36, 250.0, 30.0, 110.0),
        (10, 20, 250.0, 30.0, 110.0),
        (12, 24, 1000.0, 5.0, 120.0),
    ],
)
def test_clearance_never_reaches_gap_over_k_minus_1(
    k: int, n: int, radius: float, low: float, high: float
) -> None:
    doc = plan_json(flags(k, n, radius, low, high), expect_ok=None)
    circ = doc["clearance"]["circulation_min_m"]
    gap = high - low
    assert 0 < circ < gap / (k - 1)
    # the a2/a2 crossing is one pair among all: the true minimum can only be smaller
    assert circ <= closed_form(k, n, radius, gap) * (1 + 1e-9)
    assert doc["clearance"]["min_m"] <= circ


@pytest.mark.parametrize(
    "args",
    [
        ["-c", str(EXAMPLE)],
        flags(3, 12, 250.0, 30.0, 110.0),  # n >> k: the minimum is at a shared vertex
        flags(3, 9, 50.0, 30.0, 100.0),
        flags(5, 10, 120.0, 20.0, 100.0, "--bearing", "33"),
    ],
    ids=["example", "k3n12", "k3n9-small", "k5n10-bearing"],
)
def test_clearance_equals_brute_force_over_every_leg(args: Args) -> None:
    doc = plan_json(args)
    circ = circulation_legs(doc)
    everything = join(circ, access_legs(doc))
    c = doc["clearance"]
    assert c["circulation_min_m"] == pytest.approx(min_between_drones(circ), abs=1e-5)
    assert c["min_m"] == pytest.approx(min_between_drones(everything), abs=1e-5)
    assert c["closest"]["distance_m"] == pytest.approx(c["min_m"])


CENTRE = (40.004, -74.0)  # the example's area centre


def _site_pads_doc() -> dict[str, Any]:
    # maintenance site at the centre of the area: pads clustered there, legs radiate outwards
    return plan_json(["-c", str(EXAMPLE), "--site", f"{CENTRE[0]},{CENTRE[1]}", "--pads", "site"])


def test_site_pads_are_time_divided() -> None:
    doc = _site_pads_doc()
    c = doc["clearance"]
    assert doc["pads"]["layout"] == "site" and c["pads_time_divided"] is True
    assert c["ok"] is True
    assert c["min_m"] < c["requirement_m"]  # launch/landing legs meet at the site...
    assert c["circulation_min_m"] >= c["requirement_m"]
    assert c["access_min_m"] >= c["requirement_m"]
    acc = access_legs(doc, CENTRE)
    every = join(circulation_legs(doc, CENTRE), acc)
    assert c["min_m"] == pytest.approx(min_between_drones(every), abs=1e-5)
    # ...so the schedule must keep every conflicting pair off its access path at the same time
    p0, p1, owner = acc
    i, j = np.triu_indices(len(owner), 1)
    keep = owner[i] != owner[j]
    d = segment_distance(p0[i[keep]], p1[i[keep]], p0[j[keep]], p1[j[keep]])
    conflicts = {
        (min(int(a), int(b)), max(int(a), int(b)))
        for a, b, x in zip(owner[i[keep]], owner[j[keep]], d, strict=True)
        if x < c["requirement_m"]
    }
    assert conflicts, "the test needs conflicting launch paths"
    window = {s["drone"]: (s["launch_s"], s["cycle_start_s"]) for s in doc["schedule"]}
    for a, b in conflicts:
        (sa, ea), (sb, eb) = window[a], window[b]
        assert ea <= sb or eb <= sa, (a, b, window[a], window[b])
    # delaying a launch must not spoil the revisit figures
    staggered, _ = simulate_revisit(
        doc, {s["drone"]: s["cycle_start_s"] for s in doc["schedule"]}, CENTRE
    )
    assert doc["revisit"]["per_vertex_s"] == pytest.approx(list(staggered), rel=1e-6)


def test_pass_verdict_never_claims_a_figure_below_the_requirement() -> None:
    doc = _site_pads_doc()
    verdict = doc["clearance"]["verdict"]
    assert verdict.startswith("PASS")
    m = re.match(r"PASS: minimum clearance ([\d.]+) m", verdict)
    assert m is not None
    assert float(m.group(1)) >= doc["clearance"]["requirement_m"], verdict


def test_fail_verdict_gives_the_figure_that_fails(tmp_path: Path) -> None:
    res = run_ocu(["plan", "-c", str(EXAMPLE), "--pads", "site", "--json"], cwd=tmp_path)
    assert res.returncode == 2
    c = json.loads(res.stdout)["clearance"]
    # pads pairs are excused by the launch schedule; the access legs are what fails here
    assert c["pads_time_divided"] and c["circulation_min_m"] >= c["requirement_m"]
    assert c["access_min_m"] < c["requirement_m"]
    err = res.stderr.strip()
    assert err.startswith("error: FAIL") and len(err.splitlines()) == 1, err
    assert f"{c['access_min_m']:.3f} m" in err, err  # the figure that fails, not 0.000 m
    assert "0.000 m" not in err


# -- round, revisit and schedule -----------------------------------------------------------------
@pytest.mark.parametrize(
    "args",
    [
        ["-c", str(EXAMPLE)],
        ["-c", str(EXAMPLE), "--k", "3", "--n", "6"],
        ["-c", str(EXAMPLE), "--k", "5", "--n", "10", "--separation", "1", "--corridor", "0"],
        ["-c", str(EXAMPLE), "--k", "4", "--n", "12", "--radius", "400", "--speed", "12"],
        ["-c", str(EXAMPLE), "--k", "10", "--n", "20", "--separation", "1", "--corridor", "0"],
    ],
    ids=["example", "k3n6", "k5n10", "k4n12-fast", "k10n20"],
)
def test_round_and_revisit_match_a_resimulation(args: Args) -> None:
    doc = plan_json(args)
    c = doc["cells"][0]
    k, n, speed = c["k"], c["n"], doc["round"]["cruise_speed_mps"]
    assert speed == (float(args[args.index("--speed") + 1]) if "--speed" in args else CRUISE)
    start = {s["drone"]: s["cycle_start_s"] for s in doc["schedule"]}
    staggered, period = simulate_revisit(doc, start)
    synchronized, _ = simulate_revisit(doc, dict.fromkeys(range(k), 0.0))
    # a round is n/k pairs of one a1 leg (one step) and one a2 leg (k - 1 steps)
    xy = vertices_enu(doc)
    h1 = float(np.linalg.norm(xy[1] - xy[0]))
    h2 = float(np.linalg.norm(xy[k - 1] - xy[0]))
    gap = c["high_m"] - c["low_m"]
    length = (n / k) * (math.hypot(h1, gap) + math.hypot(h2, gap))
    o = np.zeros(3)
    a1 = leg_seconds(o, np.array([h1, 0.0, gap]), speed)  # climbing
    a2 = leg_seconds(o, np.array([h2, 0.0, -gap]), speed)  # descending
    seconds = (n / k) * (a1 + a2)
    assert seconds > (n / k) * (max(h1 / speed, gap / CLIMB) + max(h2 / speed, gap / DESCENT))
    assert doc["round"]["length_m"] == pytest.approx(length, rel=1e-9)
    assert doc["round"]["time_s"] == pytest.approx(seconds, rel=1e-4)
    assert period == pytest.approx(seconds, rel=1e-4)
    rv = doc["revisit"]
    assert rv["per_vertex_s"] == pytest.approx(list(staggered), rel=1e-6)
    assert rv["worst_s"] == pytest.approx(staggered.max(), rel=1e-6)
    assert rv["synchronized_worst_s"] == pytest.approx(synchronized.max(), rel=1e-6)
    # staggering pays: clearly below the synchronized worst, and near half a round
    assert rv["worst_s"] < 0.85 * rv["synchronized_worst_s"]
    assert abs(rv["worst_s"] - period / 2) <= period / k


def test_schedule_launches_every_drone_once_in_time_order() -> None:
    doc = plan_json(["-c", str(EXAMPLE), "--k", "5", "--n", "10", "--separation", "1"])
    slots = doc["schedule"]
    assert sorted(s["drone"] for s in slots) == list(range(5))
    launches = [s["launch_s"] for s in slots]
    assert launches == sorted(launches) and launches[0] == 0.0
    xy = vertices_enu(doc)
    low = doc["cells"][0]["low_m"]
    pads = {
        p["drone"]: to_enu(p["lat"], p["lon"], p["alt_m"])[:2] for p in doc["pads"]["positions"]
    }
    for s in slots:
        g = s["drone"]
        # takeoff straight up to L, then level to its first waypoint g^1
        o = np.zeros(3)
        takeoff = leg_seconds(o, np.array([0.0, 0.0, low - Z_PAD]))
        transit = leg_seconds(o, np.array([*(xy[g] - pads[g]), 0.0]))
        assert s["access_s"] == pytest.approx(takeoff + transit, rel=1e-4)
        assert s["cycle_start_s"] == pytest.approx(s["launch_s"] + s["access_s"])


# -- placement flags -----------------------------------------------------------------------------
def test_bearing_puts_vertex_0_there_and_numbers_counter_clockwise() -> None:
    doc = plan_json(["-c", str(EXAMPLE), "--bearing", "90"])
    center = doc["cells"][0]["center"]
    ctr = to_enu(center["lat"], center["lon"])[:2]
    xy = vertices_enu(doc) - ctr
    assert np.linalg.norm(xy, axis=1) == pytest.approx(np.full(8, 250.0), abs=1e-3)
    assert math.degrees(math.atan2(xy[0, 0], xy[0, 1])) == pytest.approx(90.0, abs=1e-6)  # east
    assert math.degrees(math.atan2(xy[1, 0], xy[1, 1])) == pytest.approx(45.0, abs=1e-6)  # NE
    x, y = xy[:, 0], xy[:, 1]
    assert 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)) > 0  # CCW


def test_polygon_area_uses_its_largest_inscribed_circle(tmp_path: Path) -> None:
    # a rectangle 0.006 deg on each side: narrower east-west (cos lat) than north-south
    ring = [[-74.003, 40.002], [-73.997, 40.002], [-73.997, 40.008], [-74.003, 40.008]]
    feature = {
        "type": "Feature",
        "properties": {},
        "geometry": {"type": "Polygon", "coordinates": [[*ring, ring[0]]]},
    }
    poly = _write(tmp_path / "area.geojson", json.dumps(feature))
    half_width = float(
        np.linalg.norm(to_enu(40.005, -73.997)[:2] - to_enu(40.005, -74.003)[:2]) / 2
    )
    plain = plan_json([*_no_area(), "--polygon", str(poly)])
    inset = plan_json([*_no_area(), "--polygon", str(poly), "--inset", "20"])
    assert plain["radius_m"] == pytest.approx(half_width, abs=0.5)
    assert inset["radius_m"] == pytest.approx(plain["radius_m"] - 20.0, abs=1e-6)
    ctr = plain["cells"][0]["center"]
    assert ctr["lon"] == pytest.approx(-74.0, abs=1e-6)
    assert 40.002 < ctr["lat"] < 40.008


# -- the advisor ---------------------------------------------------------------------------------
def _advised(extra: Args) -> dict[str, Any]:
    return plan_json(["-c", str(EXAMPLE), *extra, "--advise"], expect_ok=None)


def _circulation(*args: str) -> float:
    doc = plan_json(["-c", str(EXAMPLE), *args], expect_ok=None)
    return float(doc["clearance"]["circulation_min_m"])


def test_advisor_options_are_the_plans_figures() -> None:
    doc = _advised(["--k", "9", "--n", "18"])
    a = doc["advice"]
    assert [o["n"] for o in a["options"]] == [9 * q for q in range(2, 13)]
    best = max(a["options"], key=lambda o: o["clearance_m"])
    assert a["best_n"] == best["n"]
    assert a["options"][0]["clearance_m"] == pytest.approx(doc["clearance"]["circulation_min_m"])
    for o in (best, a["options"][-1]):
        assert o["clearance_m"] == pytest.approx(_circulation("--k", "9", "--n", str(o["n"])))
        assert o["ok"] is (o["clearance_m"] >= doc["clearance"]["requirement_m"])


def test_advised_altitude_is_the_lowest_that_reaches_the_requirement() -> None:
    # k = 9 at R = 250 m: no n suffices at H = 110 m; raising H a little does, at the best n
    doc = _advised(["--k", "9", "--n", "18"])
    a, req = doc["advice"], doc["clearance"]["requirement_m"]
    assert not any(o["ok"] for o in a["options"])
    high = a["high_needed_m"]
    assert 110.0 < high <= 120.0
    m = re.search(r"raise H to ([\d.]+) m \(H - L = [\d.]+ m\) at n = (\d+)", a["words"])
    assert m is not None, a["words"]
    assert float(m.group(1)) == pytest.approx(high, abs=0.05)
    n = m.group(2)
    assert _circulation("--k", "9", "--n", n, "--high", f"{high + 0.05:.2f}") >= req
    assert _circulation("--k", "9", "--n", n, "--high", f"{high - 0.3:.2f}") < req


REMEDIES = [  # (flags, the remedy the advice words give)
    (["--k", "5", "--n", "10", "--high", "60"], "high"),
    (["--k", "9", "--n", "18"], "radius"),
]


@pytest.mark.parametrize(("extra", "remedy"), REMEDIES, ids=[r[1] for r in REMEDIES])
def test_following_the_advice_words_reaches_the_requirement(extra: Args, remedy: str) -> None:
    doc = _advised(extra)
    words, req = doc["advice"]["words"], doc["clearance"]["requirement_m"]
    k = extra[extra.index("--k") + 1]
    base = extra[: extra.index("--n")] + extra[extra.index("--n") + 2 :]
    if remedy == "high":
        m = re.search(r"raise H to ([\d.]+) m .*?at n = (\d+)", words)
        assert m is not None, words
        fix = ["--n", m.group(2), "--high", f"{float(m.group(1)) + 0.1:.1f}"]
    else:
        m = re.search(r"enlarge the radius to (\d+) m(?: at n = (\d+))?", words)
        assert m is not None, words
        n = m.group(2) or str(doc["advice"]["best_n"])
        fix = ["--n", n, "--radius", str(int(m.group(1)) + 1)]
    assert k in base
    assert _circulation(*base, *fix) >= req, (words, fix)


def test_advisor_says_impossible_when_even_the_ceiling_is_not_enough() -> None:
    doc = _advised(["--k", "10", "--n", "20"])
    a = doc["advice"]
    assert a["high_needed_m"] is None and a["radius_needed_m"] is None
    assert "impossible" in a["words"]
    for o in a["options"]:  # not at any n, even with H at the ceiling
        assert _circulation("--k", "10", "--n", str(o["n"]), "--high", "120") < 9.0


def test_advise_on_a_passing_plan_keeps_exit_0(tmp_path: Path) -> None:
    res = run_ocu(["plan", "-c", str(EXAMPLE), "--advise"], cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    words = " ".join(res.stdout.split())
    assert "advisor: k = 4" in words and "best n =" in words and "PASS" in words


# -- determinism -----------------------------------------------------------------------------------
def test_same_input_gives_the_same_report_in_every_process(tmp_path: Path) -> None:
    docs = [
        json.loads(run_ocu(["plan", "-c", str(EXAMPLE), "--json"], tmp_path, seed).stdout)
        for seed in ("0", "4")
    ]
    assert docs[0]["clearance"]["closest"] == docs[1]["clearance"]["closest"]
    assert docs[0] == docs[1]
