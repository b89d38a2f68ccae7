"""Real ArduCopter 4.5.5 SITL for the tests in this folder (marker ``ardupilot``).

The binary comes from ``ARDUPILOT_SITL`` (default ``../shared/ardupilot/arducopter``); without
it every test here is skipped, saying so, and a fresh clone still passes. Instances are started
by :func:`ocu.ardupilot.start_instances` in free port slots, each from its own scratch folder,
and ended by PID when the test is done (they also exit if this process dies).
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import pytest

from ocu import ardupilot

HERE = Path(__file__).parent
TRIO = HERE.parents[1] / "configs" / "trio.toml"  #: three drones, 150 m radius (ArduCopter's site)
#: simulated seconds per wall second: 5 is what stays reliable here with four instances, the
#: OCU and four agents on two cores (ArduCopter's README: measure before going higher)
SPEEDUP = float(os.environ.get("ARDUPILOT_SPEEDUP", "5"))
#: the pads' ArduCopter needs with the trio mission: a battery that lasts, and baro
#: altitude that is true (default BARO_GND_TEMP reads ~4 % high)
PARAMS: dict[str, float] = {"BARO_GND_TEMP": 15.0}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    exe = ardupilot.binary()
    where = os.environ.get("ARDUPILOT_SITL", str(ardupilot.DEFAULT_BINARY))
    skip = pytest.mark.skip(
        reason=f"no ArduCopter SITL binary at {where} (set ARDUPILOT_SITL to an ArduCopter 4.5 "
        "SITL build)"
    )
    for item in items:
        if HERE in Path(str(item.fspath)).parents:
            item.add_marker(pytest.mark.ardupilot)
            if exe is None:
                item.add_marker(skip)


@contextmanager
def arducopters(
    homes: Sequence[tuple[float, float]], workdir: Path, *, params: dict[str, float] | None = None
) -> Iterator[list[ardupilot.Instance]]:
    """ArduCopter instances at ``homes`` (sysid 1, 2, ...), in free port slots."""
    first = ardupilot.free_instances(len(homes))
    inst = ardupilot.start_instances(
        homes, workdir, speedup=SPEEDUP, params={**PARAMS, **(params or {})}, first_instance=first
    )
    try:
        yield inst
    finally:
        ardupilot.stop_instances(inst)
