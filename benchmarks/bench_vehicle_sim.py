"""Timing of the simulated PX4 vehicle (`gameflight sitl MISSION --mavlink URL`) over loopback UDP.

Flies the vehicle in OFFBOARD with a 200 Hz (``--setpoint-hz``) SET_ATTITUDE_TARGET stream (hover
thrust, the yaw rate's sign flipped on every setpoint) and ATTITUDE_QUATERNION
at 250 Hz, then prints:

- telemetry rate, and the p50/p99 error of its inter-arrival times against 4 ms;
- the same from the vehicle's own time_boot_ms (sender-side scheduling);
- reaction latency: from sending a setpoint to the first ATTITUDE_QUATERNION
  whose yaw rate shows it (bounded below by the 4 ms telemetry period);
- the vehicle process's CPU use over the window (share of one core).

Usage: ``.venv/bin/python benchmarks/bench_vehicle_sim.py [--seconds 10] [--setpoint-hz 200]``
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gameflight.link import px4  # noqa: E402
from gameflight.link.connection import MavConnection  # noqa: E402


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--setpoint-hz", type=float, default=200.0, help="rate of the SET_ATTITUDE_TARGET stream")
    args = ap.parse_args()
    peer = MavConnection("udpin:127.0.0.1:0")
    port = peer.local_port
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gameflight.cli",
            "sitl",
            "missions/viviani.yaml",
            "--mavlink",
            f"udpout:127.0.0.1:{port}",
            "--duration",
            str(args.seconds + 30),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        peer.wait_heartbeat(30)
        assert peer.command_long(1, 1, px4.MAV_CMD_SET_MESSAGE_INTERVAL, px4.MSG_ID_ATTITUDE_QUATERNION, 4000) == 0
        hover = 0.35  # quad_690g
        sign = 1.0

        def send_sp(s):
            peer.mav.set_attitude_target_send(
                0, 1, 1, px4.TYPE_MASK_BODY_RATES_THRUST, [0, 0, 0, 0], 0.0, 0.0, 0.05 * s, hover * 1.02
            )

        # stream, switch, arm (ACKs are read while streaming)
        t_end = time.monotonic() + 0.5
        while time.monotonic() < t_end:
            send_sp(1.0)
            peer.recv(0.005)
        for cmd, params in [(px4.MAV_CMD_DO_SET_MODE, (1, 6, 0)), (px4.MAV_CMD_COMPONENT_ARM_DISARM, (1,))]:
            peer.command_long_send(1, 1, cmd, *params)
            deadline = time.monotonic() + 3.0
            while time.monotonic() < deadline:
                send_sp(1.0)
                m = peer.recv(0.005)
                if m is not None and m.get_type() == "COMMAND_ACK" and m.command == cmd:
                    assert m.result == px4.MAV_RESULT_ACCEPTED, m
                    break
        arrivals, boot_ms, latencies = [], [], []
        pending = None  # (send time, sign) of the newest setpoint not yet seen in telemetry
        cpu0, t0 = _cpu_seconds(proc.pid), time.monotonic()
        next_sp = t0
        while time.monotonic() - t0 < args.seconds:
            now = time.monotonic()
            if now >= next_sp:
                sign = -sign
                send_sp(sign)
                pending = (time.monotonic(), sign)
                next_sp += 1.0 / args.setpoint_hz
            m = peer.recv(max(0.0, min(next_sp - time.monotonic(), 0.001)))
            if m is not None and m.get_type() == "ATTITUDE_QUATERNION":
                t = time.monotonic()
                arrivals.append(t)
                boot_ms.append(m.time_boot_ms)
                # FRD yaw rate = -FLU z rate; the vehicle's rates follow the command without lag
                if pending is not None and np.sign(m.yawspeed) == pending[1]:
                    latencies.append(t - pending[0])
                    pending = None
        cpu = (_cpu_seconds(proc.pid) - cpu0) / (time.monotonic() - t0)
    finally:
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=10)
        peer.close()
    arr = np.diff(np.array(arrivals))
    snd = np.diff(np.array(boot_ms)) / 1000.0
    lat = np.array(latencies)
    print(f"ATTITUDE_QUATERNION asked 250 Hz: received {len(arrivals) / args.seconds:.1f} Hz over {args.seconds:g} s")
    print(
        f"  arrival interval error vs 4 ms:   p50 {1e3 * np.percentile(np.abs(arr - 0.004), 50):.3f} ms, "
        f"p99 {1e3 * np.percentile(np.abs(arr - 0.004), 99):.3f} ms, max {1e3 * np.max(np.abs(arr - 0.004)):.3f} ms"
    )
    print(
        f"  time_boot_ms interval error:      p50 {1e3 * np.percentile(np.abs(snd - 0.004), 50):.3f} ms, "
        f"p99 {1e3 * np.percentile(np.abs(snd - 0.004), 99):.3f} ms (1 ms resolution)"
    )
    print(
        f"setpoint -> telemetry reaction ({len(lat)} samples): p50 {1e3 * np.percentile(lat, 50):.2f} ms, "
        f"p99 {1e3 * np.percentile(lat, 99):.2f} ms"
    )
    print(f"vehicle process CPU while flying with {args.setpoint_hz:g} Hz setpoints: {100 * cpu:.1f} % of one core")
    text = " ".join(out.split())
    print("vehicle:", text[text.find("stopped") :] if "stopped" in text else "(no summary)")


if __name__ == "__main__":
    main()
