"""The augmented game (integral action, rate-loop lag) against Jacobians, limits, scipy's ARE and a closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import solve_continuous_are

from gameflight.core import game
from gameflight.core.augment import (
    Augmentation,
    augment_linearization,
    augmented_dynamics,
    lag_feedforward,
    solve_augmented_game,
)
from gameflight.core.flatness import nominal_trajectory
from gameflight.core.references import Reference
from gameflight.core.references.hover import Hover
from gameflight.core.references.viviani import Viviani
from gameflight.core.state import G_STANDARD
from gameflight.errors import GameEscapeError
from gameflight.planner import linearization_along, plan_reference

G = G_STANDARD
LAG = (0.064, 0.064, 0.091)  # robust-flight.md 3.1: the autotune rise-time targets as first-order lags
BLOCKS = {
    "integral": Augmentation(integral_weight=1.0),
    "rate_lag": Augmentation(rate_lag_s=LAG),
    "both": Augmentation(integral_weight=1.0, rate_lag_s=LAG),
}


def _solve(ref, rate, alpha, beta, aug, duration):
    n = int(round(duration * rate)) + 1
    t = np.linspace(0.0, (n - 1) / rate, n)
    nom = nominal_trajectory(ref.sample(t), G)
    _, b = game.linearize(nom.x, nom.u)
    sol, k = solve_augmented_game(t, linearization_along(ref, G, nom.x[:, 6:10], t), b, alpha, beta, aug)
    return t, nom, sol, k


def test_layout_and_meta_round_trip():
    aug = BLOCKS["both"]
    assert aug.n_state == 16 and aug.xi_slice == slice(10, 13) and aug.omega_slice == slice(13, 16)
    assert BLOCKS["rate_lag"].omega_slice == slice(10, 13) and BLOCKS["rate_lag"].n_state == 13
    assert Augmentation.from_meta(aug.to_meta()) == aug
    np.testing.assert_array_equal(np.diag(aug.state_weight()), [1.0] * 13 + [0.0] * 3)
    with pytest.raises(ValueError):
        Augmentation(rate_lag_s=(0.05, 0.0, 0.05))
    with pytest.raises(ValueError):
        Augmentation(integral_weight=-1.0)
    with pytest.raises(ValueError):
        Augmentation.from_meta({"blocks": ["integral", "thrust_lag"], "integral_weight": 1.0})


@pytest.mark.parametrize("name", list(BLOCKS))
def test_linearisation_equals_finite_difference_jacobian_of_the_augmented_dynamics(name):
    """A_a, B_a equal central differences of f(X_a, U) at points of the Viviani nominal (h = 1e-6)."""
    aug = BLOCKS[name]
    ref = Reference(Viviani())
    times = np.array([0.3, 2.7, 6.1, 11.4])
    nom = nominal_trajectory(ref.sample(times), G)
    a, b = game.linearize(nom.x, nom.u)
    aa, ba = augment_linearization(a, b, aug)
    rng = np.random.default_rng(4)
    h = 1e-6
    for k in range(len(times)):
        x = nom.x[k]
        parts = [x]
        if aug.integral:
            parts.append(rng.standard_normal(3))  # f is affine in xi: any value
        if aug.rate_lag:
            parts.append(nom.u[k, 1:4])  # omega_a* = omega*
        xa = np.concatenate(parts)
        u = nom.u[k].copy()
        p_ref = x[0:3]
        jac_x = np.empty((aug.n_state, aug.n_state))
        for j in range(aug.n_state):
            d = np.zeros(aug.n_state)
            d[j] = h
            jac_x[:, j] = (
                augmented_dynamics(xa + d, u, p_ref, aug, G) - augmented_dynamics(xa - d, u, p_ref, aug, G)
            ) / (2 * h)
        jac_u = np.empty((aug.n_state, 4))
        for j in range(4):
            d = np.zeros(4)
            d[j] = h
            jac_u[:, j] = (
                augmented_dynamics(xa, u + d, p_ref, aug, G) - augmented_dynamics(xa, u - d, p_ref, aug, G)
            ) / (2 * h)
        np.testing.assert_allclose(aa[k], jac_x, rtol=0, atol=1e-7 * max(1.0, np.abs(aa[k]).max()))
        np.testing.assert_allclose(ba[k], jac_u, rtol=0, atol=1e-7 * max(1.0, np.abs(ba[k]).max()))
        # on the nominal the augmented state is at rest relative to the reference: f = dX*/dt
        f = augmented_dynamics(xa, u, p_ref, aug, G)
        if aug.integral:
            np.testing.assert_array_equal(f[aug.xi_slice], 0.0)
        if aug.rate_lag:
            np.testing.assert_array_equal(f[aug.omega_slice], 0.0)


def test_zero_integral_weight_gives_todays_gains():
    """w_xi = 0: nothing depends on xi and it costs nothing, so P's xi rows vanish and K[:, :, :10] is today's K."""
    ref = Reference(Viviani(duration=6.0))
    today, _ = plan_reference(ref, alpha=0.01, beta=math.inf, rate_hz=200.0)
    _, _, _, k = _solve(ref, 200.0, 0.01, math.inf, Augmentation(integral_weight=0.0), 6.0)
    assert k.shape == (len(today), 4, 13)
    np.testing.assert_allclose(k[:, :, :10], today.K, rtol=0, atol=1e-12 * np.abs(today.K).max())  # measured 5.7e-14
    np.testing.assert_array_equal(k[:, :, 10:], 0.0)


def test_vanishing_lag_converges_to_todays_gains_at_first_order():
    """max|K_lag[:, :, :10] - K| / max|K| on 6 s of the Viviani curve (alpha = 0.01) goes as ~7 T.

    Measured: 0.0687 (T = 10 ms), 0.0281 (4 ms), 0.0071 (1 ms); the gains on omega_a vanish alike.
    """
    ref = Reference(Viviani(duration=6.0))
    today, _ = plan_reference(ref, alpha=0.01, beta=math.inf, rate_hz=200.0)
    rel = []
    for lag in (4e-3, 1e-3):
        _, _, _, k = _solve(ref, 200.0, 0.01, math.inf, Augmentation(rate_lag_s=(lag, lag, lag)), 6.0)
        rel.append(np.abs(k[:, :, :10] - today.K).max() / np.abs(today.K).max())
        assert np.abs(k[:, :, 10:]).max() < 20.0 * lag
    assert rel[1] < 0.01
    assert 3.5 < rel[0] / rel[1] < 4.5  # first order in T


@pytest.mark.parametrize(
    "alpha,beta,name",
    [(0.01, math.inf, "integral"), (0.01, math.inf, "both"), (0.0005, 0.001, "both"), (0.2, 0.5, "rate_lag")],
)
def test_long_horizon_hover_gains_equal_scipy_algebraic_riccati(alpha, beta, name):
    """Hover is LTI: with a 60 s horizon K(0) = (1/alpha) B_a^T P_are, P_are from scipy for the weight
    r = alpha beta/(beta - alpha) (the game is that LQR; beta = inf: r = alpha), q0 left out
    (its error is uncontrollable and decoupled at hover). Measured agreement ~1e-14 .. 2e-13 relative."""
    aug = BLOCKS[name]
    ref = Reference(Hover(position=(0.0, 0.0, 1.0), duration_s=60.0))
    _, nom, _, k = _solve(ref, 50.0, alpha, beta, aug, 60.0)
    a, b = game.linearize(nom.x[:1], nom.u[:1])
    aa, ba = augment_linearization(a, b, aug)
    keep = [i for i in range(aug.n_state) if i != 6]
    r_eff = alpha if math.isinf(beta) else alpha * beta / (beta - alpha)
    p_are = solve_continuous_are(
        aa[0][np.ix_(keep, keep)], ba[0][keep], aug.state_weight()[np.ix_(keep, keep)], r_eff * np.eye(4)
    )
    k_are = ba[0][keep].T @ p_are / alpha
    np.testing.assert_allclose(k[0][:, keep], k_are, rtol=0, atol=1e-9 * np.abs(k_are).max())


def test_augmented_game_equals_lqr_with_effective_weight():
    """alpha < beta: the game's P is the LQR P for r = alpha beta/(beta - alpha), on the augmented system too."""
    ref = Reference(Viviani(duration=4.0))
    alpha, beta = 0.002, 0.006
    r_eff = alpha * beta / (beta - alpha)
    _, _, _, k_game = _solve(ref, 200.0, alpha, beta, BLOCKS["both"], 4.0)
    _, _, _, k_lqr = _solve(ref, 200.0, r_eff, math.inf, BLOCKS["both"], 4.0)
    np.testing.assert_allclose(k_game, k_lqr * (r_eff / alpha), rtol=1e-9, atol=1e-12 * np.abs(k_game).max())


