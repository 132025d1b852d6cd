"""One controller per vehicle (issue 11, item 4): a second ``fly`` on the same ``udpin`` port is refused.

pymavlink's udpin binds with SO_REUSEADDR, so a second process bound the same port silently and took part of
the telemetry (Linux shares the datagrams between such sockets), then commanded the vehicle. MavConnection
now binds udpin exclusively: the second ``fly`` exits 3 and says who holds the port.
"""

from __future__ import annotations

import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest

from gameflight.errors import LinkError
from gameflight.link.connection import MavConnection, mavlink_module
from support.procs import GAMEFLIGHT, ROOT, free_udp_port, wait_for_line

#: real processes, real sockets or wall-clock bounds: the xdist group "realtime" (tests/conftest.py)
pytestmark = pytest.mark.realtime

MISSION = ROOT / "missions" / "viviani.yaml"


def _fly(port: int, log_dir: Path) -> list[str]:
    return GAMEFLIGHT + [
        "fly",
        str(MISSION),
        "--connection",
        f"udpin:127.0.0.1:{port}",
        "--log-dir",
        str(log_dir),
        "--heartbeat-timeout",
        "60",
        "--no-dashboard",
    ]


@pytest.mark.slow
def test_a_second_fly_on_the_same_port_is_refused_with_exit_3(tmp_path):
    port = free_udp_port()
    first = subprocess.Popen(
        _fly(port, tmp_path / "first"), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    try:
        wait_for_line(first, "waiting for an autopilot heartbeat", 120)
        second = subprocess.run(_fly(port, tmp_path / "second"), cwd=ROOT, capture_output=True, text=True, timeout=120)
        err = " ".join(second.stderr.split())
        assert second.returncode == 3, second.stdout + second.stderr
        assert f"UDP port {port} on 127.0.0.1 is already in use" in err
        assert f"another controller (another gameflight fly, a ground station) holds udpin:127.0.0.1:{port}" in err
        assert "Traceback" not in err
        assert first.poll() is None  # the first one still holds the port and waits for its autopilot
        # and it still hears what comes to the port (nothing was taken from it): a heartbeat reaches it
        vehicle = MavConnection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
        try:
            # a heartbeat, and the parameter read that makes its sender the target (a heartbeat alone does not)
            end = time.monotonic() + 10.0
            while time.monotonic() < end:
                vehicle.send_heartbeat(2, 12)  # a quadrotor, PX4
                msg = vehicle.recv(timeout=0.2)
                if msg is not None and msg.get_type() == "PARAM_REQUEST_READ":
                    vehicle.mav.param_value_send(b"SYS_AUTOSTART", 0.0, 6, 1, 0)
                    break
            wait_for_line(first, "autopilot system 1 component 1", 30)
        finally:
            vehicle.close()
    finally:
        first.send_signal(signal.SIGTERM)
        try:
            first.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            first.kill()
            first.communicate()


def test_mav_connection_refuses_a_port_held_even_by_a_reuseaddr_socket():
    """The holder may be pymavlink's own udpin (SO_REUSEADDR): the exclusive bind is still refused."""
    holder = mavlink_module().mavlink_connection("udpin:127.0.0.1:0")
    port = holder.port.getsockname()[1]
    try:
        with pytest.raises(LinkError, match=f"UDP port {port} on 127.0.0.1 is already in use: another controller"):
            MavConnection(f"udpin:127.0.0.1:{port}")
    finally:
        holder.close()
    first = MavConnection("udpin:127.0.0.1:0")
    try:
        assert first._master.port.getsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR) == 0
        with pytest.raises(LinkError, match="another controller"):
            MavConnection(f"udpin:127.0.0.1:{first.local_port}")
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other:  # and nobody else can share it either
            other.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            with pytest.raises(OSError):
                other.bind(("127.0.0.1", first.local_port))
    finally:
        first.close()
