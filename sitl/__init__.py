"""Pure-Python MAVLink SITL swarm: the flight-hardware stand-in (see issue 3).

N ArduCopter-like vehicles in one process, each a MAVLink 2 system (autopilot compid 1) with
a GCS link and a companion link on UDP, routing between them as ArduPilot does. Start it with
``python -m sitl`` or :class:`Swarm`. Depends on pymavlink, numpy and the standard library.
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
