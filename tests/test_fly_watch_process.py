"""A hung flyer, with real processes (issue 11 item 2): ``gameflight sitl --mavlink`` and ``gameflight fly --arm`` on
loopback; ``fly`` is stopped with SIGSTOP mid-flight and continued. Wall-clock: marked ``timing``."""

from __future__ import annotations

import signal
import subprocess
import time

import pytest

from support.procs import GAMEFLIGHT, ROOT, free_udp_port, popen_gameflight, stop, wait_for_line

MISSION = ROOT / "missions" / "viviani.yaml"

pytestmark = [pytest.mark.realtime, pytest.mark.slow, pytest.mark.timing]


def _stop_fly_in_tracking(tmp_path, stop_s: float) -> tuple[int, str, str]:
    """Fly viviani with real processes; SIGSTOP fly ``stop_s`` 2 s into tracking; (fly's exit, its output, the
    vehicle's output)."""
    schedule = tmp_path / "viviani.npz"
    done = subprocess.run(
        GAMEFLIGHT + ["plan", str(MISSION), "-o", str(schedule)], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stdout + done.stderr
    port = free_udp_port()
    veh = popen_gameflight("sitl", str(MISSION), "--mavlink", f"udpout:127.0.0.1:{port}", "--duration", "40")
    fly = None
    try:
        fly = popen_gameflight(
            "fly",
            str(MISSION),
            "--connection",
            f"udpin:127.0.0.1:{port}",
            "--log-dir",
            str(tmp_path / "logs"),
            "--no-dashboard",
            "--schedule",
            str(schedule),
            "--arm",
        )
        wait_for_line(fly, "tracking", timeout=30)
        time.sleep(2.0)
        fly.send_signal(signal.SIGSTOP)
        time.sleep(stop_s)
        fly.send_signal(signal.SIGCONT)
        out, _ = fly.communicate(timeout=60)
        time.sleep(1.0)
        veh.send_signal(signal.SIGTERM)
        veh_out, _ = veh.communicate(timeout=60)
        return fly.returncode, out, veh_out
    finally:
        stop(fly, veh)


def test_a_flyer_stopped_briefly_holds_when_it_wakes_up(tmp_path):
    """fly is SIGSTOPped 0.3 s, 2 s into tracking (below the 0.5 s offboard-loss time fly sets, so the vehicle
    stays in OFFBOARD on the last setpoint), then SIGCONTed: its first period is 0.3 s late, past fly.max_stall_s
    (0.1 s): Hold, exit 4, 'stalled'. Before: fly read the telemetry queued in its socket as fresh and steered on."""
    code, out, _ = _stop_fly_in_tracking(tmp_path, 0.3)
    assert code == 4, out
    assert "stalled" in out and "ms late" in out and "Traceback" not in out, out


def test_a_flyer_stopped_most_of_a_second_leaves_the_vehicle_holding_by_itself(tmp_path):
    """The issue's case: fly stopped 0.9 s. fly set COM_OF_LOSS_T to 0.5 s before the switch (fly.offboard_loss_s,
    default), so the vehicle leaves OFFBOARD for Hold by itself 0.5 s after the last setpoint, not after PX4's 1 s
    (before: it flew the last saturated rates for 1 s and reached 179 deg of tilt); fly wakes and ends, exit 4."""
    code, out, veh_out = _stop_fly_in_tracking(tmp_path, 0.9)
    assert code == 4, out
    assert "Traceback" not in out, out
    assert "param COM_OF_LOSS_T = 0.5" in veh_out, veh_out
    assert "offboard lost: no setpoint for 0.5 s" in veh_out, veh_out
