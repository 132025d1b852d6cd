"""Bad wire input while a flight runs: fuzzed MAVLink at fly's port and at the vehicle, fuzzed pose packets.

Each flight is a real ``gameflight sitl --mavlink`` vehicle, the relay of
``tests/support/campaign.py`` (in this process: it also decodes, on the
wire, every datagram fly sends) and a real ``gameflight fly``; the fuzzer is
its own process sending mutated packets (``support.fuzz.WireFuzzer``).
The campaign script runs the same scenarios at full scale (over 100,000
packets, figures in docs/safety.md); here a few thousand per flight keep
the wall time bounded.

What must hold for every flight: no traceback in either process, every
SET_ATTITUDE_TARGET fly put on the wire is finite and inside the vehicle's
limits, and the flight either completes or ends in a failsafe with the
vehicle holding (AUTO.LOITER, armed) afterwards.
"""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from gameflight.config.relay import RelayOptions  # noqa: E402
from gameflight.link.connection import MavConnection, mavlink_module  # noqa: E402
from support import campaign as fc  # noqa: E402

pytestmark = [pytest.mark.realtime, pytest.mark.slow]

HORIZON_S = 8.0
WINDOW = (5.0, 7.5)


def test_a_cut_frame_does_not_swallow_the_next_datagram():
    """Regression: pymavlink's stream parser let a truncated frame eat the good frame of the next datagram."""
    conn = MavConnection("udpin:127.0.0.1:0")
    mav = mavlink_module().mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = bytes(mav.heartbeat_encode(2, 12, 0, 0, 0).pack(mav))
    sat = bytes(mav.set_attitude_target_encode(1, 1, 1, 128, [1, 0, 0, 0], 0.1, 0.2, 0.3, 0.5).pack(mav))
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for _ in range(20):
                s.sendto(sat[:20], ("127.0.0.1", conn.local_port))  # a frame cut short
                s.sendto(hb, ("127.0.0.1", conn.local_port))
        got = []
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.0 and len(got) < 20:
            m = conn.recv(0.05)
            if m is not None:
                got.append(m.get_type())
        assert got == ["HEARTBEAT"] * 20
        assert conn.stats.bad == 20  # each cut frame counted once
    finally:
        conn.close()


def _common_checks(r: dict) -> None:
    assert not r["traceback"], r
    assert r["wire"]["setpoints_from_fly"] > 100
    assert r["wire"]["nonfinite"] == 0 and r["wire"]["out_of_limits"] == 0, r["wire"]
    assert r["vehicle_mode_after"] == "AUTO.LOITER armed", r  # the flight's end, or the vehicle's own failsafe
    assert r["fly_exit"] in (0, 4), r


# real-time tracking beside a 2000/s fuzzer; logic:
# test_fly_lockstep.py::test_garbage_datagrams_at_both_ends_are_dropped_and_the_flight_completes
@pytest.mark.timing
def test_garbage_mavlink_during_a_flight(tmp_path):
    """Truncated, bit-flipped, bad-CRC and random datagrams at fly's MAVLink port and at the vehicle:
    every one dropped and counted on both sides, the flight completes and tracks."""
    sc = fc.Scenario(
        "garbage",
        "",
        RelayOptions(origin="offboard"),
        fuzz_rate_hz=2000.0,
        fuzz_targets=("fly", "vehicle"),
        fuzz_kinds=fc.GARBAGE,
        horizon_s=HORIZON_S,
        error_window_s=WINDOW,
    )
    r = fc.run_scenario(sc, tmp_path)
    _common_checks(r)
    sent = r["fuzz"]["sent"]
    assert r["fuzz"]["total"] > 10_000 and min(sent.values()) > 5000, r["fuzz"]
    # each fuzzed datagram is dropped (some hold more than one bad piece; a random one may hold none)
    assert r["vehicle"]["dropped_bad"] >= 0.9 * sent["vehicle"], (r["vehicle"], sent)
    assert r["fly_link"]["bad"] >= 0.9 * sent["fly"], (r["fly_link"], sent)
    assert r["reason"] == "completed" and r["fly_exit"] == 0, r
    assert r["max_err_6_14_cm"] < 3.0 and r["true_max_err_cm"] < 3.0, (
        r
    )  # undisturbed (clean: under 2 cm over [6, 14] s)
    # saturation is counted: what the wire shows on a limit (the start, 2.5 m off the reference) was counted by fly
    assert 0 < r["wire"]["at_limits"] <= r["saturated"], (r["wire"], r["saturated"])


# real-time flight on a real-time UDP pose feed; logic:
# test_fuzzed_pose_packets_never_resync_the_gate_onto_a_far_pose (simulated clock)
@pytest.mark.timing
def test_fuzzed_pose_packets_during_a_flight(tmp_path):
    """Fuzzed pose packets (well-formed with NaN, Inf, far positions, non-unit quaternions, far timestamps;
    bad headers; truncated; bit-flipped; random) at fly's UDP pose port, beside the real 200 Hz feed."""
    sc = fc.Scenario(
        "pose",
        "",
        RelayOptions(origin="offboard"),
        pose="udp",
        fuzz_rate_hz=1000.0,
        fuzz_targets=("pose",),
        horizon_s=HORIZON_S,
        error_window_s=WINDOW,
    )
    r = fc.run_scenario(sc, tmp_path)
    _common_checks(r)
    assert r["fuzz"]["total"] > 5000, r["fuzz"]
    dropped = r["fly_pose"]["dropped"]
    assert sum(dropped.values()) >= 0.5 * r["fuzz"]["total"], dropped
    assert r["reason"] == "completed" and r["fly_exit"] == 0, r
    # a packet has no checksum and no signature: a fuzzed one that is plausible (within the gate of the last
    # pose: 0.5 m + 20 m/s x the gap) is used for one period, so the poses fly used jump by up to ~0.9 m and the
    # vehicle's own track is disturbed (the campaign measured 13.5 cm max at this rate over [6, 14] s), not lost
    assert r["true_max_err_cm"] < 25.0, r


