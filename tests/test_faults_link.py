"""Link faults between ``gameflight fly`` and the simulated vehicle, through the lossy relay.

Real processes on loopback (the vehicle, fly) and the relay of
``tests/support/campaign.py`` in this process. The figures of
docs/safety.md come from the same scenarios at full length; here the
horizon is 8 s and the faults start 3 s after the OFFBOARD switch.

Pinned behaviours (docs/safety.md):
- a lossy, duplicating, reordering, jittery link: the flight completes and
  tracks (no retry budget runs out: commands are retried until ACKed);
- the autopilot's telemetry pose stops for 0.5 s: Hold is asked between the
  pose timeout (100 ms) and 200 ms after the last pose;
- the autopilot's heartbeat stops for 5 s: the flight ends ``heartbeat lost``
  3 s after the last heartbeat (so 2 to 3 s after the cut, heartbeats being
  1 Hz) and asks Hold; the vehicle, which still hears commands, holds.
"""

from __future__ import annotations

import pytest

from gameflight.config.relay import Blackout, RelayOptions  # noqa: E402
from support import campaign as fc  # noqa: E402

pytestmark = [pytest.mark.realtime, pytest.mark.slow]

HORIZON_S = 8.0
WINDOW = (5.0, 7.5)


def _clean(r: dict) -> None:
    assert not r["traceback"], r
    assert r["wire"]["nonfinite"] == 0 and r["wire"]["out_of_limits"] == 0, r["wire"]
    assert r["vehicle_mode_after"] == "AUTO.LOITER armed", r


# real-time tracking under faults; logic:
# test_fly_lockstep.py::test_lossy_duplicating_reordering_link_still_flies_within_3_cm
@pytest.mark.timing
def test_lossy_duplicating_reordering_jittery_link_still_flies(tmp_path):
    opts = RelayOptions(loss=0.3, duplicate=0.05, reorder=0.05, jitter_ms=5.0)
    # Tuned for a 30 % lossy link (docs/safety.md): 8 tries per command (each needs the command and its ACK through,
    # 0.7^2, so 3 tries fail 13 % of the time and an unanswered set-up request ends fly with exit 3 before it arms),
    # and a 6 s heartbeat timeout (1 Hz heartbeats: 3 lost in a row, 0.3^3 = 2.7 % per second, would trip
    # the default 3 s)
    sc = fc.Scenario(
        "mixed30",
        "",
        opts,
        horizon_s=HORIZON_S,
        error_window_s=WINDOW,
        seed=5,
        fly_config={"command_retries": 8, "heartbeat_timeout_s": 6.0},
    )
    r = fc.run_scenario(sc, tmp_path)
    _clean(r)
    assert r["reason"] == "completed" and r["fly_exit"] == 0 and r["handover_acked"], r
    fwd, back = r["relay"]["forward"], r["relay"]["back"]
    # the faults really happened, in both directions (30 % +- 5 sigma of a binomial over thousands)
    for d in (fwd, back):
        assert 0.25 < d["lost"] / d["received"] < 0.35, d
        assert d["duplicated"] > 0 and d["reordered"] > 0
    print(f"\nlossy link: max position error over [6, 14] s {r['max_err_6_14_cm']:.2f} cm")
    assert r["max_err_6_14_cm"] < 3.0, r


# reaction time; logic:
# test_fly_lockstep.py::test_telemetry_pose_dropout_holds_after_exactly_the_pose_timeout
@pytest.mark.timing
def test_telemetry_pose_dropout_holds_within_200_ms(tmp_path):
    cut = Blackout(
        start_s=3.0, duration_s=0.5, direction="forward", msg_ids=(fc.LOCAL_POSITION_NED, fc.ATTITUDE_QUATERNION)
    )
    sc = fc.Scenario(
        "dropout", "", RelayOptions(blackouts=(cut,), origin="offboard"), fault_start_s=3.0, horizon_s=HORIZON_S
    )
    r = fc.run_scenario(sc, tmp_path)
    _clean(r)
    assert r["reason"] == "pose timeout" and r["fly_exit"] == 4, r
    print(f"\npose dropout: Hold asked {r['hold_after_fault_ms']:.1f} ms after the fault")
    # the last pose came at most one telemetry period (5 ms at 200 Hz) before the cut
    assert 95.0 <= r["hold_after_fault_ms"] < 200.0, r
    assert r["handover_acked"] is True


# reaction time; logic:
# test_fly_lockstep.py::test_heartbeat_gap_ends_the_flight_after_the_heartbeat_timeout
@pytest.mark.timing
def test_heartbeat_gap_ends_the_flight_after_the_timeout(tmp_path):
    cut = Blackout(start_s=3.0, duration_s=5.0, direction="forward", msg_ids=(fc.HEARTBEAT,))
    sc = fc.Scenario(
        "heartbeat", "", RelayOptions(blackouts=(cut,), origin="offboard"), fault_start_s=3.0, horizon_s=HORIZON_S
    )
    r = fc.run_scenario(sc, tmp_path)
    _clean(r)
    assert r["reason"] == "heartbeat lost" and r["fly_exit"] == 4, r
    print(f"\nheartbeat gap: Hold asked {r['hold_after_fault_ms']:.0f} ms after the fault")
    assert 1900.0 <= r["hold_after_fault_ms"] <= 3300.0, (
        r
    )  # 3 s after the last heartbeat, which was 0 to 1 s before the cut
    assert r["handover_acked"] is True  # the command path still works: the vehicle ACKed Hold
