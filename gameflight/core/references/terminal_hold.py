"""Terminal hold: brake a reference to rest, then hover (NOTES.md, P(t_f) = 0)."""

from __future__ import annotations

from dataclasses import dataclass
from math import factorial

import numpy as np

from gameflight.core.references.base import (
    N_LEVELS,
    PositionPath,
    Reference,
    YawPolicy,
    cost_hessian,
    falling,
    flat_times,
    frozen,
    number,
    poly_levels,
    positive,
    shaped,
    solve_kkt,
)
from gameflight.errors import InputError

#: default bound on the peak acceleration of the braking segment (m/s^2)
BRAKE_MAX_ACC_M_S2 = 2.0


def _brake_coeffs(start: np.ndarray, span_s: float, degree: int, n_end: int, cost_order: int) -> np.ndarray:
    """A polynomial that leaves given derivatives and comes to rest, with a free end value.

    Ascending coefficients c (degree+1, m) in tau = (t - t_0) / span_s of the
    polynomial with d^k/dt^k = start[k] at tau = 0 (k = 0..len(start)-1),
    d^k/dt^k = 0 at tau = 1 (k = 1..n_end), the end value free, minimising
    int_0^1 (d^cost_order c / dtau^cost_order)^2 dtau (KKT, exact).
    """
    start = np.asarray(start, dtype=float)
    powers = np.arange(degree + 1)
    rows, rhs = [], []
    for k in range(start.shape[0]):
        row = np.zeros(degree + 1)
        row[k] = 1.0
        rows.append(row)
        rhs.append(start[k] * span_s**k / factorial(k))
    for k in range(1, n_end + 1):
        rows.append(falling(powers, k))
        rhs.append(np.zeros(start.shape[1]))
    return solve_kkt(cost_hessian(degree, cost_order), np.array(rows), np.array(rhs), "terminal hold")


@dataclass(frozen=True, eq=False)
class _BrakedPath(PositionPath):
    """The base path on [.., end_s], a degree-9 braking polynomial for brake_s, then a hover."""

    base: PositionPath
    end_s: float
    brake_s: float
    hold_s: float
    coeffs: np.ndarray | None  #: (10, 3) in tau = (t - end_s) / brake_s, or None without a brake
    final_position: np.ndarray  #: (3,), m

    @property
    def duration(self) -> float:
        return self.end_s + self.brake_s + self.hold_s

    def derivatives(self, t):
        t, shape = flat_times(t)
        levels = [np.zeros((t.shape[0], 3)) for _ in range(N_LEVELS)]
        levels[0][:] = self.final_position
        on_base = t <= self.end_s
        if np.any(on_base):
            for out, lv in zip(levels, self.base.derivatives(t[on_base])):
                out[on_base] = lv
        braking = (t > self.end_s) & (t <= self.end_s + self.brake_s)
        if self.coeffs is not None and np.any(braking):
            tau = (t[braking] - self.end_s) / self.brake_s
            for out, lv in zip(levels, poly_levels(self.coeffs, tau, self.brake_s)):
                out[braking] = lv
        return shaped(levels, shape)


