"""PNG plots of a campaign's distributions against the certificate's figures."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def _plot(
    values: list[float],
    marks: list[tuple[float, str, str]],
    *,
    title: str,
    xlabel: str,
    path: Path,
) -> Path:
    """A histogram of per-run values with its empirical CDF, and vertical lines ``marks``
    (value, label, colour)."""
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=110)
    bins = max(5, min(40, len(values) // 2 or 1))
    ax.hist(values, bins=bins, color="0.6", edgecolor="0.3", label=f"runs ({len(values)})")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("runs")
    cdf = ax.twinx()
    xs = np.sort(np.asarray(values))
    cdf.step(xs, np.arange(1, len(xs) + 1) / len(xs), where="post", color="tab:blue", lw=1.2)
    cdf.set_ylim(0, 1.02)
    cdf.set_ylabel("fraction of runs at or below", color="tab:blue")
    for x, label, colour in marks:
        ax.axvline(x, color=colour, ls="--", lw=1.5, label=f"{label} {x:.2f} m")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_campaign(report: dict[str, Any], workdir: Path) -> list[Path]:
    """``min_separation.png`` and ``cross_track.png``; none when no run was measured."""
    rows = [r for r in report["runs_detail"] if r["status"] == "measured"]
    if not rows:
        return []
    cert = report["certificate"]
    # (a run that never had two drones airborne at once has no closest approach)
    seps = [float(r["min_separation_m"]) for r in rows if r["min_separation_m"] is not None]
    xts = [float(r["max_cross_track_m"]) for r in rows]
    sep_marks = [
        (cert["separation_m"], "separation", "tab:red"),
        (cert["certified_clearance_m"], "certified clearance", "tab:green"),
    ]
    plots = []
    if seps:
        plots.append(_plot(
            seps, sep_marks, title="closest approach of two airborne drones, per run",
            xlabel="minimum 3-D separation flown (m)", path=workdir / "min_separation.png",
        ))  # fmt: skip
    plots.append(_plot(
        xts, [(cert["corridor_m"], "corridor", "tab:red")],
        title="largest distance from the planned leg, per run",
        xlabel="max cross-track (m)", path=workdir / "cross_track.png",
    ))  # fmt: skip
    return plots
