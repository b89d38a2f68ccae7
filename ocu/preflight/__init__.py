"""Preflight: the autopilot parameters that keep the certificate true (issue 19).

- :mod:`~ocu.preflight.profile`: the mission's safe profile, one rule per parameter, and why;
- :mod:`~ocu.preflight.params`: reading and setting them over the hub, ArduPilot's way;
- :mod:`~ocu.preflight.check`: each airframe's verdict, and the gate every launch passes.
"""
