"""Operator commands (token required): launch, stop, land now, return now, replace.

A command to drones answers 200 only when every drone it went to accepted it. If any drone
refused it or did not acknowledge it, the answer is **502** (the drones, behind the OCU, did
not do it) with ``detail`` naming them and ``results`` per drone as with a 200: an emergency
command that was not carried out must never look like one that was.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field, StrictInt

from ocu.api.deps import Ocu, Token
from ocu.link.address import MAX_ID_OFFSET, SYSTEM_IDS

router = APIRouter(prefix="/api/commands", tags=["commands"], dependencies=[Token])


class Target(BaseModel):
    """Which drones: ``drones``, or every drone of ``cells``; neither (or null) means all."""

    model_config = ConfigDict(extra="forbid")
    drones: list[StrictInt] | None = Field(default=None, description="global drone indices")
    cells: list[StrictInt] | None = Field(
        default=None,
        description="cell indices: every drone of these cells (a launch puts them on the "
        "plan's schedule, as a launch of all does); not with drones",
    )


class Replacement(BaseModel):
    model_config = ConfigDict(extra="forbid")
    drone: StrictInt = Field(ge=0, description="the lost drone's global index (its swarm ID)")
    sysid: StrictInt = Field(
        ge=1, le=MAX_ID_OFFSET + SYSTEM_IDS,
        description="the spare airframe's id: its MAVLink system id, plus its link's id_offset",
    )  # fmt: skip


def _check(ocu: Ocu, drones: list[int] | None) -> list[int] | None:
    if drones is None:
        return None
    known = ocu.planbook.mission.plan.drones
    bad = [d for d in drones if not 0 <= d < known]
    if bad:
        raise HTTPException(422, f"drones {bad} are not in the plan (0..{known - 1})")
    return drones


def _targets(ocu: Ocu, target: Target) -> list[int] | None:
    """The drones a command goes to (None: all), checked against the plan."""
    if target.cells is None:
        return _check(ocu, target.drones)
    if target.drones is not None:
        raise HTTPException(422, "give drones or cells, not both")
    plan = ocu.planbook.mission.plan
    bad = [c for c in target.cells if not 0 <= c < len(plan.cells)]
    if bad:
        raise HTTPException(422, f"cells {bad} are not in the plan (0..{len(plan.cells) - 1})")
    return sorted(
        {c.first_drone + i for c in (plan.cells[j] for j in target.cells) for i in range(c.k)}
    )


@router.post("/launch")
def launch(ocu: Ocu, target: Target) -> dict[str, Any]:
    """Step 5: all drones, or every drone of the given cells, on the plan's launch schedule;
    the given drones now."""
    drones = _targets(ocu, target)
    scheduled = ocu.operator.launch(drones, on_schedule=target.cells is not None)
    # an operator's launch asks again an airframe the rotation refused
    ocu.recharge.release([ocu.bindings.sysid_of(s.drone) for s in scheduled])
    return {"scheduled": [{"drone": s.drone, "at": s.due} for s in scheduled]}


def _answer(what: str, results: dict[int, str]) -> Any:
    """200 with ``results`` when every drone accepted; else 502 saying which did not."""
    failed = {d: r for d, r in results.items() if not r.startswith("MAV_RESULT_ACCEPTED")}
    body: dict[str, Any] = {"results": results}
    if not failed:
        return body
    body["failed"] = sorted(failed)
    body["detail"] = f"{what} was not carried out by drones {sorted(failed)}: " + "; ".join(
        f"{d}: {r.removeprefix('failed: ')}" for d, r in sorted(failed.items())
    )
    return JSONResponse(body, status_code=502)


_FAILED: dict[int | str, dict[str, Any]] = {
    502: {"description": "some drone refused the command or did not acknowledge it"}
}


@router.post("/stop", responses=_FAILED)
def stop(ocu: Ocu, target: Target) -> Any:
    """Step 9: land at the pad on the next pass home (the paper's STOP); no relaunch."""
    return _answer("STOP", ocu.operator.stop(_targets(ocu, target)))


@router.post("/land-now", responses=_FAILED)
def land_now(ocu: Ocu, target: Target) -> Any:
    """Emergency: land where it is."""
    return _answer("LAND NOW", ocu.operator.land_now(_targets(ocu, target)))


@router.post("/return-now", responses=_FAILED)
def return_now(ocu: Ocu, target: Target) -> Any:
    """Emergency: fly straight back to the pad and land (not deconflicted)."""
    return _answer("RETURN NOW", ocu.operator.return_now(_targets(ocu, target)))


@router.post("/replace")
def replace(ocu: Ocu, body: Replacement) -> dict[str, Any]:
    """Step 7: bind a spare airframe to a lost drone's ID and launch it."""
    _check(ocu, [body.drone])
    ocu.operator.replace(body.drone, body.sysid)
    return {"drone": body.drone, "sysid": body.sysid, "launch": "scheduled now"}
