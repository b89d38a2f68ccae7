"""An agent on a ``tcp:`` link (ArduPilot's SERIALn ports): it reconnects when its autopilot
comes back, and a SIGTERM ends it at once when the autopilot is gone. It used to sit in
pymavlink's own reconnect, several seconds blocked on every send and read, deaf to SIGTERM."""

from __future__ import annotations

import signal
import socket
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as M

from tests.firmware_rules.agent_helpers import agent_process

SYSID = 5


def _listener(port: int = 0) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind(("127.0.0.1", port))
    s.listen(1)
    s.settimeout(30.0)
    return s


def _talk(conn: socket.socket, seconds: float) -> bool:
    """Play the autopilot (HEARTBEATs) until the agent answers as our system, or time out."""
    mav = M.MAVLink(None, srcSystem=SYSID, srcComponent=1)
    codec = M.MAVLink(None)
    codec.robust_parsing = True
    conn.settimeout(0.2)
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        hb = M.MAVLink_heartbeat_message(
            M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, M.MAV_STATE_STANDBY, 3
        )
        conn.sendall(hb.pack(mav))
        try:
            data = conn.recv(4096)
        except TimeoutError:
            continue
        for m in codec.parse_buffer(data) or []:
            if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == SYSID:
                return True  # it learnt its system id from us: the link works
    return False


def test_tcp_agent_reconnects_and_stops_on_sigterm_with_its_autopilot_gone(
    tmp_path: Path,
) -> None:
    server = _listener()
    port = server.getsockname()[1]
    with agent_process(f"tcp:127.0.0.1:{port}", tmp_path, "agent") as agent:
        conn, _ = server.accept()
        assert _talk(conn, 30.0), "the agent never answered on its tcp link"
        conn.close()
        server.close()  # the autopilot is gone: nothing listens any more
        time.sleep(0.5)
        server = _listener(port)  # ... and back: the agent opens the link again by itself
        conn, _ = server.accept()
        assert _talk(conn, 30.0), "the agent did not speak again after reconnecting"
        conn.close()
        server.close()  # gone for good
        time.sleep(1.0)  # it is trying to reconnect now
        agent.proc.send_signal(signal.SIGTERM)
        try:
            rc = agent.proc.wait(timeout=5.0)
        except Exception:
            raise AssertionError("the agent ignored SIGTERM with its tcp autopilot gone") from None
        assert rc == 0, (tmp_path / "agent.err").read_text()
