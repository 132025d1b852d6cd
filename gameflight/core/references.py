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

__all__ = [
    "RefSample",
    "PositionPath",
    "YawPolicy",
    "Reference",
    "Viviani",
    "ConstantYaw",
]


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
