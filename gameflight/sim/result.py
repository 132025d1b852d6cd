"""What a SITL flight returns: its time series on the controller's ticks (:class:`FlightResult`).

Both ways of flying (the compiled engine of :mod:`gameflight.sim.batch` and the per-flight reference of
:mod:`gameflight.sim.reference`) return these; :func:`gameflight.sim.flight.simulate` is the single-flight
call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from gameflight.core.quat import yaw_of
from gameflight.core.state import P, Q
from gameflight.report.flight_plots import plot_flight
from gameflight.sim.metrics import FlightSummary, score
from gameflight.sim.plant import SATURATION_CHANNELS

__all__ = ["FlightResult", "ThrottleSeries"]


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
