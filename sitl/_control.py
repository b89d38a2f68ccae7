"""Fault and control operations, and the JSON-over-UDP control channel that exposes them.

Control channel (``--control-port``): send one JSON object per UDP datagram to
``127.0.0.1:PORT``; the reply (to the sender) is one JSON object::

    -> {"id": 1, "cmd": "kill", "sysid": 3}
    <- {"id": 1, "ok": true, "result": null}
    <- {"id": 1, "ok": false, "error": "no vehicle with sysid 3"}

Commands and their arguments (``sysid`` picks the vehicle, or ``index`` (0-based) when
sysids repeat beyond 254 vehicles; ``link`` is "gcs", "companion" or "shared"; percentages
are 0..100):

- ``ping`` → ``{"sim_time", "vehicles", "speedup", "real_time_factor"}``
- ``state`` {sysid} → the vehicle's true state (position, mode, EKF start-up, battery, faults)
- ``kill`` {sysid}: the vehicle goes silent and loses thrust; ``revive`` {sysid} reboots it
- ``link`` {sysid, link, cut?, drop?, duplicate?, reorder?, corrupt?}: set link faults
  (fields not given are kept)
- ``battery`` {sysid, drain_factor?, to_percent?, fail?}: drain faster, set the charge, or
  fail the battery (power lost: a flying vehicle falls)
- ``recharge`` {sysid, seconds?}: full battery (only when disarmed on the ground); with
  ``seconds``, on a charger that fills an empty battery in that many simulated seconds (arming
  takes it off the charger)
- ``place`` {sysid, lat, lon}: carry a vehicle disarmed on the ground to another spot (a person
  moving a spare to a lost drone's pad)
- ``clear`` {sysid?, link?}: clear faults (of one link, one vehicle, or every vehicle)
- ``radio`` {sysid? | index? | radio?, latency_ms?, jitter_ms?, bytes_per_s?, queue_bytes?,
  loss?, duplicate?}: change the link model (:mod:`sitl._radio`) of every radio, of the one a
  vehicle is behind, or of radio number ``radio``; figures not given are kept. Returns every
  changed radio's state; with no figure, the states only (``load``: share of air time used)
- ``pause`` {paused}: stop simulated time (true) or let it go on (false); links, routing and
  the mission protocol still run, so a test can do something "before the drone gets there"
  on simulated time instead of racing the wall clock
"""

from __future__ import annotations

import json
import logging
import math
from typing import TYPE_CHECKING, Any

from sitl._errors import ControlError, SitlError
from sitl._faults import LinkFaults
from sitl._flight import Mode
from sitl._radio import RadioModel

if TYPE_CHECKING:
    from sitl._core import SwarmCore
    from sitl._link import Addr, Endpoint
    from sitl._vehicle import Vehicle

log = logging.getLogger("sitl.control")
LINKS = ("gcs", "companion", "shared")
REPLY_RADIOS = 16  #: past this many radios a reply sums them up (a datagram holds ~64 kB)


def summarise(states: list[dict[str, Any]]) -> dict[str, Any]:
    """Many radios' states in one: totals, the busiest radio's load, the first one's model."""
    total = {k: sum(s[k] for s in states) for k in ("packets", "bytes", "queue_drops", "lost")}
    loads = [float(s["load"]) for s in states]
    return {
        "radios": len(states), **total,
        "duplicated": sum(s["duplicated"] for s in states),
        "load_max": max(loads), "load_mean": sum(loads) / len(loads),
        "model": states[0]["model"],
    }  # fmt: skip


