"""The identification mathematics (gameflight.core.identify) against independent computations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal, stats

from gameflight.core.identify import (
    effective_samples,
    fit_hover_throttle,
    fit_rate_lag,
    fit_thrust_curve,
    least_squares_fit,
    simulate_rate_lag,
)

G = 9.80665


def test_least_squares_matches_scipy_linregress():
    rng = np.random.default_rng(3)
    x = rng.uniform(0, 1, 400)
    y = 2.0 + 3.0 * x + rng.normal(0, 0.1, 400)
    fit = least_squares_fit(np.column_stack([np.ones_like(x), x]), y)
    ref = stats.linregress(x, y)
    assert fit.theta[1] == pytest.approx(ref.slope, rel=1e-12)
    assert fit.theta[0] == pytest.approx(ref.intercept, rel=1e-12)
    # white residuals: n_eff close to n, so the standard error is the textbook one (within the r1 clipping)
    assert np.sqrt(fit.cov[1, 1]) == pytest.approx(ref.stderr, rel=0.15)


def test_effective_samples_of_white_and_correlated_noise():
    rng = np.random.default_rng(0)
    white = rng.normal(size=20000)
    assert effective_samples(white) == pytest.approx(20000, rel=0.05)
    ar = signal.lfilter([1.0], [1.0, -0.9], white)  # AR(1), r1 = 0.9: n (1 - 0.9) / (1 + 0.9)
    assert effective_samples(ar) == pytest.approx(20000 * 0.1 / 1.9, rel=0.1)


def test_simulate_rate_lag_matches_a_fine_continuous_simulation():
    """The exact discretisation with a fractional delay against scipy's lsim on a 100x finer grid."""
    rng = np.random.default_rng(1)
    ts, tc, delay, gain = 0.005, 0.04, 0.0123, 0.9
    u = np.repeat(rng.normal(size=40), 25)
    y = simulate_rate_lag(u, 0.0, ts, tc, delay, gain, offset=0.0)
    fine = 100
    t_f = np.arange(len(u) * fine) * ts / fine
    u_f = np.repeat(u, fine)
    shift = int(round(delay / (ts / fine)))
    u_del = np.concatenate([np.full(shift, u[0]), u_f[:-shift]])
    _, y_f, _ = signal.lsim(([gain], [tc, 1.0]), u_del, t_f, X0=[0.0], interp=False)
    # lsim starts the state at 0 as simulate_rate_lag does with y0 = 0 (and u before the start = u[0])
    y_ref = y_f[::fine]
    assert np.max(np.abs(y - y_ref)) < 2e-3 * np.max(np.abs(y_ref))


@pytest.mark.parametrize("tc, delay", [(0.03, 0.0075), (0.064, 0.0), (0.09, 0.02)])
def test_rate_lag_fit_recovers_a_noisy_lag(tc, delay):
    rng = np.random.default_rng(7)
    ts = 0.0025
    u = np.repeat(rng.normal(0, 1.0, 600), 40)
    y = simulate_rate_lag(u, 0.0, ts, tc, delay, 1.0, 0.02) + rng.normal(0, 0.02, len(u))
    fit = fit_rate_lag(u, y, ts)
    assert fit.time_constant_s.value == pytest.approx(tc, rel=0.02)
    assert fit.delay_s.value == pytest.approx(delay, abs=0.001)
    assert fit.gain.value == pytest.approx(1.0, rel=0.01)
    assert fit.time_constant_s.low <= tc <= fit.time_constant_s.high
    assert fit.offset_rad_s.low <= 0.02 <= fit.offset_rad_s.high


def test_rate_lag_fit_refuses_a_still_command():
    with pytest.raises(ValueError, match="excitation"):
        fit_rate_lag(np.zeros(500), np.zeros(500), 0.005)


def test_hover_fit_recovers_the_hover_throttle_and_covers_it():
    rng = np.random.default_rng(2)
    t_up = rng.uniform(0.3, 0.55, 2000)
    a = G * t_up / 0.42 - G + rng.normal(0, 0.3, 2000)
    fit = fit_hover_throttle(t_up, a, G)
    assert fit.hover_throttle.value == pytest.approx(0.42, rel=0.005)
    assert fit.hover_throttle.low < 0.42 < fit.hover_throttle.high
    # the slope is sum(T y) / sum(T^2), computed by hand
    assert fit.slope_m_s2.value == pytest.approx(float(t_up @ (a + G) / (t_up @ t_up)), rel=1e-12)


@pytest.mark.parametrize("k", [0.0, 0.35, 0.7])
def test_thrust_curve_recovers_thr_mdl_fac(k):
    rng = np.random.default_rng(5)
    s = rng.uniform(0.25, 0.8, 3000)
    full = 22.0  # m/s^2 at s = 1
    y = full * (k * s * s + (1 - k) * s) + rng.normal(0, 0.2, len(s))
    fit = fit_thrust_curve(s, y, G)
    assert fit.thr_mdl_fac.value == pytest.approx(k, abs=0.03)
    assert fit.thr_mdl_fac.low - 1e-9 <= k <= fit.thr_mdl_fac.high + 1e-9
    assert fit.full_thrust_m_s2.value == pytest.approx(full, rel=0.01)
    h = fit.hover_signal.value
    assert full * (k * h * h + (1 - k) * h) == pytest.approx(G, rel=0.01)
    # the same coefficients as numpy's polynomial fit through the origin
    c = np.linalg.lstsq(np.column_stack([s * s, s]), y, rcond=None)[0]
    assert fit.fit.theta == pytest.approx(c, rel=1e-10)
