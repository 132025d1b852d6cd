"""Closed-loop SITL flights: a controller at its own rate, the plant at 1 kHz, zero-order hold.

:func:`simulate` flies a schedule (the ``gameflight plan`` output) with the
controller object that ``gameflight fly`` uses (:class:`GameController` by
default, or a baseline of :mod:`gameflight.core.baselines`) against the plant of
:mod:`gameflight.sim.plant` with the mission's disturbance and sensors.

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

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from gameflight.config.controller import controller_spec
from gameflight.config.disturbance import DisturbanceConfig, preset
from gameflight.config.sitl import SitlConfig
from gameflight.config.vehicle import Vehicle
from gameflight.core.dynamics import Disturbance
from gameflight.core.quat import yaw_of
from gameflight.core.schedule import Schedule
from gameflight.core.state import Command, P, Q, State, V
from gameflight.core.thrust_map import ThrustMap, true_hover_throttle
from gameflight.errors import FlightAborted, InputError
from gameflight.report.flight_plots import plot_flight
from gameflight.sim.metrics import FlightSummary, score
from gameflight.sim.plant import SATURATION_CHANNELS, Plant
from gameflight.sim.rotorpy_plant import make_plant
from gameflight.sim.sensors import PoseSensor

__all__ = [
    "FlightResult",
    "ThrottleSeries",
    "simulate",
    "resolve_disturbance",
    "physical_vehicle",
    "sitl_thrust_map",
    "thrust_path_on",
]

Progress = Callable[[float, float], None]


@dataclass
class ThrottleSeries:
    """The throttle path of a flight, on the controller's ticks (shape (N,) each; dimensionless but status)."""

    throttle: np.ndarray  #: throttle sent (after clipping), 0..1
    hover_estimate: np.ndarray  #: hover throttle the map used for that tick
    hover_true: np.ndarray  #: nature's hover throttle at the tick
    status: list  #: the estimator's status value at the tick ("off" without an estimator)
    summary: dict  #: :meth:`~gameflight.core.thrust_map.HoverEstimateSummary.as_dict` of the flight


@dataclass
class FlightResult:
    """The time series of one flight, on the controller's ticks (see module docstring).

    Shapes: t (N,), x and x_ref (N, 10) = [p, v, q], u and u_ref (N, 4) =
    [tau, wx, wy, wz], saturated (N, 5) booleans in the order of
    :data:`~gameflight.sim.plant.SATURATION_CHANNELS`. Paper frames, SI.
    """

    t: np.ndarray
    x: np.ndarray
    x_ref: np.ndarray
    u: np.ndarray
    u_ref: np.ndarray
    saturated: np.ndarray
    meta: dict = field(default_factory=dict)
    #: scoring options (window, tolerance) the summary uses by default
    window_s: tuple[float, Optional[float]] = (6.0, None)
    convergence_tol_m: float = 0.05
    wall_time_s: float = math.nan
    #: the throttle path's series, or None when tau went to the plant directly
    throttle: Optional[ThrottleSeries] = None
    #: the plant's actual body rates at each tick (after lag, saturation and rate bias: what a gyro measures),
    #: rad/s, body FLU, shape (N, 3); None for a result built without them
    omega_meas: Optional[np.ndarray] = None

    @property
    def p(self) -> np.ndarray:
        return self.x[:, P]

    @property
    def p_ref(self) -> np.ndarray:
        return self.x_ref[:, P]

    @property
    def yaw(self) -> np.ndarray:
        return yaw_of(self.x[:, Q])

    @property
    def yaw_ref(self) -> np.ndarray:
        return yaw_of(self.x_ref[:, Q])

    @property
    def position_error(self) -> np.ndarray:
        """||p - p*|| at each tick, m, shape (N,)."""
        return np.linalg.norm(self.p - self.p_ref, axis=1)

    def summary(self, window: tuple[float, Optional[float]] | None = None, tol_m: float | None = None) -> FlightSummary:
        """The scores of :func:`gameflight.sim.metrics.score` for this flight."""
        return score(
            self.t,
            self.p,
            self.p_ref,
            self.yaw,
            self.yaw_ref,
            self.u,
            self.u_ref,
            self.saturated,
            window=self.window_s if window is None else window,
            tol_m=self.convergence_tol_m if tol_m is None else tol_m,
        )

    def plot(self, path, *, window: tuple[float, float] | None = None):
        """Draw the flight to a PNG (:func:`gameflight.report.flight_plots.plot_flight`); drawing only."""
        return plot_flight(self, path, window=window if window is not None else self.summary().window_s)

    def saturation_time_by_channel(self) -> dict[str, float]:
        dt = np.diff(self.t)
        return {name: float(np.sum(dt[self.saturated[:-1, i]])) for i, name in enumerate(SATURATION_CHANNELS)}


def resolve_disturbance(
    sitl: SitlConfig,
    schedule: Schedule,
    rng: np.random.Generator,
    override: str | DisturbanceConfig | Disturbance | None = None,
) -> Disturbance:
    """The mission's disturbance, or an override: a preset name, a section, or a realised Disturbance."""
    if isinstance(override, Disturbance):
        return override
    config = preset(override) if isinstance(override, str) else override or sitl.disturbance_config()
    return config.build(u_nom=schedule.u_nom, rng=rng)


def physical_vehicle(vehicle: Vehicle, hover_true: float) -> Vehicle:
    """The vehicle as nature has it: the true hover throttle, motors off to full thrust (throttle 0..1)
    (the vehicle file's min/max throttle bound what a flyer sends, not what the motors can)."""
    thrust = vehicle.thrust.model_copy(
        update={"hover_throttle": float(hover_true), "min_throttle": 0.0, "max_throttle": 1.0}
    )
    return vehicle.model_copy(update={"thrust": thrust})


def _estimator_on(mission, sitl: SitlConfig, override: Optional[bool]) -> bool:
    if override is not None:
        return bool(override)
    if sitl.hover_estimator is not None:
        return bool(sitl.hover_estimator)
    return sitl.vehicle_truth is not None and mission.fly.hover_estimator.enabled


def thrust_path_on(mission, sitl: SitlConfig, hover_estimator: Optional[bool] = None) -> bool:
    """Whether :func:`simulate` flies the throttle path (a truth section, or the estimator on)."""
    return sitl.vehicle_truth is not None or _estimator_on(mission, sitl, hover_estimator)


def sitl_thrust_map(mission, sitl: SitlConfig, hover_estimator: Optional[bool] = None) -> ThrustMap:
    """The map the in-process sitl's "flyer" uses, as ``fly`` would build it: seeded with the vehicle file's
    hover throttle (``auto``: the reported MPC_THR_HOVER, else the true one), from ``fly.hover_estimator``."""
    thrust = mission.vehicle_config.thrust
    truth = sitl.vehicle_truth
    if thrust.hover_throttle == "auto":
        seed = (truth.reported_hover_throttle or truth.hover_throttle) if truth is not None else None
        seed = float(seed) if seed is not None else thrust.hover()
    else:
        seed = thrust.hover()
    on = _estimator_on(mission, sitl, hover_estimator)
    return mission.fly.hover_estimator.build(seed, mission.g, enabled=on)


def make_controller(name: str, schedule: Schedule, mission=None):
    """A controller by name: ``game`` (eq. 23), ``geometric`` or ``cascade`` (baselines); see
    :mod:`gameflight.config.controller`. With a mission, the control period is ``1 / mission.rate_hz``."""
    dt = 1.0 / float(mission.rate_hz) if mission is not None else None
    return controller_spec(name).build(schedule, dt=dt)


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
