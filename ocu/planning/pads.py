"""Launch/landing pads and the access legs between a pad and a drone's first waypoint.

Section VI-B offers space division (a pad per drone, legs that do not cross) or time division
(a shared site, staggered launches). ``radial`` pads stand ``offset`` metres radially outside
vertex i, so drone i's access legs stay outside the circle, clear of the other drones' legs.
``site`` pads stand in a compact grid around the maintenance site; their legs converge, and the
launch schedule must keep conflicting ones apart in time.
"""

from __future__ import annotations

import math

import numpy as np

from ocu.config import PadConfig
from ocu.planning.cell import Cell
from ocu.planning.geodesy import FloatArray


def radial_pads(cell: Cell, *, offset: float, altitude: float) -> FloatArray:
    """(k, 3) pads: pad i on the ray from the centre through vertex i, ``offset`` beyond it."""
    c = np.asarray(cell.center)
    v = cell.xy[: cell.k]
    out = v - c
    norm = np.linalg.norm(out, axis=-1, keepdims=True)
    unit = out / np.where(norm > 0, norm, 1.0)
    xy = v + offset * unit
    return np.column_stack([xy, np.full(cell.k, altitude)])


def site_pads(
    count: int, *, site: tuple[float, float], spacing: float, altitude: float
) -> FloatArray:
    """(count, 3) pads in a square grid centred on the site, ``spacing`` metres apart."""
    side = math.ceil(math.sqrt(count))
    idx = np.arange(count)
    gx = (idx % side) - (side - 1) / 2.0
    gy = (idx // side) - (side - 1) / 2.0
    xy = np.column_stack([site[0] + spacing * gx, site[1] + spacing * gy])
    return np.column_stack([xy, np.full(count, altitude)])


def place_pads(cells: list[Cell], cfg: PadConfig, site: tuple[float, float]) -> FloatArray:
    """Pads for every drone of every cell, indexed by global drone index."""
    if cfg.layout == "site":
        total = sum(c.k for c in cells)
        return site_pads(total, site=site, spacing=cfg.spacing_m, altitude=cfg.altitude_m)
    return np.concatenate(
        [radial_pads(c, offset=cfg.offset_m, altitude=cfg.altitude_m) for c in cells]
    )