@dataclass(frozen=True, eq=False)
class _BrakedYaw(YawPolicy):
    """The base yaw policy up to end_s, then a degree-6 polynomial that brakes the yaw rate, then constant."""

    base: YawPolicy
    end_s: float
    brake_s: float
    coeffs: np.ndarray | None  #: (7, 1), yaw change from psi(end_s), in tau = (t - end_s) / brake_s
    end_vel: np.ndarray  #: base path velocity at end_s, (3,)
    end_acc: np.ndarray

    def yaw(self, t, vel, acc):
        t = np.atleast_1d(np.asarray(t, dtype=float)).reshape(-1)
        vel = np.asarray(vel, dtype=float).reshape(-1, 3)
        acc = np.asarray(acc, dtype=float).reshape(-1, 3)
        on_base = t <= self.end_s
        # sample the base policy together with end_s, so psi(end_s) is on the same branch as the samples
        yaw_b, rate_b = self.base.yaw(
            np.concatenate([t[on_base], [self.end_s]]),
            np.concatenate([vel[on_base], self.end_vel[None]]),
            np.concatenate([acc[on_base], self.end_acc[None]]),
        )
        yaw_b, rate_b = np.asarray(yaw_b, dtype=float).reshape(-1), np.asarray(rate_b, dtype=float).reshape(-1)
        psi_end = yaw_b[-1]
        yaw = np.empty(t.shape)
        rate = np.zeros(t.shape)
        yaw[on_base], rate[on_base] = yaw_b[:-1], rate_b[:-1]
        after = ~on_base
        if self.coeffs is None:
            yaw[after] = psi_end
            return yaw, rate
        tau = np.clip((t[after] - self.end_s) / self.brake_s, 0.0, 1.0)
        lv = poly_levels(self.coeffs, tau, self.brake_s, n_levels=2)
        yaw[after] = psi_end + lv[0][:, 0]
        rate[after] = np.where(t[after] <= self.end_s + self.brake_s, lv[1][:, 0], 0.0)
        return yaw, rate


@dataclass(frozen=True)
class TerminalHold(Reference):
    """A reference extended by :func:`with_terminal_hold`: original, braking segment, hover.

    ``duration = reference_end_s + brake_s + hold_s``.
    """

    reference_end_s: float = 0.0  #: s, duration of the original reference
    brake_s: float = 0.0  #: s, length of the braking segment (0 if the reference ended at rest)
    hold_s: float = 0.0  #: s, length of the final hover
    original: Reference | None = None


