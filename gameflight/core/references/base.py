"""The base of the references: Gamma(t) = [x*, y*, z*, psi*] (paper section II).

A :class:`Reference` couples a :class:`PositionPath` (position and its first
four derivatives, world frame z up, SI units) with a :class:`YawPolicy` (yaw
and yaw rate, rad and rad/s, about world z, measured from world x). Every
``sample`` call is vectorised over a 1-D array of times (s) and returns a
:class:`RefSample` with arrays of shape (N, 3) or (N,).

The flatness map (:mod:`gameflight.core.flatness`) needs position up to jerk
and yaw up to its rate; every path also gives snap in closed form.

This module also holds :class:`ConstantYaw` (the default yaw of a Reference),
:class:`WithDuration` (a path flown for a given horizon) and the helpers the
paths share: argument checks and the polynomial machinery (derivative levels
of a polynomial in normalised time, the integrated-squared-derivative cost and
the exact KKT solve) used by the line, the minimum-snap waypoints and the
terminal hold. Each path kind has its own module in this package.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar, Optional

import numpy as np

from gameflight.core.parameters import check_parameters
from gameflight.errors import InputError

__all__ = [
    "N_LEVELS",
    "RefSample",
    "PositionPath",
    "PATH_KINDS",
    "YawPolicy",
    "ConstantYaw",
    "Reference",
    "WithDuration",
    "vec3",
    "number",
    "positive",
    "flat_times",
    "shaped",
    "falling",
    "poly_levels",
    "frozen",
    "as_times",
    "as_points",
    "cost_hessian",
    "solve_kkt",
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


#: every path class a mission can name, by its ``kind`` (filled in by :meth:`PositionPath.__init_subclass__`)
PATH_KINDS: dict[str, type[PositionPath]] = {}


class PositionPath(ABC):
    """A smooth position path p*(t) over [0, duration].

    A mission kind is a frozen dataclass subclass with a ``kind`` and its mission
    parameters as fields marked as :mod:`gameflight.core.parameters` says
    (``radius_m: Annotated[float, Positive, Unit("m")]``). Defining it registers
    it in :data:`PATH_KINDS`; the configuration layer derives the mission spec
    from its fields (the pydantic model, the error messages, the natural
    duration), and :meth:`__post_init__` checks the same constraints in core.
    So a new kind is its module in this package (imported by the package's
    ``__init__``, which imports every module of it) plus its test.
    """

    #: natural length of the path in s (a periodic curve: one period unless told otherwise)
    duration: float
    #: the mission's ``reference.kind`` of this class (None: not a mission kind, or one config describes itself)
    kind: ClassVar[Optional[str]] = None
    #: the mission parameter that gives the natural duration (s) before the path is built, if any
    duration_field: ClassVar[Optional[str]] = None

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        kind = cls.__dict__.get("kind")
        if kind is None:
            return
        if PATH_KINDS.setdefault(kind, cls) is not cls:
            raise TypeError(
                f"reference kind {kind!r} is defined twice: {PATH_KINDS[kind].__qualname__}, {cls.__qualname__}"
            )

    def __post_init__(self):
        """A mission kind's fields are checked against their markers (an InputError naming ``kind field``)."""
        if type(self).kind is not None:
            check_parameters(self, type(self).kind)

    @abstractmethod
    def derivatives(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity, acceleration, jerk, snap at times t (N,), each (N, 3)."""


class YawPolicy(ABC):
    """How yaw is chosen along a path."""

    @abstractmethod
    def yaw(self, t: np.ndarray, vel: np.ndarray, acc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Yaw (rad) and yaw rate (rad/s) at times t (N,), given the path's vel and acc (N, 3)."""

    def bind(self, path: PositionPath) -> YawPolicy:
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
class WithDuration(PositionPath):
    """A path flown for a given time (s): periodic curves continue, rest-to-rest paths hold their end point."""

    inner: PositionPath
    duration: float

    def derivatives(self, t):
        return self.inner.derivatives(t)


# ----------------------------------------------------------------------------
# helpers shared by the paths
# ----------------------------------------------------------------------------


def vec3(name: str, value) -> np.ndarray:
    """A finite 3-vector (m, world z up) or an InputError naming the argument."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be three finite numbers [x, y, z] in m, got {value!r}")
    return arr


def number(name: str, value, unit: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number ({unit}), got {value!r}") from None
    if not np.isfinite(x):
        raise InputError(f"{name} must be finite ({unit}), got {value!r}")
    return x


def positive(name: str, value, unit: str) -> float:
    x = number(name, value, unit)
    if x <= 0.0:
        raise InputError(f"{name} must be > 0 ({unit}), got {value!r}")
    return x


def flat_times(t) -> tuple[np.ndarray, tuple[int, ...]]:
    """Times as a flat float array, and the shape to give the outputs back."""
    t = np.asarray(t, dtype=float)
    return t.reshape(-1), t.shape


def shaped(levels, shape: tuple[int, ...]):
    """Reshape each (N, 3) level back to ``shape + (3,)``."""
    return tuple(np.asarray(x).reshape(shape + (3,)) for x in levels)


def falling(n, k: int) -> np.ndarray:
    """Falling factorial n (n-1) ... (n-k+1): the factor d^k/dtau^k brings down from tau^n."""
    n = np.asarray(n, dtype=float)
    out = np.ones_like(n)
    for i in range(k):
        out = out * (n - i)
    return out


def poly_levels(coeffs: np.ndarray, tau: np.ndarray, span_s, n_levels: int = N_LEVELS) -> list[np.ndarray]:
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
        basis = falling(n, k)[None, :] * tau[:, None] ** (n - k)[None, :]  # (N, D+1-k)
        value = np.einsum("nd,ndm->nm", basis, coeffs[:, k:, :])
        out.append(value / span[:, None] ** k)
    return out


def cost_hessian(degree: int, order: int) -> np.ndarray:
    """Q with ``c^T Q c = int_0^1 (d^order c / dtau^order)^2 dtau`` for ascending coefficients c.

    Q[n, m] = f(n) f(m) / (n + m - 2 order + 1) for n, m >= order, f the falling factorial.
    """
    n = np.arange(degree + 1)
    f = falling(n, order)
    q = np.zeros((degree + 1, degree + 1))
    idx = n[n >= order]
    q[np.ix_(idx, idx)] = np.outer(f[idx], f[idx]) / (idx[:, None] + idx[None, :] - 2 * order + 1)
    return q


#: sweeps of the symmetric (Ruiz) equilibration of a KKT matrix
_RUIZ_SWEEPS = 12


def solve_kkt(hessian: np.ndarray, a_eq: np.ndarray, b_eq: np.ndarray, what: str) -> np.ndarray:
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


def as_times(name: str, times_s, minimum: int) -> np.ndarray:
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


def as_points(name: str, positions, count: int) -> np.ndarray:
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


def frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a
