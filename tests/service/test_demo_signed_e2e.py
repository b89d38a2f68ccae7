"""A signed swarm end to end: the DemoStack of configs/example.toml with a signing key (sitl
vehicles, agent processes) and a real ``ocu serve`` process given the same key file, at x20.
Launched through REST, every drone flies; a vehicle ignores what is not signed."""

from __future__ import annotations

import contextlib
import secrets
import socket
import stat
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from ocu.config import load_mission
from ocu.demo import DemoStack
from ocu.soak.service import service_for
from tests.service.ocu_process import OcuProcess, wait_for

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "example.toml"
SPEEDUP = 20.0
SIGNED = 0x01  # MAVLink 2 incompat flag: the frame carries a signature


@pytest.fixture
def signed(tmp_path: Path) -> Iterator[tuple[DemoStack, OcuProcess]]:
    demo = DemoStack(
        mission=load_mission(EXAMPLE), workdir=tmp_path, spares=1, speedup=SPEEDUP,
        battery_wh=[400.0], signing_key=secrets.token_bytes(32),
    )  # fmt: skip
    try:
        demo.start()
        ocu = service_for(demo, EXAMPLE, tmp_path / "ocu.sqlite")
        try:
            yield demo, ocu.start()
        finally:
            ocu.stop()
    finally:
        demo.stop()


def _unsigned_request_is_ignored(port: int, sysid: int) -> tuple[bool, bool]:
    """Send unsigned REQUEST_MESSAGEs to a vehicle's GCS port for 2 s: (it sent something and
    all of it was signed, it answered our command)."""
    mav = M.MAVLink(None, srcSystem=200, srcComponent=190)
    mav.robust_parsing = True
    heard: list[Any] = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(0.2)
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            msg = M.MAVLink_command_long_message(
                sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                0, 0, 0, 0, 0, 0,
            )  # fmt: skip
            s.sendto(msg.pack(mav), ("127.0.0.1", port))
            with contextlib.suppress(TimeoutError):
                heard += mav.parse_buffer(s.recv(65536)) or []
    heard = [m for m in heard if m.get_type() != "BAD_DATA"]
    signed = all(m._header.incompat_flags & SIGNED for m in heard)
    acks = [m for m in heard if m.get_type() == "COMMAND_ACK"]
    return bool(heard) and signed, bool(acks)


def test_a_signed_demo_swarm_launches_and_flies(signed: tuple[DemoStack, OcuProcess]) -> None:
    demo, ocu = signed
    key_file = demo.signing_key_file
    assert stat.S_IMODE(key_file.stat().st_mode) == 0o600
    assert stat.S_IMODE((demo.workdir / "sitl.json").stat().st_mode) == 0o600
    assert demo.signing_key is not None and key_file.read_text().strip() == demo.signing_key.hex()

    def get(path: str) -> Any:
        return httpx.get(ocu.url + path, timeout=5).json()

    def states() -> dict[int, str]:
        drones = get("/api/drones")["drones"]
        return {
            d["drone"]: ((d["airframe"] or {}).get("agent") or {}).get("state", "none")
            for d in drones
        }

    wait_for("5 airframes", lambda: len(get("/api/drones")["airframes"]) == 5, 20)
    wait_for("4 agents idle", lambda: set(states().values()) == {"idle"} or None, 20)
    r = httpx.post(ocu.url + "/api/commands/launch", json={}, headers=ocu.auth(), timeout=30)
    assert r.status_code == 200, r.text
    assert sorted(s["drone"] for s in r.json()["scheduled"]) == [0, 1, 2, 3]
    wait_for("all 4 flying", lambda: set(states().values()) == {"flying"} or None, 40)
    # the spare (sysid 5) signs what it sends and ignores an unsigned command
    all_signed, answered = _unsigned_request_is_ignored(demo.base_port + 40, 5)
    assert all_signed and not answered
    # a forger floods the OCU's port with unsigned RADIO_STATUS (the one id a signed link lets
    # through) in drone 0's airframe's name: LAND NOW still reaches the drone, not the forger
    sysid = next(d["airframe"]["sysid"] for d in get("/api/drones")["drones"] if d["drone"] == 0)
    forged = M.MAVLink_radio_status_message(200, 200, 100, 0, 0, 0, 0).pack(
        M.MAVLink(None, srcSystem=sysid, srcComponent=1)
    )
    stop = threading.Event()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as forger:
        forger.bind(("127.0.0.1", 0))

        def flood() -> None:  # bounded: until the command is answered, 20 s at most
            deadline = time.monotonic() + 20.0
            while not stop.is_set() and time.monotonic() < deadline:
                forger.sendto(forged, ("127.0.0.1", demo.mavlink_port))
                time.sleep(0.001)

        flooder = threading.Thread(target=flood, daemon=True)
        flooder.start()
        try:
            time.sleep(0.5)
            r = httpx.post(
                ocu.url + "/api/commands/land-now", json={"drones": [0]}, headers=ocu.auth(),
                timeout=30,
            )  # fmt: skip
        finally:
            stop.set()
            flooder.join()
        assert r.status_code == 200 and r.json()["results"]["0"] == "MAV_RESULT_ACCEPTED", r.text
        wait_for("drone 0 landing", lambda: states()[0] in ("landing", "landed") or None, 30)
        forger.settimeout(0.5)
        with pytest.raises(TimeoutError):
            forger.recv(65536)  # not one byte of the OCU's traffic came to the forger
