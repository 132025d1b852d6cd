"""Position and yaw references Gamma(t) = [x*, y*, z*, psi*] (paper section II).

A :class:`Reference` couples a :class:`PositionPath` (position and its first
four derivatives, world frame z up, SI units) with a :class:`YawPolicy` (yaw
and yaw rate, rad and rad/s, about world z, measured from world x). Every
``sample`` call is vectorised over a 1-D array of times (s) and returns a
:class:`RefSample` with arrays of shape (N, 3) or (N,).

The flatness map (:mod:`gameflight.core.flatness`) needs position up to jerk
and yaw up to its rate; every path here also gives snap in closed form.

Paths: :class:`Viviani` (Table 1), :class:`Circle` (or helix),
:class:`FigureEight`, :class:`Hover`, :class:`Line`, :class:`Waypoints`
(minimum snap) and :class:`SampledPath` (:func:`load_csv_reference`). Outside
[0, duration] the periodic curves continue their closed form and the
rest-to-rest paths hold their end points with zero derivatives. Yaw policies:
:class:`ConstantYaw`, :class:`GivenYaw`, :class:`VelocityYaw`.
:func:`with_terminal_hold` brakes a reference to rest and appends a hover.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from math import factorial

import numpy as np

from gameflight.errors import InputError

__all__ = [
    "RefSample",
    "PositionPath",
    "YawPolicy",
    "Reference",
    "Viviani",
    "ConstantYaw",
    "Circle",
    "FigureEight",
    "Hover",
    "Line",
    "Waypoints",
    "SampledPath",
    "load_csv_reference",
    "GivenYaw",
    "VelocityYaw",
    "TerminalHold",
    "with_terminal_hold",
]

#: number of levels a path returns: position, velocity, acceleration, jerk, snap
N_LEVELS = 5


@dataclass(frozen=True)
class RefSample:
    """A sampled reference. Shapes: t (N,), pos/vel/acc/jerk/snap (N, 3), yaw/yaw_rate (N,)."""

    t: np.ndarray  #: s
    pos: np.ndarray  #: m, world z up
    vel: np.ndarray  #: m/s
    acc: np.ndarray  #: m/s^2
    jerk: np.ndarray  #: m/s^3
    snap: np.ndarray  #: m/s^4 (zeros where a path does not provide it)
    yaw: np.ndarray  #: rad, about world z from world x
    yaw_rate: np.ndarray  #: rad/s


class PositionPath(ABC):
    """A smooth position path p*(t) over [0, duration]."""

    #: natural length of the path in s (a periodic curve: one period unless told otherwise)
    duration: float

    @abstractmethod
    def derivatives(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity, acceleration, jerk, snap at times t (N,), each (N, 3)."""