@pytest.mark.parametrize("name", ["integral", "both"])
def test_escape_is_detected_at_the_independently_integrated_time(name):
    """alpha > beta at hover: the augmented solve refuses, at the time scipy's DOP853 integration of the
    same augmented equation passes ||P|| = 1e7 (to one 5 ms step). The integral weight raises Q, so it
    escapes no later than the 10-state game; the lag filters the adversary's input too, so with both
    blocks the escape comes later (measured 0.40 s before t_f against 0.34 s)."""
    aug = BLOCKS[name]
    ref = Reference(Hover(position=(0.0, 0.0, 1.0), duration_s=5.0))
    with pytest.raises(GameEscapeError) as plain:
        plan_reference(ref, alpha=1.0, beta=0.1, rate_hz=200.0)
    with pytest.raises(GameEscapeError) as info:
        _solve(ref, 200.0, 1.0, 0.1, aug, 5.0)
    nom = nominal_trajectory(ref.sample(np.array([0.0])), G)
    aa, ba = augment_linearization(*game.linearize(nom.x, nom.u), aug)
    qw = aug.state_weight()
    n = aug.n_state

    def blow(tau, y):
        return np.abs(y).max() - 1e7

    blow.terminal = True
    rhs = lambda tau, y: game.riccati_rhs(y.reshape(n, n), aa[0], ba[0], 1.0 - 10.0, qw).ravel()  # noqa: E731
    sol = solve_ivp(rhs, (0.0, 5.0), np.zeros(n * n), method="DOP853", rtol=1e-10, atol=1e-12, events=blow)
    assert sol.status == 1
    assert abs((5.0 - info.value.t) - sol.t_events[0][0]) <= 0.0051
    if name == "integral":
        assert info.value.t >= plain.value.t - 1e-9  # backward in time: a later t is an earlier escape


