"""The operator's install does not carry the stand-in harness: ``ocu`` and its service start
without loading ``ocu.demo``, ``ocu.soak``, ``ocu.sitl_control`` or the ``sitl`` package
(they are loaded by ``ocu demo`` / ``ocu soak`` only, and need the ``[soak]`` extra)."""

from __future__ import annotations

import subprocess
import sys

HARNESS = ("ocu.demo", "ocu.soak", "ocu.sitl_control", "sitl", "httpx")


def test_the_cli_and_the_service_load_no_stand_in_harness() -> None:
    probe = (
        "import sys, ocu.cli, ocu.service.ocu, ocu.api; "
        f"bad = sorted(m for m in sys.modules if m.split('.')[0] in {HARNESS!r} "
        f"or any(m == h or m.startswith(h + '.') for h in {HARNESS!r})); "
        "print(','.join(bad))"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True
    )
    assert out.stdout.strip() == "", f"loaded at start-up: {out.stdout.strip()}"
