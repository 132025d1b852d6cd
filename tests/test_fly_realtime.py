"""fly's loop on a busy computer (issue 19): the garbage collector out of the tick, the scheduling it asks for, and a
loop that warns when it runs below its rate.

The flights run in lockstep (tests/support/lockstep.py: the real loop over real UDP on a simulated clock), so the
rate figures are exact; the scheduling is asked of the real kernel (this process, or a child process with its
limits lowered and its user changed, where a refusal is what a user without root meets).
"""

from __future__ import annotations

import gc
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from gameflight.config.fly import FlyConfig
from gameflight.config.mission import load_mission
from gameflight.errors import InputError
from gameflight.flight import loop as fly_loop
from gameflight.flight.failsafe import EndReason
from gameflight.flight.session import Session
from gameflight.flight.watch import RateWatch
from gameflight.planner import plan
from gameflight.services.fly import check_cpu, flight_config
from support.lockstep import Lockstep

VEHICLE = ROOT / "configs" / "vehicles" / "quad_690g.yaml"
HOVER_S = 3.0


@pytest.fixture(scope="module")
def hover(tmp_path_factory):
    """A 3 s hover at 1 m from the hover point (the vehicle starts there): a short lockstep flight."""
    path = tmp_path_factory.mktemp("mission") / "hover.yaml"
    path.write_text(
        f"""version: 1
name: hover
reference: {{kind: hover, position: [0.0, 0.0, 1.0], duration_s: {HOVER_S}}}
game: {{alpha: 0.01}}
rate_hz: 200
vehicle: {VEHICLE}
sitl:
  initial_state: {{position: [0.0, 0.0, 1.0]}}
"""
    )
    mission = load_mission(path)
    return mission, plan(mission)


def _config(mission, **overrides) -> FlyConfig:
    cfg = flight_config(mission, hold_s=0.5)
    return FlyConfig.model_validate({**cfg.model_dump(), **overrides})


# --------------------------------------------------------------------------- the rate watch, closed forms


def _sends(*stretches: tuple[float, float]) -> list[float]:
    """Send instants: consecutive stretches of (duration s, period s) from t = 100 s."""
    out, t = [], 100.0
    for duration, period in stretches:
        n = int(round(duration / period))
        out.extend(t + period * np.arange(n))
        t += n * period
    return out


def _feed(watch: RateWatch, sends) -> list:
    return [ep for ep in (watch.sent(float(t)) for t in sends) if ep is not None]


def test_rate_watch_steady_loop_has_no_episode():
    watch = RateWatch(200.0)
    assert _feed(watch, _sends((5.0, 0.005))) == []
    assert watch.below_s == 0.0 and not watch.below
    assert watch.rate_hz == pytest.approx(200.0, rel=0.011)  # 100 or 101 sends in the 0.5 s window


def test_rate_watch_half_rate_stretch_is_one_episode_of_closed_form_length():
    """200 Hz, then 100 Hz for 2 s, then 200 Hz. Over a 0.5 s window the rate reads 200 (1 - f) + 100 f for a
    fraction f of the window at 100 Hz: below 180 Hz once f > 0.2, i.e. from 0.1 s after the slow-down until 0.4 s
    after the recovery (2.3 s in all); the episode ends there, confirmed 1 s later."""
    watch = RateWatch(200.0, window_s=0.5, fraction=0.9, recover_s=1.0)
    sends = _sends((2.0, 0.005), (2.0, 0.010), (3.0, 0.005))
    episodes = _feed(watch, sends)
    assert len(episodes) == 1 and len(watch.episodes) == 1
    ep = watch.episodes[0]
    assert ep.start == pytest.approx(102.0 + 0.1, abs=0.011)
    assert ep.end == pytest.approx(104.0 + 0.4, abs=0.011)
    assert watch.below_s == pytest.approx(2.3, abs=0.02)
    assert ep.lowest_hz == pytest.approx(100.0, abs=2.1)
    assert not watch.below
    assert watch.summary()["below_rate_episodes"] == 1


def test_rate_watch_short_recovery_does_not_end_the_episode():
    """Two slow stretches 0.6 s apart (less than recover_s = 1 s at rate): one episode; 3 s apart: two."""
    one = RateWatch(200.0)
    _feed(one, _sends((1.0, 0.005), (1.0, 0.010), (0.6 + 0.5, 0.005), (1.0, 0.010), (2.0, 0.005)))
    assert len(one.episodes) == 1
    two = RateWatch(200.0)
    _feed(two, _sends((1.0, 0.005), (1.0, 0.010), (3.0, 0.005), (1.0, 0.010), (2.0, 0.005)))
    assert len(two.episodes) == 2 and all(e.end is not None for e in two.episodes)


def test_rate_watch_reset_forgets_the_window():
    """A gap the loop did not make (a phase it does not watch) is not a slow loop."""
    watch = RateWatch(200.0)
    _feed(watch, _sends((1.0, 0.005)))
    watch.reset()
    _feed(watch, [110.0 + 0.005 * i for i in range(400)])
    assert watch.episodes == []


