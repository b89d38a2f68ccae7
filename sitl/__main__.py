"""``python -m sitl``: run a swarm of simulated ArduCopters until SIGINT/SIGTERM.

Prints one JSON line per vehicle on stdout (sysid, ports, home), then runs. Logs go to stderr.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
from collections.abc import Sequence
from types import FrameType

from sitl._errors import SitlError
from sitl._swarm import Swarm


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sitl",
        description="Run N simulated ArduCopter vehicles speaking MAVLink 2 over UDP.",
    )
    p.add_argument("--vehicles", type=int, help="number of vehicles (default: from --config)")
    p.add_argument("--home", help="LAT,LON[,ALT] around which default pads are laid out")
    p.add_argument("--base-port", type=int, default=5760, help="GCS port of vehicle 0 (0: any)")
    p.add_argument("--speedup", type=float, default=1.0, help="simulated seconds per second")
    p.add_argument("--config", help="JSON or TOML file with per-vehicle settings")
    p.add_argument("--out", action="append", default=[], metavar="HOST:PORT",
                   help="also stream every GCS link to this address (repeatable)")  # fmt: skip
    p.add_argument("--shared-gcs-port", type=int, help="one port serving all vehicles by sysid")
    p.add_argument("--control-port", type=int, help="JSON fault/control channel port")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--seed", type=int, default=0, help="seed for noise, wind and packet faults")
    p.add_argument("--record", metavar="FILE",
                   help="append true positions to FILE (format: sitl._record)")  # fmt: skip
    p.add_argument("--record-every", type=float, default=0.2, metavar="S",
                   help="simulated seconds between recorded samples (default 0.2)")  # fmt: skip
    p.add_argument("--radio", metavar="K=V,...",
                   help="link model, e.g. latency_ms=20,jitter_ms=5,bytes_per_s=7200,"
                   "queue_bytes=4096,loss=1,duplicate=0,per_radio=0 (default: the config's "
                   "[radio], else loopback-fast; see sitl/_radio.py)")  # fmt: skip
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        stream=sys.stderr,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
    )
    try:
        if args.vehicles is not None and args.vehicles < 1:
            raise SitlError("--vehicles must be at least 1")
        if args.vehicles is None and args.config is None:
            raise SitlError("give --vehicles (or a --config with vehicle entries)")
        if args.home is None and args.config is None:
            raise SitlError("give --home LAT,LON (or a --config with homes)")
        swarm = Swarm(
            vehicles=args.vehicles, home=args.home, base_port=args.base_port,
            speedup=args.speedup, config=args.config, out=args.out,
            shared_gcs_port=args.shared_gcs_port, control_port=args.control_port,
            host=args.host, seed=args.seed, record=args.record, record_every=args.record_every,
            radio=args.radio,
        )  # fmt: skip
        core = swarm.open()
    except SitlError as exc:
        print(f"sitl: error: {exc}", file=sys.stderr)
        return 2

    def _stop(signum: int, frame: FrameType | None) -> None:
        core.request_stop()

    if threading.current_thread() is threading.main_thread():  # before anyone knows we are up
        signal.signal(signal.SIGINT, _stop)
        signal.signal(signal.SIGTERM, _stop)
    for record in core.describe():
        print(json.dumps(record), flush=True)
    logging.getLogger("sitl").info(
        "%d vehicles running, speedup %g", len(core.vehicles), args.speedup
    )
    try:
        core.run()
    finally:
        core.close()
    rtf = core.clock.real_time_factor()
    logging.getLogger("sitl").info("stopped after %.1f s simulated (x%.2f)", core.clock.now, rtf)
    return 0


if __name__ == "__main__":
    sys.exit(main())
