"""The game Riccati solver against independent integrations and closed forms (NOTES.md items 6-7)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import solve_continuous_are

from gameflight.core import game
from gameflight.core.flatness import nominal_trajectory
from gameflight.core.references import Reference
from gameflight.core.references.hover import Hover
from gameflight.core.references.viviani import Viviani
from gameflight.core.state import G_STANDARD
from gameflight.errors import GameEscapeError
from gameflight.planner import critical_beta, linearization_along, plan_reference

G = G_STANDARD


def _independent_p(ref, alpha, beta, tf, times):
    """The same equation integrated by scipy (DOP853, 100 unknowns, A and B evaluated at each call)."""
    s = 1.0 / alpha - (0.0 if math.isinf(beta) else 1.0 / beta)

    def rhs(tau, y):
        nom = nominal_trajectory(ref.sample(np.array([tf - tau])), G)
        a, b = game.linearize(nom.x, nom.u)
        p = y.reshape(10, 10)
        return game.riccati_rhs(p, a[0], b[0], s).ravel()

    sol = solve_ivp(rhs, (0.0, tf), np.zeros(100), method="DOP853", rtol=1e-11, atol=1e-12, dense_output=True)
    return np.array([sol.sol(tf - t).reshape(10, 10) for t in times])


@pytest.mark.parametrize("alpha,beta", [(0.01, math.inf), (0.0005, 0.001)], ids=["lqr", "game"])
def test_riccati_matches_independent_integration(alpha, beta):
    """P on the schedule grid equals a tight adaptive integration to 1e-6 relative (6 s of the Viviani curve)."""
    ref = Reference(Viviani(duration=6.0))
    sched, summary = plan_reference(ref, alpha=alpha, beta=beta, rate_hz=200.0, g=G)
    times = np.array([0.0, 1.0, 2.5, 4.0, 5.5, 5.9])
    p_ref = _independent_p(ref, alpha, beta, 6.0, times)
    nom = nominal_trajectory(ref.sample(times), G)
    _, b = game.linearize(nom.x, nom.u)
    k_ref = game.gains(p_ref, b, alpha)
    idx = np.rint(times * 200).astype(int)
    rel = np.abs(sched.K[idx] - k_ref).max() / np.abs(k_ref).max()
    assert rel < 1e-6


def test_p_is_symmetric_positive_semidefinite_and_zero_at_tf():
    ref = Reference(Viviani())
    t = np.linspace(0, 16, 3201)
    nom = nominal_trajectory(ref.sample(t), G)
    sol = game.solve_game_riccati(t, linearization_along(ref, G, nom.x[:, 6:10], t), 0.0005, 0.001)
    np.testing.assert_array_equal(sol.P[-1], 0.0)
    np.testing.assert_allclose(sol.P, np.transpose(sol.P, (0, 2, 1)), atol=0)
    eig = np.linalg.eigvalsh(sol.P[::50])
    assert eig.min() > -1e-9 * eig.max()  # alpha < beta: P is a cost-to-go, never negative


def test_single_step_update_keeps_symmetry_without_forcing():
    """The Magnus update itself preserves symmetry (the explicit symmetrisation only removes round-off)."""
    ref = Reference(Viviani(duration=1.0))
    t = np.linspace(0, 1.0, 201)
    nom = nominal_trajectory(ref.sample(t), G)
    lin = linearization_along(ref, G, nom.x[:, 6:10], t)
    p = game.solve_game_riccati(t, lin, 0.01, math.inf).P[100]
    a1, b1 = lin(np.array([0.5 - 0.001]))
    # one more step by hand, without symmetrising
    from scipy.linalg import expm

    h = game._hamiltonians(a1, b1, 100.0)[0]
    phi = expm(0.005 * h)
    x = phi[:10, :10] + phi[:10, 10:] @ p
    y = phi[10:, :10] + phi[10:, 10:] @ p
    p_next = np.linalg.solve(x.T, y.T).T
    assert np.abs(p_next - p_next.T).max() < 1e-10 * np.abs(p_next).max()


@pytest.mark.parametrize(
    "alpha,beta", [(0.01, math.inf), (0.0005, 0.001), (0.2, 0.5)], ids=["lqr", "paper-game", "mild-game"]
)
def test_hover_gains_converge_to_algebraic_riccati_of_reduced_system(alpha, beta):
    """At hover, the 9 states other than q0 form a controllable LTI system decoupled from q0's error.

    A long horizon then makes K(0) equal (1/alpha) B^T P_are, with P_are the
    algebraic Riccati solution of that system for the weight r = alpha beta / (beta - alpha)
    (beta = inf: r = alpha). This pins the game, and beta = inf as the LQR case,
    to scipy's independent ARE solver.
    """
    ref = Reference(Hover(position=(0.0, 0.0, 1.0), duration_s=40.0))
    sched, _ = plan_reference(ref, alpha=alpha, beta=beta, rate_hz=100.0, g=G)
    nom = nominal_trajectory(ref.sample(np.array([0.0])), G)
    a, b = game.linearize(nom.x, nom.u)
    keep = [0, 1, 2, 3, 4, 5, 7, 8, 9]
    a_r, b_r = a[0][np.ix_(keep, keep)], b[0][keep]
    r_eff = alpha if math.isinf(beta) else alpha * beta / (beta - alpha)
    p_are = solve_continuous_are(a_r, b_r, np.eye(9), r_eff * np.eye(4))
    k_are = b_r.T @ p_are / alpha
    np.testing.assert_allclose(sched.K[0][:, keep], k_are, rtol=1e-6, atol=1e-8 * np.abs(k_are).max())


def test_game_equals_lqr_with_effective_weight():
    """With alpha < beta the game P equals the LQR P for weight alpha beta/(beta - alpha); gains scale by r/alpha."""
    ref = Reference(Viviani(duration=4.0))
    alpha, beta = 0.002, 0.006
    r_eff = alpha * beta / (beta - alpha)
    k_game, _ = plan_reference(ref, alpha=alpha, beta=beta, rate_hz=200.0)
    k_lqr, _ = plan_reference(ref, alpha=r_eff, beta=math.inf, rate_hz=200.0)
    np.testing.assert_allclose(k_game.K, k_lqr.K * (r_eff / alpha), rtol=1e-9, atol=1e-12)


def _independent_escape_time(ref, alpha, beta, tf):
    """Backward time at which scipy's integration of the full equation passes ||P|| = 1e7."""
    s = 1.0 / alpha - 1.0 / beta

    def rhs(tau, y):
        nom = nominal_trajectory(ref.sample(np.array([tf - tau])), G)
        a, b = game.linearize(nom.x, nom.u)
        return game.riccati_rhs(y.reshape(10, 10), a[0], b[0], s).ravel()

    def blow(tau, y):
        return np.abs(y).max() - 1e7

    blow.terminal = True
    sol = solve_ivp(rhs, (0.0, tf), np.zeros(100), method="DOP853", rtol=1e-10, atol=1e-12, events=blow)
    assert sol.status == 1, "the independent integration did not escape"
    return float(sol.t_events[0][0])