# --------------------------------------------------------------------------- the garbage collector


def test_flight_gc_restores_the_collector_after_an_exception():
    assert gc.isenabled()
    with pytest.raises(RuntimeError):
        with fly_loop.FlightGc(0.002):
            assert not gc.isenabled() and gc.get_freeze_count() > 0
            raise RuntimeError("a bug in the loop")
    assert gc.isenabled() and gc.get_freeze_count() == 0
    gc.disable()  # a caller that had it off gets it back off
    try:
        with fly_loop.FlightGc(0.002):
            pass
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_flight_gc_collects_young_only_with_slack_or_far_over_its_threshold():
    t0 = gc.get_threshold()[0]
    keep = []
    with fly_loop.FlightGc(0.002) as fgc:
        keep.extend([] for _ in range(2 * t0))  # tracked containers: the young count is over its threshold
        assert not fgc.collect_young(0.001)  # no slack: not yet
        assert fgc.collect_young(0.003)  # slack: collected
        assert gc.get_count()[0] < t0
        keep.extend([] for _ in range(fly_loop.GC_FORCE_FACTOR * t0 + 10))
        assert fgc.collect_young(0.0)  # far over: collected without slack
        assert fgc.forced == 1
    assert fgc.young + fgc.middle == 2


@pytest.mark.slow
def test_planted_cyclic_garbage_runs_no_collection_inside_the_tick(hover, monkeypatch):
    """Every tick makes 300 reference cycles (the collector's prey: garbage only it frees). With automatic
    collection, allocations inside the tick would start collections there, generation 2 among them; with the
    flight's collector, none starts inside a tick, the young generations are collected between ticks, generation
    2 never during the loop, and the garbage does not pile up. The collector is off in every tick, and back on
    (nothing frozen) after the flight."""
    mission, schedule = hover
    state = {"in_tick": False, "ticks": 0, "enabled_in_tick": 0, "max_count0": 0}
    collections: list[tuple[int, bool]] = []  # (generation, inside a tick) of each collection during the loop
    real_tick = Session.tick

    def tick(self, now):
        state["in_tick"] = True
        try:
            state["ticks"] += 1
            state["enabled_in_tick"] += gc.isenabled()
            state["max_count0"] = max(state["max_count0"], gc.get_count()[0])
            for _ in range(300):
                a, b = [], []
                a.append(b)
                b.append(a)
            return real_tick(self, now)
        finally:
            state["in_tick"] = False

    def probe(phase, info):
        if phase == "start" and state["ticks"] > 0 and not gc.isenabled():  # in the loop, after its first tick
            collections.append((info["generation"], state["in_tick"]))

    monkeypatch.setattr(Session, "tick", tick)
    gc.callbacks.append(probe)
    try:
        with Lockstep(mission, schedule, _config(mission)) as ls:
            run = ls.fly(arm=True)
    finally:
        gc.callbacks.remove(probe)
    assert run.result is not None and run.result.reason is EndReason.COMPLETED, run.events
    assert gc.isenabled() and gc.get_freeze_count() == 0
    assert state["ticks"] > 200 * HOVER_S and state["enabled_in_tick"] == 0
    assert collections, "the young generation was never collected: the planted garbage piled up"
    assert not [c for c in collections if c[1]], "a collection ran inside a tick"
    assert not [c for c in collections if c[0] == 2], "a generation-2 collection ran during the loop"
    # 600 tracked lists a tick, collected in the slack: the young generation stays near its threshold
    assert state["max_count0"] < gc.get_threshold()[0] + 2 * 600 + 1000
    loop = run.result.loop.summary()
    assert loop["gc"]["gen0"] + loop["gc"]["gen1"] == len(collections) and loop["gc"]["forced"] == 0
    # a loop that kept its rate says nothing about it; the scheduling asked nothing (lockstep) and says so
    assert loop["below_rate_episodes"] == 0 and loop["below_rate_s"] == 0.0
    assert not [text for level, text in run.events if "below its rate" in text]
    assert ("info", "loop at 200 Hz: normal scheduling") in run.events
    assert loop["scheduling"]["policy"] == "normal"


# --------------------------------------------------------------------------- a loop below its rate, in flight


