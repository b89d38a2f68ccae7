"""The ``ocu`` command line. Errors print what is wrong and how to fix it, and exit 2."""

from __future__ import annotations

import sys

import typer

from ocu.cli.campaign import campaign_command
from ocu.cli.demo import demo_command
from ocu.cli.envelope import envelope_command
from ocu.cli.plan import plan_command
from ocu.cli.serve import serve_command
from ocu.cli.soak import soak_command
from ocu.errors import OcuError

app = typer.Typer(
    name="ocu",
    help="Ground station for a drone swarm flying a circulant digraph G_n(1, k-1).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.command("plan")(plan_command)
app.command("serve")(serve_command)
app.command("demo")(demo_command)
app.command("soak")(soak_command)
app.command("envelope")(envelope_command)
app.command("campaign")(campaign_command)


@app.callback()
def _root() -> None:
    """Ground station for a drone swarm flying a circulant digraph G_n(1, k-1)."""


def main() -> None:
    """Console entry point."""
    try:
        app(standalone_mode=True)
    except OcuError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)


__all__ = ["app", "main"]