def with_terminal_hold(
    reference: Reference,
    hold_s: float,
    brake_s: float | None = None,
    max_brake_acc_m_s2: float = BRAKE_MAX_ACC_M_S2,
) -> TerminalHold:
    """Extend a reference by a hover at its final point (NOTES.md, P(t_f) = 0).

    The game Riccati equation ends at P(t_f) = 0, so the gains fall to zero at
    the end of the horizon; extending the horizon with a hover keeps the end of
    the reference under feedback.

    If the reference ends moving (velocity, acceleration, jerk or yaw rate not
    zero at T = ``reference.duration``; Viviani ends at about 0.88 m/s), a
    braking segment of ``brake_s`` comes first: per axis the degree-9
    polynomial that matches position, velocity, acceleration, jerk and snap at
    T, has zero velocity, acceleration, jerk and snap at T + brake_s, and whose
    free end point minimises the integrated squared snap of the segment (KKT,
    exact). The yaw brakes alongside with the degree-6 polynomial matching yaw,
    yaw rate and yaw acceleration at T (the last from a one-sided second-order
    difference of the yaw rate, step 1 ms), with zero rate, acceleration and
    yaw jerk at the end, its free end value minimising the integrated squared
    yaw jerk; then it holds that constant. A reference that ends at rest gets
    no brake (``brake_s = 0``) unless one is asked for.

    Parameters
    ----------
    reference : Reference
    hold_s : float
        Length of the final hover, s (>= 0).
    brake_s : float, optional
        Length of the braking segment, s. Default: 0 if the reference ends at
        rest, else the shortest of 1 s * 1.1^k (k = 0..47, 1 s to 88 s) whose peak
        acceleration |a| over the segment is at most
        max(``max_brake_acc_m_s2``, |a(T)|); if none is, the one with the
        smallest peak (the search stops at the first span whose fit is
        ill-conditioned: longer ones only get worse). A fast closed curve (a
        figure-eight, circle or Viviani curve ending at full speed, its jerk
        and snap matched) may never meet the bound; it gets that smallest-peak
        brake, and the planner's own checks judge its feasibility.
    max_brake_acc_m_s2 : float
        The peak-acceleration bound of that rule, m/s^2.

    Returns
    -------
    TerminalHold
        A Reference with ``duration = T + brake_s + hold_s`` and the attributes
        ``reference_end_s`` (= T), ``brake_s`` and ``hold_s``.
    """
    if not isinstance(reference, Reference):
        raise InputError(f"terminal hold: expected a Reference, got {type(reference).__name__}")
    hold = number("terminal hold hold_s", hold_s, "s")
    if hold < 0.0:
        raise InputError(f"terminal hold hold_s must be >= 0 s, got {hold_s!r}")
    a_max = positive("terminal hold max_brake_acc_m_s2", max_brake_acc_m_s2, "m/s^2")
    end = reference.duration
    h = 1e-3
    s = reference.sample(np.array([end - 2 * h, end - h, end]))
    start = np.stack([s.pos[-1], s.vel[-1], s.acc[-1], s.jerk[-1], s.snap[-1]])  # (5, 3)
    yaw_rate = s.yaw_rate[-1]
    yaw_acc = (3.0 * s.yaw_rate[-1] - 4.0 * s.yaw_rate[-2] + s.yaw_rate[-3]) / (2.0 * h)
    moving = bool(np.max(np.abs(start[1:4])) > 1e-7 or abs(yaw_rate) > 1e-7)
    if brake_s is None:
        brake = _auto_brake_s(start, a_max) if moving else 0.0
    else:
        brake = number("terminal hold brake_s", brake_s, "s")
        if brake < 0.0 or (brake == 0.0 and moving):
            raise InputError(
                f"terminal hold brake_s must be > 0 s: the reference ends moving "
                f"(|v| = {np.linalg.norm(start[1]):.3g} m/s, yaw rate {yaw_rate:.3g} rad/s), got {brake_s!r}"
            )
    if brake > 0.0:
        coeffs = frozen(_brake_coeffs(start, brake, degree=9, n_end=4, cost_order=4))
        yaw_coeffs = frozen(
            _brake_coeffs(np.array([[0.0], [yaw_rate], [yaw_acc]]), brake, degree=6, n_end=3, cost_order=3)
        )
        final = frozen(coeffs.sum(axis=0))
    else:
        coeffs = yaw_coeffs = None
        final = frozen(start[0])
    path_ = _BrakedPath(base=reference.path, end_s=end, brake_s=brake, hold_s=hold, coeffs=coeffs, final_position=final)
    policy = _BrakedYaw(
        base=reference.bound_yaw_policy,
        end_s=end,
        brake_s=brake,
        coeffs=yaw_coeffs,
        end_vel=frozen(start[1]),
        end_acc=frozen(start[2]),
    )
    return TerminalHold(
        path=path_, yaw_policy=policy, reference_end_s=end, brake_s=brake, hold_s=hold, original=reference
    )


def _auto_brake_s(start: np.ndarray, a_max: float) -> float:
    """The default braking time of :func:`with_terminal_hold` (see there)."""
    limit = max(a_max, float(np.linalg.norm(start[2]))) * (1.0 + 1e-9)
    tau = np.linspace(0.0, 1.0, 201)
    best, best_peak = None, np.inf
    for k in range(48):
        span = 1.1**k
        try:
            coeffs = _brake_coeffs(start, span, degree=9, n_end=4, cost_order=4)
        except InputError:
            # the fit's right-hand side grows as span^4 (snap): past some span it is ill-conditioned, and
            # longer spans only worsen it; a start whose jerk and snap alone exceed the bound (a fast closed
            # curve: the figure-eight at 6 s) never meets it, so stop here with the smallest peak so far
            if best is None:
                raise
            break
        peak = float(np.max(np.linalg.norm(poly_levels(coeffs, tau, span, n_levels=3)[2], axis=1)))
        if peak <= limit:
            return span
        if peak < best_peak:
            best, best_peak = span, peak
    return best