class Controls:
    """Fault/control operations on a running core. Call on the loop thread."""

    def __init__(self, core: SwarmCore) -> None:
        self.core = core

    def _link(self, v: Vehicle, link: str) -> Any:
        if link not in LINKS:
            raise ControlError(f"link must be one of {', '.join(LINKS)}, got {link!r}")
        ch = self.core.links.get((v.i, link))
        if ch is None:
            raise ControlError(f"vehicle {v.sysid} has no {link} link")
        return ch

    def kill(self, v: Vehicle) -> None:
        v.kill()

    def revive(self, v: Vehicle) -> None:
        if not v.alive:
            v.reboot()

    def set_link_fault(self, v: Vehicle, link: str, **fields: Any) -> dict[str, Any]:
        allowed = {"cut", "drop", "duplicate", "reorder", "corrupt"}
        unknown = sorted(set(fields) - allowed)
        if unknown:
            raise ControlError(f"unknown link fault(s): {', '.join(unknown)}")
        faults: LinkFaults = self._link(v, link).faults
        faults.update(**fields)
        return faults.as_dict()

    def clear_link_faults(self, v: Vehicle, link: str | None = None) -> None:
        for name in [link] if link else LINKS:
            if (v.i, name) in self.core.links or link:
                self._link(v, name).faults.clear()

    def drain_battery(
        self, v: Vehicle, *, factor: float | None = None, to_percent: float | None = None
    ) -> None:
        b = v.fleet.batt
        if factor is not None:
            if not (isinstance(factor, int | float) and math.isfinite(factor) and factor >= 0):
                raise ControlError(f"drain factor must be >= 0, got {factor!r}")
            b.drain_factor[v.i] = float(factor)
        if to_percent is not None:
            if not (isinstance(to_percent, int | float) and 0 <= to_percent <= 100):
                raise ControlError(f"to_percent must be within 0..100, got {to_percent!r}")
            frac = float(to_percent) / 100.0
            b.energy_wh[v.i] = b.capacity_wh[v.i] * frac
            b.consumed_mah[v.i] = b.capacity_mah(v.i) * (1.0 - frac)
            if frac <= 0 and v.flight.armed and not v.flight.airborne:
                v.flight.on_battery_empty()

    def fail_battery(self, v: Vehicle) -> None:
        v.fleet.batt.failed[v.i] = True
        v.flight.on_battery_empty()

    def recharge(self, v: Vehicle, seconds: object = 0.0) -> None:
        if v.flight.armed or v.flight.airborne:
            raise ControlError(f"vehicle {v.sysid} must be disarmed on the ground to recharge")
        if (
            not isinstance(seconds, int | float)
            or isinstance(seconds, bool)
            or not (math.isfinite(seconds) and seconds >= 0.0)
        ):
            raise ControlError(f"recharge seconds must be a number >= 0, got {seconds!r}")
        v.fleet.batt.recharge(v.i, float(seconds))
        v.failsafes.reset_battery()

    def place(self, v: Vehicle, lat: object, lon: object) -> None:
        if v.flight.armed or v.flight.airborne:
            raise ControlError(f"vehicle {v.sysid} must be disarmed on the ground to be carried")
        if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in (lat, lon)):
            raise ControlError("place needs numeric lat and lon (degrees)")
        la, lo = float(lat), float(lon)  # type: ignore[arg-type]
        if not (-90.0 <= la <= 90.0 and -180.0 <= lo <= 180.0):
            raise ControlError(f"no such place: lat {la}, lon {lo}")
        f, i = v.fleet, v.i
        f.lat0[i], f.lon0[i] = la, lo  # the vehicle's local frame moves with it
        f.kin.pos[i] = 0.0
        f.kin.leg_start[i] = 0.0
        f.kin.place_on_ground(i)
        if v.flight.home is not None:
            v.flight.home = (la, lo, v.flight.home[2])

    def clear_faults(self, v: Vehicle | None = None) -> None:
        targets = [v] if v is not None else self.core.vehicles
        for v in targets:
            self.clear_link_faults(v)
            v.fleet.batt.drain_factor[v.i] = 1.0
            v.fleet.batt.failed[v.i] = False
            if not v.alive:
                v.reboot()

    def set_radio(
        self, sysid: int | None, index: int | None, radio: object, values: dict[str, Any]
    ) -> list[dict[str, Any]]:
        """Change the model of the chosen radios (all when none is chosen); none changes when a
        figure is bad."""
        radios = self.core.radios
        if radio is not None:
            if isinstance(radio, bool) or not isinstance(radio, int):
                raise ControlError("radio must be an integer (a radio's number)")
            if not 0 <= radio < len(radios):
                raise ControlError(f"no radio {radio}: this swarm has radios 0..{len(radios) - 1}")
            chosen = [radios[radio]]
        elif sysid is not None or index is not None:
            chosen = [self.core.radio_of(self.core.vehicle(sysid, index).i)]
        else:
            chosen = radios
        if values:
            RadioModel(**chosen[0].model.as_dict()).update(**values)  # check before any change
            for r in chosen:
                r.configure(**values)
                r.reset_counters()
        return [r.state() for r in chosen]

    def radios(self) -> list[dict[str, Any]]:
        return [r.state() for r in self.core.radios]

    def ping(self) -> dict[str, Any]:
        c = self.core
        return {
            "sim_time": c.clock.now,
            "vehicles": len(c.vehicles),
            "speedup": c.clock.speedup,
            "real_time_factor": c.clock.real_time_factor(),
        }

    def pause(self, paused: object) -> dict[str, Any]:
        """Stop or restart simulated time; the links keep running."""
        if not isinstance(paused, bool):
            raise ControlError("paused must be true or false")
        clock = self.core.clock
        clock.pause() if paused else clock.resume()
        return {"sim_time": clock.now, "paused": clock.paused}

    def state(self, v: Vehicle) -> dict[str, Any]:
        f, i = v.fleet, v.i
        lat, lon, alt = v.flight.position()
        b = f.batt
        links = {}
        for name in LINKS:
            ch = self.core.links.get((v.i, name))
            if ch is not None:
                links[name] = {
                    "faults": ch.faults.as_dict(),
                    "counters": ch.injector.counters(),
                    "peers": [f"{h}:{p}" for h, p in ch.endpoint.peers],
                    "rx_messages": ch.rx_messages,
                    "rx_errors": ch.rx_errors,
                }
        mode = v.flight.mode
        return {
            "sysid": v.sysid,
            "index": v.i,
            "alive": v.alive,
            "armed": v.flight.armed,
            "airborne": v.flight.airborne,
            "mode": mode.name if isinstance(mode, Mode) else str(mode),
            "custom_mode": int(mode),
            "gps_fix": v.flight.has_fix,
            "ekf_origin": v.flight.ekf_origin,
            "ekf_ready": v.flight.position_ok,
            "lat": lat,
            "lon": lon,
            "alt": alt,
            "relative_alt": alt - v.flight.home_alt(),
            "velocity": [float(x) for x in f.kin.vel[i]],
            "home": list(v.flight.home) if v.flight.home else None,
            "battery": {
                "remaining_pct": round(b.soc_of(i) * 100.0, 3),
                "energy_wh": float(b.energy_wh[i]),
                "capacity_wh": float(b.capacity_wh[i]),
                "voltage": b.voltage_of(i),
                "failed": bool(b.failed[i]),
                "drain_factor": float(b.drain_factor[i]),
                "charging": b.charging(i),
            },
            "mission": {
                "count": len(v.mission.plans[0]),
                "plan_id": v.mission.plan_id(0),
                "current": v.runner.current,
                "running": v.runner.running,
                "fence_count": len(v.mission.plans[1]),
                "rally_count": len(v.mission.plans[2]),
            },
            "links": links,
            "radio": self.core.radio_of(v.i).state(),
            "sim_time": self.core.clock.now,
        }