def test_escape_is_refused_at_the_independently_integrated_time():
    """alpha > beta at hover: the solver refuses, naming alpha, beta and the time of the escape.

    The time agrees with scipy's integration of the same equation (to one 5 ms step;
    1e7 vs 1e9 differ by microseconds near a pole). A closed form bounds it too: the
    yaw block alone is the scalar dp/dtau = 1 + (|s|/4) p^2, whose solution
    tan(sqrt(c) tau)/sqrt(c), c = |s|/4, escapes at tau* = pi/(2 sqrt(c)) = pi/3 for
    s = -9; coupled blocks can only escape sooner.
    """
    ref = Reference(Hover(position=(0.0, 0.0, 1.0), duration_s=5.0))
    with pytest.raises(GameEscapeError) as info:
        plan_reference(ref, alpha=1.0, beta=0.1, rate_hz=200.0)
    exc = info.value
    assert exc.alpha == 1.0 and exc.beta == 0.1
    assert "alpha = 1, beta = 0.1" in str(exc) and "no saddle point" in str(exc)
    tau_detected = 5.0 - exc.t
    tau_scipy = _independent_escape_time(ref, 1.0, 0.1, 5.0)
    assert abs(tau_detected - tau_scipy) <= 0.0051
    assert tau_detected < math.pi / 3


def test_yaw_block_escapes_at_the_closed_form_time():
    """The yaw block alone (q3, driven by w_z only at hover) escapes at pi / (2 sqrt(c))."""
    t = np.linspace(0.0, 3.0, 601)
    ref = Reference(Hover(position=(0.0, 0.0, 1.0), duration_s=3.0))

    def yaw_only(times):
        a, b = linearization_along(ref, G)(times)
        keep = np.zeros((10,), bool)
        keep[9] = True
        a = a * np.outer(keep, keep)  # cut every coupling but q3's own
        b = b * keep[:, None]
        return a, b

    with pytest.raises(GameEscapeError) as info:
        game.solve_game_riccati(t, yaw_only, 1.0, 0.1)
    # P's other diagonal entries grow only linearly (dp/dtau = 1), so only q3 can escape
    assert abs((3.0 - info.value.t) - math.pi / 3) <= 0.0051


