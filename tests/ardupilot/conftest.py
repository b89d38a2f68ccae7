"""Real ArduCopter 4.5.5 SITL for the tests in this folder (marker ``ardupilot``).

The binary comes from ``ARDUPILOT_SITL`` (default ``../shared/ardupilot/arducopter``); without
it every test here is skipped, saying so, and a fresh clone still passes. Instances are started
by :func:`ocu.ardupilot.start_instances` in free port slots, each from its own scratch folder,
and ended by PID when the test is done (they also exit if this process dies).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest

from ocu import ardupilot
from ocu.demo import free_udp_ports
from ocu.fleet.fleet import Fleet
from ocu.link.hub import LinkHub
from ocu.service.events import EventLog
from ocu.store import Database

HERE = Path(__file__).parent
TRIO = HERE.parents[1] / "configs" / "trio.toml"  #: three drones, 150 m radius (ArduCopter's site)
#: simulated seconds per wall second: 5 is what stays reliable here with four instances, the
#: OCU and four agents on two cores (ArduCopter's README: measure before going higher)
SPEEDUP = float(os.environ.get("ARDUPILOT_SPEEDUP", "5"))
#: the pads' ArduCopter needs with the trio mission: a battery that lasts, and baro
#: altitude that is true (default BARO_GND_TEMP reads ~4 % high)
PARAMS: dict[str, float] = {"BARO_GND_TEMP": 15.0}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    exe = ardupilot.binary()
    where = os.environ.get("ARDUPILOT_SITL", str(ardupilot.DEFAULT_BINARY))
    skip = pytest.mark.skip(
        reason=f"no ArduCopter SITL binary at {where} (set ARDUPILOT_SITL to an ArduCopter 4.5 "
        "SITL build)"
    )
    for item in items:
        if HERE in Path(str(item.fspath)).parents:
            item.add_marker(pytest.mark.ardupilot)
            if exe is None:
                item.add_marker(skip)


@contextmanager
def arducopters(
    homes: Sequence[tuple[float, float]], workdir: Path, *, params: dict[str, float] | None = None
) -> Iterator[list[ardupilot.Instance]]:
    """ArduCopter instances at ``homes`` (sysid 1, 2, ...), in free port slots."""
    first = ardupilot.free_instances(len(homes))
    inst = ardupilot.start_instances(
        homes, workdir, speedup=SPEEDUP, params={**PARAMS, **(params or {})}, first_instance=first
    )
    try:
        yield inst
    finally:
        ardupilot.stop_instances(inst)


@dataclass
class Autopilot:
    """One autopilot, ArduCopter or the stand-in, with two ground links."""

    kind: str  #: "arducopter" or "stand-in"
    url: str  #: the OCU's link to it
    other: str  #: another ground station's link (pymavlink)


@contextmanager
def one_autopilot(kind: str, home: tuple[float, float], workdir: Path) -> Iterator[Autopilot]:
    """ArduCopter 4.5.5 SITL or the stand-in (one vehicle, sysid 1) at ``home``: what the
    tests here run on both, to hold the stand-in to ArduCopter."""
    if kind == "arducopter":
        with arducopters([home], workdir) as (inst,):
            yield Autopilot(kind, inst.url(0), f"tcp:127.0.0.1:{ardupilot.port(inst.index, 2)}")
        return
    ocu_port, base = free_udp_ports(2)
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl", "--vehicles", "1", "--home", f"{home[0]},{home[1]}",
         "--base-port", str(base), "--out", f"127.0.0.1:{ocu_port}", "--speedup", f"{SPEEDUP:g}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        yield Autopilot(kind, f"udpin:127.0.0.1:{ocu_port}", f"udpout:127.0.0.1:{base}")
    finally:
        proc.terminate()
        proc.wait(timeout=10)


@contextmanager
def ground_station(ap: Autopilot, db_path: Path) -> Iterator[tuple[LinkHub, Fleet, EventLog]]:
    """The OCU's hub, fleet and event log on ``ap``'s link, once its HEARTBEAT is heard."""
    hub = LinkHub([ap.url], sysid=255)
    fleet = Fleet(lost_after_s=30.0)
    hub.add_listener(fleet.handle)
    db = Database(db_path)
    hub.start()
    try:
        deadline = time.monotonic() + 60
        while (af := fleet.get(1)) is None or af.autopilot is None:
            assert time.monotonic() < deadline, "no HEARTBEAT from the autopilot"
            time.sleep(0.1)
        yield hub, fleet, EventLog(db)
    finally:
        hub.close()
        db.close()
