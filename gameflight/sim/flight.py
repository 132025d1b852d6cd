"""Closed-loop SITL flights: a controller at its own rate, the plant at 1 kHz, zero-order hold.

:func:`simulate` flies a schedule (the ``gameflight plan`` output) with the
controller that ``gameflight fly`` uses (:class:`GameController` by
default, or a baseline of :mod:`gameflight.core.baselines`) against the plant of
:mod:`gameflight.sim.plant` with the mission's disturbance and sensors. It is the
engine of :mod:`gameflight.sim.batch` with one flight (B = 1, compiled); a flight
the engine cannot fly (the RotorPy plant, a controller object it does not know, a
disturbance term without a compiled form) takes the per-flight path of
:mod:`gameflight.sim.reference`, and ``meta["engine"]`` says which path flew
(``compiled``, or ``per-flight: <why>``).

Timing: ticks ``t_k = k / rate_hz``, k = 0..N with ``N = round(duration * rate_hz)``.
At tick k the controller gets the measurement (the true state unless sensors
are configured), its command is recorded and held for one period. The
recorded series are on the ticks: true state X(t_k), reference X*(t_k), command
U_k, nominal U*(t_k), and which saturation channels clipped U_k.

The throttle path (on when ``sitl.vehicle_truth`` is given or the hover estimator runs;
:func:`thrust_path_on`), the one ``gameflight fly`` flies::

    controller tau -> ThrustMap (vehicle file's hover throttle, or the reported MPC_THR_HOVER for
    ``hover_throttle: auto``; + the estimate) -> throttle clipped to [min_throttle, max_throttle]
    -> true tau = g throttle / h_true(t) -> the plant (built with the true vehicle: throttle 0..1)

with :class:`~gameflight.core.thrust_map.ThrustMap` fed, as in ``fly``, the measurement (p, v) each tick in
the air and the throttle sent with the attitude measured. Without it (no truth section, estimator off)
tau goes to the plant as it is, bit for bit as before the throttle path existed.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Optional

import numpy as np

from gameflight.config.disturbance import DisturbanceConfig
from gameflight.config.sitl import SitlConfig
from gameflight.core.dynamics import Disturbance
from gameflight.core.schedule import Schedule
from gameflight.errors import FlightAborted
from gameflight.sim.batch import ENGINE, engine_refusal, fly_engine, prepare_flight
from gameflight.sim.reference import simulate_reference
from gameflight.sim.result import FlightResult
from gameflight.sim.world import make_controller, resolve_disturbance

__all__ = ["simulate"]

Progress = Callable[[float, float], None]


def simulate(
    mission,
    schedule: Schedule,
    controller=None,
    *,
    duration: float | None = None,
    rng: np.random.Generator | None = None,
    progress: Optional[Progress] = None,
    disturbance: str | DisturbanceConfig | Disturbance | None = None,
    sitl: SitlConfig | None = None,
    hover_estimator: Optional[bool] = None,
) -> FlightResult:
    """Fly ``schedule`` in closed loop against the SITL plant.

    Parameters
    ----------
    mission : a loaded mission (its ``rate_hz``, ``g``, ``vehicle_config``, ``sitl`` are used).
    schedule : the gain schedule the controller flies (and the reference that is scored).
    controller : object with ``command(t, p, v, q) -> Command``; default a
        :class:`~gameflight.core.controller.GameController` on the schedule.
    duration : flight length, s; default ``sitl.duration_s`` or the schedule's horizon.
    rng : Generator for gusts and sensor noise; default ``default_rng(sitl.seed)``.
    progress : called as ``progress(t_sim, duration)`` about every simulated second.
    disturbance : overrides the mission's disturbance (preset name, section or resolved).
    sitl : overrides the mission's ``sitl`` section.
    hover_estimator : fly the hover-throttle estimator (True / False); default ``sitl.hover_estimator``
        (null: on when ``sitl.vehicle_truth`` is given and ``fly.hover_estimator.enabled``).

    Returns
    -------
    FlightResult (``meta["engine"]``: the path that flew it)

    Raises
    ------
    FlightAborted : the controller returned a non-finite command.
    """
    sitl = sitl if sitl is not None else mission.sitl
    rng = rng if rng is not None else np.random.default_rng(sitl.seed)
    if controller is None:
        controller = make_controller("game", schedule, mission)

    def on_reference(why: str, disturbance_given) -> FlightResult:
        result = simulate_reference(
            mission,
            schedule,
            controller,
            duration=duration,
            rng=rng,
            progress=progress,
            disturbance=disturbance_given,
            sitl=sitl,
            hover_estimator=hover_estimator,
        )
        result.meta["engine"] = f"per-flight: {why}"
        return result

    why = engine_refusal(mission, sitl, controller, schedule)
    if why is not None:  # the RotorPy plant or an unknown controller: the gusts are drawn by the reference
        return on_reference(why, disturbance)
    dist = resolve_disturbance(sitl, schedule, rng, disturbance)
    why = engine_refusal(mission, sitl, controller, schedule, dist)
    if why is not None:  # a term outside the kernel's family: the reference flies the disturbance drawn here
        return on_reference(why, dist)
    if hasattr(controller, "reset"):
        controller.reset()
    observer = getattr(controller, "disturbance_observer", None)  # the game's: flown in the kernel, state back
    flight = prepare_flight(mission, schedule, sitl, rng, dist, duration, hover_estimator, observer)
    (result,) = fly_engine(mission, schedule, controller, [flight], progress=progress)
    assert result.meta["engine"] == ENGINE
    if "aborted" in result.meta:
        raise FlightAborted(result.meta["aborted"], action="stop the simulation")
    return result
