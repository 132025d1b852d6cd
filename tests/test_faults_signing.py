"""MAVLink 2 signing on the command link: key files, a signed vehicle that ignores unsigned input, signed flights.

The vehicle side has its own test (tests/test_vehicle_sim_wire.py::
test_signed_link_drops_unsigned_input: an unsigned COMMAND_LONG gets no
ACK). Here: the key file format (docs/safety.md), and that neither
unsigned nor wrongly signed *setpoints* count as the proof-of-life stream
PX4 wants before OFFBOARD: the vehicle refuses the switch right after
seeing them, and accepts it after a signed stream.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time

import pytest

from conftest import ROOT, run_gameflight
from gameflight.errors import InputError
from gameflight.link import px4
from gameflight.link.connection import MavConnection, load_signing_key

pytestmark = [pytest.mark.realtime, pytest.mark.slow]

KEY = bytes(range(100, 132))


# ----------------------------------------------------------------------------- key files
@pytest.mark.parametrize(
    "content", [KEY, KEY.hex().encode(), KEY.hex().upper().encode() + b"\n", b"  " + KEY.hex().encode() + b"\r\n"]
)
def test_key_file_formats(tmp_path, content):
    f = tmp_path / "k"
    f.write_bytes(content)
    assert load_signing_key(f) == KEY


@pytest.mark.parametrize(
    "content,text",
    [
        (KEY[:31], "31 bytes"),
        (KEY + b"\x00", "33 bytes"),
        (b"z" * 64, "64 bytes"),
        (KEY.hex()[:63].encode(), "63 bytes"),
        (b"", "0 bytes"),
    ],
)
def test_bad_key_files_are_refused(tmp_path, content, text):
    f = tmp_path / "k"
    f.write_bytes(content)
    with pytest.raises(InputError) as info:
        load_signing_key(f)
    assert text in str(info.value) and "32 raw bytes, or 64 hexadecimal characters" in str(info.value)
    assert info.value.exit_code == 2


def test_missing_key_file_is_refused(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_signing_key(tmp_path / "nope")


# ----------------------------------------------------------------------------- the signed vehicle
def _stream(peer: MavConnection, seconds: float, thrust: float = 0.3) -> int:
    """SET_ATTITUDE_TARGET (body rates + thrust) at 50 Hz for ``seconds``; returns how many were sent."""
    n = 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        peer.mav.set_attitude_target_send(0, 1, 1, px4.TYPE_MASK_BODY_RATES_THRUST, [1, 0, 0, 0], 0.0, 0.0, 0.0, thrust)
        n += 1
        peer.drain()
        time.sleep(0.02)
    return n


def test_signed_vehicle_ignores_unsigned_and_wrongly_signed_setpoints(tmp_path):
    key_file = tmp_path / "key.hex"
    key_file.write_text(KEY.hex() + "\n")
    peer = MavConnection("udpin:127.0.0.1:0")
    cmd = [
        sys.executable,
        "-m",
        "gameflight.cli",
        "sitl",
        "missions/viviani.yaml",
        "--mavlink",
        f"udpout:127.0.0.1:{peer.local_port}",
        "--duration",
        "40",
        "--signing-key",
        str(key_file),
    ]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env={**os.environ, "COLUMNS": "250"}
    )
    try:
        hb = peer.wait_heartbeat(30.0)  # no key yet: signed input still parses here
        assert hb.get_msgbuf()[2] & 0x01  # the vehicle signs (incompat flag MAVLINK_IFLAG_SIGNED)
        bad = _stream(peer, 1.0)  # unsigned
        peer.command_long_send(1, 1, px4.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        assert peer.recv_match("COMMAND_ACK", timeout=0.5) is None
        peer.setup_signing(bytes(32))  # a wrong key
        bad += _stream(peer, 1.0)
        peer.setup_signing(KEY)
        # right after 50 Hz of unsigned and wrongly signed setpoints: were they counted, OFFBOARD would be accepted
        assert peer.command_long(1, 1, px4.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, timeout=1.0) == px4.MAV_RESULT_ACCEPTED
        base = float(px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | px4.MAV_MODE_FLAG_SAFETY_ARMED)
        assert (
            peer.command_long(1, 1, px4.MAV_CMD_DO_SET_MODE, base, 6.0, 0.0, timeout=1.0)
            == px4.MAV_RESULT_TEMPORARILY_REJECTED
        )
        good = _stream(peer, 1.0)
        assert peer.command_long(1, 1, px4.MAV_CMD_DO_SET_MODE, base, 6.0, 0.0, timeout=1.0) == px4.MAV_RESULT_ACCEPTED
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=5)
        peer.close()
    m = re.search(r"dropped undecodable or unsigned (\d+)\), sent \d+, setpoints (\d+)", out)
    assert m, out
    dropped, setpoints = int(m.group(1)), int(m.group(2))
    assert dropped >= bad + 1  # every unsigned or wrongly signed frame (and the unsigned arm)
    assert good - 5 <= setpoints <= good + 5, (setpoints, good)  # only the signed stream (and the last few in flight)


# ----------------------------------------------------------------------------- signed flights
def test_fly_refuses_a_bad_key_file_with_exit_2(tmp_path):
    bad = tmp_path / "k"
    bad.write_bytes(b"not a key\n")
    res = run_gameflight(
        "fly",
        ROOT / "missions" / "viviani.yaml",
        "--connection",
        "udpin:127.0.0.1:0",
        "--signing-key",
        bad,
        "--log-dir",
        tmp_path / "logs",
    )
    assert res.returncode == 2 and "Traceback" not in res.stderr
    err = " ".join(res.stderr.split())  # the console wraps long lines
    assert "signing key file" in err and "64 hexadecimal characters" in err


def test_fly_with_the_wrong_key_hears_no_autopilot(tmp_path):
    """The vehicle's signed heartbeats fail fly's signature check: no autopilot, exit 3, nothing commanded."""
    from support import campaign as fc

    right, wrong = tmp_path / "right.key", tmp_path / "wrong.key"
    right.write_bytes(KEY)
    wrong.write_text(bytes(32).hex())
    port = fc.free_udp_port()
    veh = subprocess.Popen(
        fc.GAMEFLIGHT
        + [
            "sitl",
            "missions/viviani.yaml",
            "--mavlink",
            f"udpout:127.0.0.1:{port}",
            "--duration",
            "20",
            "--signing-key",
            str(right),
        ],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        res = run_gameflight(
            "fly",
            "missions/viviani.yaml",
            "--connection",
            f"udpin:127.0.0.1:{port}",
            "--signing-key",
            wrong,
            "--heartbeat-timeout",
            "3",
            "--log-dir",
            tmp_path / "logs",
            "--arm",
            timeout=60,
        )
    finally:
        veh.kill()
        veh.wait(timeout=5)
    assert res.returncode == 3, res.stdout + res.stderr
    assert "no autopilot heartbeat" in res.stderr


# real-time flight beside a 1500/s fuzzer; logic:
# test_fly_lockstep.py::test_signed_flight_with_unsigned_and_wrongly_signed_frames_completes
@pytest.mark.timing
def test_signed_flight_under_fuzz_completes(tmp_path):
    """Signed on both sides, with valid-CRC frames (fuzzed fields) and garbage fuzzed at fly and at the vehicle:
    none is signed, so all are dropped, and the flight completes (unsigned, the same fuzz ends it:
    tests/test_faults_wire.py::test_valid_frames_with_fuzzed_fields_unsigned)."""
    from gameflight.config.relay import RelayOptions
    from support import campaign as fc

    key = tmp_path / "key"
    key.write_text(KEY.hex() + "\n")
    kinds = dict(fc.VALID, **{k: 0.1 for k in fc.GARBAGE})
    sc = fc.Scenario(
        "signed",
        "",
        RelayOptions(origin="offboard"),
        fuzz_rate_hz=1500.0,
        fuzz_targets=("fly", "vehicle"),
        fuzz_kinds=kinds,
        horizon_s=8.0,
        error_window_s=(5.0, 7.5),
        fly_args=("--hold-s", "0.5", "--signing-key", str(key)),
        sitl_args=("--signing-key", str(key)),
    )
    r = fc.run_scenario(sc, tmp_path / "run")
    assert not r["traceback"], r
    assert r["reason"] == "completed" and r["fly_exit"] == 0, r
    sent = r["fuzz"]["sent"]
    assert min(sent.values()) > 3000, r["fuzz"]
    assert r["vehicle"]["dropped_bad"] >= sent["vehicle"] and r["fly_link"]["bad"] >= sent["fly"], (
        r["vehicle"],
        r["fly_link"],
        sent,
    )
    assert r["vehicle"]["setpoints_rejected"] == 0  # no fuzzed setpoint even got to the vehicle's checks
    assert r["wire"]["nonfinite"] == 0 and r["wire"]["out_of_limits"] == 0
    print(f"\nsigned under fuzz: max position error over [6, 14] s {r['max_err_6_14_cm']:.2f} cm")
    assert r["max_err_6_14_cm"] < 3.0 and r["vehicle_mode_after"] == "AUTO.LOITER armed", r
