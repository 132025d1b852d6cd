"""The parameters fly changes are restored whatever happens (issue 22, items 1 and 2).

Before: a set whose PARAM_VALUE read-backs were lost had been applied by the vehicle (COM_OF_LOSS_T 0.5), fly
exited 3 ("did not answer PARAM_SET") and never restored it: the change was recorded only after a successful
read-back. Now every change is written to the vehicle's record on disk before the PARAM_SET and counts as
changed from then on (gameflight/flight/param_record.py); a restore that cannot be confirmed leaves it in the
record, and the next fly against the vehicle puts it back first.

These run the flyer's real assembly against the simulated vehicle on a simulated clock
(tests/support/lockstep.py); a killed ``fly`` process is tests/test_safety_params_process.py.
"""

from __future__ import annotations

import json
import os

import pytest

from gameflight.config.fly import FlyConfig
from gameflight.errors import InputError, LinkError
from gameflight.flight.param_record import ParamRecord, VehicleIdentity, restore_recorded
from support.lockstep import LinkFaults, Lockstep, short_hold_config

pytestmark = pytest.mark.slow

PARAM_VALUE = 22
PX4 = VehicleIdentity(1, 1, 12)


def _config(mission, **overrides) -> FlyConfig:
    # short set-up timeouts: a request that is never answered waits in real time (the simulated clock stands)
    return short_hold_config(mission, **{"ack_timeout_s": 0.05, **overrides})


class _LoseReadBacks:
    """Drop every PARAM_VALUE to the flyer while the vehicle's COM_OF_LOSS_T is 0.5 (fly's value, set but never
    confirmed); the restore's own answers (after it is back at 1) get through."""

    def __init__(self):
        self.ls = None
        self.dropped = 0

    def __call__(self, direction: str, msg_id, t_s: float) -> bool:
        if direction != "down" or msg_id != PARAM_VALUE or self.ls is None:
            return False
        if abs(float(self.ls.sim.params["COM_OF_LOSS_T"].value) - 0.5) < 1e-6:
            self.dropped += 1
            return True
        return False


def test_a_set_whose_read_back_is_lost_is_restored(viviani, tmp_path):
    mission, schedule = viviani
    cut = _LoseReadBacks()
    with Lockstep(mission, schedule, _config(mission), faults=LinkFaults(cut=cut)) as ls:
        cut.ls = ls
        run = ls.fly(arm=True, param_record_dir=tmp_path)
        value = float(ls.sim.params["COM_OF_LOSS_T"].value)
        sets = [float(m.param_value) for _, m in run.vehicle_inbox if m.get_type() == "PARAM_SET"]
    print(f"\n{run.error}; PARAM_VALUEs dropped {cut.dropped}; PARAM_SETs {sets}; COM_OF_LOSS_T now {value:g}")
    assert isinstance(run.error, LinkError) and "did not answer PARAM_SET COM_OF_LOSS_T" in str(run.error)
    assert cut.dropped >= 3  # the vehicle applied 0.5 and its answers were lost
    assert sets[0] == 0.5 and sets[-1] == 1.0  # the set, then the restore (before: no restore was sent)
    assert value == 1.0  # before: 0.5 for good
    assert ("info", "COM_OF_LOSS_T restored to 1") in run.events
    assert not (tmp_path / PX4.file_name).exists()  # confirmed: out of the record
    assert not any(m.get_type() == "COMMAND_LONG" and m.command == 400 for _, m in run.vehicle_inbox)  # no arm


