"""``ocu demo``: the whole system on 127.0.0.1 with simulated drones, then the OCU's URL."""

from __future__ import annotations

import logging
import secrets
import signal
import threading
import time
from pathlib import Path
from types import FrameType
from typing import Annotated

import typer
import uvicorn

from ocu.api import create_app
from ocu.api.server import server_config
from ocu.config import load_mission
from ocu.link.signing import read_signing_key
from ocu.service.ocu import OcuService
from ocu.settings import load_service

DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "example.toml"


def _interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def demo_command(
    config: Annotated[Path, typer.Option("--config", "-c", help="mission TOML")] = DEFAULT_CONFIG,
    workdir: Annotated[Path, typer.Option(help="state, logs, configs")] = Path("out/demo"),
    port: Annotated[int, typer.Option(help="HTTP port of the OCU")] = 8080,
    speedup: Annotated[float, typer.Option(help="simulated seconds per second")] = 5.0,
    spares: Annotated[int, typer.Option(help="spare airframes at the site")] = 1,
    launch: Annotated[bool, typer.Option(help="launch every drone on the schedule")] = True,
    duration: Annotated[float, typer.Option(help="stop after this many seconds (0: never)")] = 0,
    signing_key: Annotated[
        Path | None,
        typer.Option(
            "--signing-key",
            metavar="FILE",
            help="MAVLink 2 signing key file (64 hex digits, or a passphrase): every link of "
            "the demo is signed with it (default: a fresh random key for this demo)",
        ),
    ] = None,
    signing: Annotated[
        bool,
        typer.Option(
            help="sign every MAVLink link (--no-signing: unsigned, anyone who can reach a "
            "port can command a drone or forge its position)"
        ),
    ] = True,
) -> None:
    """Start simulated drones (sitl), their onboard agents and the OCU, all on 127.0.0.1."""
    # SIGTERM (a service manager, `kill`) and SIGHUP (the terminal closed) end the demo as
    # Ctrl-C does: every child is stopped; on kill -9 the kernel ends them (die_with_parent)
    signal.signal(signal.SIGTERM, _interrupt)
    signal.signal(signal.SIGHUP, _interrupt)
    if signing_key is not None and not signing:
        raise typer.BadParameter("--signing-key and --no-signing contradict each other: give one")
    from ocu.demo import DemoStack  # the stand-in harness: loaded only by the demo itself

    mission = load_mission(config)
    key: bytes | None = None
    if signing:
        key = read_signing_key(signing_key) if signing_key is not None else secrets.token_bytes(32)
    logging.basicConfig(level="WARNING", format="%(asctime)s %(name)s %(message)s")
    stack = DemoStack(
        mission=mission, workdir=workdir, spares=spares, speedup=speedup, signing_key=key
    )
    try:
        stack.start()
        settings = load_service(
            None,
            {"db_path": workdir / "ocu-state.sqlite", "port": port, **stack.service_overrides()},
        )
        ocu = OcuService(settings, mission).start()
        app = create_app(ocu, settings.token())
        server = uvicorn.Server(
            server_config(
                app, host="127.0.0.1", port=port, log_level="warning",
                header_timeout_s=settings.http_header_timeout_s,
                limit_concurrency=settings.http_limit_concurrency,
            )
        )  # fmt: skip
        thread = threading.Thread(target=server.run, daemon=True)
        thread.start()
        typer.echo(f"OCU: http://127.0.0.1:{port}/  API docs: http://127.0.0.1:{port}/docs")
        typer.echo(f"API token: {settings.token()}  (also in {workdir / 'ocu-state.sqlite.token'})")
        typer.echo(f"{stack.vehicles} simulated vehicles at x{speedup:g}; logs in {workdir}")
        if key is not None:
            typer.echo(f"every link MAVLink 2 signed (key in {stack.signing_key_file})")
        else:
            typer.echo("WARNING: MAVLink links unsigned (--no-signing): anyone on this machine "
                       "can command the drones", err=True)  # fmt: skip
        if launch:
            deadline = time.monotonic() + 30.0
            while len(ocu.fleet.airframes) < stack.vehicles and time.monotonic() < deadline:
                time.sleep(0.2)
            scheduled = ocu.operator.launch()
            typer.echo(f"launching {len(scheduled)} drones on the plan's schedule")
        started = time.monotonic()
        try:
            while thread.is_alive() and (not duration or time.monotonic() - started < duration):
                time.sleep(0.5)
        except KeyboardInterrupt:
            pass
        server.should_exit = True
        thread.join(timeout=5)
        report = ocu.drones_json()
        for d in report["drones"]:
            af = d["airframe"] or {}
            typer.echo(
                f"drone {d['drone']} (airframe {d['sysid']}): "
                f"{(af.get('agent') or {}).get('state', 'unknown')}"
            )
        ocu.stop()
    finally:
        stack.stop()
