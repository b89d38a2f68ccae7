"""The operator's install: ``pip install .`` without extras in a fresh venv (what the Dockerfile
runs). Its ``ocu`` once died at start-up importing httpx, a dev-only dependency."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import venv
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.service.ocu_process import free_port, free_udp_port, wait_for

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "configs" / "example.toml"


@pytest.fixture(scope="module")
def ocu_bin(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    env_dir = tmp_path_factory.mktemp("plain") / "venv"
    venv.create(env_dir, with_pip=True)
    pip = [str(env_dir / "bin" / "python"), "-m", "pip", "install", "--quiet"]
    done = subprocess.run(
        [*pip, "--disable-pip-version-check", str(ROOT)],
        capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    if done.returncode != 0 and "Could not find a version" in done.stderr:
        pytest.skip(f"no package index reachable: {done.stderr[-300:]}")
    assert done.returncode == 0, done.stderr[-3000:]
    yield env_dir / "bin" / "ocu"


def _run(ocu: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run(
        [str(ocu), *args], capture_output=True, text=True, timeout=120, cwd="/", env=env
    )


def test_help_and_plan_run_without_any_extra(ocu_bin: Path) -> None:
    assert sys.prefix not in str(ocu_bin)
    r = _run(ocu_bin, "--help")
    assert r.returncode == 0 and "serve" in r.stdout, r.stderr
    r = _run(ocu_bin, "plan", "-c", str(EXAMPLE), "--json")
    assert r.returncode == 0, r.stderr
    assert '"ok": true' in r.stdout


def test_serve_answers_its_health_and_the_page(ocu_bin: Path, tmp_path: Path) -> None:
    port = free_port()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    proc = subprocess.Popen(
        [str(ocu_bin), "serve", "-c", str(EXAMPLE), "--db", str(tmp_path / "s.sqlite"),
         "--port", str(port), "--mavlink", f"udpin:127.0.0.1:{free_udp_port()}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd="/", env=env,
    )  # fmt: skip
    try:

        def health() -> bool:
            try:
                return httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=1).is_success
            except httpx.HTTPError:
                assert proc.poll() is None, proc.communicate()[0]
                return False

        wait_for("ocu serve from the plain install", health, 60)
        page = httpx.get(f"http://127.0.0.1:{port}/")
        assert page.is_success and "leaflet" in page.text  # the page's files are installed
        assert httpx.get(f"http://127.0.0.1:{port}/static/vendor/swagger-ui/VERSION").is_success
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)


def test_the_soak_says_which_extra_it_needs(ocu_bin: Path) -> None:
    r = _run(ocu_bin, "soak", "--minutes", "1")
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "circulant-swarm-ocu[soak]" in r.stderr and "Traceback" not in r.stderr