def test_valid_frames_with_fuzzed_fields_unsigned(tmp_path):
    """Valid frames (correct CRC) with NaN, Inf, huge or random fields and ids, on an unsigned link.

    Without signing these are indistinguishable from the autopilot's own
    frames: a spoofed HEARTBEAT in another mode ends the flight (left
    offboard) and a spoofed command is obeyed. What must still hold: fly never
    sends a bad setpoint and the vehicle ends up holding.
    """
    sc = fc.Scenario(
        "valid",
        "",
        RelayOptions(origin="offboard"),
        fuzz_rate_hz=1500.0,
        fuzz_targets=("fly", "vehicle"),
        fuzz_kinds=fc.VALID,
        horizon_s=HORIZON_S,
        error_window_s=WINDOW,
    )
    r = fc.run_scenario(sc, tmp_path)
    _common_checks(r)
    assert r["fuzz"]["total"] > 200
    if r["fly_exit"] == 4:
        # each a fail-safe end: a fuzzed heartbeat, ACK or telemetry frame is seen for what it claims
        # (a mode or armed flag nobody asked for, an ACK fly never asked for, a stale pose, a bad value)
        failsafes = ("left offboard", "heartbeat lost", "pose timeout", "non-finite command")
        failsafes += ("another controller", "disarmed", "hand-over not acknowledged")
        assert r["reason"] in failsafes, r


def test_fuzzed_pose_packets_never_resync_the_gate_onto_a_far_pose():
    """60,000 fuzzed packets mutated from poses 50 m away (7000/s beside a 50 Hz real feed, on a simulated clock):
    none is accepted, every real pose is. Regression: the resync on a persistent clock lead (the stale-burst fix)
    accepted the fourth future-stamped packet in a row whatever its position, so random stamps re-anchored the
    gate 86 m away and the flight ended 'too far'."""
    from gameflight.link.pose_wire import pack_pose_packet
    from gameflight.pose.gate import PoseGate
    from gameflight.pose.udp import UdpPoseSource
    from support.fuzz import WireFuzzer

    src = UdpPoseSource("127.0.0.1", 0, gate=PoseGate())
    fuzzer, rng = WireFuzzer(np.random.default_rng(101)), np.random.default_rng(102)
    truth = np.array([0.2, 0.1, 1.5])  # ENU of the NED (0.1, 0.2, -1.5) below
    t, n_real, real_ok, spoofs_ok = 0.0, 0, 0, 0
    try:
        for i in range(60_000):
            t += 1 / 7000
            if i % 140 == 0:
                real_ok += (
                    src.accept(
                        pack_pose_packet(n_real, int(t * 1e6), (0.1, 0.2, -1.5), (1, 0, 0, 0), (0, 0, 0), ned=True), t
                    )
                    is not None
                )
                n_real += 1
            seed = pack_pose_packet(
                i, int(t * 1e6) + 2000, rng.normal(0, 1, 3) + 50.0, (1.0, 0, 0, 0), rng.normal(0, 0.5, 3), ned=True
            )
            pose = src.accept(fuzzer.pose_packet(seed)[1], t)
            spoofs_ok += pose is not None and float(np.linalg.norm(pose.p - truth)) > 1.0
    finally:
        src.close()
    assert spoofs_ok == 0 and real_ok == n_real, (spoofs_ok, real_ok, n_real, src.stats.dropped)
    assert src.gate.resyncs == 0
    assert src.stats.dropped["clock jump"] > 3000 and src.stats.dropped["position jump"] > 3000


def test_a_reordered_telemetry_pose_is_dropped():
    """A LOCAL_POSITION_NED older (by the autopilot's time_boot_ms) than the one in use is not used: with 5 ms of
    jitter the relay reorders telemetry, and an older position paired with the newest attitude moved the pose back."""
    from gameflight.pose.mavlink import MavlinkPoseSource

    mav = mavlink_module().mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    src = MavlinkPoseSource("local_position")
    src.feed(mav.attitude_quaternion_encode(100, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [0, 0, 0, 0]), 0.100)
    assert src.feed(mav.local_position_ned_encode(110, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0), 0.111) is not None
    assert src.feed(mav.local_position_ned_encode(105, 0.9, 0.0, -1.0, 0.0, 0.0, 0.0), 0.112) is None  # late
    assert src.stats.dropped == {"out of order": 1}
    assert (
        src.feed(mav.local_position_ned_encode(110, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0), 0.113) is not None
    )  # a duplicate is harmless
    assert src.latest.p[0] == pytest.approx(0.0) and src.latest.p[1] == pytest.approx(1.0)  # ENU of NED (1, 0, -1)
