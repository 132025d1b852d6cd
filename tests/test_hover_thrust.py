"""The hover-throttle estimator (PX4 mc_hover_thrust_estimator) on synthetic data."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gameflight.core.hover_thrust import (
    HoverThrustConfig,
    HoverThrustEstimator,
    HoverThrustStatus,
    hover_thrust_bounds,
)

G = 9.80665


def _fly(est, th_true, seconds, rng, dt=0.02, noise=0.5, drift=0.0, t0=0.0):
    """Synthetic hover: T wobbles about 0.5, z = g T / Th_true(t) - g + white noise (std `noise` m/s^2)."""
    rows = []
    for k in range(int(round(seconds / dt))):
        t = t0 + k * dt
        th = th_true + drift * t
        thrust = 0.5 + 0.05 * math.sin(2 * math.pi * 0.3 * t)
        z = G * thrust / th - G + noise * rng.standard_normal()
        step = est.update(dt, thrust, z)
        rows.append((t, th, est.hover_thrust, step, est.acc_var, thrust))
    return rows


def test_config_has_px4_defaults_and_is_immutable():
    c = HoverThrustConfig()
    assert (c.ht_noise, c.acc_gate, c.ht_err_init, c.thr_range) == (0.0036, 3.0, 0.1, 0.2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.ht_noise = 1.0
    est = HoverThrustEstimator(0.5)
    assert est.var == pytest.approx(0.01) and est.hover_thrust == 0.5
    assert (est.th_min, est.th_max) == pytest.approx((0.3, 0.7))
    assert hover_thrust_bounds(0.1, 0.2) == (0.0, pytest.approx(0.3)) and hover_thrust_bounds(0.8, 0.2) == (
        pytest.approx(0.6),
        0.9,
    )


def test_converges_from_035_to_true_05_within_1_5_s_and_becomes_valid_within_4_s():
    """50 Hz, 0.5 m/s^2 noise: |Th - 0.5| < 0.01 for good after <= 1.5 s (measured 0.72 s), valid by 4 s."""
    est = HoverThrustEstimator(0.35)
    rows = _fly(est, 0.5, 30.0, np.random.default_rng(3))
    err = np.array([abs(r[2] - 0.5) for r in rows])
    t = np.array([r[0] for r in rows])
    outside = np.nonzero(err >= 0.01)[0]
    t_conv = t[outside[-1] + 1] if len(outside) else 0.0
    assert t_conv <= 1.5
    t_valid = next(r[0] for r in rows if r[3].status is HoverThrustStatus.VALID)
    assert 2.0 <= t_valid <= 4.0  # 2 s rising-edge hysteresis first
    assert abs(est.hover_thrust - 0.5) < 0.005 and est.valid and not est.status.failsafe


def test_tracks_a_drift_of_0_004_per_s_with_bounded_lag():
    """A ramp of c = 0.004/s is followed with at most the steady-state lag c sqrt(R)/(|H| sigma_q).

    For a random walk filter with per-step process variance (sigma_q dt)^2 and
    measurement variance R/H^2 in Th units, the steady gain is K = dt sigma_q |H|/sqrt(R),
    a time constant sqrt(R)/(|H| sigma_q) (14 s at Th = 0.5, R = 1), so a ramp leaves a
    lag c sqrt(R)/(|H| sigma_q), approached from below. With the learned R at its floor
    (1 (m/s^2)^2) that is 0.06..0.09 of throttle here: the PX4 defaults follow a slow
    drift with a bounded but not small lag (about 1.2 m/s^2 of thrust bias).
    """
    est = HoverThrustEstimator(0.5)
    rows = _fly(est, 0.46, 40.0, np.random.default_rng(5), noise=0.3, drift=0.004)
    lag = np.array([r[1] - r[2] for r in rows])
    h = np.array([G * r[5] / r[1] ** 2 for r in rows])
    bound = 0.004 * np.sqrt([r[4] for r in rows]) / (h * est.config.ht_noise)
    assert est.acc_var == pytest.approx(1.0)
    assert np.all(lag[50:] < 1.05 * bound[50:])  # bounded through the whole run (after the first second)
    assert 0.06 < lag[-1] < 0.09
    assert lag[-1] > 0.6 * bound[-1]  # and the filter really is that slow
    assert est.status is HoverThrustStatus.VALID


def test_gate_rejects_an_outlier_and_keeps_the_estimate():
    est = HoverThrustEstimator(0.5)
    rng = np.random.default_rng(11)
    _fly(est, 0.5, 10.0, rng)
    th, var = est.hover_thrust, est.var
    step = est.update(0.02, 0.5, 25.0)  # 25 m/s^2 up at hover thrust: a spike
    assert not step.fused and step.test_ratio > 1.0
    assert est.hover_thrust == th
    assert est.var == pytest.approx(var + (0.0036 * 0.02) ** 2)  # only the predict step
    assert est.valid  # one gated sample does not drop validity


def test_clamps_at_the_bound_and_says_so():
    """Seed 0.3 (bounds [0.1, 0.5]) on a vehicle whose true hover throttle is 0.7: pinned high, a failsafe."""
    est = HoverThrustEstimator(0.3)
    _fly(est, 0.7, 10.0, np.random.default_rng(2))
    assert est.hover_thrust == pytest.approx(0.5)
    assert est.status is HoverThrustStatus.PINNED_HIGH and est.status.failsafe
    low = HoverThrustEstimator(0.6)  # bounds [0.4, 0.8], true 0.3
    _fly(low, 0.3, 10.0, np.random.default_rng(2))
    assert low.hover_thrust == pytest.approx(0.4) and low.status is HoverThrustStatus.PINNED_LOW
    assert 1e-10 <= low.var <= 1.0


def test_never_converged_is_a_failsafe():
    """No information (T = 0: H = 0) for longer than the timeout: P never falls, status NEVER_CONVERGED."""
    est = HoverThrustEstimator(0.5)
    for _ in range(int(15.0 / 0.02) + 1):
        est.update(0.02, 0.0, -G)
    assert est.var >= 0.01 and not est.valid
    assert est.status is HoverThrustStatus.NEVER_CONVERGED and est.status.failsafe
    est.reset()
    assert est.status is HoverThrustStatus.CONVERGING


def test_skips_bad_dt_and_non_finite_inputs():
    est = HoverThrustEstimator(0.5)
    for dt, thr, z in [(0.0, 0.5, 0.0), (2.0, 0.5, 0.0), (0.02, math.nan, 0.0), (0.02, 0.5, math.inf)]:
        assert not est.update(dt, thr, z).ran
    assert est.hover_thrust == 0.5 and est.var == 0.1**2 and est.run_time_s == 0.0


def test_one_update_equals_a_hand_computed_kalman_step():
    est = HoverThrustEstimator(0.4)
    dt, thrust, z = 0.01, 0.45, 1.3
    th0, p0, r = 0.4, 0.01 + (0.0036 * 0.01) ** 2, 5.0
    h = -G * thrust / th0**2
    s = h * h * p0 + r
    k = p0 * h / s
    innov = z - (G * thrust / th0 - G)
    step = est.update(dt, thrust, z)
    assert step.fused
    assert step.H == pytest.approx(h, rel=1e-14)
    assert step.innovation == pytest.approx(innov, rel=1e-14)
    assert step.innovation_var == pytest.approx(s, rel=1e-14)
    assert step.gain == pytest.approx(k, rel=1e-14)
    assert est.hover_thrust == pytest.approx(th0 + k * innov, rel=1e-14)
    assert est.var == pytest.approx(p0 * (1 - k * h), rel=1e-14)
    assert step.test_ratio == pytest.approx(innov**2 / (9.0 * s), rel=1e-14)


def test_recovery_inflation_lets_a_payload_step_through():
    """After convergence the hover throttle jumps 0.45 -> 0.70 (a payload; range 0.3): the gate
    rejects (bias ~3.9 m/s^2 against sqrt(S) ~ 1), the filtered test ratio passes 0.2, P is
    inflated, and the estimate is within 0.03 after 10 s (measured 0.674); without the
    inflation it is still below 0.5 (measured 0.485)."""
    cfg = HoverThrustConfig(thr_range=0.3)
    results = {}
    for factor in (1000.0, 0.0):
        est = HoverThrustEstimator(0.45, dataclasses.replace(cfg, recovery_factor=factor))
        rng = np.random.default_rng(8)
        _fly(est, 0.45, 20.0, rng, noise=0.2)
        rows = _fly(est, 0.70, 10.0, rng, noise=0.2, t0=20.0)
        assert any(not r[3].fused for r in rows[:50])  # the first samples after the jump are gated
        results[factor] = est.hover_thrust
    assert abs(results[1000.0] - 0.70) < 0.03
    assert results[0.0] < 0.5
