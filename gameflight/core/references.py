"""Position and yaw references Gamma(t) = [x*, y*, z*, psi*] (paper section II).

A :class:`Reference` couples a :class:`PositionPath` (position and its first
three derivatives, world frame z up, SI units) with a :class:`YawPolicy` (yaw
and yaw rate, rad and rad/s, about world z, measured from world x). Every
``sample`` call is vectorised over a 1-D array of times (s) and returns a
:class:`RefSample` with arrays of shape (N, 3) or (N,).

The flatness map (:mod:`gameflight.core.flatness`) needs position up to jerk
and yaw up to its rate; paths also give snap where they can (used to check
smoothness), else zeros.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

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

    @property
    def duration(self) -> float:
        return float(self.path.duration)

    def sample(self, t: np.ndarray | float) -> RefSample:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        pos, vel, acc, jerk, snap = self.path.derivatives(t)
        yaw, yaw_rate = self.yaw_policy.yaw(t, vel, acc)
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
