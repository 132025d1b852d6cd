"""Issue 20 item 4: ``gameflight.fly_controller`` is the controller ``fly`` flies (planned entry, disturbance
observer, hover estimate, shaper), one object with ``command(t, p, v, q)``; ``GameController`` stays the paper's.

Flown here on the built-in plant's per-flight path (:func:`gameflight.sim.reference.simulate_reference`, which
flies any object with ``command``) from viviani_experiment's own start, on the ground at the origin 2.5 m from
the reference (with the mission's mocap noise and latency): the paper's game alone steps at the reference and
spends seconds at the limits; the fly controller takes off along its planned entry.
"""

from __future__ import annotations

import numpy as np
import pytest

import gameflight
from gameflight.config.mission import load_mission
from gameflight.core.controller import GameController
from gameflight.errors import InputError
from gameflight.flight.failsafe import NonFiniteCommand
from gameflight.sim.reference import simulate_reference


@pytest.fixture(scope="module")
def experiment():
    mission = load_mission("viviani_experiment")
    init = mission.sitl.initial_state
    ctrl = gameflight.fly_controller(mission, p=init.position, v=init.velocity, q=init.quaternion)
    return mission, ctrl, simulate_reference(mission, ctrl.schedule, ctrl, duration=ctrl.horizon)


def test_the_fly_controller_takes_off_where_the_papers_game_alone_saturates(experiment):
    mission, ctrl, flown = experiment
    assert ctrl.entry is not None and ctrl.entry.kind == "takeoff" and ctrl.entry_s > 3.0
    assert ctrl.game.disturbance_observer is not None and ctrl.shaper.thrust_map.estimator is not None
    assert isinstance(ctrl.game, GameController) and ctrl.schedule is ctrl.game.schedule
    # the whole flight against the schedule flown (entry and mission): within 5 cm, rarely at a limit
    assert float(flown.position_error.max()) < 0.05
    assert flown.summary().saturation_time_s < 0.5
    assert float(flown.position_error[-1]) < 0.05  # at the end point at the horizon
    # the paper's game alone, same plant, same start: a 2.5 m step, seconds at the limits
    schedule = gameflight.plan(mission)
    paper = simulate_reference(mission, schedule, GameController(schedule))
    assert float(paper.position_error.max()) > 2.0 and paper.summary().saturation_time_s > 2.0


def test_commands_are_what_the_shaper_sends_and_a_nan_pose_is_refused():
    """Each command is the shaped setpoint in paper frames: the throttle within the vehicle's band, the rates
    within its limits, tau the throttle's thrust through the map in use; a NaN pose raises (fly's Hold)."""
    ctrl = gameflight.fly_controller("viviani", p=[0.0, 0.0, 0.0])  # on the ground at the origin: a take-off
    vehicle = load_mission("viviani").vehicle_config
    far = ctrl.command(ctrl.entry_s, [-3.0, 0.0, 0.5], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0])  # 5 m off: clipped
    sp = ctrl.setpoint
    assert ctrl.saturated
    assert vehicle.thrust.min_throttle <= sp.thrust_norm <= vehicle.thrust.max_throttle
    assert np.all(np.abs(sp.omega_frd) <= np.asarray(vehicle.max_body_rate_rad_s) + 1e-12)
    assert far.tau == pytest.approx(ctrl.shaper.thrust_map.tau_for(sp.thrust_norm), rel=1e-12)
    assert np.allclose(far.omega, [sp.omega_frd[0], -sp.omega_frd[1], -sp.omega_frd[2]])  # FRD -> FLU
    with pytest.raises(NonFiniteCommand):
        ctrl.command(ctrl.entry_s + 0.005, [np.nan, 0.0, 1.5], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0])


def test_entry_none_flies_the_missions_schedule_and_bad_options_are_named():
    ctrl = gameflight.fly_controller("viviani", entry="none")
    assert ctrl.entry is None and ctrl.entry_s == 0.0 and ctrl.horizon == pytest.approx(16.0)
    with pytest.raises(InputError, match="entry must be plan or none"):
        gameflight.fly_controller("viviani", entry="later")
    with pytest.raises(InputError, match="cannot fly a given schedule"):
        gameflight.fly_controller("viviani", schedule=ctrl.schedule, entry="plan")
    with pytest.raises(InputError, match="too far|max_distance"):
        gameflight.fly_controller("viviani", p=[40.0, 0.0, 0.0])
