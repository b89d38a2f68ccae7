"""``ocu serve`` refuses MAVLink links whose airframe ids would be mistaken for each other, with
one clear line and exit 2, before it opens any socket or database."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from ocu.cli import main

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "example.toml"


@pytest.mark.parametrize(
    ("second", "says"),
    [
        ("udpin:127.0.0.1:0?id_offset=100", "would give the same airframe ids"),
        ("udpin:127.0.0.1:0?id_offset=x", "id_offset must be a whole number"),
        ("udpin:127.0.0.1:0?offset=1000", "the link options are ?id_offset=N and budget=B"),
        ("udpin:127.0.0.1:0?budget=fast", "budget is the link's bytes per second"),
        ("udpin:127.0.0.1:0?id_offset=1000&budget=50", "a number >= 100"),
    ],
)
def test_serve_refuses_links_with_clashing_or_bad_id_offsets(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    second: str,
    says: str,
) -> None:
    db = tmp_path / "ocu.sqlite"
    argv = ["ocu", "serve", "-c", str(EXAMPLE), "--db", str(db), "--port", "0"]
    argv += ["--mavlink", "udpin:127.0.0.1:0", "--mavlink", second]
    monkeypatch.setattr(sys, "argv", argv)
    with pytest.raises(SystemExit) as stop:
        main()
    err = capsys.readouterr().err.strip().splitlines()
    assert stop.value.code == 2 and len(err) == 1 and says in err[0], err
    assert not db.exists()  # refused before anything was made