class ControlServer:
    """Serves :class:`Controls` as JSON datagrams on an endpoint (loop thread)."""

    def __init__(self, core: SwarmCore, endpoint: Endpoint) -> None:
        self.controls = Controls(core)
        self.endpoint = endpoint

    def on_datagram(self, data: bytes, addr: Addr) -> None:
        req_id: Any = None
        try:
            try:
                request = json.loads(data)
            except ValueError:
                raise ControlError("request is not valid JSON") from None
            if not isinstance(request, dict):
                raise ControlError("request must be a JSON object")
            req_id = request.pop("id", None)
            result = self.dispatch(request)
            reply: dict[str, Any] = {"id": req_id, "ok": True, "result": result}
        except (SitlError, TypeError, ValueError) as exc:
            reply = {"id": req_id, "ok": False, "error": str(exc)}
        except Exception as exc:  # a bug: answer rather than kill the swarm
            log.exception("control request failed")
            reply = {"id": req_id, "ok": False, "error": f"internal error: {exc!r}"}
        try:
            self.endpoint.sock.sendto(json.dumps(reply).encode(), addr)
        except OSError:
            log.warning("could not answer control request from %s", addr)

    def dispatch(self, request: dict[str, Any]) -> Any:
        c = self.controls
        cmd = request.pop("cmd", None)
        sysid = request.pop("sysid", None)
        index = request.pop("index", None)
        if sysid is not None and (isinstance(sysid, bool) or not isinstance(sysid, int)):
            raise ControlError("sysid must be an integer")

        def need() -> Vehicle:
            if sysid is None and index is None:
                raise ControlError(f"{cmd} needs a sysid or an index")
            return self.controls.core.vehicle(sysid, index)

        if cmd == "ping":
            return c.ping()
        if cmd == "state":
            return c.state(need())
        if cmd == "kill":
            return c.kill(need())
        if cmd == "revive":
            return c.revive(need())
        if cmd == "link":
            link = request.pop("link", None)
            return c.set_link_fault(need(), str(link), **request)
        if cmd == "battery":
            v = need()
            fail = request.pop("fail", False)
            factor = request.pop("drain_factor", None)
            to_percent = request.pop("to_percent", None)
            if request:
                raise ControlError(f"unknown battery argument(s): {', '.join(sorted(request))}")
            c.drain_battery(v, factor=factor, to_percent=to_percent)
            if fail:
                c.fail_battery(v)
            return None
        if cmd == "recharge":
            return c.recharge(need(), request.pop("seconds", 0.0))
        if cmd == "place":
            return c.place(need(), request.pop("lat", None), request.pop("lon", None))
        if cmd == "pause":
            return c.pause(request.pop("paused", True))
        if cmd == "radio":
            states = c.set_radio(sysid, index, request.pop("radio", None), request)
            return states if len(states) <= REPLY_RADIOS else summarise(states)
        if cmd == "clear":
            link = request.pop("link", None)
            if link is not None:
                return c.clear_link_faults(need(), str(link))
            return c.clear_faults(need() if sysid is not None or index is not None else None)
        raise ControlError(f"unknown command {cmd!r}")
