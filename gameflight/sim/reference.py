"""The per-flight SITL path: one flight, one Python loop over the controller's ticks (the reference).

This is the loop :func:`gameflight.sim.flight.simulate` ran before the compiled engine
(:mod:`gameflight.sim.batch`): the controller object's ``command`` at each tick, the
:class:`~gameflight.sim.plant.Plant` (or RotorPy's) stepped between ticks, the
:class:`~gameflight.sim.sensors.PoseSensor` and the :class:`~gameflight.core.thrust_map.ThrustMap` objects.
It stays for three uses, and only these:

- the independent reference the engine is compared with (tests/test_batch.py: 1e-9 on every shipped mission);
- the RotorPy plant (``sitl.plant: rotorpy``), which the engine cannot run (RotorPy's Multirotor is Python);
- what the engine does not know: a controller object other than the shipped ones (a test's own), or a
  disturbance term without a compiled form (:meth:`gameflight.core.dynamics.Term.acceleration_forms`);
  :func:`gameflight.sim.flight.simulate` names the reason in ``meta["engine"]``.

Timing and the throttle path: :mod:`gameflight.sim.flight`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Optional

import numpy as np

from gameflight.config.disturbance import DisturbanceConfig
from gameflight.config.sitl import SitlConfig
from gameflight.core.dynamics import Disturbance
from gameflight.core.schedule import Schedule
from gameflight.core.state import Command, P, Q, State, V
from gameflight.core.thrust_map import true_hover_throttle
from gameflight.errors import FlightAborted, InputError
from gameflight.sim.plant import SATURATION_CHANNELS, Plant
from gameflight.sim.result import FlightResult, ThrottleSeries
from gameflight.sim.rotorpy_plant import make_plant
from gameflight.sim.sensors import PoseSensor
from gameflight.sim.world import make_controller, physical_vehicle, resolve_disturbance, sitl_thrust_map, thrust_path_on

__all__ = ["simulate_reference", "plant_step_to"]

Progress = Callable[[float, float], None]


def simulate_reference(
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
    FlightResult
    """
    sitl = sitl if sitl is not None else mission.sitl
    rng = rng if rng is not None else np.random.default_rng(sitl.seed)
    if controller is None:
        controller = make_controller("game", schedule, mission)
    rate = float(mission.rate_hz)
    duration = float(duration or sitl.duration_s or schedule.horizon)
    n = int(round(duration * rate))
    if n < 1:
        raise InputError(f"flight of {duration} s is shorter than one controller period")
    dt = 1.0 / rate
    dist = resolve_disturbance(sitl, schedule, rng, disturbance)
    init = sitl.initial_state
    start = State(
        p=np.array(init.position, float), v=np.array(init.velocity, float), q=np.array(init.quaternion, float)
    )
    vehicle = mission.vehicle_config
    path_on = thrust_path_on(mission, sitl, hover_estimator)
    if path_on:
        truth = sitl.vehicle_truth
        hover0 = truth.hover_throttle if truth is not None and truth.hover_throttle is not None else None
        hover0 = float(hover0) if hover0 is not None else float(vehicle.thrust.hover())
        sag = float(truth.hover_sag_per_s) if truth is not None else 0.0
        tmap = sitl_thrust_map(mission, sitl, hover_estimator)
        thr_min, thr_max = vehicle.thrust.min_throttle, vehicle.thrust.max_throttle
        plant_vehicle = physical_vehicle(vehicle, hover0)
        throttles = np.empty(n + 1)
        hover_used = np.empty(n + 1)
        hover_nature = np.empty(n + 1)
        statuses: list = []
    else:
        plant_vehicle = vehicle
    plant = make_plant(sitl.plant, start, g=mission.g, vehicle=plant_vehicle, disturbance=dist, rng=rng)
    if hasattr(controller, "reset"):
        controller.reset()

    t = np.arange(n + 1) * dt
    xs = np.empty((n + 1, 10))
    us = np.empty((n + 1, 4))
    omegas = np.empty((n + 1, 3))
    sat = np.zeros((n + 1, len(SATURATION_CHANNELS)), dtype=bool)
    every = max(1, int(round(rate)))
    wall0 = time.perf_counter()

    sensor = None
    if sitl.sensors.active:
        sensor = PoseSensor(sitl.sensors, rng)
        mocap_period = 1.0 / sitl.sensors.mocap_rate_hz
        j = 0  # next mocap sample index

    command_fn = controller.command
    # the augmented game: the measured body rates (the plant's actual rates, as a gyro gives them: with the
    # sensor model too, the autopilot's rates are not the mocap's) and the plant's clipping (anti-windup)
    needs_rates = bool(getattr(controller, "needs_body_rates", False))
    note_clipped = getattr(controller, "note_clipped", None)
    last_cmd = None  # nothing is held before the first controller tick
    for k in range(n + 1):
        tk = t[k]
        if sensor is None:
            x = plant.x
            p, v, q = x[P], x[V], x[Q]
        else:
            while j * mocap_period <= tk + 1e-12:
                plant_step_to(plant, j * mocap_period, last_cmd)
                sensor.sample(j * mocap_period, plant.state)
                j += 1
            plant_step_to(plant, tk, last_cmd)
            p, v, q = sensor.measure(tk)
            x = plant.x
        xs[k] = x
        omega_k = plant.omega_body
        omegas[k] = omega_k
        if path_on:
            tmap.measure(tk, p, v)
        cmd = command_fn(tk, p, v, q, omega=omega_k) if needs_rates else command_fn(tk, p, v, q)
        us[k, 0] = cmd.tau
        us[k, 1:4] = cmd.omega
        if not math.isfinite(us[k, 0] + us[k, 1] + us[k, 2] + us[k, 3]):
            raise FlightAborted(
                f"the controller returned a non-finite command at t = {tk:.3f} s", action="stop the simulation"
            )
        if path_on:  # what fly sends, and what the motors make of it
            raw = tmap.throttle_for(cmd.tau)
            thr = min(max(raw, thr_min), thr_max)
            tmap.sent(tk, thr, q)
            h_true = true_hover_throttle(hover0, sag, tk)
            throttles[k], hover_used[k], hover_nature[k] = thr, tmap.hover_throttle, h_true
            statuses.append(tmap.status.value if tmap.status is not None else "off")
            cmd = Command(tau=thr * mission.g / h_true, omega=cmd.omega)
            flags = plant.clip(cmd)[4]
            sat[k] = (raw < thr_min, raw > thr_max) + flags[2:]
        else:
            sat[k] = plant.clip(cmd)[4]
        if note_clipped is not None:
            note_clipped(bool(sat[k].any()))
        if k < n:
            if sensor is None:
                plant.step(cmd, dt)
            last_cmd = cmd
        if progress is not None and k % every == 0:
            progress(tk, duration)
    if progress is not None:
        progress(duration, duration)
    wall = time.perf_counter() - wall0

    x_ref, u_ref = schedule.sample(t)
    hold = getattr(controller, "hold", None)
    if hold is not None:  # past the horizon the reference is the controller's hold at the final point
        past = t > schedule.horizon
        x_ref[past], u_ref[past] = hold.x_ref, hold.u_ref
    meta = {
        "mission": getattr(mission, "name", None),
        "controller": getattr(controller, "name", type(controller).__name__),
        "alpha": schedule.meta.get("alpha"),
        "beta": schedule.meta.get("beta"),
        "disturbance": dist.describe(),
        "rate_hz": rate,
        "physics_rate_hz": sitl.plant.physics_rate_hz,
        "duration_s": duration,
        "horizon_s": float(schedule.horizon),
        "seed": sitl.seed,
        "plant": sitl.plant.model_dump(),
        "g": float(mission.g),
        "sensors": sitl.sensors.model_dump() if sensor is not None else None,
        "game_extensions": schedule.augmentation.blocks,
        "n_state": schedule.augmentation.n_state,
    }
    series = None
    if path_on:
        series = ThrottleSeries(throttles, hover_used, hover_nature, statuses, tmap.summary().as_dict())
        meta["hover_estimate"] = series.summary
        meta["vehicle_truth"] = sitl.vehicle_truth.model_dump() if sitl.vehicle_truth is not None else None
    return FlightResult(
        t=t,
        x=xs,
        x_ref=x_ref,
        u=us,
        u_ref=u_ref,
        saturated=sat,
        meta=meta,
        window_s=sitl.metrics.window_s,
        convergence_tol_m=sitl.metrics.convergence_tol_m,
        wall_time_s=wall,
        throttle=series,
        omega_meas=omegas,
    )


def plant_step_to(plant: Plant, t_target: float, command) -> None:
    """Advance the plant to t_target holding command (nothing before the first command)."""
    h = t_target - plant.t
    if command is None or h <= 1e-12:
        return
    plant.step(command, h)
