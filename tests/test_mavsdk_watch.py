"""The watch on the MAVSDK backend (issue 11): real ``sitl --mavlink`` and ``fly --backend mavsdk`` processes.

Before, the MAVSDK backend saw no COMMAND_ACK but its own plugins' results and could set no parameter:
a command sent to the vehicle with fly's ids by someone else went unnoticed (exit 0, "completed"), and
the offboard-loss time stayed the autopilot's. Now COMMAND_ACKs come raw through MavlinkDirect (an ACK
addressed to fly for a command nobody on fly's side sent ends the flight: exit 4, "another controller"),
and fly sets COM_OF_LOSS_T through MAVSDK's param plugin for the flight and puts it back after.
"""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path

import pytest

from gameflight.link.connection import mavlink_module
from support.procs import free_udp_port, mission_for_a_loaded_machine, popen_gameflight, stop, wait_for_line

#: real processes, real sockets or wall-clock bounds: the xdist group "realtime" (tests/conftest.py)
pytestmark = pytest.mark.realtime

pytest.importorskip("mavsdk")


def _flight(tmp_path: Path, intrude: bool) -> tuple[int, str, str, dict]:
    mission = mission_for_a_loaded_machine(tmp_path)
    port = free_udp_port()
    veh = popen_gameflight("sitl", str(mission), "--mavlink", f"udpin:127.0.0.1:{port}", "--duration", "50")
    fly = None
    try:
        time.sleep(1.0)  # the vehicle's socket is bound before MAVSDK sends to it
        fly = popen_gameflight(
            "fly",
            str(mission),
            "--connection",
            f"udpout:127.0.0.1:{port}",
            "--backend",
            "mavsdk",
            "--arm",
            "--no-dashboard",
            "--hold-s",
            "0.5",
            "--log-dir",
            str(tmp_path / "logs"),
        )
        seen = "".join(wait_for_line(fly, "tracking", timeout=60))
        if intrude:
            time.sleep(2.0)
            # someone else commands the vehicle with MAVSDK's ids (system 1, component 195): a take-off
            mav = mavlink_module().mavlink.MAVLink(None, srcSystem=1, srcComponent=195)
            frame = bytes(mav.command_long_encode(1, 1, 22, 0, 0, 0, 0, 0, 0, 0, 5.0).pack(mav))
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.sendto(frame, ("127.0.0.1", port))
        out, _ = fly.communicate(timeout=60)
        time.sleep(1.0)
        veh.terminate()
        veh_out, _ = veh.communicate(timeout=60)
        summary = json.loads((tmp_path / "logs" / "summary.json").read_text())
        return fly.returncode, seen + out, veh_out, summary
    finally:
        stop(fly, veh)


def test_mavsdk_backend_sets_the_offboard_loss_time_and_stops_on_an_intruders_ack(tmp_path):
    code, out, veh_out, summary = _flight(tmp_path, intrude=True)
    assert "Traceback" not in out, out
    assert code == 4, out
    assert summary["reason"] == "another controller", summary
    assert "command 22 fly never sent" in summary["detail"], summary
    assert "param COM_OF_LOSS_T = 0.5" in veh_out and "param COM_OF_LOSS_T = 1" in veh_out, veh_out
