"""The thrust map of ``fly`` and ``sitl``: specific thrust tau (m/s^2) <-> normalised throttle, with an in-flight
hover-throttle estimate.

PX4's linear model (robust-flight.md 1.1, 1.6)::

    throttle = h tau / g,        tau = g throttle / h                      (h: the hover throttle, 0..1)

``h`` is the seed (the vehicle file's ``hover_throttle``, or MPC_THR_HOVER) or, with an estimator, the current
estimate of :class:`~gameflight.core.hover_thrust.HoverThrustEstimator`. The same :class:`ThrustMap` object is
used by the flyer (``gameflight fly``: :class:`~gameflight.flight.failsafe.SetpointShaper`) and by the in-process
``sitl`` (:func:`gameflight.sim.flight.simulate`), fed the same way, so the two estimate alike.

The measurement the estimator needs (:meth:`ThrustMap.measure`), from the pose stream only:

- ``z``: the world-up kinematic acceleration, the slope of the least-squares **line** through the last
  ``window`` vertical velocities ``v_z(t_i)`` (a Savitzky-Golay first derivative of degree 1, causal: the
  end of the window). For a uniform window of n samples at period dt its lag is ``(n - 1) dt / 2`` (20 ms for
  n = 9 at 200 Hz); exactly, it is the weighted mean ``z = sum_j w_j a_j`` of the accelerations ``a_j`` over the
  n - 1 intervals ``[t_{j-1}, t_j]``, with ``w_j = (t_j - t_{j-1}) sum_{i >= j} c_i`` and
  ``c_i = (t_i - tbar) / sum_k (t_k - tbar)^2`` (the weights sum to 1, largest at the centre).
- ``T``: the upward world component of the throttle sent, ``throttle * R(q)[2, 2]`` (z of the body z axis in
  the world, from the pose's attitude at the time it was sent), recorded by :meth:`ThrustMap.sent`, and
  averaged with the **same** weights ``w_j`` (the throttle in force at each interval's midpoint). With a held
  throttle per interval and the linear model, ``z = g T / h - g`` holds exactly for these two numbers: the
  measurement and the input are time-aligned by construction.

Estimation runs only while the caller says so (tracking, after the offboard switch) and the vehicle is in the
air (``p_up >= min_height_m``, ground at z = 0); a sample on the ground empties the window, so a measurement never
spans ground contact. R is scaled by PX4's speed scale (the estimator's ``speed_scale``), and the estimate is
bounded to the seed +- ``thr_range`` (HTE_THR_RANGE).

:class:`ThrustMap` also turns the estimator's status into a failsafe decision (:meth:`ThrustMap.failsafe`):
an estimate pinned at a bound for ``pinned_s`` (a transient touch of the bound is not a failure) or never valid
within ``converge_timeout_s``.

Nature's side (what the simulators use as the truth): :func:`true_hover_throttle` (a hover throttle that
rises at a constant rate, battery sag).

Pure arithmetic; no clock, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gameflight.core.hover_thrust import (
    HoverThrustEstimator,
    HoverThrustStatus,
    HoverThrustStep,
    hover_status,
    hover_update,
)
from gameflight.core.state import G_STANDARD

__all__ = [
    "ThrustMap",
    "HoverEstimateSummary",
    "STATUS_CODES",
    "true_hover_throttle",
    "vertical_acceleration",
    "map_sent",
    "map_measure",
    "map_state_reset",
    "N_MS",
]

#: the number a CSV log writes for the estimator's status (logs are numeric: docs/flight-log.md); 0: no estimator
STATUS_CODES: dict[str, int] = {
    "off": 0,
    HoverThrustStatus.CONVERGING.value: 1,
    HoverThrustStatus.VALID.value: 2,
    HoverThrustStatus.PINNED_LOW.value: 3,
    HoverThrustStatus.PINNED_HIGH.value: 4,
    HoverThrustStatus.NEVER_CONVERGED.value: 5,
}


def true_hover_throttle(hover0: float, sag_per_s: float, t_since_start_s: float) -> float:
    """Nature's hover throttle: ``h(t) = min(h0 + sag * max(t, 0), 1)`` (dimensionless; sag in 1/s, t in s)."""
    return min(hover0 + sag_per_s * max(t_since_start_s, 0.0), 1.0)


