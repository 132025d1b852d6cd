"""The SITL engine: B flights of one mission and one schedule, each in its own world, stepped together.

:func:`simulate_batch` flies B flights, each with its own :class:`~gameflight.config.sitl.SitlConfig`
(seed, vehicle truth, disturbance, sensors, initial state, plant options such as the rate lag), in the
compiled kernel of :mod:`gameflight.sim.kernel`: every controller tick advances all B flights, with the
game's gains interpolated once per tick for the batch (``u_b = U* - K e_b``). Element i of its answer
is what :func:`gameflight.sim.flight.simulate` returns for ``sitl=sitls[i]`` with the game as ``gameflight sitl``
flies it there (its own disturbance observer when :func:`~gameflight.sim.world.disturbance_observer_on`; a
:class:`~gameflight.sim.result.FlightResult`, the same series and meta, ``meta["engine"]`` saying which
path flew it) or, with ``keep_series=False``, only its :meth:`~gameflight.sim.result.FlightResult.summary`
(so 1000 flights fit in well under 1 GiB: the series are scored chunk by chunk and dropped).

One engine: ``gameflight sitl`` (:func:`gameflight.sim.flight.simulate`) is this engine with B = 1, and
``gameflight sweep`` flies each (alpha, beta) pair's seeds as one batch.

What each flight's world is, built in Python before the kernel runs (:mod:`gameflight.sim.world`,
shared with the per-flight reference): the disturbance drawn from ``default_rng(sitl.seed)`` (gusts),
then, from the same Generator in the order the per-flight path draws them, the sensor noise (blocks of
512 samples); the plant's initial state and limits (:class:`~gameflight.sim.plant.Plant`); the thrust
map and hover-thrust estimator (:func:`~gameflight.sim.world.sitl_thrust_map`).

How a disturbance term reaches the kernel: its :meth:`~gameflight.core.dynamics.Term.acceleration_forms`
(coefficients of drag on the air velocity with wind and gust sinusoids, a constant force, an oscillating
force) plus its thrust and rate biases. A flight the kernel cannot fly goes to the per-flight path
(:func:`gameflight.sim.reference.simulate_reference`), alone, and its ``meta["engine"]`` names why:

- a term whose acceleration has no compiled form (``acceleration_forms()`` is None);
- the RotorPy plant (``sitl.plant: rotorpy``: RotorPy's Multirotor is Python, outside the kernel).

:func:`engine_refusal` says beforehand whether (and why) a flight would leave the engine, so a campaign
can refuse such a flight with an InputError instead.

A flight whose controller returns a non-finite command stops there (the others go on). By default
(``aborted="raise"``) :func:`simulate_batch` then raises :class:`~gameflight.errors.FlightAborted`, as one
``simulate`` after the other would; with ``aborted="keep"`` it returns the flight marked: its result keeps
the ticks up to and including that one, ``meta["aborted"]`` holds the message FlightAborted carries, and
its summary is an :class:`AbortedFlightSummary` (the scores of the ticks flown, and ``reason``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Optional

import numpy as np

from gameflight.config.plant import PlantConfig
from gameflight.config.sitl import SitlConfig
from gameflight.core.baselines import CascadeController, GeometricController
from gameflight.core.controller import GameController
from gameflight.core.disturbance_observer import MAX_STEP_S, N_OB, DisturbanceObserver
from gameflight.core.dynamics import N_PP, Disturbance
from gameflight.core.hover_thrust import N_HP, N_HT, HoverThrustStatus, hover_status
from gameflight.core.schedule import Schedule
from gameflight.core.state import State
from gameflight.core.thrust_map import HoverEstimateSummary, ThrustMap
from gameflight.errors import FlightAborted, InputError
from gameflight.sim.metrics import FlightSummary
from gameflight.sim.plant import SATURATION_CHANNELS, Plant
from gameflight.sim.reference import simulate_reference
from gameflight.sim.result import FlightResult, ThrottleSeries
from gameflight.sim.sensors import PoseSensor
from gameflight.sim.world import (
    make_controller,
    physical_vehicle,
    resolve_disturbance,
    sitl_disturbance_observer,
    sitl_thrust_map,
    thrust_path_on,
)

__all__ = [
    "simulate_batch",
    "engine_refusal",
    "fly_engine",
    "prepare_flight",
    "AbortedFlightSummary",
    "ENGINE",
    "CHUNK_FLIGHTS",
]

#: ``meta["engine"]`` of a flight the compiled kernel flew
ENGINE = "compiled"
#: flights per kernel call: bounds the memory of the series (about 0.45 MB per 16 s flight at 200 Hz)
CHUNK_FLIGHTS = 64

Progress = Callable[[float, float], None]

#: the estimator's status codes of the kernel (core.thrust_map.STATUS_CODES) back to their values
_STATUS_NAMES = ("off",) + tuple(
    s.value
    for s in (
        HoverThrustStatus.CONVERGING,
        HoverThrustStatus.VALID,
        HoverThrustStatus.PINNED_LOW,
        HoverThrustStatus.PINNED_HIGH,
        HoverThrustStatus.NEVER_CONVERGED,
    )
)


def _kernel():
    """The compiled engine, :mod:`gameflight.sim.kernel`, imported by the first flight rather than with this module:
    its import is numba's (about 0.3 s of CPU, more on a loaded machine) and its first call loads the compiled code
    from numba's cache (about as much again), which ``gameflight plan --no-check`` and the Python API's planning
    never need (tests/test_startup.py)."""
    from gameflight.sim import kernel

    return kernel


@dataclass(frozen=True)
class AbortedFlightSummary(FlightSummary):
    """The summary of a flight stopped by a non-finite command: the scores of the ticks flown, and why."""

    reason: str = ""


def _controller_kind(controller, schedule: Schedule) -> tuple[Optional[int], Optional[str]]:
    """(kernel controller code, None) or (None, why the kernel cannot fly this controller object)."""
    kernel = _kernel()
    if type(controller) is GameController:
        if controller.schedule is not schedule:
            return None, "the game controller flies another schedule than the one scored"
        if controller.limits is not None:
            return None, "a game controller with its own command limits"
        return kernel.CTRL_GAME, None
    if type(controller) in (GeometricController, CascadeController):
        if controller.schedule is not schedule:
            return None, f"the {controller.name} controller flies another schedule than the one scored"
        return kernel.CTRL_GEOMETRIC if type(controller) is GeometricController else kernel.CTRL_CASCADE, None
    return None, f"the controller {type(controller).__name__} is not one the engine knows"


def engine_refusal(mission, sitl: SitlConfig, controller, schedule: Schedule, disturbance=None) -> Optional[str]:
    """Why the compiled engine cannot fly this flight (None: it can).

    ``controller`` is a name (game, geometric, cascade) or a controller object; ``disturbance`` a realised
    :class:`~gameflight.core.dynamics.Disturbance` (its terms are checked) or None (not checked).
    """
    if not isinstance(sitl.plant, PlantConfig):
        return "sitl.plant: rotorpy (RotorPy's Multirotor is Python, outside the compiled kernel)"
    ctrl = make_controller(controller, schedule, mission) if isinstance(controller, str) else controller
    _, why = _controller_kind(ctrl, schedule)
    if why is not None:
        return why
    if disturbance is not None:
        for term in disturbance.terms:
            if term.acceleration_forms() is None:
                return f"the disturbance term {type(term).__name__} has no compiled form (acceleration_forms)"
    return None


@dataclass
class _Flight:
    """One flight's world, prepared for the kernel (see the module docstring)."""

    sitl: SitlConfig
    n: int
    duration: float
    dist: Disturbance
    plant: Plant
    path_on: bool
    hover0: float
    sag: float
    tmap: Optional[ThrustMap]
    noise: Optional[np.ndarray]
    forms: tuple
    #: the game's disturbance observer of this flight (its parameters; its final state is written back), or None
    observer: Optional[DisturbanceObserver] = None


