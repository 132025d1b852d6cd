"""Yaw policies beside :class:`~gameflight.core.references.base.ConstantYaw`: through given samples,
along the velocity."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gameflight.core.references.base import (
    PositionPath,
    YawPolicy,
    as_times,
    frozen,
    number,
)
from gameflight.errors import InputError


@dataclass(frozen=True, eq=False)
class GivenYaw(YawPolicy):
    """Yaw through given (time, yaw) samples: a cubic spline (C^2) of the unwrapped yaw.

    The samples are unwrapped (``numpy.unwrap``) before fitting, so a yaw given
    as 3.1, -3.1 turns by 0.08 rad, not by 6.2. With ``end_rates_zero`` (the
    default) the spline is clamped: zero yaw rate at the first and last sample,
    so holding the end values outside the samples keeps the rate continuous;
    otherwise it uses not-a-knot ends (a sampled yaw that is still turning).
    Outside [t_first, t_last] the yaw holds its end value with zero rate.
    Yaw in rad about world z from world x, rate in rad/s; at least 2 samples.
    """

    times_s: tuple[float, ...]
    yaw_rad: tuple[float, ...]
    end_rates_zero: bool = True

    def __post_init__(self):

        t = as_times("given yaw", self.times_s, 2)
        try:
            psi = np.asarray(self.yaw_rad, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"given yaw: yaw values must be numbers in rad, got {self.yaw_rad!r}") from None
        if psi.shape != t.shape:
            raise InputError(f"given yaw: {t.shape[0]} times but {psi.size} yaw values")
        if not np.all(np.isfinite(psi)):
            raise InputError("given yaw: yaw values must be finite")
        psi = np.unwrap(psi)
        object.__setattr__(self, "times_s", tuple(float(x) for x in t))
        object.__setattr__(self, "yaw_rad", tuple(float(x) for x in psi))
        from scipy.interpolate import CubicSpline  # lazily: scipy.interpolate is ~1 s of a cold start

        spline = CubicSpline(t, psi, bc_type="clamped" if self.end_rates_zero else "not-a-knot")
        object.__setattr__(self, "_t", frozen(t))
        object.__setattr__(self, "_spline", spline)
        object.__setattr__(self, "_rate", spline.derivative(1))

    def yaw(self, t, vel, acc):
        t = np.asarray(t, dtype=float)
        tc = np.clip(t, self._t[0], self._t[-1])
        rate = np.where((t < self._t[0]) | (t > self._t[-1]), 0.0, self._rate(tc))
        return np.asarray(self._spline(tc), dtype=float), np.asarray(rate, dtype=float)


@dataclass(frozen=True)
class VelocityYaw(YawPolicy):
    """Yaw along the horizontal velocity::

        psi = atan2(v_y, v_x) + offset_rad
        psi_dot = (v_x a_y - v_y a_x) / (v_x^2 + v_y^2)

    (world frame z up; rad, rad/s). Where the horizontal speed is at or below
    ``min_speed_m_s`` the heading is undefined: there the yaw holds the value
    of the last sample (in time order) that was faster, with zero rate; samples
    before the first fast one take the first fast sample's yaw (so a path that
    starts at rest already points where it will go), and if no sample is fast
    the yaw is ``offset_rad``. The yaw is unwrapped over the samples of one
    call, in time order: between consecutive fast samples the 2 pi branch is the
    one nearest the trapezoidal integral of the rate, across a slow stretch the
    one nearest the held value (the smallest turn).

    Called directly, ``yaw`` only knows the samples it is given, so two calls
    may differ by 2 pi or in the held values. Inside a :class:`Reference` the
    policy is bound to its path (:meth:`bind`) and the yaw is a function of
    time alone: the path is scanned once at 200 Hz (see :class:`_PathVelocityYaw`),
    each slow stretch holds the yaw at the exact instant (bisection) the speed
    fell to ``min_speed_m_s`` (or, for a path that starts slow, the instant it
    first exceeds it), and every fast sample takes the 2 pi branch nearest the
    scanned yaw.
    """

    offset_rad: float = 0.0
    min_speed_m_s: float = 0.05

    def __post_init__(self):
        object.__setattr__(self, "offset_rad", number("velocity yaw offset_rad", self.offset_rad, "rad"))
        speed = number("velocity yaw min_speed_m_s", self.min_speed_m_s, "m/s")
        if speed < 0.0:
            raise InputError(f"velocity yaw min_speed_m_s must be >= 0, got {speed!r}")
        object.__setattr__(self, "min_speed_m_s", speed)

    def yaw(self, t, vel, acc):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        vel = np.asarray(vel, dtype=float).reshape(-1, 3)
        acc = np.asarray(acc, dtype=float).reshape(-1, 3)
        vx, vy, ax, ay = vel[:, 0], vel[:, 1], acc[:, 0], acc[:, 1]
        speed2 = vx**2 + vy**2
        fast = speed2 > self.min_speed_m_s**2
        safe = np.where(fast, speed2, 1.0)
        rate = np.where(fast, (vx * ay - vy * ax) / safe, 0.0)
        raw = np.arctan2(vy, vx) + self.offset_rad
        order = np.argsort(t, kind="stable")
        fast_sorted = fast[order]
        if not np.any(fast_sorted):
            return np.full(t.shape, self.offset_rad), np.zeros(t.shape)
        pos_fast = np.flatnonzero(fast_sorted)  # positions in time order
        idx = order[pos_fast]
        r, rr, tt = raw[idx], rate[idx], t[idx]
        step = np.diff(r)
        predicted = 0.5 * (rr[1:] + rr[:-1]) * np.diff(tt)
        predicted[np.diff(pos_fast) > 1] = 0.0  # across a slow stretch: the smallest turn
        step = step + 2.0 * np.pi * np.round((predicted - step) / (2.0 * np.pi))
        unwrapped = r[0] + np.concatenate([[0.0], np.cumsum(step)])
        # hold: each slow sample takes the last fast one before it, or the first fast one
        last_fast = np.maximum.accumulate(np.where(fast_sorted, np.arange(t.shape[0]), -1))
        which = np.searchsorted(pos_fast, np.where(last_fast < 0, pos_fast[0], last_fast))
        yaw = np.empty(t.shape)
        yaw[order] = unwrapped[which]
        return yaw, rate

    def bind(self, path: PositionPath) -> YawPolicy:
        return _PathVelocityYaw.scan(self, path)


#: largest heading change across a stop (a slow stretch inside the path) that the held yaw may step, rad
MAX_TURN_AT_REST_RAD = np.radians(5.0)


def _refuse_turn_at_rest(slow_lo, slow_hi, hold, resume_yaw, min_speed) -> None:
    """Refuse a path that stops and leaves in another direction (a reversal, a corner taken at rest).

    Across a slow stretch inside the path the yaw holds the heading it had when the speed fell
    below ``min_speed``; if the path leaves in another heading the yaw would step by the
    difference in one sample with a reported rate of 0 (a 180 deg step at a reversal), which
    no vehicle follows and no gain schedule can repair. Raises InputError naming the time.
    """
    # stretch j runs from slow_lo[j] (-inf when the path starts slow) to slow_hi[j] (+inf when it ends
    # slow), where the path leaves heading resume_yaw[j]; only stops inside the path can step
    for j in range(len(slow_lo)):
        if not (np.isfinite(slow_lo[j]) and np.isfinite(slow_hi[j])):
            continue
        step = float(resume_yaw[j] - hold[j])
        step = (step + np.pi) % (2.0 * np.pi) - np.pi
        if abs(step) > MAX_TURN_AT_REST_RAD:
            raise InputError(
                f"yaw kind velocity: the path stops at t = {slow_lo[j]:.2f} s and leaves at t = {slow_hi[j]:.2f} s "
                f"heading {np.degrees(step):+.0f} deg from where it stopped; the yaw along the velocity would step "
                f"{abs(np.degrees(step)):.0f} deg in one sample there (the heading is undefined below "
                f"{min_speed:g} m/s). Use yaw kind given (turn during the stop at a rate the vehicle can fly) "
                "or constant, or a path that turns while it moves"
            )


#: time step (s) of the scan that binds a VelocityYaw to its path, and the most points it may take
_SCAN_DT_S = 5e-3
_SCAN_MAX_POINTS = 200_001


@dataclass(frozen=True, eq=False)
class _PathVelocityYaw(YawPolicy):
    """:class:`VelocityYaw` bound to a path: yaw as a function of time alone.

    Built by :meth:`scan`: the path is sampled on a grid over
    [min(0, start), duration] (step 5 ms, at most 200 001 points), unwrapped as
    :meth:`VelocityYaw.yaw` does, and every change between slow and fast is
    located by bisection on |v_xy|^2 - min_speed^2 (60 halvings). A slow
    stretch [lo, hi] holds ``hold`` (the yaw at lo, or at hi for a path that
    starts slow); a fast sample takes atan2(v_y, v_x) + offset on the 2 pi
    branch nearest the scanned yaw (linearly interpolated, and extrapolated at
    the end rate beyond the grid).
    """

    policy: VelocityYaw
    grid_t: np.ndarray  #: (G,) s
    grid_yaw: np.ndarray  #: (G,) rad, unwrapped, holds included
    grid_rate: np.ndarray  #: (G,) rad/s
    slow_lo: np.ndarray  #: (S,) s, start of each slow stretch (-inf if the grid starts slow)
    slow_hi: np.ndarray  #: (S,) s, end of each slow stretch (+inf if the grid ends slow)
    slow_hold: np.ndarray  #: (S,) rad, the yaw held over each slow stretch

    @classmethod
    def scan(cls, policy: VelocityYaw, path: PositionPath) -> _PathVelocityYaw:
        lo = min(0.0, float(getattr(path, "start_s", 0.0)))
        hi = max(float(path.duration), lo + _SCAN_DT_S)
        n = int(min(_SCAN_MAX_POINTS, max(2, np.ceil((hi - lo) / _SCAN_DT_S) + 1)))
        grid = np.linspace(lo, hi, n)
        _, vel, acc, _, _ = path.derivatives(grid)
        yaw, rate = policy.yaw(grid, vel, acc)
        v2_min = policy.min_speed_m_s**2

        def is_fast(v):
            return v[:, 0] ** 2 + v[:, 1] ** 2 > v2_min

        fast = is_fast(vel)
        if not np.any(fast):
            inf = np.array([np.inf])
            return cls(policy, frozen(grid), frozen(yaw), frozen(rate), -inf, inf, frozen([policy.offset_rad]))
        change = np.flatnonzero(fast[1:] != fast[:-1])  # a switch between grid[i] and grid[i+1]
        a, b = grid[change].copy(), grid[change + 1].copy()
        fast_at_a = fast[change]
        for _ in range(60):
            mid = 0.5 * (a + b)
            same = is_fast(path.derivatives(mid)[1]) == fast_at_a
            a, b = np.where(same, mid, a), np.where(same, b, mid)
        edge_fast = np.where(fast_at_a, a, b)  # the fast side of each switch, within ~1e-18 s of it
        _, v_e, a_e, _, _ = path.derivatives(edge_fast)
        # the yaw at the switch, on the branch of the neighbouring fast grid sample
        near = np.where(fast_at_a, yaw[change], yaw[change + 1])
        raw = np.arctan2(v_e[:, 1], v_e[:, 0]) + policy.offset_rad
        at_edge = raw + 2.0 * np.pi * np.round((near - raw) / (2.0 * np.pi))
        # slow stretches: from a fast->slow switch (or -inf) to the next slow->fast switch (or +inf)
        starts = list(edge_fast[fast_at_a])
        start_yaw = list(at_edge[fast_at_a])
        ends = list(edge_fast[~fast_at_a])
        end_yaw = list(at_edge[~fast_at_a])
        if not fast[0]:
            starts.insert(0, -np.inf)
            start_yaw.insert(0, end_yaw[0])  # starts slow: hold where it will go
        if not fast[-1]:
            ends.append(np.inf)
        hold = np.array(start_yaw)
        slow_lo, slow_hi = np.array(starts), np.array(ends)
        _refuse_turn_at_rest(slow_lo, slow_hi, hold, np.array(end_yaw), policy.min_speed_m_s)
        # the scanned yaw with these exact holds
        for s_lo, s_hi, value in zip(slow_lo, slow_hi, hold):
            yaw[(grid >= s_lo) & (grid <= s_hi) & ~fast] = value
        return cls(policy, frozen(grid), frozen(yaw), frozen(rate), frozen(slow_lo), frozen(slow_hi), frozen(hold))

    def _scanned(self, t: np.ndarray) -> np.ndarray:
        g, y, r = self.grid_t, self.grid_yaw, self.grid_rate
        out = np.interp(t, g, y)
        out = np.where(t > g[-1], y[-1] + r[-1] * (t - g[-1]), out)
        return np.where(t < g[0], y[0] + r[0] * (t - g[0]), out)

    def yaw(self, t, vel, acc):
        t = np.atleast_1d(np.asarray(t, dtype=float)).reshape(-1)
        vel = np.asarray(vel, dtype=float).reshape(-1, 3)
        acc = np.asarray(acc, dtype=float).reshape(-1, 3)
        vx, vy, ax, ay = vel[:, 0], vel[:, 1], acc[:, 0], acc[:, 1]
        speed2 = vx**2 + vy**2
        fast = speed2 > self.policy.min_speed_m_s**2
        rate = np.where(fast, (vx * ay - vy * ax) / np.where(fast, speed2, 1.0), 0.0)
        near = self._scanned(t)
        raw = np.arctan2(vy, vx) + self.policy.offset_rad
        yaw = raw + 2.0 * np.pi * np.round((near - raw) / (2.0 * np.pi))
        # slow: the hold of the stretch that contains t (else, at a switch, the scanned value)
        slow_yaw = near
        if self.slow_lo.shape[0]:
            j = np.searchsorted(self.slow_lo, t, side="right") - 1
            jc = np.clip(j, 0, self.slow_lo.shape[0] - 1)
            inside = (j >= 0) & (t <= self.slow_hi[jc])
            slow_yaw = np.where(inside, self.slow_hold[jc], near)
        return np.where(fast, yaw, slow_yaw), rate
