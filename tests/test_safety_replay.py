"""Issue 11 item 3: a signed session replayed into a restarted vehicle does not fly it.

The attack, with real processes on loopback: a signed ``fly --arm`` session flies
against ``sitl --mavlink --signing-key``; every datagram fly sends is recorded on the
way (a relay between them, as anyone on the network could). The vehicle is killed
(SIGKILL: no orderly save), restarted with the same key, and the recording is sent
to it again with its original timing. The MAVLink 2 spec accepts a frame of a stream
it does not know if its timestamp is within a minute of the local clock, so a
vehicle that forgets its streams on restart takes the whole replay as new: it arms,
switches OFFBOARD and climbs (the control case below, ``--signing-state none``).
With its signing timestamps kept (gameflight/link/signing_state.py: the default) the
restarted vehicle continues fly's stream where it was, and every replayed frame is
an old one: refused, never armed.
"""

from __future__ import annotations

import signal
import socket
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from gameflight.config.relay import RelayOptions
from gameflight.link import px4
from gameflight.link.connection import mavlink_module
from gameflight.link.relay import LossyRelay
from gameflight.link.signing_state import load_signing_state
from support.campaign import ENV, GAMEFLIGHT, ROOT, free_udp_port, write_mission
from support.procs import LOADED_MACHINE_FLY

#: real processes, real sockets or wall-clock bounds: the xdist group "realtime" (tests/conftest.py)
pytestmark = pytest.mark.realtime

KEY_HEX = "5a" * 32


def _vehicle(mission: Path, url: str, key: Path, state: str) -> subprocess.Popen:
    cmd = GAMEFLIGHT + ["sitl", str(mission), "--mavlink", url, "--duration", "60"]
    cmd += ["--signing-key", str(key), "--signing-state", state]
    return subprocess.Popen(cmd, cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _record_a_signed_flight(tmp_path: Path, key: Path, state: str) -> tuple[Path, list[tuple[float, bytes]]]:
    """Fly a short signed session through a recording relay; return the mission and fly's datagrams."""
    mission = write_mission(tmp_path, horizon_s=3.0, fly=LOADED_MACHINE_FLY)
    listen, fly_port = free_udp_port(), free_udp_port()
    relay = LossyRelay(("127.0.0.1", listen), ("127.0.0.1", fly_port), RelayOptions(), np.random.default_rng(0))
    recorded: list[tuple[float, bytes]] = []
    relay.observers.append(lambda direction, data, now: recorded.append((now, data)) if direction == "back" else None)
    stop = threading.Event()
    thread = threading.Thread(target=relay.run, args=(stop,), daemon=True)
    thread.start()
    vehicle = _vehicle(mission, f"udpout:127.0.0.1:{listen}", key, state)
    try:
        fly = subprocess.run(
            GAMEFLIGHT
            + ["fly", str(mission), "--connection", f"udpin:127.0.0.1:{fly_port}", "--arm", "--no-dashboard"]
            + ["--log-dir", str(tmp_path / "logs"), "--hold-s", "0.5", "--signing-key", str(key)],
            cwd=ROOT,
            env=ENV,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert fly.returncode == 0, fly.stdout + fly.stderr
    finally:
        vehicle.send_signal(signal.SIGKILL)  # a crash: whatever the vehicle had not saved is lost
        vehicle.communicate(timeout=60)
        stop.set()
        thread.join(timeout=5)
        relay.close()
    assert len(recorded) > 500  # heartbeats, requests, the arm and mode commands, ~600 setpoints
    return mission, recorded


def _replay_into_a_restarted_vehicle(
    mission: Path, key: Path, state: str, recorded, until_armed: bool = False
) -> tuple[list[bool], str]:
    """Restart the vehicle, send it the recording with its original timing; its armed flags and its output.

    ``until_armed``: stop the replay at the first heartbeat that says armed (the control needs no more)."""
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker.bind(("127.0.0.1", 0))
    attacker.settimeout(0.05)
    vehicle = _vehicle(mission, f"udpout:127.0.0.1:{attacker.getsockname()[1]}", key, state)
    mav = mavlink_module().mavlink.MAVLink(None)
    mav.robust_parsing = True
    armed: list[bool] = []

    def listen(until: float) -> None:
        while time.monotonic() < until:
            try:
                data, _ = attacker.recvfrom(65535)
            except TimeoutError:
                continue
            for m in mav.parse_buffer(data) or []:
                if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                    armed.append(bool(m.base_mode & px4.MAV_MODE_FLAG_SAFETY_ARMED))

    try:
        addr = None
        deadline = time.monotonic() + 30.0
        while addr is None and time.monotonic() < deadline:  # the restarted vehicle's first heartbeat
            try:
                data, addr = attacker.recvfrom(65535)
            except TimeoutError:
                continue
        assert addr is not None, "the restarted vehicle never sent a heartbeat"
        t0, start = recorded[0][0], time.monotonic()
        for t, data in recorded:
            delay = start + (t - t0) - time.monotonic()
            if delay > 0:
                listen(time.monotonic() + delay)
            if until_armed and any(armed):
                break
            attacker.sendto(data, addr)
        else:
            listen(time.monotonic() + 2.5)  # heartbeats at 1 Hz: what the replay left behind
    finally:
        vehicle.send_signal(signal.SIGTERM)
        out, _ = vehicle.communicate(timeout=60)
        attacker.close()
    return armed, out


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """ONE signed session flown and recorded for both tests (a take-off from the ground: the recording holds the
    arm and mode commands), the vehicle's signing state kept in a file through its crash. The two tests replay
    the same datagrams: into a vehicle restarted with that state, and into one restarted without any."""
    folder = tmp_path_factory.mktemp("replay")
    key = folder / "signing.key"
    key.write_text(KEY_HEX)
    key.chmod(0o600)
    state = folder / "vehicle-signing.json"
    mission, recorded = _record_a_signed_flight(folder, key, str(state))
    return mission, key, state, recorded, time.time()


def test_without_kept_timestamps_the_same_replay_arms_the_vehicle(session):
    """The control: the attack is real when a restarted vehicle forgets its streams (the bare spec's minute).

    The very recording the test below replays, into a vehicle restarted with ``--signing-state none``; the
    replay stops once a heartbeat says armed. Its frames must still be within the spec's minute of the clock
    (else they would be refused as stale and the control would prove nothing): checked first, and this test runs
    first of the two, right after the recording."""
    mission, key_file, _, recorded, recorded_wall = session
    oldest_s = time.time() - recorded_wall + (recorded[-1][0] - recorded[0][0])  # its first frame's age, about
    assert oldest_s < 45.0, f"the recording is {oldest_s:.0f} s old, too near the spec's minute for a control"
    armed, out = _replay_into_a_restarted_vehicle(mission, key_file, "none", recorded, until_armed=True)
    assert any(armed), out


def test_a_recorded_session_replayed_into_a_restarted_vehicle_is_refused(session):
    mission, key_file, state, recorded, _ = session
    saved = load_signing_state(state)
    assert saved is not None and saved.streams  # fly's stream was kept through the crash
    armed, out = _replay_into_a_restarted_vehicle(mission, key_file, str(state), recorded)
    assert armed and not any(armed), out  # heard, and never armed
    assert "timestamps restored" in out, out
    refused = int(out.split("signing: ")[1].split(" replayed")[0])
    assert refused > 500, out  # the whole recording, refused as old frames of a known stream