def test_short_horizon_with_alpha_above_beta_is_solvable():
    """Condition (20): alpha > beta can still have a saddle point when the horizon is short enough."""
    ref = Reference(Hover(position=(0.0, 0.0, 1.0), duration_s=0.25))  # escape needs ~0.34 s
    sched, summary = plan_reference(ref, alpha=1.0, beta=0.1, rate_hz=200.0)
    assert "alpha/beta = 10 > 1" in summary.solvability
    assert np.all(np.isfinite(sched.K))


def test_critical_beta_brackets_the_escape():
    """The bisection's beta is solvable and a slightly smaller one escapes."""
    ref = Reference(Hover(position=(0.0, 0.0, 1.0), duration_s=2.0))
    beta_c = critical_beta(ref, alpha=1.0, rate_hz=50.0, iterations=12)
    plan_reference(ref, alpha=1.0, beta=beta_c, rate_hz=50.0)
    with pytest.raises(GameEscapeError):
        plan_reference(ref, alpha=1.0, beta=beta_c * 0.98, rate_hz=50.0)
    # coupled blocks escape sooner than the yaw block alone, which for tau* = 2 s needs
    # c = (pi/4)^2, i.e. 1/beta = 1 + 4c: the critical beta lies above that
    assert beta_c > 1.0 / (1.0 + 4 * (math.pi / 4) ** 2)
    assert beta_c < 1.0


@pytest.mark.parametrize(
    "alpha,beta", [(0.0, 1.0), (-1.0, 1.0), (math.nan, 1.0), (1.0, 0.0), (1.0, math.nan), (math.inf, 1.0)]
)
def test_bad_game_parameters_are_refused(alpha, beta):
    with pytest.raises(ValueError, match="game.(alpha|beta)"):
        game.game_weight(alpha, beta)


@pytest.mark.parametrize("scale", [1e-3, 0.1, 0.3, 0.6, 1.5, 4.0, 40.0])
def test_batched_expm_matches_scipy_on_every_branch(scale):
    """Taylor (small norms), Pade 3-9 and scaling-and-squaring all agree with scipy.linalg.expm."""
    from scipy.linalg import expm

    from gameflight.core.expm import expm_stack

    rng = np.random.default_rng(7)
    a = rng.standard_normal((6, 20, 20))
    a *= scale / np.abs(a).sum(axis=-2).max()
    ours = expm_stack(a)
    ref = np.stack([expm(x) for x in a])
    np.testing.assert_allclose(ours, ref, rtol=1e-12, atol=1e-13 * np.abs(ref).max())


def test_sampled_loop_radius_matches_an_independent_computation():
    """At hover (LTI) the ZOH closed loop is exp(A dt) - int exp(A s) ds B K; scipy gives the same radius."""
    from scipy.integrate import quad_vec
    from scipy.linalg import expm

    from gameflight.planner import sampled_loop_radius

    ref = Reference(Hover(position=(0.0, 0.0, 1.0), duration_s=30.0))
    sched, summary = plan_reference(ref, alpha=0.0005, beta=0.001, rate_hz=200.0)
    nom = nominal_trajectory(ref.sample(np.array([0.0])), G)
    a, b = game.linearize(nom.x, nom.u)
    dt = 0.005
    gamma = quad_vec(lambda s: expm(a[0] * s) @ b[0], 0.0, dt, epsabs=1e-14)[0]
    closed = expm(a[0] * dt) - gamma @ sched.K[0]
    keep = [0, 1, 2, 3, 4, 5, 7, 8, 9]  # at hover q* = [1,0,0,0]: the subspace e_q0 = 0
    rho_ref = np.abs(np.linalg.eigvals(closed[np.ix_(keep, keep)])).max()
    rho, _ = sampled_loop_radius(sched.t[:1000], sched.x_nom, a.repeat(1000, 0), b.repeat(1000, 0), sched.K[:1000], dt)
    assert rho == pytest.approx(rho_ref, rel=1e-9)
    assert rho < 1.0 and summary.sampled_loop_radius < 1.0


def test_plan_refuses_gains_too_fast_for_the_control_rate(tmp_path):
    """alpha = beta: the game term vanishes and the gains (1/alpha) B^T P are far too fast for 200 Hz."""
    from conftest import ROOT, run_gameflight

    text = (ROOT / "missions" / "viviani.yaml").read_text().replace("beta: .inf", "beta: 0.01")
    text = text.replace("../configs/vehicles/quad_690g.yaml", (ROOT / "configs/vehicles/quad_690g.yaml").as_posix())
    m = tmp_path / "eq.yaml"
    m.write_text(text)
    res = run_gameflight("plan", m, "-o", tmp_path / "eq.npz")
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "too fast for a 200 Hz loop" in res.stderr and "spectral radius" in res.stderr
    assert not (tmp_path / "eq.npz").exists()
