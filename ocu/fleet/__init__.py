"""Fleet state: every airframe the OCU hears, its binding to a swarm ID, and coverage."""
