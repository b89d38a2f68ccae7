"""The vertex edit check of Section VI: move one vertex, accept only if the plan stays safe.

An edit is accepted only if the polygon stays strictly convex (rule 1) and the clearance
certificate still holds (our strict form of rule 2: no two legs of different drones come
closer than the requirement — which subsumes "no isosceles triangle"). The certificate is
updated incrementally; :func:`check_move` returns the new certificate either way, so a rejected
edit can say what clearance it would have had.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from ocu.planning.plan import Plan
from ocu.safety.clearance import Clearance, ClearanceReport
from ocu.safety.convexity import moved_convexity_problem


@dataclass(frozen=True, slots=True)
class EditVerdict:
    """The outcome of one vertex edit."""

    accepted: bool
    reason: str
    cell: int
    vertex: int
    lat: float
    lon: float
    clearance: Clearance  #: the certificate of the edited plan (accepted or not)
    report: ClearanceReport
    elapsed_s: float

    @property
    def plan(self) -> Plan:
        return self.clearance.plan


def check_move(
    current: Clearance, *, cell: int, vertex: int, lat: float, lon: float
) -> EditVerdict:
    """Check moving ``vertex`` of ``cell`` to (lat, lon) against the current certificate."""
    t0 = time.perf_counter()
    plan = current.plan
    moved, changed = plan.moved_vertex(cell, vertex, lat, lon)
    cert = current.moved(moved, changed)
    before = current.convexity
    problem = moved_convexity_problem(
        plan.cells[cell].xy, moved.cells[cell].xy, vertex, before[cell]
    )
    cert.__dict__["convexity"] = (*before[:cell], problem, *before[cell + 1 :])
    report = cert.report(worst=1)
    elapsed = time.perf_counter() - t0
    if problem is not None:
        reason = f"rejected: {problem}; keep the polygon strictly convex (Section VI, rule 1)"
        accepted = False
    elif not report.ok:
        reason = f"rejected: {report.verdict()}"
        accepted = False
    else:
        reason = f"accepted: {report.verdict()}"
        accepted = True
    return EditVerdict(
        accepted=accepted,
        reason=reason,
        cell=cell,
        vertex=vertex,
        lat=lat,
        lon=lon,
        clearance=cert,
        report=report,
        elapsed_s=elapsed,
    )
