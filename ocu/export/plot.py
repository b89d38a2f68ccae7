"""A PNG plot of the plan in plan view, legs coloured by drone, the tightest pair marked."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ocu.planning.leg import LegKind
from ocu.planning.plan import Plan
from ocu.safety.clearance import ClearanceReport


def plot_plan(plan: Plan, report: ClearanceReport, path: Path) -> Path:
    legs = plan.legs
    fig, ax = plt.subplots(figsize=(8, 8), dpi=110)
    cmap = plt.get_cmap("tab20" if plan.drones > 10 else "tab10")
    ax.plot(
        plan.area.boundary[:, 0],
        plan.area.boundary[:, 1],
        color="0.75",
        lw=1,
        label="area of interest",
    )
    for i in range(len(legs)):
        kind = LegKind(int(legs.kind[i]))
        color = cmap(int(legs.owner[i]) % cmap.N)
        style = {LegKind.A1: "-", LegKind.A2: "--"}.get(kind, ":")
        ax.plot(
            [legs.p0[i, 0], legs.p1[i, 0]],
            [legs.p0[i, 1], legs.p1[i, 1]],
            style,
            color=color,
            lw=1.0 if plan.drones <= 20 else 0.3,
        )
    label_every = max(1, sum(c.n for c in plan.cells) // 40)
    for c in plan.cells:
        ax.scatter(c.xy[:, 0], c.xy[:, 1], s=12, color="k", zorder=3)
        for j in range(0, c.n, label_every):
            v = c.xy[j] - np.asarray(c.center)
            off = 0.06 * c.radius * v / max(float(np.linalg.norm(v)), 1e-9)
            ax.annotate(str(j), c.xy[j] + off, ha="center", va="center", fontsize=7)
    ax.scatter(plan.pads[:, 0], plan.pads[:, 1], marker="s", s=14, color="0.3", label="pads")
    ax.scatter([0.0], [0.0], marker="*", s=120, color="k", label="maintenance site")
    if report.closest is not None:
        a, b = np.asarray(report.closest.point_a), np.asarray(report.closest.point_b)
        mid = (a + b) / 2
        ax.scatter(
            [mid[0]],
            [mid[1]],
            s=160,
            facecolors="none",
            edgecolors="red",
            lw=2,
            zorder=5,
            label=f"min clearance {report.closest.distance_m:.2f} m",
        )
    k = ", ".join(f"k={c.k} n={c.n}" for c in plan.cells)
    verdict = "PASS" if report.ok else "FAIL"
    ax.set_title(
        f"{k}: min clearance {report.min_m:.2f} m (required "
        f"{report.requirement_m:.2f} m) {verdict}",
        fontsize=10,
    )
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal")
    ax.grid(True, lw=0.3)
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