def test_an_unconfirmed_restore_stays_in_the_record_and_the_next_fly_restores_it_first(viviani, tmp_path):
    """Every PARAM_VALUE lost from the set on: neither the set nor the restore is confirmed. The record stays;
    the next fly against the same vehicle (answers back) reads 0.5, puts back 1, then flies (and sets 0.5
    for its own flight, restored after)."""
    mission, schedule = viviani
    lose = {"on": True}

    def cut(direction, msg_id, t_s):
        return lose["on"] and direction == "down" and msg_id == PARAM_VALUE and seen_set()

    with Lockstep(mission, schedule, _config(mission), faults=LinkFaults(cut=cut)) as ls:

        def seen_set():
            return any(m.get_type() == "PARAM_SET" for _, m in ls.inbox)

        # the vehicle deaf to the restore: only the first PARAM_SET (0.5) is applied
        ls.vehicle_filter = lambda m: not (m.get_type() == "PARAM_SET" and float(m.param_value) != 0.5)
        first = ls.fly(arm=True, param_record_dir=tmp_path)
        assert isinstance(first.error, LinkError), first.error
        assert float(ls.sim.params["COM_OF_LOSS_T"].value) == 0.5
        doc = json.loads((tmp_path / PX4.file_name).read_text())
        assert doc["vehicle"] == {"system": 1, "component": 1, "autopilot": 12}
        assert doc["params"] == [{"name": "COM_OF_LOSS_T", "original": 1.0, "new": 0.5, "param_type": 9}]
        assert any("stays in" in text and "restore-params" in text for _, text in first.events), first.events
        lose["on"], ls.vehicle_filter = False, None
        _until_the_next_heartbeat(ls)
        second = ls.fly(arm=True, param_record_dir=tmp_path)
        value = float(ls.sim.params["COM_OF_LOSS_T"].value)
    assert second.error is None, second.error
    texts = [text for _, text in second.events]
    print("\n" + "\n".join(texts[:6]))
    assert any(text.startswith("a previous fly left parameters changed on system 1 component 1") for text in texts)
    assert "COM_OF_LOSS_T restored to 1 (left at 0.5 by a previous fly)" in texts
    # and the flight's own change afterwards sees the vehicle's value 1 s, not 0.5 "already" (issue 22 item 1)
    assert "COM_OF_LOSS_T set to 0.5 s for the flight (was 1 s; restored at the end)" in texts
    assert second.result.reason.key == "completed" and value == 1.0
    assert not (tmp_path / PX4.file_name).exists()


def _until_the_next_heartbeat(ls) -> None:
    """Run the vehicle alone until its next HEARTBEAT is in the flyer's socket (what came before is read away:
    the socket would overflow in the simulated second)."""
    beats = sum(1 for _, d, i in ls.relay.trace if d == "down" and i == 0)
    while sum(1 for _, d, i in ls.relay.trace if d == "down" and i == 0) == beats:
        ls.fconn.drain()
        ls.wait([], 0.05)


class _FakeLink:
    def __init__(self, values):
        self.values, self.sets = dict(values), []

    def read_param(self, name, timeout_s=1.0, retries=3):
        return self.values[name]

    def set_param(self, name, value, param_type, timeout_s=1.0, retries=3):
        self.sets.append((name, value))
        self.values[name] = value
        return value


def test_a_recorded_parameter_someone_else_changed_since_is_left_as_it_is(tmp_path):
    record = ParamRecord.for_vehicle(tmp_path, PX4)
    record.add("COM_OF_LOSS_T", 1.0, 0.5, 9)
    record.add("GUID_OPTIONS", 0.0, 8.0, 6)
    assert oct(os.stat(record.path).st_mode & 0o777) == "0o600"
    link = _FakeLink({"COM_OF_LOSS_T": 2.0, "GUID_OPTIONS": 0.0})  # someone set 2; GUID_OPTIONS already back
    events = []
    restored = restore_recorded(
        link, ParamRecord.for_vehicle(tmp_path, PX4), timeout_s=0.1, retries=1, on_event=lambda *e: events.append(e)
    )
    assert restored == [] and link.sets == [] and not record.path.exists()
    assert any("COM_OF_LOSS_T = 2, neither fly's 0.5 nor the original 1" in text for _, text in events), events


@pytest.mark.parametrize(
    ("content", "why"),
    [
        (b"not json", "is not JSON"),
        (b'{"format": "x", "version": 1}', "is not a gameflight-param-record file"),
        (
            b'{"format": "gameflight-param-record", "version": 1, "vehicle": {"system": 2, "component": 1, '
            b'"autopilot": 12}, "params": []}',
            "is about",
        ),
        (
            b'{"format": "gameflight-param-record", "version": 1, "vehicle": {"system": 1, "component": 1, '
            b'"autopilot": 12}, "params": [{"name": "X", "original": 1e999, "new": 0, "param_type": 9}]}',
            "has a bad entry",
        ),
    ],
)
def test_a_bad_record_file_is_refused_naming_it(tmp_path, content, why):
    (tmp_path / PX4.file_name).write_bytes(content)
    with pytest.raises(InputError, match=why) as err:
        ParamRecord.for_vehicle(tmp_path, PX4)
    assert str(tmp_path / PX4.file_name) in str(err.value)


def test_a_record_that_cannot_be_written_refuses_the_set(tmp_path):
    (tmp_path / "file").write_text("")  # the record's folder cannot be made under a regular file
    record = ParamRecord(tmp_path / "file" / "state" / PX4.file_name, PX4)
    with pytest.raises(InputError, match="COM_OF_LOSS_T was not set"):
        record.add("COM_OF_LOSS_T", 1.0, 0.5, 9)
    assert record.params == []