def _slope_weights(t_s: np.ndarray) -> np.ndarray:
    """Weights ``w_j`` (shape (n-1,)) of the intervals: the LS-line slope of v over t equals ``sum_j w_j a_j``."""
    tt = t_s - t_s.mean()
    c = tt / float(tt @ tt)
    tail = np.cumsum(c[::-1])[::-1]  # sum_{i >= j} c_i
    return tail[1:] * np.diff(t_s)


def vertical_acceleration(t_s: np.ndarray, v_up: np.ndarray) -> float:
    """Slope (m/s^2) of the least-squares line through ``(t_i, v_up_i)`` (shape (n,), s and m/s), n >= 2."""
    tt = t_s - t_s.mean()
    return float(tt @ (v_up - v_up.mean()) / (tt @ tt))


#: the map's measurement state (one float array, after the filter's state in the engine's rows): the last and
#: the first measurement's time (s; nan: none), the time to valid (s; nan: not yet), the estimator updates that
#: ran, the samples in the acceleration window, the throttles recorded (the newest ``sent.shape[0]`` are held)
MS_LAST_T = 0
MS_FIRST_T = 1
MS_TTV = 2
MS_MEAS = 3
MS_WIN_N = 4
MS_SENT_N = 5
N_MS = 6


def map_state_reset(ms):
    """A map that has measured nothing into ms (N_MS,)."""
    ms[:] = 0.0
    ms[MS_LAST_T] = ms[MS_FIRST_T] = ms[MS_TTV] = math.nan


def map_sent(ms, sent, t_s, throttle, qx, qy):
    """:meth:`ThrustMap.sent`'s law: the throttle's upward component ``throttle R(q)[2, 2]`` at t_s (s) into the
    ring sent (S, 2) [t, T] (a repeated or older stamp replaces the newest)."""
    zb_up = 1.0 - 2.0 * (qx * qx + qy * qy)  # R(q)[2, 2]
    n = int(ms[MS_SENT_N])
    cap = sent.shape[0]
    if n > 0 and t_s <= sent[min(n, cap) - 1, 0]:
        sent[min(n, cap) - 1, 1] = throttle * zb_up
        return
    if n >= cap:
        for i in range(cap - 1):
            sent[i, 0] = sent[i + 1, 0]
            sent[i, 1] = sent[i + 1, 1]
        sent[cap - 1, 0] = t_s
        sent[cap - 1, 1] = throttle * zb_up
    else:
        sent[n, 0] = t_s
        sent[n, 1] = throttle * zb_up
    ms[MS_SENT_N] = n + 1


def map_measure(ms, win, sent, wbuf, est, hp, hout, t_s, p_up, vx, vy, vz, min_height):
    """:meth:`ThrustMap.measure`'s law: a pose sample (t_s s; height p_up m and velocity m/s, world z up) into
    the window win (W, 2) [t, v_z]; once it is full, the LS slope of v_z (acc_up) and the throttle sent averaged
    with the same interval weights (thrust_up, wbuf (W,) scratch) are one step of the filter (est (N_HT,), hp,
    hout: :func:`~gameflight.core.hover_thrust.hover_update`). Returns -1 (no step: on the ground, not a new
    sample, the window filling, no throttle sent before it began), 0 (the filter skipped the step) or 1."""
    if p_up < min_height:  # on the ground: the window empties, the estimate is kept
        ms[MS_WIN_N] = 0.0
        ms[MS_LAST_T] = math.nan
        return -1
    w = win.shape[0]
    n = int(ms[MS_WIN_N])
    if n > 0 and t_s <= win[n - 1, 0]:
        return -1  # not a new sample
    if n >= w:
        for i in range(w - 1):
            win[i, 0] = win[i + 1, 0]
            win[i, 1] = win[i + 1, 1]
        win[w - 1, 0] = t_s
        win[w - 1, 1] = vz
    else:
        win[n, 0] = t_s
        win[n, 1] = vz
        n += 1
        ms[MS_WIN_N] = n
    if n < w:
        return -1
    ns = min(int(ms[MS_SENT_N]), sent.shape[0])
    if ns == 0 or sent[0, 0] > win[0, 0]:
        return -1
    # the slope of the LS line through (t_i, v_i), and the throttle averaged with the same interval weights
    tm = 0.0
    vm = 0.0
    for i in range(w):
        tm += win[i, 0]
        vm += win[i, 1]
    tm /= w
    vm /= w
    dd = 0.0
    dv = 0.0
    for i in range(w):
        di = win[i, 0] - tm
        dd += di * di
        dv += di * (win[i, 1] - vm)
    acc_up = dv / dd
    tail = 0.0
    for j in range(w - 1, 0, -1):  # w_j = (t_j - t_{j-1}) sum_{i >= j} c_i, c_i = (t_i - tbar) / sum (t_k - tbar)^2
        tail += (win[j, 0] - tm) / dd
        wbuf[j] = tail * (win[j, 0] - win[j - 1, 0])
    thrust_up = 0.0
    for j in range(1, w):
        mid = 0.5 * (win[j, 0] + win[j - 1, 0])
        idx = 0
        for i in range(ns - 1, -1, -1):
            if sent[i, 0] <= mid:
                idx = i
                break
        thrust_up += wbuf[j] * sent[idx, 1]
    last = ms[MS_LAST_T]
    dt = t_s - last if not math.isnan(last) else 1.0 / 200.0
    ms[MS_LAST_T] = t_s
    v_xy = math.hypot(vx, vy)
    if not hover_update(est, hp, dt, thrust_up, acc_up, v_xy, vz, hout):
        return 0
    ms[MS_MEAS] += 1.0
    if math.isnan(ms[MS_FIRST_T]):
        ms[MS_FIRST_T] = t_s
    if math.isnan(ms[MS_TTV]) and hover_status(est, hp) == 2:
        ms[MS_TTV] = t_s - ms[MS_FIRST_T]
    return 1