def prepare_flight(
    mission,
    schedule: Schedule,
    sitl: SitlConfig,
    rng,
    dist: Disturbance,
    duration,
    hover_estimator,
    observer: Optional[DisturbanceObserver] = None,
) -> _Flight:
    rate = float(mission.rate_hz)
    duration = float(duration or sitl.duration_s or schedule.horizon)
    n = int(round(duration * rate))
    if n < 1:
        raise InputError(f"flight of {duration} s is shorter than one controller period")
    init = sitl.initial_state
    start = State(
        p=np.array(init.position, float), v=np.array(init.velocity, float), q=np.array(init.quaternion, float)
    )
    vehicle = mission.vehicle_config
    path_on = thrust_path_on(mission, sitl, hover_estimator)
    hover0 = sag = math.nan
    tmap = None
    plant_vehicle = vehicle
    if path_on:
        truth = sitl.vehicle_truth
        h0 = truth.hover_throttle if truth is not None and truth.hover_throttle is not None else None
        hover0 = float(h0) if h0 is not None else float(vehicle.thrust.hover())
        sag = float(truth.hover_sag_per_s) if truth is not None else 0.0
        tmap = sitl_thrust_map(mission, sitl, hover_estimator)
        plant_vehicle = physical_vehicle(vehicle, hover0)
    # the engine flies this plant's record and state, never its step: its compiled RK4 is not loaded (0.6 s)
    plant = Plant(sitl.plant, start, g=mission.g, vehicle=plant_vehicle, disturbance=dist, rng=rng, warm=False)
    noise = None
    if sitl.sensors.active:
        # the samples the flight takes (j / mocap_rate_hz <= t_N), drawn as PoseSensor draws them
        period = 1.0 / sitl.sensors.mocap_rate_hz
        t_end = n * (1.0 / rate)
        count = 0
        while count * period <= t_end + 1e-12:
            count += 1
        blocks = [rng.standard_normal((512, 9)) for _ in range(-(-count // 512))]
        noise = np.concatenate(blocks) if blocks else np.zeros((1, 9))
    forms = tuple(f for term in dist.terms for f in term.acceleration_forms())
    return _Flight(sitl, n, duration, dist, plant, path_on, hover0, sag, tmap, noise, forms, observer)


def _pack(flights: list[_Flight], mission, ctrl_kind: int):
    """The kernel's parameter and state arrays for a chunk of flights."""
    kernel = _kernel()
    nb = len(flights)
    fp = np.zeros((nb, kernel.N_F))
    ip = np.zeros((nb, kernel.N_I), dtype=np.int64)
    packed = [fl.plant.forms for fl in flights]  # core.dynamics.pack_forms, by each flight's Plant
    nd = max(p.drag.shape[0] for p in packed)
    no = max(p.osc.shape[0] for p in packed)
    kmax = max(p.gust.shape[2] for p in packed)
    drag = np.zeros((nb, nd, 6))
    gust = np.zeros((nb, nd, 3, kmax, 3))
    ngust = np.zeros((nb, nd), dtype=np.int64)
    osc = np.zeros((nb, no, 5))
    rows = max([1] + [len(fl.noise) for fl in flights if fl.noise is not None])
    noise = np.zeros((nb, rows, 9))
    x = np.zeros((nb, 14))
    est = np.zeros((nb, kernel.N_EST))
    est[:, kernel.E_VALID_SINCE] = math.nan
    est[:, kernel.E_LAST_RATIO] = math.inf
    est[:, kernel.E_LAST_MEAS_T] = math.nan
    est[:, kernel.E_FIRST_MEAS_T] = math.nan
    est[:, kernel.E_TTV] = math.nan
    sens = np.zeros((nb, kernel.N_SENS))
    sens[:, kernel.S_T_FED] = math.nan
    ctrl = np.zeros((nb, kernel.N_CTRL))
    ctrl[:, kernel.C_OB_SKIP] = 1.0  # DisturbanceObserver.reset: the first interval only sets v_hat
    win_w, keep_w, sg_w = 3, 2, 3
    for b, fl in enumerate(flights):
        plant, sitl = fl.plant, fl.sitl
        row = fp[b]
        ip[b, kernel.I_N_TICKS] = fl.n
        row[:N_PP] = plant.record
        tau_lim, rate_lim = plant.limits()
        if tau_lim is not None:
            row[kernel.F_TAU_LO], row[kernel.F_TAU_HI], row[kernel.F_HAS_TAU_LIM] = tau_lim[0], tau_lim[1], 1.0
        if rate_lim is not None:
            row[kernel.F_RX], row[kernel.F_RY], row[kernel.F_RZ], row[kernel.F_HAS_RATE_LIM] = (
                rate_lim[0],
                rate_lim[1],
                rate_lim[2],
                1.0,
            )
        pk = packed[b]
        drag[b, : pk.drag.shape[0]] = pk.drag
        gust[b, : pk.gust.shape[0], :, : pk.gust.shape[2]] = pk.gust
        ngust[b, : pk.ngust.shape[0]] = pk.ngust
        osc[b, : pk.osc.shape[0]] = pk.osc
        ip[b, kernel.I_N_DRAG], ip[b, kernel.I_N_OSC] = pk.nd, pk.no
        x[b] = plant.internal_state
        obs = fl.observer
        if obs is not None and ctrl_kind == kernel.CTRL_GAME:
            row[kernel.F_OBS_ON] = 1.0
            row[kernel.F_OBS_W], row[kernel.F_OBS_W3] = obs.bandwidth_rad_s, obs.bandwidth_rad_s**3
            row[kernel.F_OBS_LIM], row[kernel.F_OBS_G] = obs.limit_m_s2, obs.g
            row[kernel.F_OBS_MIN_H], row[kernel.F_OBS_MAX_STEP] = obs.min_height_m, MAX_STEP_S
        thrust = mission.vehicle_config.thrust
        if fl.path_on:
            tmap = fl.tmap
            row[kernel.F_PATH_ON] = 1.0
            row[kernel.F_HOVER0], row[kernel.F_SAG] = fl.hover0, fl.sag
            row[kernel.F_THR_MIN], row[kernel.F_THR_MAX] = thrust.min_throttle, thrust.max_throttle
            row[kernel.F_MAP_SEED], row[kernel.F_MAP_G] = tmap.seed, tmap.g
            row[kernel.F_MIN_HEIGHT] = tmap.min_height_m
            ip[b, kernel.I_MAP_WINDOW] = tmap.window
            win_w = max(win_w, tmap.window)
            est_obj = tmap.estimator
            if est_obj is not None:
                row[kernel.F_EST_ON] = 1.0
                row[kernel.F_HP : kernel.F_HP + N_HP] = est_obj.params  # core.hover_thrust.hover_parameters
                est[b, :N_HT] = est_obj.state
        if sitl.sensors.active:
            s = sitl.sensors
            row[kernel.F_SENS_ON] = 1.0
            row[kernel.F_PERIOD] = 1.0 / s.mocap_rate_hz
            row[kernel.F_LATENCY] = s.latency_s
            row[kernel.F_POSE_NOISE], row[kernel.F_ATT_NOISE], row[kernel.F_VEL_NOISE] = (
                s.pose_noise_m,
                s.attitude_noise_rad,
                (s.velocity_noise_m_s),
            )
            row[kernel.F_VFP] = float(bool(s.velocity_from_pose))
            ip[b, kernel.I_SG_WINDOW], ip[b, kernel.I_SG_POLY] = s.savgol_window, s.savgol_polyorder
            ip[b, kernel.I_KEEP] = PoseSensor.capacity(s)
            keep_w = max(keep_w, ip[b, kernel.I_KEEP])
            sg_w = max(sg_w, s.savgol_window)
            noise[b, : len(fl.noise)] = fl.noise
    n_max = max(fl.n for fl in flights)
    return {
        "fp": fp,
        "ip": ip,
        "drag": drag,
        "gust": gust,
        "ngust": ngust,
        "osc": osc,
        "noise": noise,
        "x": x,
        "pt": np.zeros(nb),
        "ctrl": ctrl,
        "est": est,
        "win": np.zeros((nb, win_w, 2)),
        "sent": np.zeros((nb, 4 * win_w, 2)),
        "sens": sens,
        "smp": np.zeros((nb, keep_w, 11)),
        "sg": np.zeros((nb, sg_w, 4)),
        "xs": np.zeros((nb, n_max + 1, 10)),
        "us": np.zeros((nb, n_max + 1, 4)),
        "sat": np.zeros((nb, n_max + 1, len(SATURATION_CHANNELS)), dtype=np.bool_),
        "thr": np.zeros((nb, n_max + 1, 3)),
        "status": np.zeros((nb, n_max + 1), dtype=np.int8),
        "om": np.zeros((nb, n_max + 1, 3)),
        "abort": np.full(nb, -1, dtype=np.int64),
        "n_max": n_max,
    }


def _gains(controller) -> np.ndarray:
    """The baselines' gains in the kernel's layout (kernel.N_GAINS; zeros for the game)."""
    kernel = _kernel()
    out = np.zeros(kernel.N_GAINS)
    g = getattr(controller, "gains", None)
    if isinstance(controller, GeometricController):
        out[0:3], out[3:6], out[6:9] = g.kp, g.kv, g.kr
    elif isinstance(controller, CascadeController):
        out[0:3], out[3:6], out[6:9], out[9:12], out[12:15] = g.pos_p, g.vel_p, g.vel_i, g.vel_d, g.att_p
        out[15], out[16] = g.max_vel_m_s, g.max_int_m_s2
    return out


def _engage(controller) -> float:
    """The integral separation threshold ||e_p|| (m) of a game controller; inf: integrate always."""
    engage = getattr(controller, "integral_engage", None)
    return float(engage) if engage is not None else math.inf


def _schedule_arrays(schedule: Schedule, controller) -> dict:
    aug = schedule.augmentation
    hold = getattr(controller, "hold", None)
    n_state = schedule.K.shape[2]
    game = isinstance(controller, GameController)
    return {
        "gains": _gains(controller),
        "integral": game and bool(aug.integral),
        "rate_lag": game and bool(aug.rate_lag),
        "integral_limit": float(getattr(controller, "integral_limit", 0.0)),
        "integral_engage": _engage(controller),
        "ctrl_dt": float(getattr(controller, "dt", schedule.dt)),
        "sched_t0": float(schedule.t[0]),
        "sched_dt": float(schedule.dt),
        "k_s": np.ascontiguousarray(schedule.K, dtype=float),
        "x_s": np.ascontiguousarray(schedule.x_nom, dtype=float),
        "u_s": np.ascontiguousarray(schedule.u_nom, dtype=float),
        "w_s": np.ascontiguousarray(schedule.omega_nom if aug.rate_lag else np.zeros((len(schedule), 3)), dtype=float),
        "horizon": float(schedule.horizon),
        "has_hold": hold is not None,
        "hold_k": np.ascontiguousarray(hold.K if hold is not None else np.zeros((4, n_state)), dtype=float),
        "hold_x": np.ascontiguousarray(hold.x_ref if hold is not None else np.zeros(10), dtype=float),
        "hold_u": np.ascontiguousarray(hold.u_ref if hold is not None else np.zeros(4), dtype=float),
    }


def records(arrays: dict, sched: dict, ctrl_kind: int, g: float, rate_dt: float) -> tuple:
    """The kernel's five records (:data:`~gameflight.sim.kernel.Law`, ``Nominal``, ``World``, ``Flights``,
    ``Records``) of a chunk's arrays (:func:`_pack`) and the schedule's (:func:`_schedule_arrays`): the one place
    they are built."""
    kernel = _kernel()
    a, s = arrays, sched
    return (
        kernel.Law(
            ctrl_kind, s["gains"], s["integral"], s["rate_lag"], s["integral_limit"], s["integral_engage"],
            s["ctrl_dt"], rate_dt, g,
        ),
        kernel.Nominal(
            s["sched_t0"], s["sched_dt"], s["horizon"], s["has_hold"], s["k_s"], s["x_s"], s["u_s"], s["w_s"],
            s["hold_k"], s["hold_x"], s["hold_u"],
        ),
        kernel.World(a["fp"], a["ip"], a["drag"], a["gust"], a["ngust"], a["osc"], a["noise"]),
        kernel.Flights(a["x"], a["pt"], a["ctrl"], a["est"], a["win"], a["sent"], a["sens"], a["smp"], a["sg"]),
        kernel.Records(a["xs"], a["us"], a["sat"], a["thr"], a["status"], a["om"], a["abort"]),
    )  # fmt: skip


def _run(recs: tuple, k0: int, k1: int) -> None:
    _kernel().run_ticks(k0, k1, *recs)


def _meta(mission, schedule: Schedule, controller, fl: _Flight, engine: str) -> dict:
    sitl = fl.sitl
    meta = {
        "mission": getattr(mission, "name", None),
        "controller": getattr(controller, "name", type(controller).__name__),
        "alpha": schedule.meta.get("alpha"),
        "beta": schedule.meta.get("beta"),
        "disturbance": fl.dist.describe(),
        "rate_hz": float(mission.rate_hz),
        "physics_rate_hz": sitl.plant.physics_rate_hz,
        "duration_s": fl.duration,
        "horizon_s": float(schedule.horizon),
        "seed": sitl.seed,
        "plant": sitl.plant.model_dump(),
        "g": float(mission.g),
        "sensors": sitl.sensors.model_dump() if sitl.sensors.active else None,
        "game_extensions": schedule.augmentation.blocks,
        "n_state": schedule.augmentation.n_state,
    }
    return meta


def _reference_series(schedule: Schedule, controller, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x_ref, u_ref = schedule.sample(t)
    hold = getattr(controller, "hold", None)
    if hold is not None:  # past the horizon the reference is the controller's hold at the final point
        past = t > schedule.horizon
        x_ref[past], u_ref[past] = hold.x_ref, hold.u_ref
    return x_ref, u_ref


def _result(mission, schedule, controller, fl: _Flight, arrays: dict, b: int, wall: float, refs: dict):
    kernel = _kernel()
    n = fl.n
    aborted_at = int(arrays["abort"][b])
    last = n if aborted_at < 0 else aborted_at
    dt = 1.0 / float(mission.rate_hz)
    if n not in refs:
        t_full = np.arange(n + 1) * dt
        refs[n] = (t_full, *_reference_series(schedule, controller, t_full))
    t_full, x_ref, u_ref = refs[n]
    m = last + 1
    meta = _meta(mission, schedule, controller, fl, ENGINE)
    series = None
    if fl.path_on:
        tmap = fl.tmap
        est_on = tmap.estimator is not None
        est = arrays["est"][b]
        codes = arrays["status"][b, :m]
        statuses = [_STATUS_NAMES[c] for c in codes.tolist()]
        if est_on:
            final = float(est[kernel.E_TH])
            code = kernel_status(arrays, b)
            ttv = float(est[kernel.E_TTV])
            summary = HoverEstimateSummary(
                enabled=True,
                seed=tmap.seed,
                final=final,
                status=_STATUS_NAMES[code],
                time_to_valid_s=None if math.isnan(ttv) else ttv,
                bounds=(tmap.estimator.th_min, tmap.estimator.th_max),
                measurements=int(est[kernel.E_MEAS]),
            )
        else:
            summary = HoverEstimateSummary(False, tmap.seed, tmap.seed, "off", None, None, 0)
        thr = arrays["thr"][b]
        series = ThrottleSeries(thr[:m, 0].copy(), thr[:m, 1].copy(), thr[:m, 2].copy(), statuses, summary.as_dict())
        meta["hover_estimate"] = series.summary
        meta["vehicle_truth"] = fl.sitl.vehicle_truth.model_dump() if fl.sitl.vehicle_truth is not None else None
    meta["engine"] = ENGINE
    if aborted_at >= 0:
        meta["aborted"] = f"the controller returned a non-finite command at t = {t_full[aborted_at]:.3f} s"
    return FlightResult(
        t=t_full[:m].copy(),
        x=arrays["xs"][b, :m].copy(),
        x_ref=x_ref[:m].copy(),
        u=arrays["us"][b, :m].copy(),
        u_ref=u_ref[:m].copy(),
        saturated=arrays["sat"][b, :m].copy(),
        meta=meta,
        window_s=fl.sitl.metrics.window_s,
        convergence_tol_m=fl.sitl.metrics.convergence_tol_m,
        wall_time_s=wall,
        throttle=series,
        omega_meas=arrays["om"][b, :m].copy(),
    )


def kernel_status(arrays: dict, b: int) -> int:
    """The estimator's status code of flight b now (HoverThrustEstimator.status)."""
    kernel = _kernel()
    return int(hover_status(arrays["est"][b], arrays["fp"][b, kernel.F_HP : kernel.F_HP + N_HP]))


def fly_engine(
    mission,
    schedule: Schedule,
    controller,
    flights: list[_Flight],
    *,
    keep_series: bool = True,
    progress: Optional[Progress] = None,
) -> list:
    """Fly prepared flights in the kernel, :data:`CHUNK_FLIGHTS` at a time; results in order.

    ``controller`` is the controller object whose parameters (gains' schedule, hold, integrator) every
    flight uses; with one flight its final state (the integrator, the frozen and separated counts) is written back
    to it. Each flight's disturbance observer (``_Flight.observer``) gets its final state back.
    ``progress(t, duration)`` (one flight only) is called about every simulated second.
    """
    kernel = _kernel()
    ctrl_kind, why = _controller_kind(controller, schedule)
    if why is not None:
        raise ValueError(why)
    sched = _schedule_arrays(schedule, controller)
    from gameflight.sim import kernel_cache  # lazily, as the kernel: it imports it (and numba)

    kernel_cache.ensure_compiled()  # the first call in a process loads it from the cache (about 1 s): not flight time
    g = float(mission.g)
    rate = float(mission.rate_hz)
    rate_dt = 1.0 / rate
    out: list = []
    refs: dict = {}
    for c0 in range(0, len(flights), CHUNK_FLIGHTS):
        chunk = flights[c0 : c0 + CHUNK_FLIGHTS]
        arrays = _pack(chunk, mission, ctrl_kind)
        n_max = arrays["n_max"]
        recs = records(arrays, sched, ctrl_kind, g, rate_dt)
        wall0 = time.perf_counter()
        if progress is None:
            _run(recs, 0, n_max + 1)
        else:
            every = max(1, int(round(rate)))
            duration = chunk[0].duration
            k = 0
            while k <= n_max:
                k1 = min(n_max + 1, k + 1 if k == 0 else k + every)
                _run(recs, k, k1)
                last = k1 - 1
                if last % every == 0 and arrays["abort"][0] < 0:
                    progress(last * rate_dt, duration)
                k = k1
            progress(duration, duration)
        wall = (time.perf_counter() - wall0) / len(chunk)
        for b, fl in enumerate(chunk):
            if fl.observer is not None and ctrl_kind == kernel.CTRL_GAME:
                _write_back_observer(fl.observer, arrays["ctrl"][b])
            r = _result(mission, schedule, controller, fl, arrays, b, wall, refs)
            out.append(r if keep_series else summarize(r))
        if len(flights) == 1 and ctrl_kind == kernel.CTRL_GAME:
            st = arrays["ctrl"][0]
            controller.xi = st[kernel.C_XI : kernel.C_XI + 3].copy()
            controller.integrator_frozen_count = int(st[kernel.C_FROZEN])
            controller.integrator_separated_count = int(st[kernel.C_SEPARATED])
    return out


def _write_back_observer(obs: DisturbanceObserver, c: np.ndarray) -> None:
    """The kernel's observer state of one flight (its ctrl row) into its DisturbanceObserver, as if it had flown."""
    kernel = _kernel()
    obs.state[:] = c[kernel.C_OB : kernel.C_OB + N_OB]


def summarize(result: FlightResult) -> FlightSummary:
    """``result.summary()``, or for an aborted flight an :class:`AbortedFlightSummary` of the ticks flown."""
    reason = result.meta.get("aborted")
    if reason is None:
        return result.summary()
    if len(result.t) >= 2:
        s = result.summary()
        fields = {k: getattr(s, k) for k in s.__dataclass_fields__}
    else:
        nan = math.nan
        fields = dict(
            duration_s=0.0,
            ise_m2s=nan,
            effort=nan,
            rms_error_m=None,
            max_error_m=None,
            max_yaw_error_deg=None,
            convergence_time_s=None,
            saturation_time_s=0.0,
            final_error_m=nan,
            window_s=result.window_s if result.window_s[1] is not None else (result.window_s[0], nan),
            convergence_tol_m=result.convergence_tol_m,
        )
    return AbortedFlightSummary(**fields, reason=reason)


def simulate_batch(
    mission,
    schedule: Schedule,
    sitls: Sequence[SitlConfig],
    controller: str = "game",
    *,
    hover_estimator: bool | None = None,
    disturbance_observer: bool | None = None,
    keep_series: bool = True,
    aborted: str = "raise",
) -> list[FlightResult | FlightSummary]:
    """Fly ``len(sitls)`` flights of one mission and schedule, flight i in the world ``sitls[i]``.

    Parameters
    ----------
    mission : a loaded mission (its ``rate_hz``, ``g``, ``vehicle_config``, ``fly`` are used).
    schedule : the gain schedule flown (and the reference scored).
    sitls : one :class:`~gameflight.config.sitl.SitlConfig` per flight (seed, truth, disturbance, sensors,
        initial state, plant, duration, metrics).
    controller : ``game``, ``geometric`` or ``cascade``.
    hover_estimator : as for :func:`~gameflight.sim.flight.simulate` (None: each sitl's own choice).
    disturbance_observer : the game flies its disturbance observer (True / False; None: each sitl's own choice,
        :func:`~gameflight.sim.world.disturbance_observer_on`, as ``gameflight sitl`` flies it); each flight has
        its own (parameters ``fly.disturbance_observer``). The baselines have none.
    keep_series : False returns only each flight's summary (:class:`~gameflight.sim.metrics.FlightSummary`).
    aborted : what a flight stopped by a non-finite command does to the answer: ``raise`` (the default, as one
        ``simulate`` after the other): :class:`~gameflight.errors.FlightAborted` for the first such flight, once
        all are flown; ``keep``: it is returned, marked (``meta["aborted"]``, or an :class:`AbortedFlightSummary`).

    Returns
    -------
    list, in the order of ``sitls``: FlightResult (keep_series) or FlightSummary.
    """
    if aborted not in ("raise", "keep"):
        raise InputError(f"simulate_batch: aborted must be 'raise' or 'keep', got {aborted!r}")
    if not isinstance(controller, str):
        raise InputError(f"simulate_batch: controller must be a name (game, geometric, cascade), got {controller!r}")
    ctrl = make_controller(controller, schedule, mission)
    results: list = [None] * len(sitls)
    # prepared and flown a chunk at a time, so that the drawn worlds (sensor noise) are held for one chunk only
    for c0 in range(0, len(sitls), CHUNK_FLIGHTS):
        engine_flights: list[tuple[int, _Flight]] = []
        for i in range(c0, min(c0 + CHUNK_FLIGHTS, len(sitls))):
            sitl = sitls[i]
            rng = np.random.default_rng(sitl.seed)
            dist = resolve_disturbance(sitl, schedule, rng)
            obs = sitl_disturbance_observer(mission, sitl, disturbance_observer) if controller == "game" else None
            why = engine_refusal(mission, sitl, ctrl, schedule, dist)
            if why is None:
                fl = prepare_flight(mission, schedule, sitl, rng, dist, None, hover_estimator, obs)
                engine_flights.append((i, fl))
            else:
                results[i] = _fly_reference(
                    mission, schedule, controller, sitl, rng, dist, hover_estimator, obs, why, keep_series
                )
        if engine_flights:
            done = fly_engine(mission, schedule, ctrl, [fl for _, fl in engine_flights], keep_series=keep_series)
            for (i, _), r in zip(engine_flights, done):
                results[i] = r
    if aborted == "raise":
        for r in results:
            reason = r.reason if isinstance(r, AbortedFlightSummary) else getattr(r, "meta", {}).get("aborted")
            if reason is not None:
                raise FlightAborted(reason, action="stop the simulation")
    return results


def _fly_reference(mission, schedule, controller, sitl, rng, dist, hover_estimator, observer, why, keep_series):
    """One flight on the per-flight path (the engine refused it: ``why``)."""
    try:
        r = simulate_reference(
            mission,
            schedule,
            make_controller(controller, schedule, mission, disturbance_observer=observer),
            rng=rng,
            disturbance=dist,
            sitl=sitl,
            hover_estimator=hover_estimator,
        )
    except FlightAborted as exc:
        empty = FlightResult(
            t=np.zeros(0),
            x=np.zeros((0, 10)),
            x_ref=np.zeros((0, 10)),
            u=np.zeros((0, 4)),
            u_ref=np.zeros((0, 4)),
            saturated=np.zeros((0, len(SATURATION_CHANNELS)), dtype=bool),
            meta={"engine": f"per-flight: {why}", "aborted": exc.reason, "seed": sitl.seed},
            window_s=sitl.metrics.window_s,
            convergence_tol_m=sitl.metrics.convergence_tol_m,
        )
        return empty if keep_series else summarize(empty)
    r.meta["engine"] = f"per-flight: {why}"
    return r if keep_series else summarize(r)
