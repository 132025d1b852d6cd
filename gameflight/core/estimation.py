"""Estimators from sampled measurements: the velocity of a position stream, the body rates of an attitude stream.

One estimator serves the flight (``gameflight fly``: udp and mocap pose
sources whose samples carry no velocity) and the simulated sensor of SITL
(``sitl.sensors.velocity_from_pose``), so SITL flies the estimator that flies.
Pure numpy, no I/O.
"""

from __future__ import annotations

import numpy as np

from gameflight.core.quat import quat_conj, quat_mul
from gameflight.errors import InputError

__all__ = [
    "SavitzkyGolayVelocity",
    "savgol_velocity",
    "polyfit_velocity",
    "sg_push",
    "sg_velocity",
    "body_rate_between",
    "BodyRateFromAttitude",
]


def polyfit_velocity(t_s, p, n, degree, out):
    """The law of :func:`savgol_velocity` on arrays: the first n samples of t_s (s) and p (rows, any unit u),
    the velocity (u/s) at the n-th into out (p.shape[1],)."""
    tt = t_s[:n] - t_s[n - 1]
    scale = max(-tt[0], 1e-9)  # conditions the Vandermonde matrix: s in [-1, 0]
    vander = np.empty((n, degree + 1))  # columns 1, s, s^2, ...
    for i in range(n):
        s = tt[i] / scale
        v = 1.0
        for j in range(degree + 1):
            vander[i, j] = v
            v = v * s
    coef = np.linalg.lstsq(vander, np.ascontiguousarray(p[:n]), -1.0)[0]
    for c in range(p.shape[1]):
        out[c] = coef[1, c] / scale


def sg_push(buf, n, t_s, px, py, pz):
    """Add the sample p(t) (m, at ``t_s`` s) to the window buf (W, 4) [t, p] holding n samples, oldest first (a
    repeated or older stamp replaces the newest; a full window drops its oldest); returns the samples held."""
    w = buf.shape[0]
    if n > 0 and t_s <= buf[n - 1, 0]:
        slot = n - 1
    elif n >= w:
        for i in range(w - 1):
            for c in range(4):
                buf[i, c] = buf[i + 1, c]
        slot = w - 1
    else:
        slot = n
        n += 1
    buf[slot, 0], buf[slot, 1], buf[slot, 2], buf[slot, 3] = t_s, px, py, pz
    return n


def sg_velocity(buf, n, polyorder, out):
    """The velocity (3,) (m/s) at the newest of the n samples of the window buf (W, 4) into out: the fit of
    :meth:`SavitzkyGolayVelocity.degree` (none with one sample, a line while the window fills)."""
    w = buf.shape[0]
    d = 0 if n <= 1 else (polyorder if n >= w else 1)
    if d == 0:
        out[0], out[1], out[2] = 0.0, 0.0, 0.0
        return
    polyfit_velocity(buf[:, 0], buf[:, 1:4], n, d, out)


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
    t = np.asarray(t_s, dtype=float)
    pts = np.asarray(p, dtype=float)
    out = np.empty(pts.shape[1])
    polyfit_velocity(t, pts, len(t), int(degree), out)
    return out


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
        self._buf = np.zeros((self.window, 4))  #: the window [t, p], oldest first (:func:`sg_push`)
        self._n = 0

    def __len__(self) -> int:
        """Number of samples held (at most ``window``)."""
        return self._n

    def degree(self, n: int) -> int:
        """Degree of the fit with ``n`` samples held (0: no fit, the velocity is zero); see the class table."""
        if n <= 1:
            return 0
        return self.polyorder if n >= self.window else 1

    def reset(self) -> None:
        self._n = 0

    def update(self, t_s: float, p: np.ndarray) -> np.ndarray:
        """Add the sample p(t) (shape (3,), m, at ``t_s`` s) and return the velocity at it (shape (3,), m/s)."""
        px, py, pz = (float(c) for c in p)
        self._n = sg_push(self._buf, self._n, float(t_s), px, py, pz)
        out = np.empty(3)
        sg_velocity(self._buf, self._n, self.polyorder, out)
        return out


def body_rate_between(q0: np.ndarray, q1: np.ndarray, dt_s: float) -> np.ndarray:
    """The constant body rate that turns q0 into q1 in dt_s: ``omega = 2 log(q0* (x) q1) / dt``.

    q0, q1 : [w, x, y, z] body -> world (any sign: the shorter rotation is taken), shape (4,).
    Returns omega (3,), rad/s, in the body frame of the quaternions (FLU for gameflight's
    q_enu_flu). Exact inverse of :func:`gameflight.core.quat.quat_exp_step` for rotations
    below pi: ``q1 = q0 (x) exp(omega dt / 2)``.
    """
    dq = quat_mul(quat_conj(np.asarray(q0, dtype=float)), np.asarray(q1, dtype=float))
    if dq[0] < 0.0:
        dq = -dq
    dq = dq / np.linalg.norm(dq)
    s = float(np.linalg.norm(dq[1:4]))
    if s < 1e-12:
        return 2.0 * dq[1:4] / dt_s  # small-angle limit (and exactly zero at rest)
    angle = 2.0 * np.arctan2(s, dq[0])
    return dq[1:4] * (angle / s) / dt_s


class BodyRateFromAttitude:
    """Causal body-rate estimate of an attitude stream (a mocap or UDP pose that carries no rates).

    Each :meth:`update` takes a sample q(t) and returns the rate between it and the
    previous sample (:func:`body_rate_between`, a backward difference on the rotation group:
    exact for a rate held constant between the samples, half a sample period late for a
    changing one), optionally smoothed by a first-order low-pass of time constant
    ``time_constant_s`` (0: none). The first sample, and a repeated or older stamp, return
    the previous estimate (zero at the start).

    Parameters
    ----------
    time_constant_s : float, s, >= 0
    """

    def __init__(self, time_constant_s: float = 0.0):
        if not (time_constant_s >= 0.0 and np.isfinite(time_constant_s)):
            raise InputError(f"the body-rate filter's time constant must be >= 0 s, got {time_constant_s!r}")
        self.time_constant_s = float(time_constant_s)
        self._t: float | None = None
        self._q: np.ndarray | None = None
        self._omega = np.zeros(3)

    def reset(self) -> None:
        self._t, self._q, self._omega = None, None, np.zeros(3)

    def update(self, t_s: float, q: np.ndarray) -> np.ndarray:
        """Add the attitude q(t) ([w, x, y, z], body -> world, at ``t_s`` s); the body rate (3,), rad/s, body frame."""
        q = np.asarray(q, dtype=float)
        if self._t is not None and t_s > self._t:
            dt = t_s - self._t
            raw = body_rate_between(self._q, q, dt)
            if self.time_constant_s > 0.0:
                a = dt / (self.time_constant_s + dt)
                self._omega = self._omega + a * (raw - self._omega)
            else:
                self._omega = raw
        if self._t is None or t_s > self._t:
            self._t, self._q = float(t_s), q.copy()
        return self._omega.copy()
