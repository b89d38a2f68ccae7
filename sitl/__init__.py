"""Pure-Python MAVLink SITL swarm: the flight-hardware stand-in (issue 3).

N ArduCopter-like vehicles in one process, each a MAVLink 2 system (ArduPilot dialect,
autopilot compid 1, HEARTBEAT QUADROTOR / ARDUPILOTMEGA, ArduCopter custom modes) with two
UDP links on 127.0.0.1, routed as ArduPilot routes them. As a client sees it, a vehicle
behaves like ArduCopter 4.5.5 SITL (``tests/ardupilot/test_parity.py`` checks it side by
side): it streams nothing but HEARTBEAT until asked (message intervals per link), its EKF uses
GPS only ~41 simulated seconds after boot (arming waits; ``ekf_delay`` in the config makes
it shorter), and missions read back as ArduPilot stores them. Depends on pymavlink, numpy
and the standard library only.

Command line::

    python -m sitl --vehicles N --home LAT,LON[,ALT] [--base-port P] [--speedup X]
                   [--config FILE] [--out HOST:PORT]... [--shared-gcs-port PORT]
                   [--control-port PORT] [--seed S]

prints one JSON line per vehicle (``sysid, index, host, gcs_port, companion_port,
shared_gcs_port, control_port, home{lat,lon,alt}, signing``) and runs until SIGINT/SIGTERM.
Vehicle ``i`` listens on ``P + 10*i`` (GCS link) and ``P + 10*i + 1`` (companion link);
``--base-port 0`` takes free ports. A client connects with pymavlink
``udpout:127.0.0.1:PORT`` (the vehicle answers whoever sent to it). Per-vehicle settings
(pad/home, speeds, battery, signing key, wind, GPS noise) come from ``--config``: see
:mod:`sitl._config`. Faults over JSON/UDP on ``--control-port``: see :mod:`sitl._control`.

Python::

    with Swarm(vehicles=3, home=(47.3977, 8.5456, 488.0), base_port=0, speedup=10) as swarm:
        port = swarm.vehicles[0].gcs_port
        swarm.set_link_fault(1, "gcs", drop=20.0)

``async with Swarm(...)`` works the same way; the engine runs on its own thread.
"""

from sitl._config import VehicleConfig, build_vehicle_configs, load_config_file
from sitl._errors import ConfigError, ControlError, SitlError
from sitl._flight import Mode
from sitl._swarm import Swarm, VehicleInfo

__all__ = [
    "ConfigError",
    "ControlError",
    "Mode",
    "SitlError",
    "Swarm",
    "VehicleConfig",
    "VehicleInfo",
    "build_vehicle_configs",
    "load_config_file",
]
