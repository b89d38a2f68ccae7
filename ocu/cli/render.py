"""Terminal rendering of a plan summary (rich)."""

from __future__ import annotations

import numpy as np
from rich.console import Console
from rich.table import Table

from ocu.planning.advisor import Advice
from ocu.summary import PlannedMission


def render_summary(m: PlannedMission, console: Console | None = None) -> None:
    con = console or Console()
    p, s, r = m.plan, m.schedule, m.report
    for c in p.cells:
        con.print(
            f"[bold]cell {c.index}[/]: k = {c.k} drones, n = {c.n} vertices, G_{c.n}(1, "
            f"{c.k - 1}); radius {c.radius:.1f} m; L = {c.low:g} m, H = {c.high:g} m; "
            f"pads: {p.config.pads.layout}"
        )
    con.print(
        f"round: {s.round_m.max():.0f} m, {s.round_s.max():.0f} s at "
        f"{p.config.cruise_speed_mps:g} m/s cruise (climb {p.config.climb_speed_mps:g}, "
        f"descent {p.config.descent_speed_mps:g} m/s)"
    )
    rv = s.revisit_s
    con.print(
        f"revisit interval per vertex (staggered launch): worst {rv.max():.0f} s, median "
        f"{float(np.median(rv)):.0f} s; launched together it would be "
        f"{s.synchronized_revisit_s.max():.0f} s"
        + (" (rounds differ: gaps drift)" if s.drifting else "")
    )
    if len(rv) <= 24:
        con.print("  " + "  ".join(f"v{j}:{x:.0f}s" for j, x in enumerate(rv)))
    table = Table(title="launch schedule", show_header=True)
    for col in ("drone", "launch (s)", "reaches first waypoint (s)"):
        table.add_column(col, justify="right")
    for slot in s.slots[:20]:
        table.add_row(str(slot.drone), f"{slot.launch_s:.1f}", f"{slot.cycle_start_s:.1f}")
    if len(s.slots) > 20:
        table.add_row("...", "...", "...")
    con.print(table)
    con.print(
        f"clearance: all legs {r.min_m:.3f} m; a1/a2 legs {r.circulation_min_m:.3f} m; "
        f"access vs a1/a2 {r.access_min_m:.3f} m; between launch/landing legs "
        f"{r.pads_min_m:.3f} m (method: {r.method})"
    )
    if r.closest is not None:
        w = r.closest.where
        con.print(
            f"tightest: {r.closest.leg_a_text} / {r.closest.leg_b_text} at "
            f"{w[0]:.6f}, {w[1]:.6f}, {w[2]:.1f} m"
        )
    style = "bold green" if r.ok else "bold red"
    con.print(f"[{style}]{r.verdict()}[/]")


def render_advice(a: Advice, console: Console | None = None) -> None:
    con = console or Console()
    table = Table(
        title=f"advisor: k = {a.k}, radius {a.radius_m:.0f} m, H - L = "
        f"{a.high_m - a.low_m:g} m, ceiling {a.ceiling_m:g} m"
    )
    table.add_column("n", justify="right")
    table.add_column("circulation clearance (m)", justify="right")
    table.add_column("meets requirement", justify="center")
    for o in a.options:
        table.add_row(str(o.n), f"{o.clearance_m:.2f}", "yes" if o.ok else "no")
    con.print(table)
    con.print(a.words())
