"""Entry: join the measured state to a reference's start (issue 10 item 1; robust-flight.md 4.1-4.4).

A reference planned for X*(0) is flown from wherever the vehicle is. :func:`with_entry`
prefixes the reference with one or two polynomial segments and shifts it by their length
``entry_s``: the result is one :class:`EntryReference` whose time 0 is the measured state
and whose time ``entry_s`` is the original reference's time 0.

Segments (world frame z up, m, s), each per axis the degree-7 polynomial in
tau = (t - t_i) / T_i with position, velocity, acceleration and jerk given at both ends
(8 conditions, 8 coefficients: the unique minimiser of the integrated squared snap with
those end conditions, Mellinger & Kumar 2011), chained through points where it stops::

    measured (p0, v0, a0, 0) -> rest at r_1 -> ... -> rest at r_K -> (p*(0), v*(0), a*(0), j*(0))

The planner stops a landed vehicle at the top of a vertical climb (r_1 = p0 + dz e_z), and,
when the reference starts moving, at the start of a short join r_K = p*(0) - v*(0) T_j / 2
(the distance a smooth ramp from rest to v*(0) covers in T_j): one long segment matching the
reference's acceleration and jerk would swing (those enter its end conditions as a T^2 and
j T^3), a long transit is rest to rest instead. The yaw follows a degree-5
polynomial over the whole entry from the measured yaw (at rest) to psi*(0) with its rate and
acceleration (psi*(0) taken on the branch nearest the measured yaw). Durations are given
here; choosing them within the vehicle's limits is the planner's job
(:func:`gameflight.planner.plan_entry`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from math import factorial

import numpy as np

from gameflight.core.references.base import (
    N_LEVELS,
    PositionPath,
    Reference,
    YawPolicy,
    falling,
    flat_times,
    frozen,
    poly_levels,
    shaped,
)
from gameflight.errors import InputError

__all__ = ["EntryReference", "with_entry", "join_coefficients", "ENTRY_KINDS"]

#: what an entry does: climb from the ground then join, or join from the air
ENTRY_KINDS = ("takeoff", "join")


def join_coefficients(start: np.ndarray, end: np.ndarray, span_s: float) -> np.ndarray:
    """Ascending coefficients (D+1, m) in tau of the polynomial with given derivatives at both ends.

    ``start`` and ``end`` are (L, m): d^k/dt^k at tau = 0 and tau = 1 for k = 0..L-1; the degree is
    D = 2L - 1 (L = 4: degree 7, minimum snap; L = 3: degree 5, minimum jerk). Exact (an 2L x 2L solve).
    """
    start, end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    levels = start.shape[0]
    n = 2 * levels
    powers = np.arange(n)
    a = np.zeros((n, n))
    rhs = np.zeros((n, start.shape[1]))
    for k in range(levels):
        a[k, k] = factorial(k)
        rhs[k] = start[k] * span_s**k
        a[levels + k] = falling(powers, k)
        rhs[levels + k] = end[k] * span_s**k
    return np.linalg.solve(a, rhs)


def _segment_levels(coeffs: np.ndarray, tau: np.ndarray, span_s: float) -> list[np.ndarray]:
    """:func:`~gameflight.core.references.base.poly_levels` for one coefficient set (D+1, m) at many tau:
    d^k c / dt^k = sum_n n!/(n-k)! c_n tau^(n-k) / span^k, as a (N, D+1-k) @ (D+1-k, m) product."""
    degree = coeffs.shape[0] - 1
    powers = np.empty((tau.shape[0], degree + 1))  # tau^0 .. tau^D by products (no pow per element)
    powers[:, 0] = 1.0
    for j in range(1, degree + 1):
        powers[:, j] = powers[:, j - 1] * tau
    out = []
    for k in range(N_LEVELS):
        if k > degree:
            out.append(np.zeros((tau.shape[0], coeffs.shape[1])))
            continue
        basis = falling(np.arange(k, degree + 1), k)[None, :] * powers[:, : degree + 1 - k]
        out.append((basis @ coeffs[k:]) / span_s**k)
    return out


@dataclass(frozen=True, eq=False)
class _EntryPath(PositionPath):
    """Entry segments on [0, entry_s], then the base path shifted by entry_s."""

    base: PositionPath
    knots: np.ndarray  #: (M+1,) segment boundaries, s; knots[0] = 0, knots[-1] = entry_s
    coeffs: np.ndarray  #: (M, 8, 3) per segment, in its normalised time

    @property
    def entry_s(self) -> float:
        return float(self.knots[-1])

    @property
    def duration(self) -> float:
        return self.entry_s + float(self.base.duration)

    def derivatives(self, t):
        t, shape = flat_times(t)
        levels = [np.zeros((t.shape[0], 3)) for _ in range(N_LEVELS)]
        after = t >= self.entry_s
        if np.any(after):
            for out, lv in zip(levels, self.base.derivatives(t[after] - self.entry_s)):
                out[after] = lv
        before = ~after
        if np.any(before):
            knots, spans = self.knots, np.diff(self.knots)
            where = np.flatnonzero(before)
            seg = np.clip(np.searchsorted(knots, t[where], side="right") - 1, 0, len(spans) - 1)
            for i in np.unique(seg):  # a segment at a time: one coefficient set, so a matrix product per level
                idx = where[seg == i]
                tau = np.clip((t[idx] - knots[i]) / spans[i], 0.0, 1.0)
                for out, lv in zip(levels, _segment_levels(self.coeffs[i], tau, float(spans[i]))):
                    out[idx] = lv
        return shaped(levels, shape)


@dataclass(frozen=True, eq=False)
class _EntryYaw(YawPolicy):
    """A degree-5 yaw over [0, entry_s], then the base (bound) policy shifted by entry_s."""

    base: YawPolicy
    entry_s: float
    coeffs: np.ndarray  #: (6, 1) yaw in tau = t / entry_s

    def yaw(self, t, vel, acc):
        t = np.atleast_1d(np.asarray(t, dtype=float)).reshape(-1)
        vel = np.asarray(vel, dtype=float).reshape(-1, 3)
        acc = np.asarray(acc, dtype=float).reshape(-1, 3)
        yaw, rate = np.zeros(t.shape), np.zeros(t.shape)
        after = t >= self.entry_s
        if np.any(after):
            y, r = self.base.yaw(t[after] - self.entry_s, vel[after], acc[after])
            yaw[after], rate[after] = np.asarray(y).reshape(-1), np.asarray(r).reshape(-1)
        before = ~after
        if np.any(before):
            tau = np.clip(t[before] / self.entry_s, 0.0, 1.0)
            lv = poly_levels(self.coeffs, tau, self.entry_s, n_levels=2)
            yaw[before] = lv[0][:, 0]
            rate[before] = np.where(t[before] >= 0.0, lv[1][:, 0], 0.0)
        return yaw, rate


@dataclass(frozen=True)
class EntryReference(Reference):
    """A reference with an entry in front (:func:`with_entry`): ``duration = entry_s + original.duration``.

    ``reference_end_s`` and ``brake_s`` are the original's (a terminal hold), shifted, so the planner's
    summary stays true; ``entry_kind`` is one of :data:`ENTRY_KINDS`.
    """

    entry_s: float = 0.0  #: s, length of the entry (the original's time 0 is here)
    entry_kind: str = "join"
    segments_s: tuple[float, ...] = ()  #: length of each entry segment, s
    start_p: tuple[float, float, float] = (0.0, 0.0, 0.0)  #: the measured position the entry starts from, m
    reference_end_s: float = 0.0
    brake_s: float = 0.0
    original: Reference | None = None


def _yaw_near(target: float, around: float) -> float:
    """``target`` + 2 pi k nearest ``around`` (rad)."""
    return target + 2.0 * math.pi * round((around - target) / (2.0 * math.pi))


def with_entry(
    reference: Reference,
    p0_m,
    v0_m_s,
    yaw0_rad: float,
    *,
    rest_points_m=(),
    spans_s: tuple[float, ...],
    a0_m_s2=None,
    kind: str = "join",
) -> EntryReference:
    """``reference`` with an entry from the measured state in front (module docstring).

    The entry is a chain of degree-7 segments: from the measured state (p0, v0, a0, jerk 0) to rest
    at each of ``rest_points_m`` in turn, then to the reference's state at its time 0 (p, v, a, jerk).

    Parameters
    ----------
    reference : the mission's reference (time 0 is X*(0))
    p0_m, v0_m_s : measured position (m) and velocity (m/s), world frame z up, (3,)
    yaw0_rad : measured yaw (rad, about world z from world x)
    rest_points_m : (K, 3) positions the entry stops at (a take-off's top, the start of the join), m
    spans_s : the K + 1 segments' lengths, s
    a0_m_s2 : measured acceleration (m/s^2, (3,)) at the start; default 0
    kind : one of :data:`ENTRY_KINDS` (reported)
    """
    p0 = np.asarray(p0_m, dtype=float).reshape(3)
    v0 = np.asarray(v0_m_s, dtype=float).reshape(3)
    a0 = np.zeros(3) if a0_m_s2 is None else np.asarray(a0_m_s2, dtype=float).reshape(3)
    rest = np.asarray(rest_points_m, dtype=float).reshape(-1, 3)
    spans = tuple(float(x) for x in spans_s)
    if len(spans) != rest.shape[0] + 1 or not all(math.isfinite(x) and x > 0.0 for x in spans):
        raise InputError(f"entry: {len(spans)} segment lengths {spans} for {rest.shape[0]} stops")
    if kind not in ENTRY_KINDS:
        raise InputError(f"entry: kind must be one of {', '.join(ENTRY_KINDS)}, not {kind!r}")
    s = reference.sample(np.array([0.0]))
    end = np.stack([s.pos[0], s.vel[0], s.acc[0], s.jerk[0]])
    zero = np.zeros(3)
    states = [np.stack([p0, v0, a0, zero])] + [np.stack([r, zero, zero, zero]) for r in rest] + [end]
    segments = [join_coefficients(states[i], states[i + 1], spans[i]) for i in range(len(spans))]
    knots = np.concatenate([[0.0], np.cumsum(spans)])
    entry_s = float(knots[-1])
    path = _EntryPath(base=reference.path, knots=frozen(knots), coeffs=frozen(np.stack(segments)))
    # the yaw: from the measured yaw at rest to psi*(0) with its rate and acceleration (one-sided difference)
    h = 1e-3
    sy = reference.sample(np.array([0.0, h, 2 * h]))
    yaw_end = _yaw_near(float(sy.yaw[0]), float(yaw0_rad))
    yaw_acc = (-3.0 * sy.yaw_rate[0] + 4.0 * sy.yaw_rate[1] - sy.yaw_rate[2]) / (2.0 * h)
    yc = join_coefficients(
        np.array([[float(yaw0_rad)], [0.0], [0.0]]), np.array([[yaw_end], [float(sy.yaw_rate[0])], [yaw_acc]]), entry_s
    )
    base_yaw = reference.bound_yaw_policy
    if yaw_end != float(sy.yaw[0]):  # the original yaw, moved onto the branch the entry ends on
        base_yaw = _ShiftedYaw(base_yaw, yaw_end - float(sy.yaw[0]))
    policy = _EntryYaw(base=base_yaw, entry_s=entry_s, coeffs=frozen(yc))
    end_s = float(getattr(reference, "reference_end_s", reference.duration))
    return EntryReference(
        path=path,
        yaw_policy=policy,
        entry_s=entry_s,
        entry_kind=kind,
        segments_s=spans,
        start_p=tuple(float(x) for x in p0),
        reference_end_s=entry_s + end_s,
        brake_s=float(getattr(reference, "brake_s", 0.0)),
        original=reference,
    )


@dataclass(frozen=True, eq=False)
class _ShiftedYaw(YawPolicy):
    """A policy plus a constant (a multiple of 2 pi: the same headings on another branch)."""

    base: YawPolicy
    offset_rad: float

    def yaw(self, t, vel, acc):
        y, r = self.base.yaw(t, vel, acc)
        return np.asarray(y) + self.offset_rad, r
