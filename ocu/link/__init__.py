"""MAVLink 2 links of the OCU: endpoints, the hub that routes by system id, and the
protocol clients (mission, parameters, commands)."""
