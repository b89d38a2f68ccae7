"""``python -m firmware_rules``: run the onboard agent of one drone until SIGINT/SIGTERM.

    python -m firmware_rules --autopilot udpout:127.0.0.1:5761 [--id I] [--config FILE]
                             [--sysid S] [--log FILE] [--baud B] [--signing-key FILE] [-v]

Bad input ends with a one-line message on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from collections.abc import Sequence
from types import FrameType

from firmware_rules._agent import Agent
from firmware_rules._config import load_config
from firmware_rules._errors import FirmwareError
from firmware_rules._signing import load_signing_key


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        self.print_usage(sys.stderr)
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="python -m firmware_rules",
        description="Onboard agent: flies one drone's circulant cycle through its autopilot.",
    )
    p.add_argument("--autopilot", required=True, metavar="CONN",
                   help="pymavlink connection string: udpout:HOST:PORT, udpin:HOST:PORT, "
                        "tcp:HOST:PORT or a serial device")  # fmt: skip
    p.add_argument("--id", type=int, metavar="I", help="swarm ID (parameter SWARM_ID)")
    p.add_argument("--config", metavar="FILE", help="TOML/JSON file of initial parameters")
    p.add_argument("--sysid", type=int, metavar="S",
                   help="the vehicle's system id (default: from its HEARTBEAT)")  # fmt: skip
    p.add_argument("--log", metavar="FILE", help="append the flight log (JSON lines) here")
    p.add_argument("--baud", type=int, default=57600, help="serial baud rate (default 57600)")
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing key file (64 hex digits, or a passphrase): sign all "
                        "sent, accept only signed input")  # fmt: skip
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        stream=sys.stderr,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
    )
    if args.sysid is not None and not 1 <= args.sysid <= 255:
        parser.error(f"--sysid must be within 1..255, got {args.sysid}")
    if args.id is not None and args.id < 0:
        parser.error(f"--id must be >= 0, got {args.id}")
    if args.baud <= 0:
        parser.error(f"--baud must be positive, got {args.baud}")
    try:
        params = load_config(args.config) if args.config else {}
        key = load_signing_key(args.signing_key) if args.signing_key else None
        agent = Agent(
            autopilot=args.autopilot, swarm_id=args.id, params=params, sysid=args.sysid,
            log_path=args.log, baud=args.baud, signing_key=key,
        )  # fmt: skip
    except FirmwareError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2

    def _stop(signum: int, frame: FrameType | None) -> None:
        agent.request_stop()

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    logging.getLogger("firmware_rules").info(
        "agent running on %s%s", args.autopilot, " (signed)" if key else ""
    )
    agent.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
