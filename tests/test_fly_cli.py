"""``gameflight fly`` refuses bad input with exit code 2 and a message, before it opens any link."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

#: real processes, real sockets or wall-clock bounds: the xdist group "realtime" (tests/conftest.py)
pytestmark = pytest.mark.realtime

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "viviani.yaml"


def fly(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "gameflight.cli", "fly", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture()
def silent_port():
    """A bound UDP port nobody sends to: had the flyer got as far as the link, it would wait there."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        yield s.getsockname()[1]


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--rate", "5000"], "fly.rate_hz (--rate)"),
        (["--rate", "1"], "fly.rate_hz (--rate)"),
        (["--hold-s", "-1"], "fly.hold_s (--hold-s)"),
        (["--pose", "serial:/dev/null"], "unknown pose source"),
        (["--pose", "udp://127.0.0.1"], "expected udp://HOST:PORT"),
        (["--pose", "mocap:nosuch://10.0.0.1"], "mocap type 'nosuch'"),
        (["--backend", "grpc"], "--backend must be pymavlink or mavsdk"),
    ],
)
def test_bad_options_exit_2_before_connecting(tmp_path, silent_port, extra, message):
    r = fly(
        str(MISSION),
        "--connection",
        f"udpout:127.0.0.1:{silent_port}",
        "--log-dir",
        str(tmp_path),
        "--heartbeat-timeout",
        "30",
        *extra,
    )
    assert r.returncode == 2, r.stdout + r.stderr
    err = " ".join(r.stderr.split())  # the console wraps long lines
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "flight.tlog").exists()


def test_a_schedule_planned_for_another_mission_is_refused(tmp_path, silent_port):
    from gameflight.config.mission import load_mission
    from gameflight.core.schedule import Schedule
    from gameflight.planner import plan

    other = load_mission(ROOT / "missions" / "viviani_drag.yaml")
    path = plan(other).save(tmp_path / "other.npz")
    r = fly(
        str(MISSION),
        "--connection",
        f"udpout:127.0.0.1:{silent_port}",
        "--log-dir",
        str(tmp_path / "log"),
        "--schedule",
        str(path),
    )
    assert r.returncode == 2, r.stdout + r.stderr
    err = " ".join(r.stderr.split())  # the console wraps
    assert "was planned for another version of mission 'viviani'" in err and "--force-schedule" in err, err
    assert isinstance(Schedule.load(path).t, np.ndarray)


def test_bad_connection_url_is_a_link_error(tmp_path):
    r = fly(str(MISSION), "--connection", "carrier-pigeon", "--log-dir", str(tmp_path))
    assert r.returncode == 3, r.stdout + r.stderr
    assert "unsupported connection URL" in r.stderr


def test_sigterm_while_waiting_for_the_heartbeat_exits_cleanly(tmp_path, silent_port):
    import signal
    import time

    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gameflight.cli",
            "fly",
            str(MISSION),
            "--connection",
            f"udpout:127.0.0.1:{silent_port}",
            "--log-dir",
            str(tmp_path),
            "--heartbeat-timeout",
            "30",
            "--no-dashboard",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not (tmp_path / "flight.tlog").exists():
            time.sleep(0.05)
        time.sleep(0.3)
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=60)
        assert p.returncode == 4, out + err
        assert "interrupted during the set-up" in err and "Traceback" not in err
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()


def test_an_unknown_autopilot_heartbeat_is_refused_before_arming(tmp_path):
    """A heartbeat-only MAV_AUTOPILOT_GENERIC vehicle on a loopback socket: ``fly --arm`` exits 2 naming the
    autopilot type it heard, and the autopilot never receives a command (no arm, no mode change) nor a setpoint
    (issue 13: gameflight speaks PX4 and ArduPilot, nothing else)."""
    import threading
    import time

    from gameflight.link import px4
    from gameflight.link.connection import MavConnection

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ardupilot = MavConnection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    received: list = []
    stop = threading.Event()

    def play():
        while not stop.is_set():  # a generic autopilot, custom mode 0, disarmed
            ardupilot.send_heartbeat(px4.MAV_TYPE_QUADROTOR, px4.MAV_AUTOPILOT_GENERIC)
            for m in ardupilot.drain():
                received.append(m)
                if m.get_type() == "PARAM_REQUEST_READ":  # it answers: fly takes it as the target
                    ardupilot.mav.param_value_send(b"SYSID_THISMAV", 1.0, 9, 1, 0)
            time.sleep(0.1)

    thread = threading.Thread(target=play, daemon=True)
    thread.start()
    try:
        r = fly(
            str(MISSION),
            "--connection",
            f"udpin:127.0.0.1:{port}",
            "--log-dir",
            str(tmp_path),
            "--arm",
            "--no-dashboard",
            "--heartbeat-timeout",
            "20",
        )
    finally:
        stop.set()
        thread.join(5)
        received.extend(ardupilot.drain())
        ardupilot.close()
    assert r.returncode == 2, r.stdout + r.stderr
    err = " ".join(r.stderr.split())
    assert "MAV_AUTOPILOT_GENERIC (0)" in err and "Traceback" not in err
    kinds = {m.get_type() for m in received}
    assert not kinds & {"COMMAND_LONG", "COMMAND_INT", "SET_ATTITUDE_TARGET", "SET_MODE"}, kinds
    assert (tmp_path / "flight.tlog").exists()  # it did get as far as the link


def test_mavsdk_backend_refuses_pose_forwarding_before_connecting(tmp_path, silent_port):
    """MAVSDK's Mocap plugin cannot send the vision ODOMETRY the pymavlink backend forwards: exit 2, said,
    nothing opened."""
    text = MISSION.read_text().replace(
        "vehicle: ../configs/vehicles/quad_690g.yaml", f"vehicle: {ROOT / 'configs' / 'vehicles' / 'quad_690g.yaml'}"
    )
    assert str(ROOT) in text
    mission = tmp_path / "viviani_forward.yaml"
    mission.write_text(text + "fly:\n  forward_odometry_hz: 50\n")
    r = fly(
        str(mission),
        "--connection",
        f"udpout:127.0.0.1:{silent_port}",
        "--log-dir",
        str(tmp_path / "log"),
        "--backend",
        "mavsdk",
        "--pose",
        "udp://127.0.0.1:5005",
        "--heartbeat-timeout",
        "30",
    )
    assert r.returncode == 2, r.stdout + r.stderr
    err = " ".join(r.stderr.split())
    assert (
        "fly.forward_odometry_hz: pose forwarding is supported with --backend pymavlink only" in err
        and "Traceback" not in err
    )
    assert not (tmp_path / "log" / "flight.tlog").exists()
