"""A ``fly`` killed in flight no longer leaves the offboard-loss time changed for good (issue 22, item 1).

Real processes: ``gameflight sitl --mavlink`` (the simulated PX4, COM_OF_LOSS_T 1 s at boot) and ``gameflight
fly``, SIGKILLed 2 s into tracking. Before: the vehicle kept COM_OF_LOSS_T = 0.5, the next fly printed
"COM_OF_LOSS_T = 0.5 s already" and after a full flight left 0.5: the original 1 s was lost. Now the change is
in the vehicle's record (``$XDG_STATE_HOME/gameflight``, here a temporary folder), and the next fly puts it
back first, or ``gameflight restore-params`` does.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import pytest

from gameflight.flight.autopilot import AutopilotLink
from gameflight.link.connection import MavConnection
from support.procs import GAMEFLIGHT, ROOT, free_udp_port, mission_for_a_loaded_machine, stop, wait_for_line

pytestmark = [pytest.mark.slow, pytest.mark.realtime]

RECORD = "params-system1-component1-autopilot12.json"


def _env(state) -> dict:
    return dict(os.environ, XDG_STATE_HOME=str(state), COLUMNS="250", NO_COLOR="1")


def _mission(folder):
    """A 6 s Viviani whose vehicle starts in the air at the reference's start (the point here is the parameter
    record, not the take-off nor the curve: the second fly need only complete; 6 s, not 3, so that the first fly,
    killed 2 s into tracking, is still flying then on a loaded machine)."""
    return mission_for_a_loaded_machine(folder, horizon_s=6.0, start="air")


def _vehicle(mission, port: int, env) -> subprocess.Popen:
    return subprocess.Popen(
        GAMEFLIGHT + ["sitl", str(mission), "--mavlink", f"udpout:127.0.0.1:{port}", "--duration", "150"],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def _fly(mission, port: int, log_dir, env) -> subprocess.Popen:
    cmd = ["fly", str(mission), "--connection", f"udpin:127.0.0.1:{port}", "--arm", "--no-dashboard"]
    cmd += ["--log-dir", str(log_dir), "--hold-s", "0.5", "--heartbeat-timeout", "60"]
    return subprocess.Popen(
        GAMEFLIGHT + cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )


def _kill_in_flight(mission, port: int, tmp_path, env) -> None:
    first = _fly(mission, port, tmp_path / "first", env)
    try:
        lines = wait_for_line(first, "tracking", 180)
        assert any("COM_OF_LOSS_T set to 0.5 s for the flight (was 1 s" in line for line in lines), "".join(lines)
        time.sleep(2.0)
        first.send_signal(signal.SIGKILL)
        first.wait(timeout=10)
    finally:
        stop(first)


def _read_param(port: int, name: str) -> float:
    """The vehicle's value of ``name``, asked on fly's port once fly is gone."""
    conn = MavConnection(f"udpin:127.0.0.1:{port}", lock_peer=True)
    try:
        link = AutopilotLink(conn)
        link.wait_heartbeat(20.0)
        return link.read_param(name, 1.0, 5)
    finally:
        conn.close()


def test_a_fly_killed_in_flight_is_restored_by_the_next_fly_first(tmp_path):
    mission = _mission(tmp_path)
    port, env = free_udp_port(), _env(tmp_path / "state")
    vehicle = _vehicle(mission, port, env)
    second = None
    try:
        _kill_in_flight(mission, port, tmp_path, env)
        doc = json.loads((tmp_path / "state" / "gameflight" / RECORD).read_text())
        assert doc["params"] == [{"name": "COM_OF_LOSS_T", "original": 1.0, "new": 0.5, "param_type": 9}]
        second = _fly(mission, port, tmp_path / "second", env)
        out, _ = second.communicate(timeout=240)
        print("\n" + out[-3000:])
        text = " ".join(out.split())
        assert "a previous fly left parameters changed on system 1 component 1" in text
        assert "COM_OF_LOSS_T restored to 1 (left at 0.5 by a previous fly)" in text
        assert "COM_OF_LOSS_T set to 0.5 s for the flight (was 1 s; restored at the end)" in text  # not "already"
        assert text.index("restored to 1 (left at 0.5") < text.index("set to 0.5 s for the flight")
        assert second.returncode == 0, text[-2000:]
        assert not (tmp_path / "state" / "gameflight" / RECORD).exists()
        assert _read_param(port, "COM_OF_LOSS_T") == 1.0  # before: 0.5 for good
    finally:
        stop(second, vehicle)


def test_restore_params_puts_back_what_a_killed_fly_left(tmp_path):
    mission = _mission(tmp_path)
    port, env = free_udp_port(), _env(tmp_path / "state")
    vehicle = _vehicle(mission, port, env)
    try:
        _kill_in_flight(mission, port, tmp_path, env)
        assert (tmp_path / "state" / "gameflight" / RECORD).exists()
        done = subprocess.run(
            GAMEFLIGHT + ["restore-params", "--connection", f"udpin:127.0.0.1:{port}"],
            cwd=ROOT,
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        text = " ".join((done.stdout + done.stderr).split())
        print("\n" + text)
        assert done.returncode == 0, text
        assert "COM_OF_LOSS_T restored to 1 (left at 0.5 by a previous fly)" in text
        assert "restored on system 1 component 1 (autopilot type 12): COM_OF_LOSS_T = 1" in text
        assert not (tmp_path / "state" / "gameflight" / RECORD).exists()
        assert _read_param(port, "COM_OF_LOSS_T") == 1.0
        again = subprocess.run(  # nothing left: said so, exit 0
            GAMEFLIGHT + ["restore-params", "--connection", f"udpin:127.0.0.1:{port}"],
            cwd=ROOT,
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert again.returncode == 0 and "nothing to restore on system 1 component 1" in " ".join(again.stdout.split())
    finally:
        stop(vehicle)
