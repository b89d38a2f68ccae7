"""Pure-Python MAVLink SITL swarm: the flight-hardware stand-in (see issue 3)."""
