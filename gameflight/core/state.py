"""State and command layouts of the paper, defined once.

State ``X = [p (3), v (3), q (4)]`` (10 numbers): position (m) and velocity
(m/s) in the world frame (z up), attitude as a unit quaternion [w, x, y, z]
body (z along thrust) to world. Input ``U = [tau, wx, wy, wz]``: specific
thrust tau (m/s^2, thrust over mass) and body rates (rad/s, body frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Standard gravity (m/s^2), the default of every mission.
G_STANDARD = 9.80665

N_STATE = 10
N_INPUT = 4
P = slice(0, 3)  #: position block of X
V = slice(3, 6)  #: velocity block of X
Q = slice(6, 10)  #: quaternion block of X
TAU = 0  #: specific-thrust entry of U
OMEGA = slice(1, 4)  #: body-rate block of U


@dataclass(frozen=True)
class State:
    """Vehicle state in the paper's frames (see module docstring)."""

    p: np.ndarray  #: position, world z up, m, shape (3,)
    v: np.ndarray  #: velocity, world z up, m/s, shape (3,)
    q: np.ndarray  #: attitude body->world, [w, x, y, z], shape (4,)

    def as_vector(self) -> np.ndarray:
        return np.concatenate([self.p, self.v, self.q])

    @classmethod
    def from_vector(cls, x: np.ndarray) -> State:
        x = np.asarray(x, dtype=float)
        return cls(p=x[P].copy(), v=x[V].copy(), q=x[Q].copy())

    @classmethod
    def at_rest(cls, p=(0.0, 0.0, 0.0), yaw: float = 0.0) -> State:
        return cls(
            p=np.asarray(p, dtype=float),
            v=np.zeros(3),
            q=np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]),
        )


@dataclass(frozen=True)
class Command:
    """A thrust and body-rate command in the paper's frames (eq. 23)."""

    tau: float  #: specific thrust, m/s^2, along body z
    omega: np.ndarray  #: body rates, rad/s, body frame (x fwd, y left, z up along thrust), shape (3,)

    def as_vector(self) -> np.ndarray:
        return np.concatenate([[self.tau], self.omega])

    def __iter__(self):
        """Unpack as ``tau, omega = command``."""
        return iter((self.tau, self.omega))

    def is_finite(self) -> bool:
        return bool(np.isfinite(self.tau) and np.all(np.isfinite(self.omega)))
