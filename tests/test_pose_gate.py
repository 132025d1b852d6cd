"""The pose plausibility gate recovers from a real gap in the sender's clock, but not for one stray packet."""

from __future__ import annotations

import numpy as np

from gameflight.pose.gate import PoseGate


def _feed(gate, t_recv, t_src, p=np.zeros(3)):
    reason = gate.check(t_recv, t_src, p)
    if reason is None:
        gate.accept(t_recv, t_src, p)
    return reason


def test_stale_burst_then_fresh_stream_is_accepted_after_resync():
    """The flyer reads 256 queued packets (1.07 s of sender time) at once after a stall; the kernel
    dropped the next second. Fresh packets lead by ~1 s: refused RESYNC_AFTER times, then accepted."""
    gate = PoseGate(max_clock_lead_s=0.5)
    for k in range(256):
        assert _feed(gate, 10.0, 5.0 + k / 240) is None
    reasons = [_feed(gate, 10.0 + n / 240, 7.0 + n / 240) for n in range(12)]
    assert reasons[: PoseGate.RESYNC_AFTER] == ["clock jump"] * PoseGate.RESYNC_AFTER
    assert all(r is None for r in reasons[PoseGate.RESYNC_AFTER :])
    assert gate.resyncs == 1


def test_a_single_future_packet_is_refused_and_the_stream_goes_on():
    gate = PoseGate(max_clock_lead_s=0.5)
    for n in range(10):
        assert _feed(gate, n / 240, n / 240) is None
    assert _feed(gate, 10 / 240, 1000.0) == "clock jump"
    assert all(_feed(gate, n / 240, n / 240) is None for n in range(11, 20))
    assert gate.resyncs == 0


def test_position_jump_is_still_refused():
    gate = PoseGate(max_speed_m_s=20.0, slack_m=0.5)
    assert _feed(gate, 0.0, 0.0) is None
    assert _feed(gate, 0.01, 0.01, np.array([5.0, 0.0, 0.0])) == "position jump"
