"""fly loop timing over loopback: pose-to-setpoint latency and loop period error at 200 Hz and 1 kHz.

Targets (issue 4): p99 latency from a pose received to the setpoint sent under
1 ms; 1 kHz sustained with a p99 period error under 0.3 ms.

Run:  .venv/bin/python benchmarks/bench_fly_latency.py [--seconds 8] [--cases 200:clock,200:pose,1000:clock,1000:pose]

Each case is three real processes on 127.0.0.1: the simulated PX4 vehicle
(``gameflight sitl --mavlink``), ``gameflight fly --arm --pose udp://...`` on a
hover mission planned at the loop rate, and this script sending pose packets
(docs/pose-feed.md) from a thread on monotonic deadlines: 240 Hz (the paper's
mocap rate) for the 200 Hz loop, 1 kHz for the 1 kHz loop.

What is measured, all by the flyer on its monotonic clock, only while tracking:

- latency: setpoint sent minus arrival of the pose it was computed from (the
  pose is stamped when ``select`` wakes the loop and the datagram is read),
  one sample per pose used. With ``trigger: clock`` this includes the wait
  for the next deadline (up to a period); with ``trigger: pose`` the loop
  computes the moment a fresh pose arrives after each deadline.
- period error: |interval between consecutive setpoint sends - 1/rate|.
  Meaningful for ``trigger: clock``; with ``trigger: pose`` the send instants
  follow the pose arrivals by design.

The numbers come from the flight's summary.json; the period error is also
recomputed here from the CSV's ``t_mono`` column (tick start instants) as a
cross-check.
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def write_mission(
    folder: Path,
    rate_hz: float,
    seconds: float,
    trigger: str,
    pose_port: int,
    priority: int,
    spin_s: float,
    lead_s: float = 0.0,
) -> Path:
    vehicle = ROOT / "configs" / "vehicles" / "quad_690g.yaml"
    text = f"""version: 1
name: bench-hover
reference:
  kind: hover
  position: [0.0, 0.0, 1.0]
  duration_s: {seconds}
game:
  alpha: 0.01
rate_hz: {rate_hz}
vehicle: {vehicle}
fly:
  trigger: {trigger}
  pose: udp://127.0.0.1:{pose_port}
  prestream_s: 0.5
  realtime_priority: {priority}
  spin_s: {spin_s}
  send_lead_s: {lead_s}
