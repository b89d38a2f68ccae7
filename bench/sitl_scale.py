"""SITL scale benchmark: N vehicles in one ``python -m sitl`` process, telemetry at the rates
the OCU asks for streamed to a connected client; prints real-time factor, CPU and memory.

    .venv/bin/python bench/sitl_scale.py --vehicles 1000 --speedup 1 --runs 3
    .venv/bin/python bench/sitl_scale.py --vehicles 20 --speedup 50 --runs 3
    .venv/bin/python bench/sitl_scale.py --vehicles 1000 --speedup 1 --runs 3 --radio field

``--radio field`` turns the link model on (``sitl/_radio.py``): every vehicle behind a
57.6 kbit/s radio of its own (7 200 B/s), 20 ms + up to 5 ms latency, 1 % loss; any other
value is passed to ``python -m sitl --radio`` as it is.

The client (this script, on its own core) sends a HEARTBEAT to every vehicle's GCS port once
a second from one UDP socket, asks every vehicle once for the OCU's streams
(``ocu.service.telemetry.STATUS_STREAMS``, SET_MESSAGE_INTERVAL: like ArduCopter, the stand-in
streams nothing but its HEARTBEAT until asked) and counts every MAVLink frame it receives.
Figures per run: real-time factor (simulated / wall seconds, from the control channel), CPU of
the sitl process in cores (from /proc), its RSS, and the telemetry rate received. Not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import signal
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
HOME = "47.397742,8.545594,488"
TICKS = os.sysconf("SC_CLK_TCK")


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS


def _rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return 0.0


def _control(port: int, **req: object) -> dict[str, object]:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(5)
        s.sendto(json.dumps(req).encode(), ("127.0.0.1", port))
        reply = json.loads(s.recv(65536))
    assert reply["ok"], reply
    return dict(reply["result"])


def _heartbeat() -> bytes:
    from pymavlink.dialects.v20 import ardupilotmega as m

    mav = m.MAVLink(None, 255, 190)
    return bytes(m.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav))


def _ask_streams(sysid: int) -> list[bytes]:
    """SET_MESSAGE_INTERVAL for every stream the OCU asks each vehicle for."""
    from pymavlink.dialects.v20 import ardupilotmega as m

    sys.path.insert(0, str(REPO))
    from ocu.service.telemetry import STATUS_STREAMS

    mav = m.MAVLink(None, 255, 190)
    return [
        bytes(m.MAVLink_command_long_message(
            sysid, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msgid, interval * 1e6, 0, 0, 0, 0, 0,
        ).pack(mav))
        for msgid, interval in STATUS_STREAMS.items()
    ]  # fmt: skip


def _count_frames(data: bytes) -> int:
    n, i = 0, 0
    while i + 2 < len(data):
        if data[i] == 0xFD:
            i += 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
            n += 1
        else:
            i += 1
    return n


FIELD_RADIO = "latency_ms=20,jitter_ms=5,bytes_per_s=7200,loss=1,per_radio=1"


def run_once(
    vehicles: int, speedup: float, seconds: float, warmup: float, radio: str | None = None
) -> dict[str, float]:
    extra = [] if radio is None else ["--radio", FIELD_RADIO if radio == "field" else radio]
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl",
            "--vehicles",
            str(vehicles),
            "--home",
            HOME,
            "--base-port",
            "0",
            "--speedup",
            str(speedup),
            "--control-port",
            "0",
            *extra,
        ],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
    )
    try:
        assert proc.stdout is not None
        records, buf = [], b""
        deadline = time.monotonic() + 120
        while len(records) < vehicles and time.monotonic() < deadline:
            ready, _, _ = select.select([proc.stdout], [], [], 1.0)
            if ready:
                buf += os.read(proc.stdout.fileno(), 1 << 20)
                *lines, buf = buf.split(b"\n")
                records += [json.loads(x) for x in lines if x.strip()]
        ports = [r["gcs_port"] for r in records]
        control = int(records[0]["control_port"])
        rss_idle = _rss_mib(proc.pid)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)
        hb = _heartbeat()

        def beat() -> None:
            for p in ports:
                sock.sendto(hb, ("127.0.0.1", p))

        beat()  # the vehicles learn where their ground station is, then it asks for streams
        time.sleep(0.2)
        for r in records:
            for pkt in _ask_streams(int(r["sysid"])):
                sock.sendto(pkt, ("127.0.0.1", int(r["gcs_port"])))

        def pump(until: float) -> tuple[int, int]:
            frames = nbytes = 0
            next_beat = time.monotonic()
            while time.monotonic() < until:
                if time.monotonic() >= next_beat:
                    beat()
                    next_beat += 1.0
                select.select([sock], [], [], 0.05)
                while True:
                    try:
                        data = sock.recv(65536)
                    except BlockingIOError:
                        break
                    frames += _count_frames(data)
                    nbytes += len(data)
            return frames, nbytes

        pump(time.monotonic() + warmup)
        p0 = _control(control, cmd="ping")
        c0, w0 = _cpu_seconds(proc.pid), time.monotonic()
        frames, nbytes = pump(w0 + seconds)
        p1 = _control(control, cmd="ping")
        c1, w1 = _cpu_seconds(proc.pid), time.monotonic()
        radios = _control(control, cmd="radio") if radio is not None else None
        sock.close()
        wall = w1 - w0
        rss = _rss_mib(proc.pid)
        return {
            "rtf": (float(p1["sim_time"]) - float(p0["sim_time"])) / wall,  # type: ignore[arg-type]
            "cpu_cores": (c1 - c0) / wall,
            "rss_mib": rss,
            "rss_idle_mib": rss_idle,
            "msgs_per_s": frames / wall,
            "kib_per_s": nbytes / wall / 1024,
            "radio_load_max": float(radios["load_max"]) if radios else 0.0,  # type: ignore[arg-type]
            "radio_lost": float(radios["lost"]) if radios else 0.0,  # type: ignore[arg-type]
        }
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--vehicles", type=int, default=1000)
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--seconds", type=float, default=10.0, help="measured window per run")
    ap.add_argument("--warmup", type=float, default=3.0)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--radio", help="link model: 'field' or a sitl --radio text (see above)")
    args = ap.parse_args()
    runs = [
        run_once(args.vehicles, args.speedup, args.seconds, args.warmup, args.radio)
        for _ in range(args.runs)
    ]
    print(
        f"sitl scale: {args.vehicles} vehicles, speedup x{args.speedup:g}, "
        f"{args.seconds:g} s window, {args.runs} runs (median; min..max)"
        + ("" if args.radio is None else f", radio {args.radio}")
    )
    for key, label in [
        ("rtf", "real-time factor (sim s / wall s)"),
        ("cpu_cores", "CPU of the sitl process (cores)"),
        ("msgs_per_s", "telemetry received (msg/s)"),
        ("kib_per_s", "telemetry received (KiB/s)"),
        ("rss_mib", "RSS of the sitl process (MiB)"),
        *([("radio_load_max", "busiest radio's load (air time share)")] if args.radio else []),
    ]:
        vals = [r[key] for r in runs]
        print(f"  {label:38s} {statistics.median(vals):10.2f}   ({min(vals):.2f}..{max(vals):.2f})")
    rss = statistics.median(r["rss_mib"] for r in runs)
    cpu = statistics.median(r["cpu_cores"] for r in runs)
    rtf = statistics.median(r["rtf"] for r in runs)
    print(
        f"  per vehicle: {rss * 1024 / args.vehicles:.0f} KiB RSS (whole process / N), "
        f"{cpu / args.vehicles * 1000 / max(rtf, 1e-9):.3f} ms CPU per simulated second"
    )


if __name__ == "__main__":
    main()