@dataclass(frozen=True)
class HoverEstimateSummary:
    """What a flight's hover estimate came to (for summaries and logs)."""

    enabled: bool
    seed: float  #: the hover throttle the flight started with (vehicle file or MPC_THR_HOVER)
    final: float  #: the hover throttle in use at the end
    status: str  #: the estimator's last status (HoverThrustStatus value), "off" without an estimator
    time_to_valid_s: float | None  #: from the first measurement to VALID (None: never)
    bounds: tuple[float, float] | None  #: the estimate's band (seed +- range, PX4's clamps)
    measurements: int  #: estimator updates that ran

    def as_dict(self) -> dict:
        return {
            "enabled": self.enabled,
            "seed": self.seed,
            "final": self.final,
            "status": self.status,
            "time_to_valid_s": self.time_to_valid_s,
            "bounds": list(self.bounds) if self.bounds is not None else None,
            "measurements": self.measurements,
        }


class ThrustMap:
    """The linear thrust map with a hover throttle that an estimator may update (see the module docstring).

    Parameters
    ----------
    hover_throttle : the seed h0, normalised (0, 1)
    g : gravity, m/s^2
    estimator : a :class:`HoverThrustEstimator` seeded with ``hover_throttle``, or None (the map stays at h0)
    window : number of recent velocity samples in the acceleration fit (>= 3)
    min_height_m : the vehicle counts as in the air at ``p_up >= min_height_m`` (world z up, ground at 0), m
    pinned_s : an estimate pinned at a bound this long (s) is a failsafe
    """

    def __init__(
        self,
        hover_throttle: float,
        *,
        g: float = G_STANDARD,
        estimator: HoverThrustEstimator | None = None,
        window: int = 9,
        min_height_m: float = 0.3,
        pinned_s: float = 1.0,
    ):
        if not (math.isfinite(hover_throttle) and 0.0 < hover_throttle < 1.0):
            raise ValueError(f"the hover throttle must be in (0, 1), got {hover_throttle!r}")
        if window < 3:
            raise ValueError(f"the acceleration window needs >= 3 samples, got {window}")
        self.seed = float(hover_throttle)
        self.g = float(g)
        self.estimator = estimator
        self.window = int(window)
        self.min_height_m = float(min_height_m)
        self.pinned_s = float(pinned_s)
        #: the measurement state (:data:`N_MS`, the ``MS_*`` layout), the window [t, v_z] and the ring of the
        #: throttles sent [t, T] (the newest 4 windows' worth): what :func:`map_sent` and :func:`map_measure` step
        self.measure_state = np.zeros(N_MS)
        map_state_reset(self.measure_state)
        self._win = np.zeros((self.window, 2))
        self._sent = np.zeros((4 * self.window, 2))
        self._wbuf = np.zeros(self.window)
        self._hout = np.zeros(6)
        self._pinned_since: float | None = None
        self.last_step: HoverThrustStep | None = None

    # ------------------------------------------------------------------ the map
    @property
    def hover_throttle(self) -> float:
        """h in use now: the estimate, or the seed without an estimator."""
        return self.estimator.hover_thrust if self.estimator is not None else self.seed

    def throttle_for(self, tau_m_s2: float) -> float:
        """``h tau / g``: the normalised throttle (not clipped) for a specific thrust tau (m/s^2)."""
        return self.hover_throttle * tau_m_s2 / self.g

    def tau_for(self, throttle: float) -> float:
        """``g throttle / h``: the specific thrust (m/s^2) a normalised throttle gives under this map."""
        return throttle * self.g / self.hover_throttle

    @property
    def status(self) -> HoverThrustStatus | None:
        return self.estimator.status if self.estimator is not None else None

    @property
    def status_code(self) -> int:
        """:data:`STATUS_CODES` of the status now (0 without an estimator)."""
        status = self.status
        return STATUS_CODES[status.value if status is not None else "off"]

    # ------------------------------------------------------------------ the measurement
    @property
    def measurements(self) -> int:
        """Estimator updates that ran."""
        return int(self.measure_state[MS_MEAS])

    @property
    def time_to_valid_s(self) -> float | None:
        """From the first measurement to VALID, s (None: not yet)."""
        v = float(self.measure_state[MS_TTV])
        return None if math.isnan(v) else v

    def sent(self, t_s: float, throttle: float, q_wxyz: np.ndarray) -> None:
        """Record the throttle sent at ``t_s`` (s, after clipping) with the attitude it was sent at (body->world)."""
        if self.estimator is None:
            return
        _w, x, y, _z = (float(c) for c in q_wxyz)
        map_sent(self.measure_state, self._sent, float(t_s), float(throttle), x, y)

    def pause(self) -> None:
        """Estimation stops (not tracking, or on the ground): the window empties; the estimate is kept."""
        self.measure_state[MS_WIN_N] = 0.0
        self.measure_state[MS_LAST_T] = math.nan

    def measure(self, t_s: float, p_enu: np.ndarray, v_enu: np.ndarray) -> HoverThrustStep | None:
        """A new pose sample (time s, position m and velocity m/s, world ENU): one estimator update, when possible
        (:func:`map_measure`).

        None without an estimator, on the ground (the window empties), while the window fills, or when no
        throttle was sent before the window began.
        """
        est = self.estimator
        if est is None:
            return None
        vx, vy, vz = (float(c) for c in v_enu)
        code = map_measure(
            self.measure_state, self._win, self._sent, self._wbuf, est.state, est.params, self._hout,
            float(t_s), float(p_enu[2]), vx, vy, vz, self.min_height_m,
        )  # fmt: skip
        if code < 0:
            return None
        status = est.status
        if code == 0:
            step = HoverThrustStep(
                False, False, math.nan, math.nan, math.nan, math.nan, math.nan, est.hover_thrust, est.var, status
            )
        else:
            fused, innov, innov_var, ratio, gain, hh = (float(c) for c in self._hout)
            step = HoverThrustStep(
                True, fused != 0.0, innov, innov_var, ratio, gain, hh, est.hover_thrust, est.var, status
            )
            pinned = status in (HoverThrustStatus.PINNED_LOW, HoverThrustStatus.PINNED_HIGH)
            if not pinned:
                self._pinned_since = None
            elif self._pinned_since is None:
                self._pinned_since = float(t_s)
        self.last_step = step
        return step

    def failsafe(self, t_s: float) -> HoverThrustStatus | None:
        """The status that must end a flight at ``t_s``, or None: pinned at a bound for ``pinned_s``, or
        NEVER_CONVERGED (the estimator's ``converge_timeout_s`` of running time without once being valid)."""
        status = self.status
        if status is None or not status.failsafe:
            return None
        if status is HoverThrustStatus.NEVER_CONVERGED:
            return status
        if self._pinned_since is not None and t_s - self._pinned_since >= self.pinned_s - 1e-9:
            return status
        return None

    def summary(self) -> HoverEstimateSummary:
        est = self.estimator
        return HoverEstimateSummary(
            enabled=est is not None,
            seed=self.seed,
            final=float(self.hover_throttle),
            status=est.status.value if est is not None else "off",
            time_to_valid_s=self.time_to_valid_s,
            bounds=(est.th_min, est.th_max) if est is not None else None,
            measurements=self.measurements,
        )
