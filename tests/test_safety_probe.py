"""The parameter probe that tells a live autopilot from a silent sender retries, and says what it heard
(issue 22, item 8).

Before: two lost PARAM_VALUEs (2 tries of 0.5 s) marked the real vehicle "silent" for good, and fly exited 3
with "no autopilot heartbeat ... within 0.42 s" although 19 heartbeats had arrived. Now each sender heard is
asked again and again, each try waiting twice as long, until the heartbeat timeout; the error names the
heartbeats heard (count, ids, type, autopilot) and the parameter reads that went unanswered.

The flyer's real assembly against the simulated vehicle on a simulated clock (tests/support/lockstep.py); the
probe's waits are real time (the simulated clock stands while a set-up request waits).
"""

from __future__ import annotations

import pytest

from gameflight.errors import LinkError
from support.lockstep import LinkFaults, Lockstep, short_hold_config

pytestmark = pytest.mark.slow

PARAM_VALUE = 22


class _LoseFirst:
    """Drop the first ``n`` PARAM_VALUEs to the flyer (the probe's answers)."""

    def __init__(self, n: int):
        self.n, self.dropped = n, 0

    def __call__(self, direction: str, msg_id, t_s: float) -> bool:
        if direction == "down" and msg_id == PARAM_VALUE and self.dropped < self.n:
            self.dropped += 1
            return True
        return False


def test_two_lost_answers_to_the_probe_do_not_lose_the_vehicle(viviani):
    mission, schedule = viviani
    cut = _LoseFirst(2)
    cfg = short_hold_config(mission, connect_timeout_s=5.0)
    with Lockstep(mission, schedule, cfg, faults=LinkFaults(cut=cut)) as ls:
        run = ls.fly(arm=True)
        probes = [m for _, m in ls.inbox if m.get_type() == "PARAM_REQUEST_READ" and m.param_index == 0]
    assert cut.dropped == 2
    assert run.error is None, run.error  # before: exit 3, "no autopilot heartbeat ... within 0.42 s"
    assert len(probes) == 3  # the third try was answered
    assert any("autopilot system 1 component 1" in text for _, text in run.events), run.events
    assert run.result.reason.key == "completed", run.result


def test_a_vehicle_that_never_answers_is_named_with_what_was_heard(viviani):
    mission, schedule = viviani
    cut = _LoseFirst(10**9)
    cfg = short_hold_config(mission, connect_timeout_s=2.0)
    with Lockstep(mission, schedule, cfg, faults=LinkFaults(cut=cut)) as ls:
        run = ls.fly(arm=True)
        probes = [m for _, m in ls.inbox if m.get_type() == "PARAM_REQUEST_READ" and m.param_index == 0]
    assert isinstance(run.error, LinkError), run.error
    text = str(run.error)
    print(f"\n{text}")
    assert "no autopilot answered on udpin:127.0.0.1:" in text and "within 2 s" in text
    n = len(probes)
    assert n >= 3  # 0.25 + 0.5 + 1 s, then what is left (before: 2 tries, then "silent" for good)
    assert (
        f"heard 1 heartbeat from system 1 component 1 (MAV_TYPE 2, MAV_AUTOPILOT_PX4 (12)), which did not answer "
        f"{n} parameter reads (PARAM_REQUEST_READ index 0)"
    ) in text
    assert not any(m.get_type() in ("COMMAND_LONG", "PARAM_SET") for _, m in run.vehicle_inbox)  # nothing commanded
