"""Terminal rendering of a plan summary (rich)."""

from __future__ import annotations

import numpy as np
from rich.console import Console
from rich.table import Table

from ocu.planning.advisor import Advice, CellsAdvice
from ocu.summary import PlannedMission, tiling_json


def render_summary(m: PlannedMission, console: Console | None = None) -> None:
    con = console or Console()
    p, s, r = m.plan, m.schedule, m.report
    tiling = tiling_json(p)
    for c in p.cells if tiling is None else p.cells[:1]:
        con.print(
            f"[bold]cell {c.index}[/]: k = {c.k} drones, n = {c.n} vertices, G_{c.n}(1, "
            f"{c.k - 1}); radius {c.radius:.1f} m; L = {c.low:g} m, H = {c.high:g} m; "
            f"pads: {p.config.pads.layout}"
        )
    if tiling is not None:
        cov = tiling["coverage"]
        con.print(
            f"[bold]{tiling['cells']} cells[/] like cell 0 ({p.drones} drones) on a hexagonal "
            f"lattice {tiling['pitch_m']:.1f} m apart: {tiling['gap_m']:.1f} m between "
            f"neighbouring cells' pads (the area holds {tiling['capacity']} at the densest, "
            f"{tiling['densest_pitch_m']:.1f} m); coverage: {100 * cov['share']:.1f} % of the "
            f"area within {cov['distance_m']:g} m of a vertex"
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


def render_cells_advice(a: CellsAdvice, console: Console | None = None) -> None:
    con = console or Console()
    table = Table(title=f"cells for {a.drones} drones (requirement {a.requirement_m:.2f} m)")
    for col in ("drones per cell", "n", "radius (m)", "clearance (m)", "cells", "area holds"):
        table.add_column(col, justify="right")
    for x in a.shapes:
        mark = " *" if x == a.chosen else ""
        table.add_row(
            f"{x.k}{mark}", str(x.n), f"{x.radius_m:g}", f"{x.clearance_m:.2f}", str(x.cells),
            str(x.capacity),
        )  # fmt: skip
    for k in a.unclear:
        table.add_row(str(k), "-", "-", "no radius clears", "-", "-")
    con.print(table)
    con.print(a.words())