"""
    path = folder / f"hover_{int(rate_hz)}_{trigger}.yaml"
    path.write_text(text)
    return path


def start_vehicle(mission: Path, port: int, duration: float) -> subprocess.Popen:
    cmd = [
        PY,
        "-m",
        "gameflight.cli",
        "sitl",
        str(mission),
        "--mavlink",
        f"udpout:127.0.0.1:{port}",
        "--duration",
        str(duration),
    ]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def pose_sender(port: int, rate_hz: float, stop: threading.Event) -> int:
    """Send a hovering pose (ENU, with velocity) at rate_hz until stop; return the count."""
    from gameflight.link.pose_wire import pack_pose_packet

    n = 0
    period = 1.0 / rate_hz
    t0 = time.monotonic()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        while not stop.is_set():
            s.sendto(
                pack_pose_packet(
                    n, int(time.monotonic() * 1e6), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0), v=(0.0, 0.0, 0.0)
                ),
                ("127.0.0.1", port),
            )
            n += 1
            delay = t0 + n * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
    return n


def run_case(
    rate_hz: float, trigger: str, seconds: float, priority: int = 0, spin_s: float = 0.0, lead_s: float = 0.0
) -> dict:
    from gameflight.sim.log import read_log

    pose_hz = 240.0 if rate_hz <= 240 else float(rate_hz)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        port, pose_port = free_udp_port(), free_udp_port()
        mission = write_mission(tmp, rate_hz, seconds, trigger, pose_port, priority, spin_s, lead_s)
        veh = start_vehicle(mission, port, seconds + 30)
        stop = threading.Event()
        sender = threading.Thread(target=pose_sender, args=(pose_port, pose_hz, stop), daemon=True)
        sender.start()
        fly = subprocess.Popen(
            [
                PY,
                "-m",
                "gameflight.cli",
                "fly",
                str(mission),
                "--connection",
                f"udpin:127.0.0.1:{port}",
                "--arm",
                "--hold-s",
                "0",
                "--log-dir",
                str(tmp / "log"),
                "--no-dashboard",
            ],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        try:
            out, _ = fly.communicate(timeout=seconds + 60)
        finally:
            stop.set()
            sender.join(timeout=2)
            for p in (fly, veh):
                if p.poll() is None:
                    p.kill()
                    p.wait(timeout=5)
        if fly.returncode != 0:
            raise SystemExit(f"fly failed ({fly.returncode}):\n{out}")
        summary = json.loads((tmp / "log" / "summary.json").read_text())
        log = read_log(tmp / "log" / "flight.csv")
    loop = summary["loop"]
    tick = np.diff(log["t_mono"])
    csv_err = np.abs(tick - 1.0 / rate_hz)
    return {
        "rate_hz": rate_hz,
        "trigger": trigger,
        "pose_hz": pose_hz,
        "setpoints": loop["ticks"],
        "overruns": loop["overruns"],
        "period_p50_ms": loop["period_err_p50_ms"],
        "period_p99_ms": loop["period_err_p99_ms"],
        "tick_p99_ms": 1e3 * float(np.percentile(csv_err, 99)),
        "latency_p50_ms": loop["latency_p50_ms"],
        "latency_p99_ms": loop["latency_p99_ms"],
        "compute_p99_ms": loop.get("compute_p99_ms"),
        "realtime": loop.get("realtime"),
        "spin_ms": 1e3 * spin_s,
        "lead_ms": 1e3 * lead_s,
        "pose_dropped": summary["pose"]["dropped"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=8.0, help="tracking time per case (s)")
    ap.add_argument("--cases", default="200:clock,200:pose,1000:clock,1000:pose", help="comma-separated RATE:TRIGGER")
    ap.add_argument(
        "--realtime-priority", type=int, default=0, help="fly.realtime_priority (SCHED_FIFO, needs root; 0: off)"
    )
    ap.add_argument("--spin-ms", type=float, default=0.0, help="fly.spin_s in ms (busy-wait before each deadline)")
    ap.add_argument(
        "--lead-ms",
        type=float,
        default=0.0,
        help="fly.send_lead_s in ms (compute ahead, send on the deadline; clock trigger)",
    )
    ap.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = ap.parse_args()
    rows = []
    for case in args.cases.split(","):
        rate, trigger = case.split(":")
        rows.append(
            run_case(
                float(rate), trigger, args.seconds, args.realtime_priority, args.spin_ms * 1e-3, args.lead_ms * 1e-3
            )
        )
        r = rows[-1]
        print(
            f"{r['rate_hz']:6.0f} Hz {r['trigger']:5s} (poses {r['pose_hz']:.0f} Hz): "
            f"{r['setpoints']} setpoints, {r['overruns']} overruns | "
            f"period error p50 {r['period_p50_ms']:.3f} ms p99 {r['period_p99_ms']:.3f} ms "
            f"(ticks p99 {r['tick_p99_ms']:.3f} ms) | "
            f"latency p50 {r['latency_p50_ms']:.3f} ms p99 {r['latency_p99_ms']:.3f} ms | "
            f"compute p99 {r['compute_p99_ms']:.3f} ms"
            f" | SCHED_FIFO {r['realtime']}, spin {r['spin_ms']:.2f} ms, "
            f"lead {r['lead_ms'] if r['trigger'] == 'clock' else 0:.2f} ms",
            flush=True,
        )
    if args.json:
        print(json.dumps(rows, indent=2))
    print("targets: p99 latency < 1 ms; 1 kHz with p99 period error < 0.3 ms")


if __name__ == "__main__":
    main()
