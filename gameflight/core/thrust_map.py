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

import bisect
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from gameflight.core.hover_thrust import HoverThrustEstimator, HoverThrustStatus, HoverThrustStep
from gameflight.core.state import G_STANDARD

__all__ = ["ThrustMap", "HoverEstimateSummary", "STATUS_CODES", "true_hover_throttle", "vertical_acceleration"]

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
        self._t: deque[float] = deque(maxlen=self.window)
        self._vz: deque[float] = deque(maxlen=self.window)
        self._sent_t: list[float] = []
        self._sent_T: list[float] = []
        self._last_measure_t: float | None = None
        self._first_measure_t: float | None = None
        self._pinned_since: float | None = None
        self.time_to_valid_s: float | None = None
        self.measurements = 0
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
    def sent(self, t_s: float, throttle: float, q_wxyz: np.ndarray) -> None:
        """Record the throttle sent at ``t_s`` (s, after clipping) with the attitude it was sent at (body->world)."""
        if self.estimator is None:
            return
        w, x, y, _z = (float(c) for c in q_wxyz)
        zb_up = 1.0 - 2.0 * (x * x + y * y)  # R(q)[2, 2]
        if self._sent_t and t_s <= self._sent_t[-1]:
            self._sent_T[-1] = throttle * zb_up
            return
        self._sent_t.append(float(t_s))
        self._sent_T.append(throttle * zb_up)
        if len(self._sent_t) > 8 * self.window:  # keep what the window can reach
            del self._sent_t[: 4 * self.window]
            del self._sent_T[: 4 * self.window]

    def pause(self) -> None:
        """Estimation stops (not tracking, or on the ground): the window empties; the estimate is kept."""
        self._t.clear()
        self._vz.clear()
        self._last_measure_t = None

    def measure(self, t_s: float, p_enu: np.ndarray, v_enu: np.ndarray) -> HoverThrustStep | None:
        """A new pose sample (time s, position m and velocity m/s, world ENU): one estimator update, when possible.

        None without an estimator, on the ground (the window empties), while the window fills, or when no
        throttle was sent before the window began.
        """
        est = self.estimator
        if est is None:
            return None
        if float(p_enu[2]) < self.min_height_m:
            self.pause()
            return None
        if self._t and t_s <= self._t[-1]:
            return None  # not a new sample
        self._t.append(float(t_s))
        self._vz.append(float(v_enu[2]))
        if len(self._t) < self.window:
            return None
        t = np.fromiter(self._t, float, self.window)
        if not self._sent_t or self._sent_t[0] > t[0]:
            return None
        acc_up = vertical_acceleration(t, np.fromiter(self._vz, float, self.window))
        w = _slope_weights(t)
        mid = 0.5 * (t[1:] + t[:-1])
        idx = [max(bisect.bisect_right(self._sent_t, m) - 1, 0) for m in mid]
        thrust_up = float(sum(wj * self._sent_T[i] for wj, i in zip(w, idx)))
        dt = t_s - self._last_measure_t if self._last_measure_t is not None else 1.0 / 200.0
        self._last_measure_t = float(t_s)
        v_xy = math.hypot(float(v_enu[0]), float(v_enu[1]))
        step = est.update(dt, thrust_up, acc_up, v_xy, float(v_enu[2]))
        self.last_step = step
        if step.ran:
            self.measurements += 1
            if self._first_measure_t is None:
                self._first_measure_t = float(t_s)
            if self.time_to_valid_s is None and step.status is HoverThrustStatus.VALID:
                self.time_to_valid_s = float(t_s) - self._first_measure_t
            pinned = step.status in (HoverThrustStatus.PINNED_LOW, HoverThrustStatus.PINNED_HIGH)
            if not pinned:
                self._pinned_since = None
            elif self._pinned_since is None:
                self._pinned_since = float(t_s)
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