@pytest.mark.slow
def test_a_starved_loop_warns_once_and_the_summary_says_how_long(hover, monkeypatch):
    """From 1 s to 2 s of schedule time every tick takes 7 ms of (simulated) time: the 200 Hz loop runs at about
    143 Hz, below 90 %. One warning, while it flies; the summary's time below rate is the slow second plus the
    window's lag (0.1-0.4 s at the ends), the overruns are counted, and the flight completes."""
    mission, schedule = hover
    real_tick = Session.tick
    lockstep: list[Lockstep] = []

    def tick(self, now):
        out = real_tick(self, now)
        t = out.t_flight
        if t is not None and 1.0 <= t < 2.0:
            ls = lockstep[0]
            ls.run_vehicle_until(ls.clock() + 0.007)  # the vehicle flies on while the flyer computes
        return out

    monkeypatch.setattr(Session, "tick", tick)
    with Lockstep(mission, schedule, _config(mission)) as ls:
        lockstep.append(ls)
        run = ls.fly(arm=True)
    assert run.result is not None and run.result.reason is EndReason.COMPLETED, run.events
    warnings = [text for level, text in run.events if level == "warning" and "below its rate" in text]
    assert len(warnings) == 1, run.events
    assert "target 200 Hz" in warnings[0]
    t_warned = float(warnings[0].split("at t = ")[1].split(" s")[0])
    assert 1.0 < t_warned < 1.5
    loop = run.result.loop.summary()
    assert loop["below_rate_episodes"] == 1
    assert 1.0 < loop["below_rate_s"] < 1.5
    assert 130.0 < loop["lowest_rate_hz"] < 160.0
    assert loop["overruns"] > 30  # a deadline skipped every few ticks over the slow second
    assert loop["period_p99_ms"] > 7.0 - 1e-9 and loop["period_p50_ms"] == pytest.approx(5.0, abs=1e-6)


# --------------------------------------------------------------------------- scheduling and cores


def test_fly_cpu_is_checked_against_the_cores_this_process_may_use(hover):
    mission, _ = hover
    allowed = sorted(os.sched_getaffinity(0))
    check_cpu(_config(mission, cpu=[allowed[0]]))
    with pytest.raises(InputError, match=r"fly\.cpu: core 4000 is not one this process may run on \(allowed: "):
        check_cpu(_config(mission, cpu=[4000]))
    for bad, why in (([0, 0], "distinct"), ([], "at least 1"), ([-1], "greater than or equal to 0")):
        with pytest.raises(InputError, match=rf"fly\.cpu.*{why}"):
            flight_config(mission.model_copy(update={"fly": mission.fly.model_copy(update={"cpu": bad})}))


needs_root = pytest.mark.skipif(os.geteuid() != 0, reason="asks SCHED_FIFO of the kernel as root")


@needs_root
def test_scheduler_gets_sched_fifo_and_the_core_and_restores_both():
    before = (os.sched_getscheduler(0), os.sched_getaffinity(0), os.getpriority(os.PRIO_PROCESS, 0))
    core = min(before[1])
    with fly_loop._Scheduler(10, -10, [core]) as s:
        assert os.sched_getscheduler(0) == os.SCHED_FIFO and os.sched_getparam(0).sched_priority == 10
        assert os.sched_getaffinity(0) == {core}
        assert s.got.policy == "SCHED_FIFO" and s.got.cpu == (core,)
        assert s.got.text() == f"SCHED_FIFO priority 10 on core {core}"
    assert (os.sched_getscheduler(0), os.sched_getaffinity(0), os.getpriority(os.PRIO_PROCESS, 0)) == before
    with fly_loop._Scheduler(0, 0) as s:  # nothing asked
        assert os.sched_getscheduler(0) == before[0]
    assert s.got.text() == "normal scheduling"


_CHILD = """
import json, os, resource
from gameflight.flight.loop import _Scheduler  # imported as root (the interpreter's files may be root's only)
resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
resource.setrlimit(resource.RLIMIT_NICE, (0, 0))
os.setgid(65534); os.setuid(65534)
with _Scheduler(10, -10) as s:
    inside = (os.sched_getscheduler(0), os.getpriority(os.PRIO_PROCESS, 0))
print(json.dumps({"got": s.got.as_dict(), "inside": inside}))
"""


@needs_root
def test_without_root_both_are_refused_and_named():
    """A child process that is not root, with no RLIMIT_RTPRIO and no RLIMIT_NICE (what a user account usually has):
    SCHED_FIFO and the raised nice are both refused, the loop runs at normal scheduling, and the start line and
    the summary name both refusals."""
    done = subprocess.run([sys.executable, "-c", _CHILD], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    got = out["got"]
    assert got["policy"] == "normal" and out["inside"] == [os.SCHED_OTHER, 0]
    assert got["text"] == (
        "normal scheduling (SCHED_FIFO 10 refused: operation not permitted; nice -10 refused: permission denied)"
    )


@needs_root
def test_sched_fifo_refused_falls_back_to_a_raised_nice_and_restores_it(monkeypatch):
    """SCHED_FIFO refused (a kernel that refuses it to root with CAP_SYS_NICE cannot be had here: the refusal is
    simulated, the nice value is asked of the kernel for real) -> nice -10, back to the old value after."""
    before = os.getpriority(os.PRIO_PROCESS, 0)

    def refuse(*args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with fly_loop._Scheduler(10, -10) as s:
        assert os.getpriority(os.PRIO_PROCESS, 0) == -10 and os.sched_getscheduler(0) == os.SCHED_OTHER
    assert os.getpriority(os.PRIO_PROCESS, 0) == before
    assert s.got.text() == "nice -10 (SCHED_FIFO 10 refused: operation not permitted)"