class YawPolicy(ABC):
    """How yaw is chosen along a path."""

    @abstractmethod
    def yaw(self, t: np.ndarray, vel: np.ndarray, acc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Yaw (rad) and yaw rate (rad/s) at times t (N,), given the path's vel and acc (N, 3)."""

    def bind(self, path: "PositionPath") -> "YawPolicy":
        """The policy to apply along ``path``; :class:`Reference` calls this once.

        The default is the policy itself. A policy whose value depends on more
        than the current sample (:class:`VelocityYaw` holding its heading while
        slow) returns a copy bound to the path, so that its yaw is a function of
        time alone, the same whichever times one call asks for.
        """
        return self


@dataclass(frozen=True)
class ConstantYaw(YawPolicy):
    """psi*(t) = yaw_rad for all t (the paper's experiments use 0)."""

    yaw_rad: float = 0.0

    def yaw(self, t, vel, acc):
        t = np.asarray(t, dtype=float)
        return np.full_like(t, self.yaw_rad), np.zeros_like(t)


@dataclass(frozen=True)
class Reference:
    """A position path with a yaw policy: the whole Gamma(t)."""

    path: PositionPath
    yaw_policy: YawPolicy = ConstantYaw()

    def __post_init__(self):
        object.__setattr__(self, "_bound_yaw", self.yaw_policy.bind(self.path))

    @property
    def duration(self) -> float:
        return float(self.path.duration)

    @property
    def bound_yaw_policy(self) -> YawPolicy:
        """The yaw policy as applied along this path (``yaw_policy.bind(path)``)."""
        return self._bound_yaw

    def sample(self, t: np.ndarray | float) -> RefSample:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        pos, vel, acc, jerk, snap = self.path.derivatives(t)
        yaw, yaw_rate = self._bound_yaw.yaw(t, vel, acc)
        return RefSample(t=t, pos=pos, vel=vel, acc=acc, jerk=jerk, snap=snap, yaw=yaw, yaw_rate=yaw_rate)


@dataclass(frozen=True)
class Viviani(PositionPath):
    """The Viviani curve of the paper's Table 1 (NOTES.md item 1)::

        x*(t) = a (1 + cos(w t)),  y*(t) = a sin(w t),  z*(t) = a sin(w t / 2) + z0

    with w = pi/4 rad/s (x, y repeat every 8 s; the whole curve takes 16 s).
    It starts at [2a, 0, z0], the double point of the curve.
    """

    a: float = 1.0  #: m (1.0 in the paper's simulations, 0.75 in its experiment)
    z0: float = 1.5  #: m, height of the double point
    omega: float = np.pi / 4  #: rad/s
    duration: float = 16.0  #: s, one full curve at the default omega

    def derivatives(self, t):
        t = np.asarray(t, dtype=float)
        a, w = self.a, self.omega
        h = w / 2
        c, s = np.cos(w * t), np.sin(w * t)
        ch, sh = np.cos(h * t), np.sin(h * t)
        pos = np.stack([a * (1 + c), a * s, a * sh + self.z0], axis=-1)
        vel = np.stack([-a * w * s, a * w * c, a * h * ch], axis=-1)
        acc = np.stack([-a * w**2 * c, -a * w**2 * s, -a * h**2 * sh], axis=-1)
        jerk = np.stack([a * w**3 * s, -a * w**3 * c, -a * h**3 * ch], axis=-1)
        snap = np.stack([a * w**4 * c, a * w**4 * s, a * h**4 * sh], axis=-1)
        return pos, vel, acc, jerk, snap


# ----------------------------------------------------------------------------
# helpers shared by the paths
# ----------------------------------------------------------------------------


def _vec3(name: str, value) -> np.ndarray:
    """A finite 3-vector (m, world z up) or an InputError naming the argument."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be three finite numbers [x, y, z] in m, got {value!r}")
    return arr


def _number(name: str, value, unit: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number ({unit}), got {value!r}") from None
    if not np.isfinite(x):
        raise InputError(f"{name} must be finite ({unit}), got {value!r}")
    return x


def _positive(name: str, value, unit: str) -> float:
    x = _number(name, value, unit)
    if x <= 0.0:
        raise InputError(f"{name} must be > 0 ({unit}), got {value!r}")
    return x


def _flat_times(t) -> tuple[np.ndarray, tuple[int, ...]]:
    """Times as a flat float array, and the shape to give the outputs back."""
    t = np.asarray(t, dtype=float)
    return t.reshape(-1), t.shape


def _shaped(levels, shape: tuple[int, ...]):
    """Reshape each (N, 3) level back to ``shape + (3,)``."""
    return tuple(np.asarray(x).reshape(shape + (3,)) for x in levels)


def _falling(n, k: int) -> np.ndarray:
    """Falling factorial n (n-1) ... (n-k+1): the factor d^k/dtau^k brings down from tau^n."""
    n = np.asarray(n, dtype=float)
    out = np.ones_like(n)
    for i in range(k):
        out = out * (n - i)
    return out


def _poly_levels(coeffs: np.ndarray, tau: np.ndarray, span_s, n_levels: int = N_LEVELS) -> list[np.ndarray]:
    """Derivatives d^k/dt^k, k = 0..n_levels-1, of a polynomial in normalised time.

    The polynomial is ``c(tau) = sum_n coeffs[..., n, :] tau^n`` with
    ``tau = (t - t_start) / span_s``, so ``d^k c / dt^k = c^(k)(tau) / span_s^k``.

    Parameters
    ----------
    coeffs : (N, D+1, m) or (D+1, m) array
        Ascending powers of tau, m components (one set per time, or one for all).
    tau : (N,) array
        Normalised times.
    span_s : (N,) array or float
        The length in s that tau = 1 stands for.

    Returns
    -------
    list of ``n_levels`` arrays of shape (N, m).
    """
    coeffs = np.asarray(coeffs, dtype=float)
    tau = np.asarray(tau, dtype=float)
    if coeffs.ndim == 2:
        coeffs = np.broadcast_to(coeffs, (tau.shape[0],) + coeffs.shape)
    degree = coeffs.shape[1] - 1
    span = np.broadcast_to(np.asarray(span_s, dtype=float), tau.shape)
    powers = np.arange(degree + 1)
    out = []
    for k in range(n_levels):
        if k > degree:
            out.append(np.zeros((tau.shape[0], coeffs.shape[2])))
            continue
        n = powers[k:]
        basis = _falling(n, k)[None, :] * tau[:, None] ** (n - k)[None, :]  # (N, D+1-k)
        value = np.einsum("nd,ndm->nm", basis, coeffs[:, k:, :])
        out.append(value / span[:, None] ** k)
    return out


# ----------------------------------------------------------------------------
# periodic curves
# ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Circle(PositionPath):
    """A horizontal circle, or a helix when ``climb_rate_m_s != 0``::

        theta(t) = phase_rad + s w t,   w = 2 pi / period_s,   s = -1 if clockwise else +1
        x*(t) = cx + r cos(theta),  y*(t) = cy + r sin(theta),  z*(t) = cz + climb_rate_m_s t

    World frame z up; counter-clockwise seen from above (+z) unless ``clockwise``.
    It starts at ``center + r [cos(phase), sin(phase), 0]`` and moves at the
    constant horizontal speed ``2 pi r / period_s``. ``duration = turns * period_s``;
    outside [0, duration] the closed form continues (it keeps circling and climbing).
    """

    center: tuple[float, float, float]  #: m, world z up (z at t = 0)
    radius_m: float
    period_s: float  #: time for one turn
    climb_rate_m_s: float = 0.0  #: dz/dt, m/s (a helix when non-zero)
    phase_rad: float = 0.0  #: angle of the start point about world z, from world x
    turns: float = 1.0
    clockwise: bool = False

    def __post_init__(self):
        object.__setattr__(self, "center", tuple(_vec3("circle center", self.center)))
        object.__setattr__(self, "radius_m", _positive("circle radius_m", self.radius_m, "m"))
        object.__setattr__(self, "period_s", _positive("circle period_s", self.period_s, "s"))
        object.__setattr__(self, "climb_rate_m_s", _number("circle climb_rate_m_s", self.climb_rate_m_s, "m/s"))
        object.__setattr__(self, "phase_rad", _number("circle phase_rad", self.phase_rad, "rad"))
        object.__setattr__(self, "turns", _positive("circle turns", self.turns, "turns"))

    @property
    def duration(self) -> float:
        return self.turns * self.period_s

    def derivatives(self, t):
        t, shape = _flat_times(t)
        cx, cy, cz = self.center
        r, sgn = self.radius_m, (-1.0 if self.clockwise else 1.0)
        w = 2.0 * np.pi / self.period_s
        th = self.phase_rad + sgn * w * t
        c, s = np.cos(th), np.sin(th)
        zero = np.zeros_like(t)
        pos = np.stack([cx + r * c, cy + r * s, cz + self.climb_rate_m_s * t], axis=-1)
        vel = np.stack([-r * sgn * w * s, r * sgn * w * c, zero + self.climb_rate_m_s], axis=-1)
        acc = np.stack([-r * w**2 * c, -r * w**2 * s, zero], axis=-1)
        jerk = np.stack([r * sgn * w**3 * s, -r * sgn * w**3 * c, zero], axis=-1)
        snap = np.stack([r * w**4 * c, r * w**4 * s, zero], axis=-1)
        return _shaped((pos, vel, acc, jerk, snap), shape)


@dataclass(frozen=True)
class FigureEight(PositionPath):
    """A horizontal figure-eight, the lemniscate of Gerono stretched to a box::

        x*(t) = cx + (size_x_m / 2) sin(w t)
        y*(t) = cy + (size_y_m / 2) sin(2 w t)        w = 2 pi / period_s
        z*(t) = cz

    (Gerono's curve is x = sin u, y = sin u cos u = sin(2u) / 2.) Its extent is
    exactly size_x_m along world x by size_y_m along world y, centred on
    ``center``; it starts at the centre (the crossing point) heading +x, +y and
    draws one figure-eight per period. ``duration = turns * period_s``; outside
    [0, duration] the closed form continues.
    """

    center: tuple[float, float, float]  #: m, world z up
    size_x_m: float  #: full extent along world x
    size_y_m: float  #: full extent along world y
    period_s: float  #: time for one figure-eight
    turns: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "center", tuple(_vec3("figure-eight center", self.center)))
        object.__setattr__(self, "size_x_m", _positive("figure-eight size_x_m", self.size_x_m, "m"))
        object.__setattr__(self, "size_y_m", _positive("figure-eight size_y_m", self.size_y_m, "m"))
        object.__setattr__(self, "period_s", _positive("figure-eight period_s", self.period_s, "s"))
        object.__setattr__(self, "turns", _positive("figure-eight turns", self.turns, "turns"))

    @property
    def duration(self) -> float:
        return self.turns * self.period_s

    def derivatives(self, t):
        t, shape = _flat_times(t)
        cx, cy, cz = self.center
        ax, ay = self.size_x_m / 2.0, self.size_y_m / 2.0
        w1 = 2.0 * np.pi / self.period_s
        w2 = 2.0 * w1
        s1, c1 = np.sin(w1 * t), np.cos(w1 * t)
        s2, c2 = np.sin(w2 * t), np.cos(w2 * t)
        zero = np.zeros_like(t)
        pos = np.stack([cx + ax * s1, cy + ay * s2, cz + zero], axis=-1)
        vel = np.stack([ax * w1 * c1, ay * w2 * c2, zero], axis=-1)
        acc = np.stack([-ax * w1**2 * s1, -ay * w2**2 * s2, zero], axis=-1)
        jerk = np.stack([-ax * w1**3 * c1, -ay * w2**3 * c2, zero], axis=-1)
        snap = np.stack([ax * w1**4 * s1, ay * w2**4 * s2, zero], axis=-1)
        return _shaped((pos, vel, acc, jerk, snap), shape)


# ----------------------------------------------------------------------------
# rest-to-rest paths
# ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Hover(PositionPath):
    """Hold still at ``position`` (m, world z up) for ``duration_s``; every derivative is zero."""

    position: tuple[float, float, float]
    duration_s: float

    def __post_init__(self):
        object.__setattr__(self, "position", tuple(_vec3("hover position", self.position)))
        object.__setattr__(self, "duration_s", _positive("hover duration_s", self.duration_s, "s"))

    @property
    def duration(self) -> float:
        return self.duration_s

    def derivatives(self, t):
        t, shape = _flat_times(t)
        pos = np.broadcast_to(np.asarray(self.position), (t.shape[0], 3)).copy()
        zero = np.zeros((t.shape[0], 3))
        return _shaped((pos, zero, zero, zero, zero), shape)


#: ascending coefficients of s(tau) = 126 tau^5 - 420 tau^6 + 540 tau^7 - 315 tau^8 + 70 tau^9,
#: the degree-9 time scaling with s(0) = 0, s(1) = 1 and its first four derivatives zero at both ends
_SMOOTHSTEP9 = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 126.0, -420.0, 540.0, -315.0, 70.0])


@dataclass(frozen=True)
class Line(PositionPath):
    """A straight line from ``start`` to ``end`` (m, world z up), rest to rest::

        p*(t) = start + (end - start) s(t / duration_s)
        s(tau) = 126 tau^5 - 420 tau^6 + 540 tau^7 - 315 tau^8 + 70 tau^9

    The first four derivatives of s vanish at tau = 0 and tau = 1, so velocity,
    acceleration, jerk and snap are zero at both ends; the peak speed is
    (315/128) |end - start| / duration_s, at mid-time. Before t = 0 it holds
    ``start``, after ``duration_s`` it holds ``end``, with zero derivatives.
    """

    start: tuple[float, float, float]
    end: tuple[float, float, float]
    duration_s: float

    def __post_init__(self):
        object.__setattr__(self, "start", tuple(_vec3("line start", self.start)))
        object.__setattr__(self, "end", tuple(_vec3("line end", self.end)))
        object.__setattr__(self, "duration_s", _positive("line duration_s", self.duration_s, "s"))

    @property
    def duration(self) -> float:
        return self.duration_s

    def derivatives(self, t):
        t, shape = _flat_times(t)
        T = self.duration_s
        tau = np.clip(t / T, 0.0, 1.0)
        inside = (t >= 0.0) & (t <= T)
        s_levels = _poly_levels(_SMOOTHSTEP9[:, None], tau, T)  # each (N, 1)
        p0, p1 = np.asarray(self.start), np.asarray(self.end)
        d = p1 - p0
        levels = [p0 + s_levels[0] * d]
        for k in range(1, N_LEVELS):
            levels.append(np.where(inside[:, None], s_levels[k] * d, 0.0))
        return _shaped(levels, shape)


# ----------------------------------------------------------------------------
# minimum-snap waypoints
# ----------------------------------------------------------------------------


def _cost_hessian(degree: int, order: int) -> np.ndarray:
    """Q with ``c^T Q c = int_0^1 (d^order c / dtau^order)^2 dtau`` for ascending coefficients c.

    Q[n, m] = f(n) f(m) / (n + m - 2 order + 1) for n, m >= order, f the falling factorial.
    """
    n = np.arange(degree + 1)
    f = _falling(n, order)
    q = np.zeros((degree + 1, degree + 1))
    idx = n[n >= order]
    q[np.ix_(idx, idx)] = np.outer(f[idx], f[idx]) / (idx[:, None] + idx[None, :] - 2 * order + 1)
    return q


#: sweeps of the symmetric (Ruiz) equilibration of a KKT matrix
_RUIZ_SWEEPS = 12


def _solve_kkt(hessian: np.ndarray, a_eq: np.ndarray, b_eq: np.ndarray, what: str) -> np.ndarray:
    """Minimise 1/2 x^T H x subject to A x = b, exactly, by the KKT system.

    ``[[H, A^T], [A, 0]] [x; lambda] = [0; b]``, with one column of b per axis.
    The KKT matrix is first equilibrated symmetrically (Ruiz: D K D with D from
    the row maxima, 12 sweeps), which leaves the solution unchanged and keeps
    segments of very different lengths solvable; a solution whose constraint
    residual exceeds 1e-9 of the rows' scale is refused.
    """
    n, m = hessian.shape[0], a_eq.shape[0]
    kkt = np.zeros((n + m, n + m))
    kkt[:n, :n] = hessian
    kkt[:n, n:] = a_eq.T
    kkt[n:, :n] = a_eq
    rhs = np.zeros((n + m, b_eq.shape[1]))
    rhs[n:] = b_eq
    d = np.ones(n + m)
    magnitude = np.abs(kkt)
    for _ in range(_RUIZ_SWEEPS):
        row_max = np.sqrt(np.max(magnitude * d[None, :], axis=1) * d)
        d = d / np.where(row_max > 0.0, row_max, 1.0)
    try:
        y = np.linalg.solve(kkt * d[:, None] * d[None, :], rhs * d[:, None])
    except np.linalg.LinAlgError:
        raise InputError(f"{what}: the polynomial fit is singular (check the times)") from None
    x = (y * d[:, None])[:n]
    scale = np.abs(a_eq) @ np.abs(x) + np.abs(b_eq)
    if not np.all(np.isfinite(x)) or np.any(np.abs(a_eq @ x - b_eq) > 1e-9 * np.maximum(scale, 1.0)):
        raise InputError(
            f"{what}: the polynomial fit is ill-conditioned (segment durations differ too much; "
            "make neighbouring segments closer in length)"
        )
    return x


def _as_times(name: str, times_s, minimum: int) -> np.ndarray:
    """Strictly increasing finite times (s), at least ``minimum`` of them, or an InputError."""
    try:
        t = np.asarray(times_s, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name}: times must be numbers in s, got {times_s!r}") from None
    if t.ndim != 1 or t.shape[0] < minimum:
        raise InputError(f"{name}: needs at least {minimum} times, got {t.size}")
    if not np.all(np.isfinite(t)):
        raise InputError(f"{name}: times must be finite, got {t.tolist()}")
    bad = np.flatnonzero(np.diff(t) <= 0.0)
    if bad.size:
        i = int(bad[0]) + 1
        raise InputError(
            f"{name}: times must be strictly increasing, but time[{i}] = {t[i]:g} s "
            f"follows time[{i - 1}] = {t[i - 1]:g} s"
        )
    return t


def _as_points(name: str, positions, count: int) -> np.ndarray:
    try:
        p = np.asarray(positions, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name}: positions must be [x, y, z] triples in m") from None
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"{name}: positions must be [x, y, z] triples in m, got shape {p.shape}")
    if p.shape[0] != count:
        raise InputError(f"{name}: {count} times but {p.shape[0]} positions")
    if not np.all(np.isfinite(p)):
        i = int(np.flatnonzero(~np.all(np.isfinite(p), axis=1))[0])
        raise InputError(f"{name}: position[{i}] is not finite: {p[i].tolist()}")
    return p


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Waypoints(PositionPath):
    """A minimum-snap piecewise polynomial through timed waypoints, rest to rest.

    Between waypoints i and i+1 (times t_i < t_{i+1}, T_i = t_{i+1} - t_i) each
    axis is a degree-7 polynomial in tau = (t - t_i) / T_i in [0, 1]; the
    coefficients minimise the integrated squared snap

        J = sum_i int_{t_i}^{t_{i+1}} |d^4 p / dt^4|^2 dt

    subject to p(t_i) = waypoint i, v = a = j = 0 at the first and last waypoint,
    and continuity of velocity, acceleration, jerk and snap at the interior
    waypoints. The equality-constrained QP is solved exactly by its KKT system
    (numpy, one solve for the three axes). The optimum is C^6 at the interior
    waypoints (the Euler-Lagrange conditions of J make the free derivatives
    continuous up to 2 * 4 - 2 = 6), although only C^4 is imposed; with two
    waypoints it is the classic rest-to-rest polynomial
    35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7. Snap is *not* zero at the end
    points (a degree-7 piece cannot also pin it), so it jumps to zero there.

    Times may start at any t0; ``duration`` is the last time (the path is
    defined on absolute time). Before t0 and after the last time it holds the
    end points with zero derivatives. World frame z up, m, s.

    Attributes
    ----------
    coefficients : (M, 8, 3) array
        Ascending coefficients of segment i in its normalised time tau.
    """

    times_s: tuple[float, ...]
    positions: tuple[tuple[float, float, float], ...]

    def __post_init__(self):
        t = _as_times("waypoints", self.times_s, 2)
        p = _as_points("waypoints", self.positions, t.shape[0])
        object.__setattr__(self, "times_s", tuple(float(x) for x in t))
        object.__setattr__(self, "positions", tuple(tuple(float(c) for c in row) for row in p))
        object.__setattr__(self, "_t", _frozen(t))
        object.__setattr__(self, "_spans", _frozen(np.diff(t)))
        object.__setattr__(self, "coefficients", _frozen(self._solve(t, p)))

    @staticmethod
    def _solve(t: np.ndarray, p: np.ndarray) -> np.ndarray:
        degree, snap_order, rest_order, continuity = 7, 4, 3, 4
        n_c = degree + 1
        spans = np.diff(t)
        n_seg = spans.shape[0]
        # the minimiser does not depend on the unit of time: scale spans to order 1
        spans_n = spans / spans.mean()
        q = _cost_hessian(degree, snap_order)
        hessian = np.zeros((n_seg * n_c, n_seg * n_c))
        for i in range(n_seg):
            # int (d^4 p/dt^4)^2 dt = T^-7 int (d^4 c/dtau^4)^2 dtau
            hessian[i * n_c:(i + 1) * n_c, i * n_c:(i + 1) * n_c] = q / spans_n[i] ** 7
        powers = np.arange(n_c)
        rows, rhs = [], []

        def constraint(entries, value):
            row = np.zeros(n_seg * n_c)
            for index, coef in entries:
                row[index] += coef
            rows.append(row)
            rhs.append(value)

        zero3 = np.zeros(3)
        for i in range(n_seg):
            constraint([(i * n_c, 1.0)], p[i])  # p(tau = 0) = waypoint i
            constraint([(i * n_c + n, 1.0) for n in powers], p[i + 1])  # p(tau = 1) = waypoint i+1
        last = (n_seg - 1) * n_c
        for k in range(1, rest_order + 1):
            constraint([(k, 1.0)], zero3)  # d^k p/dt^k = 0 at the start
            f = _falling(powers, k)
            constraint([(last + n, f[n]) for n in powers], zero3)  # ... and at the end
        for i in range(n_seg - 1):
            ratio = spans_n[i] / spans_n[i + 1]
            for k in range(1, continuity + 1):
                f = _falling(powers, k)
                # c_i^(k)(1) / T_i^k = c_{i+1}^(k)(0) / T_{i+1}^k, multiplied through by T_i^k
                entries = [(i * n_c + n, f[n]) for n in powers]
                entries.append(((i + 1) * n_c + k, -float(factorial(k)) * ratio**k))
                constraint(entries, zero3)
        x = _solve_kkt(hessian, np.array(rows), np.array(rhs), "waypoints")
        return x.reshape(n_seg, n_c, 3)

    @property
    def duration(self) -> float:
        return self._t[-1]

    @property
    def start_s(self) -> float:
        """Time of the first waypoint (s)."""
        return self._t[0]

    def derivatives(self, t):
        t, shape = _flat_times(t)
        knots = self._t
        seg = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, self._spans.shape[0] - 1)
        span = self._spans[seg]
        tau = np.clip((t - knots[seg]) / span, 0.0, 1.0)
        levels = _poly_levels(self.coefficients[seg], tau, span)
        outside = (t < knots[0]) | (t > knots[-1])
        for k in range(1, N_LEVELS):
            levels[k][outside] = 0.0
        return _shaped(levels, shape)


# ----------------------------------------------------------------------------
# sampled references (CSV)
# ----------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SampledPath(PositionPath):
    """A path through sampled positions, fitted by an interpolating quintic B-spline.

    ``scipy.interpolate.make_interp_spline(t, p, k=5)`` (not-a-knot ends): C^4,
    so velocity, acceleration, jerk and snap are continuous; needs at least 6
    samples with strictly increasing times. ``duration`` is the last time (the
    path is defined on absolute time). Outside [t_first, t_last] it holds the
    end samples with zero derivatives (no polynomial extrapolation).
    World frame z up, m, s.
    """

    times_s: tuple[float, ...]
    positions: tuple[tuple[float, float, float], ...]

    def __post_init__(self):
        from scipy.interpolate import make_interp_spline

        t = _as_times("sampled path", self.times_s, 6)
        p = _as_points("sampled path", self.positions, t.shape[0])
        object.__setattr__(self, "times_s", tuple(float(x) for x in t))
        object.__setattr__(self, "positions", tuple(tuple(float(c) for c in row) for row in p))
        spline = make_interp_spline(t, p, k=5, axis=0)
        object.__setattr__(self, "_t", _frozen(t))
        object.__setattr__(self, "_splines", tuple([spline] + [spline.derivative(k) for k in range(1, N_LEVELS)]))

    @property
    def duration(self) -> float:
        return self._t[-1]

    @property
    def start_s(self) -> float:
        return self._t[0]

    def derivatives(self, t):
        t, shape = _flat_times(t)
        tc = np.clip(t, self._t[0], self._t[-1])
        outside = (t < self._t[0]) | (t > self._t[-1])
        levels = [np.asarray(s(tc)) for s in self._splines]
        for k in range(1, N_LEVELS):
            levels[k][outside] = 0.0
        return _shaped(levels, shape)


# ----------------------------------------------------------------------------
# yaw policies
# ----------------------------------------------------------------------------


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
        from scipy.interpolate import CubicSpline

        t = _as_times("given yaw", self.times_s, 2)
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
        spline = CubicSpline(t, psi, bc_type="clamped" if self.end_rates_zero else "not-a-knot")
        object.__setattr__(self, "_t", _frozen(t))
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
        object.__setattr__(self, "offset_rad", _number("velocity yaw offset_rad", self.offset_rad, "rad"))
        speed = _number("velocity yaw min_speed_m_s", self.min_speed_m_s, "m/s")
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
    def scan(cls, policy: VelocityYaw, path: PositionPath) -> "_PathVelocityYaw":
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
            return cls(policy, _frozen(grid), _frozen(yaw), _frozen(rate), -inf, inf, _frozen([policy.offset_rad]))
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
        # the scanned yaw with these exact holds
        for s_lo, s_hi, value in zip(slow_lo, slow_hi, hold):
            yaw[(grid >= s_lo) & (grid <= s_hi) & ~fast] = value
        return cls(policy, _frozen(grid), _frozen(yaw), _frozen(rate), _frozen(slow_lo), _frozen(slow_hi), _frozen(hold))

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


# ----------------------------------------------------------------------------
# CSV loader
# ----------------------------------------------------------------------------

#: columns of a reference CSV; exactly one of the two yaw columns
_CSV_REQUIRED = ("t", "x", "y", "z")
_CSV_YAW = ("yaw", "yaw_deg")


def _csv_error(file: str, message: str, line: int | None = None, column: str | None = None) -> InputError:
    from gameflight.errors import Problem

    return InputError(str(Problem(path=f"column '{column}'" if column else "", message=message, line=line, file=file)))


def load_csv_reference(path) -> Reference:
    """Load a sampled reference from a CSV file with the header ``t,x,y,z,yaw``.

    Columns: ``t`` (s, strictly increasing), ``x, y, z`` (m, world frame z up)
    and ``yaw`` (rad, about world z from world x) or ``yaw_deg`` (degrees)
    instead; in any order, no other columns. Blank lines and lines starting
    with ``#`` are skipped. The position is fitted by :class:`SampledPath` (a
    C^4 quintic spline, at least 6 rows) and the yaw, unwrapped, by
    :class:`GivenYaw` with not-a-knot ends (a sampled yaw may still be turning
    at its ends).

    Raises
    ------
    InputError
        Naming the file, the line and the column: unreadable file, no header,
        a missing, unknown or repeated column, a row with the wrong number of
        fields, a value that is not a finite number, a time that does not
        increase, or fewer than 6 rows.
    """
    import csv
    from pathlib import Path

    name = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise _csv_error(name, f"cannot read the reference CSV: {reason}") from None
    rows = [
        (lineno, [f.strip() for f in fields])
        for lineno, fields in enumerate(csv.reader(text.splitlines()), start=1)
        if fields and any(f.strip() for f in fields) and not fields[0].lstrip().startswith("#")
    ]
    if not rows:
        raise _csv_error(name, "empty file: expected a header t,x,y,z,yaw")
    head_line, header = rows[0]
    header = [h.lower() for h in header]
    for i, col in enumerate(header):
        if col in header[:i]:
            raise _csv_error(name, "repeated column", head_line, col)
        if col not in _CSV_REQUIRED + _CSV_YAW:
            raise _csv_error(name, "unknown column (expected t, x, y, z and yaw or yaw_deg)", head_line, col)
    for col in _CSV_REQUIRED:
        if col not in header:
            msg = "missing column (the header must name t, x, y, z and yaw or yaw_deg)"
            raise _csv_error(name, msg, head_line, col)
    yaw_cols = [c for c in _CSV_YAW if c in header]
    if len(yaw_cols) != 1:
        msg = "missing column (give yaw in rad or yaw_deg)" if not yaw_cols else "give either yaw or yaw_deg, not both"
        raise _csv_error(name, msg, head_line, "yaw")
    yaw_col = yaw_cols[0]
    data = np.empty((len(rows) - 1, len(header)))
    prev_t, prev_line = -np.inf, None
    t_index = header.index("t")
    for r, (lineno, fields) in enumerate(rows[1:]):
        if len(fields) != len(header):
            raise _csv_error(name, f"expected {len(header)} fields ({','.join(header)}), got {len(fields)}", lineno)
        for c, (col, field) in enumerate(zip(header, fields)):
            try:
                value = float(field)
            except ValueError:
                raise _csv_error(name, f"not a number: {field!r}", lineno, col) from None
            if not np.isfinite(value):
                raise _csv_error(name, f"value is not finite: {field!r}", lineno, col)
            data[r, c] = value
        t_now = data[r, t_index]
        if t_now <= prev_t:
            raise _csv_error(
                name, f"time {t_now:g} s does not increase (previous {prev_t:g} s on line {prev_line})", lineno, "t"
            )
        prev_t, prev_line = t_now, lineno
    if data.shape[0] < 6:
        raise _csv_error(name, f"needs at least 6 data rows for the quintic spline fit, got {data.shape[0]}")
    col = {h: data[:, i] for i, h in enumerate(header)}
    yaw = col[yaw_col] if yaw_col == "yaw" else np.deg2rad(col[yaw_col])
    path_ = SampledPath(times_s=col["t"], positions=np.stack([col["x"], col["y"], col["z"]], axis=-1))
    return Reference(path_, GivenYaw(times_s=col["t"], yaw_rad=yaw, end_rates_zero=False))


# ----------------------------------------------------------------------------
# terminal hold: brake to rest, then hover
# ----------------------------------------------------------------------------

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
        rows.append(_falling(powers, k))
        rhs.append(np.zeros(start.shape[1]))
    return _solve_kkt(_cost_hessian(degree, cost_order), np.array(rows), np.array(rhs), "terminal hold")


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
        t, shape = _flat_times(t)
        levels = [np.zeros((t.shape[0], 3)) for _ in range(N_LEVELS)]
        levels[0][:] = self.final_position
        on_base = t <= self.end_s
        if np.any(on_base):
            for out, lv in zip(levels, self.base.derivatives(t[on_base])):
                out[on_base] = lv
        braking = (t > self.end_s) & (t <= self.end_s + self.brake_s)
        if self.coeffs is not None and np.any(braking):
            tau = (t[braking] - self.end_s) / self.brake_s
            for out, lv in zip(levels, _poly_levels(self.coeffs, tau, self.brake_s)):
                out[braking] = lv
        return _shaped(levels, shape)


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
        lv = _poly_levels(self.coeffs, tau, self.brake_s, n_levels=2)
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
        smallest peak.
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
    hold = _number("terminal hold hold_s", hold_s, "s")
    if hold < 0.0:
        raise InputError(f"terminal hold hold_s must be >= 0 s, got {hold_s!r}")
    a_max = _positive("terminal hold max_brake_acc_m_s2", max_brake_acc_m_s2, "m/s^2")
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
        brake = _number("terminal hold brake_s", brake_s, "s")
        if brake < 0.0 or (brake == 0.0 and moving):
            raise InputError(
                f"terminal hold brake_s must be > 0 s: the reference ends moving "
                f"(|v| = {np.linalg.norm(start[1]):.3g} m/s, yaw rate {yaw_rate:.3g} rad/s), got {brake_s!r}"
            )
    if brake > 0.0:
        coeffs = _frozen(_brake_coeffs(start, brake, degree=9, n_end=4, cost_order=4))
        yaw_coeffs = _frozen(
            _brake_coeffs(np.array([[0.0], [yaw_rate], [yaw_acc]]), brake, degree=6, n_end=3, cost_order=3)
        )
        final = _frozen(coeffs.sum(axis=0))
    else:
        coeffs = yaw_coeffs = None
        final = _frozen(start[0])
    path_ = _BrakedPath(
        base=reference.path, end_s=end, brake_s=brake, hold_s=hold, coeffs=coeffs, final_position=final
    )
    policy = _BrakedYaw(
        base=reference.bound_yaw_policy,
        end_s=end,
        brake_s=brake,
        coeffs=yaw_coeffs,
        end_vel=_frozen(start[1]),
        end_acc=_frozen(start[2]),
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
        coeffs = _brake_coeffs(start, span, degree=9, n_end=4, cost_order=4)
        peak = float(np.max(np.linalg.norm(_poly_levels(coeffs, tau, span, n_levels=3)[2], axis=1)))
        if peak <= limit:
            return span
        if peak < best_peak:
            best, best_peak = span, peak
    return best
