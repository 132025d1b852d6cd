"""Estimators from sampled measurements: the velocity of a position stream.

One estimator serves the flight (``gameflight fly``: udp and mocap pose
sources whose samples carry no velocity) and the simulated sensor of SITL
(``sitl.sensors.velocity_from_pose``), so SITL flies the estimator that flies.
Pure numpy, no I/O.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from gameflight.errors import InputError

__all__ = ["SavitzkyGolayVelocity", "savgol_velocity"]


def savgol_velocity(t_s: np.ndarray, p: np.ndarray, degree: int) -> np.ndarray:
    """Derivative, at the newest sample, of the least-squares polynomial through the samples.

    With the n samples ``(t_k, p_k)`` (t_n the newest) and ``T = t_n - t_1``,
    fit each axis by least squares

        p(t) ~ sum_{j=0..d} c_j s^j,   s = (t - t_n) / T  in [-1, 0],

    and return ``dp/dt(t_n) = c_1 / T``. On uniform samples this is the
    Savitzky-Golay derivative filter evaluated at the window's end,
    ``scipy.signal.savgol_coeffs(n, d, deriv=1, delta=dt, pos=n-1) @ p``; on
    irregular samples it stays the exact local fit. A polynomial trajectory
    of degree <= d is differentiated exactly (up to rounding).

    Parameters
    ----------
    t_s : shape (n,), s, strictly increasing
    p : shape (n, m), any unit u (m = 3 for a position in m)
    degree : d, 1 <= d <= n - 1

    Returns
    -------
    np.ndarray, shape (m,), u/s
    """
    tt = np.asarray(t_s, dtype=float) - float(t_s[-1])
    scale = max(-tt[0], 1e-9)  # conditions the Vandermonde matrix: s in [-1, 0]
    vander = np.vander(tt / scale, degree + 1, increasing=True)  # columns 1, s, s^2, ...
    coef, *_ = np.linalg.lstsq(vander, np.asarray(p, dtype=float), rcond=None)
    return coef[1] / scale


class SavitzkyGolayVelocity:
    """Causal Savitzky-Golay velocity over a sliding window of (t, p) samples.

    Each :meth:`update` adds a sample and returns the velocity at it: the
    derivative at the newest sample of a least-squares polynomial through the
    last ``window`` samples (:func:`savgol_velocity`). The degree of that
    polynomial, by number n of samples held:

    =====================  ===========================  ==========================
    n                      fit                          exact for trajectories of
    =====================  ===========================  ==========================
    1                      none: the velocity is zero   degree 0 (at rest)
    2 .. window - 1        a straight line (degree 1)   degree <= 1
    window (steady state)  degree ``polyorder``         degree <= ``polyorder``
    =====================  ===========================  ==========================

    The start-up is a line rather than a short high-order fit because a
    quadratic through three noisy samples differentiates their noise 3.6
    times as much as the line through them (noise gain sqrt(26)/2 against
    1/sqrt(2), in units of sigma/dt). It is the start-up the SITL sensor had,
    kept so the SITL figures of the docs stand (docs/pose-feed.md). A repeated or older stamp replaces the newest sample
    (it adds no information, and the fit stays well posed).

    Parameters
    ----------
    window : int
        Number of recent samples, >= polyorder + 1.
    polyorder : int
        Degree of the steady-state polynomial, >= 1 (2 by default: exact on
        constant acceleration).
    """

    def __init__(self, window: int = 9, polyorder: int = 2):
        if polyorder < 1 or window < polyorder + 1:
            raise InputError(f"Savitzky-Golay filter needs 1 <= polyorder < window (got {polyorder}, {window})")
        self.window, self.polyorder = int(window), int(polyorder)
        self._t: deque[float] = deque(maxlen=self.window)
        self._p: deque[np.ndarray] = deque(maxlen=self.window)

    def __len__(self) -> int:
        """Number of samples held (at most ``window``)."""
        return len(self._t)

    def degree(self, n: int) -> int:
        """Degree of the fit with ``n`` samples held (0: no fit, the velocity is zero); see the class table."""
        if n <= 1:
            return 0
        return self.polyorder if n >= self.window else 1

    def reset(self) -> None:
        self._t.clear()
        self._p.clear()

    def update(self, t_s: float, p: np.ndarray) -> np.ndarray:
        """Add the sample p(t) (shape (3,), m, at ``t_s`` s) and return the velocity at it (shape (3,), m/s)."""
        if self._t and t_s <= self._t[-1]:
            self._t[-1], self._p[-1] = float(t_s), np.array(p, dtype=float)
        else:
            self._t.append(float(t_s))
            self._p.append(np.array(p, dtype=float))
        n = len(self._t)
        d = self.degree(n)
        if d == 0:
            return np.zeros(len(self._p[-1]))
        return savgol_velocity(np.fromiter(self._t, float, n), np.stack(self._p), d)
