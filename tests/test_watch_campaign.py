"""Issue 11 with real processes, through the fault campaign's runner (tests/support/campaign.py): ``sitl --mavlink``
and ``fly --arm`` as processes, a relay between them, and someone else acting on the link 3 s after the switch.

- A second ground station force-disarms the vehicle, then re-arms it 4 s later. Before: fly streamed on to the
  end and exited 0 "completed", and the re-armed vehicle took off under the old stream. Now the flight ends (exit
  4: ``disarmed`` from the heartbeat, or ``too far`` first as the vehicle falls) and the re-armed vehicle holds.
- One forged frame (timestamp 2^48 - 1, wrong signature) to each side of a signed link. Before (pymavlink's
  checker): every later genuine frame of that stream was refused as old, and the vehicle went to Hold. Now each
  side drops that one frame and the flight completes.
"""

from __future__ import annotations

import dataclasses

import pytest

from support.campaign import run_scenario, scenarios
from support.procs import LOADED_MACHINE_FLY

pytestmark = [pytest.mark.realtime, pytest.mark.slow]


def _scenario(name: str, **changes):
    """The campaign's scenario, with a stall check a loaded CI machine cannot trip (the point here is the link)."""
    sc = next(s for s in scenarios() if s.name == name)
    # and a pose timeout a busy scheduler cannot trip either: 100 ms pauses happen under load
    fly_config = {**(sc.fly_config or {}), **LOADED_MACHINE_FLY, "pose_timeout_s": 0.3}
    return dataclasses.replace(sc, fly_config=fly_config, **changes)


def test_a_second_ground_stations_disarm_ends_the_flight_and_its_rearm_never_restarts_it(tmp_path):
    r = run_scenario(_scenario("disarm_gcs"), tmp_path)
    assert not r["traceback"], r
    assert r["action"].get("rearm_sent_wall") is not None, r["action"]
    assert r["fly_exit"] == 4 and r["reason"] in ("disarmed", "too far"), (r.get("reason"), r.get("detail"))
    assert r["vehicle_mode_after"] == "AUTO.LOITER armed", r["vehicle_mode_after"]  # re-armed, holding
    assert r["fly_link"]["foreign_acks"] >= 1  # the disarm's ACK, addressed to the other station, was not fly's


def test_one_forged_frame_per_side_of_a_signed_link_is_dropped_and_the_flight_completes(tmp_path):
    # 8 s of the curve, not 16: the forged frames go 3 s after the switch and 5 s of stream follow them
    r = run_scenario(_scenario("forged_timestamp", horizon_s=8.0), tmp_path)
    assert not r["traceback"], r
    assert r["action"].get("forged_sent") == 2, r["action"]
    assert r["fly_exit"] == 0 and r["reason"] == "completed", (r.get("reason"), r.get("detail"))
    assert r["vehicle"]["dropped_bad"] == 1 and r["fly_link"]["bad"] == 1, (r["vehicle"], r["fly_link"])
    # fly's stream was never locked out: ~1 s of prestream + 8 s + the hold at 200 Hz is ~1900 setpoints; a stream
    # refused from the forged frame on (3 s after the switch) would have left ~800
    took, sent = r["vehicle"]["setpoints"], r["wire"]["setpoints_from_fly"]
    print(f"\nforged frames: the vehicle took {took} setpoints, fly sent {sent}")
    assert r["vehicle"]["setpoints"] > 1400
