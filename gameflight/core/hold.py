"""The calm end: steady-state gains of the hover game at the final point (after the horizon).

The schedule's game has P(t_f) = 0, so its gains fall to zero at t_f while the
reference may still move (0.8 m/s at the end of the Viviani curve). Past the
horizon the controller switches to the *infinite-horizon* game at hover at the
final point (NOTES.md item 6 with P_dot = 0)::

    A^T P + P A - s P B B^T P + Q_w = 0,   s = 1/alpha - 1/beta,   K = (1/alpha) B^T P

with Q_w = diag(w_p I_3, I_7) (:data:`HOLD_POSITION_WEIGHT`; the paper's Q = I
leaves a 1 s time constant on the position whatever alpha), A, B of eq. (17) linearised
at hover (gameflight.core.game.linearize at
X_h = [p_f, 0, q(yaw_f)], U_h = [g, 0, 0, 0]), the schedule's alpha and beta
and, for an augmented schedule, its blocks and state weight (Q_w of
:mod:`gameflight.core.augment`). The reference after the horizon is
X_h: the final position, zero velocity, level at the final yaw; the nominal
input is hover. The vehicle is braked to rest by the feedback itself.

The quaternion error has 4 components but 3 degrees of freedom: the direction
d = [0, 0, q_h, 0...] (a change of |q|) has d^T A = 0 and d^T B = 0 at hover, an
uncontrollable mode at eigenvalue 0, so the 10-state ARE has no stabilising
solution. It is solved on the complement: with T (n, n-1) an orthonormal basis of
d's orthogonal complement, A_r = T^T A T, B_r = T^T B, Q_r = T^T Q_w T, and the
gains are K = K_r T^T (zero gain along d, which is second order in the attitude
error). The state layout is the schedule's (10 states, plus the augmented blocks).

Hold weight: ``weight_scale`` c >= 1 multiplies alpha and beta (alpha_h = c alpha,
beta_h = c beta, so the game stays solvable and keeps its robustness ratio);
the gains shrink about as c^(-1/2) to c^(-1/6) per channel. :func:`hold_for_schedule`
picks the smallest c in :data:`HOLD_SCALES` whose linear brake from the final state
spends at most :data:`MAX_BRAKE_SATURATION_S` outside the thrust band and body-rate
limits given (a clip of a few periods is harmless; a brake saturated for long is not
the loop the gains were designed for). All shipped missions keep c = 1: the
Viviani curve at alpha = 0.01 clips 54 ms, at alpha = 0.0005 (viviani_drag) 0.12 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gameflight.core import game, quat
from gameflight.core.augment import Augmentation, augment_linearization
from gameflight.core.state import N_STATE, P, Q
from gameflight.errors import InputError

__all__ = [
    "HoldGains",
    "hover_linearization",
    "solve_hold_game",
    "hold_for_schedule",
    "brake_saturation_s",
    "HOLD_SCALES",
    "HOLD_POSITION_WEIGHT",
    "MAX_BRAKE_SATURATION_S",
]

#: w_p, the hold's weight on the position error (1/m^2, the weights on v and q stay the paper's 1): with
#: Q = I the cheap-control limit leaves a pole at s = -1 per axis whatever alpha (the zero of e_p + e_v),
#: so a 2 s hold would end at e^-2 = 14 % of the error left after the brake; w_p moves it to about -sqrt(w_p)
HOLD_POSITION_WEIGHT = 9.0
#: hold weights tried, gentlest last (alpha and beta are multiplied by c)
HOLD_SCALES = (1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0)
#: longest time the linear brake from the final state may spend outside the limits (s); a clipped
#: command for a few periods is harmless, a brake that is saturated for long is not the linear loop
MAX_BRAKE_SATURATION_S = 0.2


@dataclass(frozen=True, eq=False)
class HoldGains:
    """The steady-state hold at the final point (module docstring).

    K : (4, n) gains, u = -K e (e = X - X_h and the augmented blocks, the schedule's layout)
    x_ref : (10,) X_h = [p_f (m), 0 (m/s), q(yaw_f)]
    u_ref : (4,) U_h = [g (m/s^2), 0, 0, 0 (rad/s)]
    P : (n, n) the ARE solution (zero rows and columns along the |q| direction)
    alpha, beta : the hold game's weights (the schedule's times ``weight_scale``)
    weight_scale : c (1: the schedule's own alpha and beta)
    """

    K: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    P: np.ndarray
    alpha: float
    beta: float
    weight_scale: float = 1.0

    def meta(self) -> dict:
        """A JSON-able summary (for reports and logs)."""
        return {
            "alpha": self.alpha,
            "beta": "inf" if math.isinf(self.beta) else self.beta,
            "weight_scale": self.weight_scale,
            "p_enu_m": [float(x) for x in self.x_ref[P]],
            "yaw_deg": float(np.degrees(quat.yaw_of(self.x_ref[Q]))),
            "gain_max_abs": float(np.max(np.abs(self.K))),
        }


def hover_linearization(p_m: np.ndarray, yaw_rad: float, g: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """X_h (10,), U_h (4,) and A (10, 10), B (10, 4) of eq. (17) at hover: returns (x_h, u_h, (a, b))."""
    x_h = np.zeros(N_STATE)
    x_h[P] = p_m
    x_h[Q] = quat.quat_from_yaw(float(yaw_rad))
    u_h = np.array([float(g), 0.0, 0.0, 0.0])
    a, b = game.linearize(x_h[None], u_h[None])
    return x_h, u_h, (a[0], b[0])


def solve_hold_game(
    a: np.ndarray, b: np.ndarray, q_h: np.ndarray, alpha: float, beta: float, q_weight: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """K (4, n) and P (n, n) of the infinite-horizon game at hover (module docstring), A (n, n), B (n, 4).

    ``q_h`` (4,) is the hover quaternion (its direction in the quaternion rows is removed).
    """
    n = a.shape[0]
    s = game.game_weight(alpha, beta)
    d = np.zeros(n)
    d[Q] = q_h / np.linalg.norm(q_h)
    # orthonormal basis of d's complement: the last n-1 left singular vectors of d
    u_svd, _, _ = np.linalg.svd(d[:, None], full_matrices=True)
    t_basis = u_svd[:, 1:]
    a_r = t_basis.T @ a @ t_basis
    b_r = t_basis.T @ b
    q_w = np.eye(n) if q_weight is None else np.asarray(q_weight, dtype=float)
    q_r = t_basis.T @ q_w @ t_basis
    try:
        p_r = solve_care(a_r, b_r @ b_r.T * s, q_r)
    except np.linalg.LinAlgError as exc:  # e.g. alpha = 1e300: the weight 1/alpha underflows, nothing is controlled
        raise InputError(
            f"the hold at the final point has no stabilising gains for alpha = {alpha:g}, beta = {beta:g} "
            f"(game weight {s:.3g}): choose a smaller game.alpha ({exc})"
        ) from exc
    p = t_basis @ (0.5 * (p_r + p_r.T)) @ t_basis.T
    k = (b.T @ p) / alpha
    return k, p


def solve_care(a: np.ndarray, g: np.ndarray, q: np.ndarray, newton_steps: int = 3) -> np.ndarray:
    """The stabilising solution P of ``A'P + PA - P G P + Q = 0`` (G = B R^-1 B', symmetric), numpy only.

    The stable invariant subspace of the Hamiltonian ``[[A, -G], [-Q, -A']]`` (its eigenvectors of the n
    eigenvalues left of the imaginary axis, ``P = V2 V1^-1``), then Newton-Kleinman steps, each a Lyapunov
    equation of the closed loop solved as one linear system (Kronecker form; n is 9-15 here): what
    ``scipy.linalg.solve_continuous_are`` returns (tests/test_hold.py compares the two), without importing
    scipy.linalg (0.3-0.7 s of every command's start). Raises ``numpy.linalg.LinAlgError`` when there is no
    stabilising solution (an eigenvalue on the imaginary axis, or the subspace is not a graph).
    """
    n = a.shape[0]
    h = np.block([[a, -g], [-q, -a.T]])
    w, v = np.linalg.eig(h)
    stable = np.argsort(w.real)[:n]
    if not np.all(w.real[stable] < 0.0) or np.any(np.abs(w.real[stable]) < 1e-12 * max(1.0, np.abs(w).max())):
        raise np.linalg.LinAlgError("the Hamiltonian has eigenvalues on the imaginary axis: no stabilising solution")
    v1, v2 = v[:n, stable], v[n:, stable]
    p = np.real(np.linalg.solve(v1.T, v2.T).T)
    p = 0.5 * (p + p.T)
    eye = np.eye(n)
    for _ in range(newton_steps):  # (A - G P)' X + X (A - G P) = -(Q + P G P)
        acl = a - g @ p
        lyap = np.kron(eye, acl.T) + np.kron(acl.T, eye)
        rhs = -(q + p @ g @ p)
        x = np.linalg.solve(lyap, rhs.reshape(-1, order="F")).reshape(n, n, order="F")
        p = 0.5 * (x + x.T)
    return p


def brake_saturation_s(k, u_h, a, b, e0, limits, horizon_s=4.0, dt=0.002) -> float:
    """Time (s) the linear closed loop e_dot = (A - B K) e from e0 spends with U_h - K e outside the
    limits' thrust band or body-rate box (forward Euler at dt over horizon_s)."""
    acl = a - b @ k
    e = np.array(e0, dtype=float)
    lim = np.asarray(limits.omega_max, dtype=float)
    out = 0
    for _ in range(int(round(horizon_s / dt))):
        u = u_h - k @ e
        out += int(not (limits.tau_min <= u[0] <= limits.tau_max) or bool(np.any(np.abs(u[1:4]) > lim)))
        e = e + dt * (acl @ e)
    return out * dt


def hold_for_schedule(
    schedule, limits=None, scale: float | None = None, position_weight: float = HOLD_POSITION_WEIGHT
) -> HoldGains | None:
    """The hold at the final point of a schedule, or None when its meta lacks alpha, beta or gravity.

    Parameters
    ----------
    schedule : :class:`gameflight.core.schedule.Schedule` (meta ``alpha``, ``beta``, ``gravity_m_s2``)
    limits : optional :class:`gameflight.core.controller.CommandLimits`; with it the gentlest needed
        weight of :data:`HOLD_SCALES` is chosen so that the linear brake from the final state
        (the error X*(t_f) - X_h, the integrator and rate-lag states at zero) spends at most
        :data:`MAX_BRAKE_SATURATION_S` outside the thrust band and the body-rate limits; without it c = 1.
    scale : force the hold weight c (overrides the search).
    position_weight : w_p, the weight on e_p in Q_w (1/m^2; the paper's is 1), :data:`HOLD_POSITION_WEIGHT`.
    """
    meta = schedule.meta
    try:
        alpha = float(meta["alpha"])
        beta = float(meta["beta"])
        g = float(meta["gravity_m_s2"])
    except (KeyError, TypeError, ValueError):
        return None
    x_f = schedule.x_nom[-1]
    yaw_f = float(quat.yaw_of(x_f[Q]))
    x_h, u_h, (a10, b10) = hover_linearization(x_f[P], yaw_f, g)
    aug: Augmentation = schedule.augmentation
    a_a, b_a = augment_linearization(a10, b10, aug)
    a_a, b_a = a_a[0], b_a[0]
    q_w = aug.state_weight()
    q_w[0:3, 0:3] *= float(position_weight)
    e0 = np.zeros(aug.n_state)
    e0[0:N_STATE] = x_f - x_h
    if x_f[Q] @ x_h[Q] < 0.0:
        e0[Q] = -x_f[Q] - x_h[Q]
    scales = (float(scale),) if scale is not None else (HOLD_SCALES if limits is not None else (1.0,))
    hold = None
    for c in scales:
        k, p = solve_hold_game(a_a, b_a, x_h[Q], c * alpha, c * beta, q_w)
        hold = HoldGains(K=k, x_ref=x_h, u_ref=u_h, P=p, alpha=c * alpha, beta=c * beta, weight_scale=c)
        if limits is None or scale is not None:
            break
        if brake_saturation_s(k, u_h, a_a, b_a, e0, limits) <= MAX_BRAKE_SATURATION_S:
            break
    return hold
