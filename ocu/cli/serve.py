"""``ocu serve``: the ground station service (FastAPI on uvicorn, 127.0.0.1 by default)."""

from __future__ import annotations

import gc
import logging
from pathlib import Path
from typing import Annotated

import typer
import uvicorn

from ocu.api import create_app
from ocu.api.server import server_config
from ocu.config import load_mission
from ocu.service.ocu import OcuService
from ocu.settings import load_service


def serve_command(
    config: Annotated[Path, typer.Option("--config", "-c", help="mission + service TOML")],
    host: Annotated[str | None, typer.Option(help="bind address (default 127.0.0.1)")] = None,
    port: Annotated[int | None, typer.Option(help="HTTP port (default 8080)")] = None,
    db: Annotated[Path | None, typer.Option(help="SQLite state file")] = None,
    mavlink: Annotated[list[str] | None, typer.Option(help="pymavlink connection (repeat)")] = None,
    log_level: Annotated[str, typer.Option(help="debug, info, warning")] = "info",
) -> None:
    """Run the OCU: MAVLink fleet link, Algorithm 1, REST API and live stream."""
    settings = load_service(
        config, {"host": host, "port": port, "db_path": db, "mavlink": mavlink or None}
    )
    mission = load_mission(config)
    logging.basicConfig(level=log_level.upper(), format="%(asctime)s %(name)s %(message)s")
    token = settings.token()
    ocu = OcuService(settings, mission).start()
    app = create_app(ocu, token)
    # The plan, its certificate, the service and the app live as long as the process: out of
    # the cyclic collector's reach, a full collection no longer walks them with the GIL held
    # (62-66 ms pauses with a 1000-drone plan, which were every request's p99)
    gc.freeze()
    where = settings.api_token_file or settings.db_path.with_name(settings.db_path.name + ".token")
    typer.echo(
        f"OCU on http://{settings.host}:{settings.port}/ (API docs at /docs); "
        f"token in {where if settings.api_token is None else 'the configuration'}",
        err=True,
    )
    try:
        uvicorn.Server(
            server_config(
                app,
                host=settings.host,
                port=settings.port,
                log_level=log_level.lower(),
                header_timeout_s=settings.http_header_timeout_s,
                limit_concurrency=settings.http_limit_concurrency,
            )
        ).run()
    finally:
        ocu.stop()
