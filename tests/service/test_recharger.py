"""The maintenance site's recharger and the soak both drive a real sitl's control channel."""

from __future__ import annotations

import time

import pytest

from ocu.errors import OcuError
from ocu.service.maintenance import SitlRecharger
from ocu.sitl_control import SitlControl
from sitl import Swarm


def test_recharger_fills_a_landed_battery_and_control_errors_say_why() -> None:
    with Swarm(vehicles=2, home="40.0,-74.0", base_port=0, control_port=0, speedup=5) as swarm:
        port = swarm.control_port
        assert port is not None
        control = SitlControl(("127.0.0.1", port))
        swarm.drain_battery(1, to_percent=20.0)
        assert control.state(1)["battery"]["remaining_pct"] == pytest.approx(20.0, abs=0.5)
        assert SitlRecharger(f"127.0.0.1:{port}").recharge(1)
        assert control.state(1)["battery"]["remaining_pct"] == pytest.approx(100.0, abs=0.1)
        t0 = control.sim_time()
        time.sleep(0.2)
        assert control.sim_time() > t0  # simulated time runs
        with pytest.raises(OcuError, match="no vehicle with sysid 9"):
            control.call(cmd="kill", sysid=9)
        assert not SitlRecharger(f"127.0.0.1:{port}").recharge(9)  # refused: False, no raise
    with pytest.raises(OcuError, match="did not answer"):
        SitlControl(("127.0.0.1", port), timeout=0.2, tries=2).sim_time()  # sitl is gone
