"""Vehicle identification from flight data: hover throttle, thrust curve, rate-loop lag. Pure arithmetic, no I/O.

Three fits (``gameflight identify``; docs/analysis.md):

1. **Hover throttle** (PX4's linear thrust model, the one gameflight flies; core.thrust_map)::

       a_up + g = (g / h) T_up,        T_up = throttle * R(q)[2, 2]  (upward part of the thrust sent)

   one regressor, no intercept: ``c = sum(T y) / sum(T^2)``, ``h = g / c`` (:func:`fit_hover_throttle`).
2. **Thrust curve** (PX4's THR_MDL_FAC form, ``rel_thrust = k s^2 + (1 - k) s``; s the signal 0..1)::

       (a_up + g) / R(q)[2, 2] = c1 s^2 + c2 s,      k = c1 / (c1 + c2)

   two regressors, no intercept; the hover signal solves ``c1 h^2 + c2 h = g`` (:func:`fit_thrust_curve`).
   Drag and rotor inflow are ignored: gate out fast vertical motion before fitting.
3. **Rate loop**, per body axis, a first-order lag after a pure delay with a gain and a measurement offset::

       omega(s) = K e^(-L s) / (T s + 1) omega_c(s) + c

   on uniformly sampled data, input held between samples (zero-order hold). First an equation-error
   ARX(1, 1, d) least squares over a grid of whole-sample delays d (``y[k] = a y[k-1] + b u[k-1-d] + e``),
   then an output-error refinement of (T, L, K, c) by nonlinear least squares
   (:func:`scipy.optimize.least_squares`) on the exact discretisation with a fractional delay
   ``L = d Ts + theta`` (0 <= theta < Ts)::

       y[k+1] = a y[k] + K (a^((Ts - theta) / Ts) - a) u[k-d-1] + K (1 - a^((Ts - theta) / Ts)) u[k-d] + (1 - a) c,
       a = exp(-Ts / T)

   (:func:`fit_rate_lag`).

Confidence intervals: 95 %, Student t, from the residual variance and the (Jacobian) normal matrix, with the
sample count replaced by an effective one, ``n_eff = n (1 - r1) / (1 + r1)`` (r1: the lag-1 autocorrelation of
the residuals, clipped to [0, 0.99]); time-series residuals are correlated and the textbook interval would be
too narrow. Derived quantities (h from c, k from c1 and c2) take the delta method.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize, signal, stats

__all__ = [
    "Estimate",
    "LinearFit",
    "HoverFit",
    "ThrustCurveFit",
    "RateLagFit",
    "least_squares_fit",
    "fit_hover_throttle",
    "fit_thrust_curve",
    "fit_rate_lag",
    "simulate_rate_lag",
    "effective_samples",
]


@dataclass(frozen=True)
class Estimate:
    """A fitted number with its 95 % confidence interval ``[low, high]`` (same unit)."""

    value: float
    low: float
    high: float

    @property
    def half_width(self) -> float:
        return 0.5 * (self.high - self.low)

    def as_dict(self) -> dict:
        return {"value": self.value, "ci95": [self.low, self.high]}

    @classmethod
    def of(cls, value: float, std: float, t95: float) -> Estimate:
        return cls(float(value), float(value - t95 * std), float(value + t95 * std))


def effective_samples(residuals: np.ndarray) -> float:
    """``n (1 - r1) / (1 + r1)``, r1 the lag-1 autocorrelation of the residuals clipped to [0, 0.99]."""
    r = np.asarray(residuals, float)
    n = len(r)
    if n < 3:
        return float(n)
    r = r - r.mean()
    den = float(r @ r)
    r1 = float(r[1:] @ r[:-1]) / den if den > 0 else 0.0
    r1 = min(max(r1, 0.0), 0.99)
    return n * (1.0 - r1) / (1.0 + r1)


@dataclass(frozen=True)
class LinearFit:
    """``y = X theta + e`` by least squares: theta (p,), its covariance (p, p), residual RMS, n, n_eff, t95."""

    theta: np.ndarray
    cov: np.ndarray
    rms: float
    n: int
    n_eff: float
    t95: float

    def estimate(self, i: int) -> Estimate:
        return Estimate.of(self.theta[i], math.sqrt(max(self.cov[i, i], 0.0)), self.t95)


def least_squares_fit(x: np.ndarray, y: np.ndarray) -> LinearFit:
    """Ordinary least squares of y (n,) on the columns of x (n, p), with the covariance of the module docstring.

    ``cov = s^2 (X^T X)^-1 n / n_eff``, ``s^2 = ||e||^2 / (n - p)``; ``t95`` = Student t at 97.5 % with
    ``n_eff - p`` degrees of freedom.
    """
    x = np.asarray(x, float)
    if x.ndim == 1:
        x = x[:, None]
    y = np.asarray(y, float)
    n, p = x.shape
    if n <= p:
        raise ValueError(f"least squares needs more than {p} samples (has {n})")
    theta, *_ = np.linalg.lstsq(x, y, rcond=None)
    e = y - x @ theta
    s2 = float(e @ e) / (n - p)
    n_eff = max(effective_samples(e), p + 1.0)
    cov = s2 * np.linalg.pinv(x.T @ x) * (n / n_eff)
    t95 = float(stats.t.ppf(0.975, max(n_eff - p, 1.0)))
    return LinearFit(theta, cov, math.sqrt(float(e @ e) / n), n, float(n_eff), t95)


@dataclass(frozen=True)
class HoverFit:
    """:func:`fit_hover_throttle`: h (0..1), the slope c = g / h (m/s^2), the fit, and the data it used."""

    hover_throttle: Estimate
    slope_m_s2: Estimate
    fit: LinearFit
    thrust_up: np.ndarray = field(repr=False)  #: T_up of the samples used (n,)
    accel_plus_g: np.ndarray = field(repr=False)  #: a_up + g of the samples used (n,), m/s^2


def fit_hover_throttle(thrust_up: np.ndarray, a_up_m_s2: np.ndarray, g: float) -> HoverFit:
    """Fit ``a_up + g = (g / h) T_up`` (module docstring, fit 1).

    thrust_up : upward part of the normalised thrust sent, ``throttle * R[2, 2]``, (n,).
    a_up_m_s2 : world-up kinematic acceleration at the same samples, m/s^2, (n,).
    g : gravity, m/s^2.
    """
    t_up = np.asarray(thrust_up, float)
    y = np.asarray(a_up_m_s2, float) + g
    lf = least_squares_fit(t_up[:, None], y)
    c = float(lf.theta[0])
    sc = math.sqrt(max(lf.cov[0, 0], 0.0))
    h = g / c
    sh = g / c**2 * sc  # delta method, dh/dc = -g / c^2
    return HoverFit(Estimate.of(h, sh, lf.t95), lf.estimate(0), lf, t_up, y)


@dataclass(frozen=True)
class ThrustCurveFit:
    """:func:`fit_thrust_curve`: k (THR_MDL_FAC), c1 + c2 (full-signal specific thrust, m/s^2), hover signal."""

    thr_mdl_fac: Estimate
    full_thrust_m_s2: Estimate
    hover_signal: Estimate
    fit: LinearFit
    signal: np.ndarray = field(repr=False)  #: s of the samples used (n,)
    specific_thrust: np.ndarray = field(repr=False)  #: (a_up + g) / R[2, 2] (n,), m/s^2


def _hover_signal(c1: float, c2: float, g: float) -> float:
    if abs(c1) < 1e-12 * max(abs(c2), 1.0):
        return g / c2
    disc = c2 * c2 + 4.0 * c1 * g
    return (-c2 + math.sqrt(max(disc, 0.0))) / (2.0 * c1)


def fit_thrust_curve(signal_norm: np.ndarray, specific_thrust_m_s2: np.ndarray, g: float) -> ThrustCurveFit:
    """Fit ``y = c1 s^2 + c2 s`` (module docstring, fit 2); k = c1 / (c1 + c2), hover: ``c1 h^2 + c2 h = g``.

    signal_norm : motor signal (or thrust sent) 0..1, (n,); specific_thrust_m_s2 : ``(a_up + g) / R[2, 2]``, (n,).
    The interval of k and of the hover signal: delta method on the covariance of (c1, c2).
    """
    s = np.asarray(signal_norm, float)
    y = np.asarray(specific_thrust_m_s2, float)
    lf = least_squares_fit(np.column_stack([s * s, s]), y)
    c1, c2 = (float(v) for v in lf.theta)
    tot = c1 + c2
    jk = np.array([c2 / tot**2, -c1 / tot**2])  # d k / d (c1, c2)
    k = c1 / tot
    sk = math.sqrt(max(float(jk @ lf.cov @ jk), 0.0))
    jt = np.array([1.0, 1.0])
    st = math.sqrt(max(float(jt @ lf.cov @ jt), 0.0))
    h = _hover_signal(c1, c2, g)
    eps = 1e-6 * max(abs(c1), abs(c2), 1.0)
    jh = np.array(
        [
            (_hover_signal(c1 + eps, c2, g) - _hover_signal(c1 - eps, c2, g)) / (2 * eps),
            (_hover_signal(c1, c2 + eps, g) - _hover_signal(c1, c2 - eps, g)) / (2 * eps),
        ]
    )
    sh = math.sqrt(max(float(jh @ lf.cov @ jh), 0.0))
    return ThrustCurveFit(
        Estimate.of(k, sk, lf.t95), Estimate.of(tot, st, lf.t95), Estimate.of(h, sh, lf.t95), lf, s, y
    )


# ---------------------------------------------------------------------------------------------- rate loop
def simulate_rate_lag(
    u: np.ndarray, y0: float, ts_s: float, time_constant_s: float, delay_s: float, gain: float = 1.0, offset=0.0
) -> np.ndarray:
    """The exact sampled response of ``K e^(-L s) / (T s + 1)`` plus an offset to a held input (module docstring).

    u : input samples (n,), each held over ``[k Ts, (k + 1) Ts)``; before the first sample the input is u[0].
    y0 : output at sample 0. Returns y (n,), y[0] = y0.
    """
    u = np.asarray(u, float)
    n = len(u)
    a = math.exp(-ts_s / time_constant_s)
    d = int(math.floor(delay_s / ts_s + 1e-12))
    theta = delay_s - d * ts_s
    ap = a ** ((ts_s - theta) / ts_s)  # exp(-(Ts - theta) / T)
    b_old, b_new = gain * (ap - a), gain * (1.0 - ap)
    pad = np.concatenate([np.full(d + 1, u[0]), u])  # pad[j] = u[j - d - 1]
    # input of step k -> k+1: b_new u[k - d] + b_old u[k - d - 1] = b_new pad[k + 1] + b_old pad[k]
    v = b_new * pad[1 : n + 1] + b_old * pad[:n] + (1.0 - a) * offset
    forced = signal.lfilter([0.0, 1.0], [1.0, -a], v)  # forced[k] = a forced[k-1] + v[k-1]
    return y0 * a ** np.arange(n) + forced


@dataclass(frozen=True)
class RateLagFit:
    """:func:`fit_rate_lag` of one axis: T, L (s), K, offset c (rad/s), residual RMS and the ARX first guess."""

    time_constant_s: Estimate
    delay_s: Estimate
    gain: Estimate
    offset_rad_s: Estimate
    rms_rad_s: float
    n: int
    arx_time_constant_s: float
    arx_delay_samples: int
    ts_s: float
    u: np.ndarray = field(repr=False)  #: the input used (n,)
    y: np.ndarray = field(repr=False)  #: the measured output (n,)
    y_fit: np.ndarray = field(repr=False)  #: the fitted model's output (n,)

    def as_dict(self) -> dict:
        return {
            "time_constant_s": self.time_constant_s.as_dict(),
            "delay_s": self.delay_s.as_dict(),
            "gain": self.gain.as_dict(),
            "offset_rad_s": self.offset_rad_s.as_dict(),
            "rms_rad_s": self.rms_rad_s,
            "samples": self.n,
            "sample_time_s": self.ts_s,
        }


def _arx(u: np.ndarray, y: np.ndarray, max_delay: int) -> tuple[float, float, float, int]:
    """Best ARX(1, 1, d) over d = 0..max_delay: (a, b, offset term, d) of least residual."""
    best = None
    m = max_delay + 1
    for d in range(max_delay + 1):
        yk, y1, ud = y[m:], y[m - 1 : -1], u[m - 1 - d : len(u) - 1 - d]
        x = np.column_stack([y1, ud, np.ones_like(y1)])
        th, *_ = np.linalg.lstsq(x, yk, rcond=None)
        e = yk - x @ th
        sse = float(e @ e)
        if best is None or sse < best[0]:
            best = (sse, float(th[0]), float(th[1]), float(th[2]), d)
    _, a, b, c, d = best
    return a, b, c, d


def fit_rate_lag(u: np.ndarray, y: np.ndarray, ts_s: float, *, max_delay_s: float = 0.1) -> RateLagFit:
    """Fit one axis's rate loop (module docstring, fit 3) on uniform samples.

    u : commanded rate (n,), rad/s, held over each sample; y : measured rate (n,), rad/s; ts_s : sample time, s.
    max_delay_s : the largest delay the ARX grid tries.
    Raises ValueError when the data cannot carry a fit (too short, no excitation).
    """
    u = np.asarray(u, float)
    y = np.asarray(y, float)
    n = len(u)
    max_d = max(0, int(round(max_delay_s / ts_s)))
    if n < 20 + max_d:
        raise ValueError(f"too few samples for a rate-loop fit ({n})")
    if float(np.std(u)) < 1e-6:
        raise ValueError("the commanded rate does not move: no excitation to fit a lag to")
    a, b, c_arx, d = _arx(u, y, max_d)
    if 0.0 < a < 1.0:
        t0 = -ts_s / math.log(a)
        k0 = b / (1.0 - a) if abs(1.0 - a) > 1e-9 else 1.0
        off0 = c_arx / (1.0 - a)
    else:
        t0, k0, off0 = 5.0 * ts_s, 1.0, 0.0
    t0 = min(max(t0, 0.05 * ts_s), 5.0)
    l0 = d * ts_s + 0.5 * ts_s if d > 0 else 0.25 * ts_s

    def resid(p):
        return simulate_rate_lag(u, y[0], ts_s, math.exp(p[0]), abs(p[1]), p[2], p[3]) - y

    p0 = np.array([math.log(t0), l0, k0, off0])
    sol = optimize.least_squares(resid, p0, x_scale=np.array([0.1, ts_s, 0.1, 0.01]), method="lm")
    p = sol.x
    e = sol.fun
    jac = sol.jac
    # parameters reported: T = exp(p0) (dT = T dp0), L = |p1|, K, c
    tc = math.exp(p[0])
    jac_phys = jac / np.array([tc, 1.0, 1.0, 1.0])
    s2 = float(e @ e) / max(n - 4, 1)
    n_eff = max(effective_samples(e), 5.0)
    cov = s2 * np.linalg.pinv(jac_phys.T @ jac_phys) * (n / n_eff)
    t95 = float(stats.t.ppf(0.975, max(n_eff - 4, 1.0)))
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    y_fit = e + y
    delay = abs(float(p[1]))
    lo_d = max(delay - t95 * sd[1], 0.0)
    return RateLagFit(
        time_constant_s=Estimate.of(tc, sd[0], t95),
        delay_s=Estimate(delay, lo_d, delay + t95 * sd[1]),
        gain=Estimate.of(p[2], sd[2], t95),
        offset_rad_s=Estimate.of(p[3], sd[3], t95),
        rms_rad_s=math.sqrt(float(e @ e) / n),
        n=n,
        arx_time_constant_s=float(t0),
        arx_delay_samples=int(d),
        ts_s=float(ts_s),
        u=u,
        y=y,
        y_fit=y_fit,
    )
