"""The soak: the whole stand-in system flown faster than real time under faults, and judged
from ground truth (``ocu soak``; the figures of issue 6).

- :mod:`~ocu.soak.faults`: the seeded plan of launches and faults
- :mod:`~ocu.soak.harness`: runs sitl, the agents and ``ocu serve`` and plays the plan
- :mod:`~ocu.soak.journal`: what it did and saw; the database checks after each crash
- :mod:`~ocu.soak.truth`: the sitl recording in the plan's frame
- :mod:`~ocu.soak.separation`, :mod:`~ocu.soak.corridor`, :mod:`~ocu.soak.revisit`: the figures
- :mod:`~ocu.soak.report`: the criteria, the report and :func:`run_soak`
- :mod:`~ocu.soak.service`: ``ocu serve`` as a child process (also used by the tests)
"""