def _closed_loop_offset(aug, k0, a, b, d_tau, seconds=60.0):
    """Integrate e_a' = A_a e_a + B_a (-K e_a + [d_tau, 0, 0, 0]) from rest; return e_a at the end."""
    aa, ba = augment_linearization(a, b, aug)
    closed = aa[0] - ba[0] @ k0
    dist = ba[0] @ np.array([d_tau, 0.0, 0.0, 0.0])
    sol = solve_ivp(
        lambda t, e: closed @ e + dist, (0.0, seconds), np.zeros(aug.n_state), method="LSODA", rtol=1e-10, atol=1e-12
    )
    assert sol.success
    return sol.y[:, -1]


@pytest.mark.parametrize("name", ["integral", "both"])
def test_integral_loop_removes_a_constant_thrust_bias(name):
    """A thrust bias of -0.5 m/s^2 (a hover throttle 5 % too low) at hover with the frozen long-horizon gains:
    the plain game settles 4.9 cm low (d/K_z, measured), the integral loop settles to e_z -> 0."""
    d_tau = -0.5
    ref = Reference(Hover(position=(0.0, 0.0, 1.0), duration_s=30.0))
    plain, _ = plan_reference(ref, alpha=0.01, beta=math.inf, rate_hz=100.0)
    nom = nominal_trajectory(ref.sample(np.array([0.0])), G)
    a, b = game.linearize(nom.x, nom.u)
    e_plain = _closed_loop_offset(Augmentation(), plain.K[0], a, b, d_tau)
    assert e_plain[2] == pytest.approx(d_tau / plain.K[0][0, 2], rel=1e-6)  # the static offset d / K_z
    assert e_plain[2] < -0.04
    aug = BLOCKS[name]
    _, _, _, k = _solve(ref, 100.0, 0.01, math.inf, aug, 30.0)
    e_int = _closed_loop_offset(aug, k[0], a, b, d_tau)
    assert abs(e_int[2]) < 1e-6 and np.abs(e_int[0:6]).max() < 1e-6
    # the integrator holds what cancels the bias: K_xi_z xi_z = d_tau
    assert k[0][0, 12] * e_int[12] == pytest.approx(d_tau, rel=1e-6)


def test_lag_feedforward_keeps_the_lagged_rates_on_the_nominal():
    """omega_c* = omega* + T omega*_dot: integrating omega_a' = (omega_c* - omega_a)/T from omega*(0)
    stays on omega* (to the difference error) where omega_c* = omega* lags by ~T omega*_dot."""
    ref = Reference(Viviani(duration=8.0))
    t = np.linspace(0.0, 8.0, 1601)
    nom = nominal_trajectory(ref.sample(t), G)
    aug = BLOCKS["rate_lag"]
    wc = lag_feedforward(t, nom.omega, aug)
    lag = np.asarray(LAG)

    def run(cmd):
        def rhs(tt, w):
            return (np.array([np.interp(tt, t, cmd[:, i]) for i in range(3)]) - w) / lag

        sol = solve_ivp(rhs, (0.0, 8.0), nom.omega[0], t_eval=t[::20], rtol=1e-9, atol=1e-12, max_step=0.005)
        return np.abs(sol.y.T - nom.omega[::20]).max()

    with_ff, without = run(wc), run(nom.omega)
    assert with_ff < 0.02 * without
