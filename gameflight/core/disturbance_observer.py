"""An acceleration-disturbance observer and the nominal it shifts (offset-free tracking; beyond the paper).

Drag, wind and a wrong thrust map all enter eq. (1b) as an unknown specific force
(world frame z up, m/s^2)::

    v_dot = tau z_B(q) - g z_W + d(t)

The observer estimates d and its rate from the velocity residual, with d modelled as
a ramp (constant rate, a third-order observer; facts: /work/shared/reference/robust-flight.md
section 2.2, the disturbance states of offset-free MPC)::

    v_hat' = tau z_B(q) - g z_W + d_hat + 3 w (v - v_hat)
    d_hat' = d_dot_hat + 3 w^2 (v - v_hat)
    d_dot_hat' = w^3 (v - v_hat)

three poles at -w (``bandwidth_rad_s``) per world axis; tau and q are the command sent
over the interval and the attitude measured at its start. The estimation error is
``d - d_hat = s^2 (s + 3w) / (s + w)^3 d``: a constant d and a ramp are estimated without
offset; a sinusoid of angular frequency om is followed with an error of about 3 (om / w)^2
of its amplitude (11 % at the Viviani curve's 0.79 rad/s and w = 4 rad/s). It is stepped
once per controller tick (forward Euler, the tick's own dt), ``d_hat`` clamped to
+-``limit_m_s2`` per axis; an interval whose command was clipped (:meth:`DisturbanceObserver.skip`) or longer than
:data:`MAX_STEP_S` only resets v_hat to the measurement.

The estimate is flown as a shift of the nominal (the steady-state target of offset-free
MPC, computed in closed form by flatness, :func:`shifted_nominal`): the thrust vector
``f* = tau* z_B* = a* + g z_W`` of eqs. (5), (9) becomes ``f' = f* - d_hat``, so

    tau' = |f'|,  z_B' = f' / tau',  q' = q_rot(z_B* -> z_B') (x) q*   (the smallest rotation, world frame)
    w_x' = w_x* + y_B' . d_dot_hat / tau',  w_y' = w_y* - x_B' . d_dot_hat / tau'   (eqs. 12-13 with j - d_dot)

and the game's feedback acts on the error to that shifted nominal: its gains, planned
along the unshifted nominal, are unchanged.
"""

from __future__ import annotations

import math

import numpy as np

from gameflight.core import quat
from gameflight.core.state import G_STANDARD, Q

__all__ = [
    "DisturbanceObserver",
    "shifted_nominal",
    "DEFAULT_BANDWIDTH_RAD_S",
    "DEFAULT_LIMIT_M_S2",
    "MAX_STEP_S",
    "DEFAULT_MIN_HEIGHT_M",
]

#: default w, rad/s: settles in about 1.5 s; the Viviani curve's drag (0.39 and 0.79 rad/s) is followed within
#: 3 % and 11 % (docs/robustness.md measures 2, 4 and 8)
DEFAULT_BANDWIDTH_RAD_S = 4.0
#: default clamp of each component of d_hat, m/s^2 (a 0.4 g push; a 3 m/s wind on RotorPy's Hummingbird is ~1)
DEFAULT_LIMIT_M_S2 = 4.0
#: an interval between two measurements longer than this (a stall, a lost pose) is not integrated, s
MAX_STEP_S = 0.1
#: default height below which nothing is integrated, m (world z up, ground at 0): on the ground the ground's
#: reaction is a push the nominal must not cancel (the hover-throttle estimate's fly.hover_estimator.min_height_m)
DEFAULT_MIN_HEIGHT_M = 0.3


class DisturbanceObserver:
    """Third-order observer of the specific force d (world frame z up, m/s^2) from the velocity (module docstring).

    Parameters
    ----------
    bandwidth_rad_s : w, the triple pole of the error dynamics, rad/s (> 0)
    limit_m_s2 : clamp of each component of d_hat, m/s^2 (> 0)
    g : gravity, m/s^2
    min_height_m : below this height (world z up, ground at 0) an interval is not integrated, m (>= 0)
    """

    def __init__(
        self,
        bandwidth_rad_s: float = DEFAULT_BANDWIDTH_RAD_S,
        limit_m_s2: float = DEFAULT_LIMIT_M_S2,
        g: float = G_STANDARD,
        min_height_m: float = DEFAULT_MIN_HEIGHT_M,
    ):
        w = float(bandwidth_rad_s)
        if not (math.isfinite(w) and w > 0.0):
            raise ValueError(f"bandwidth_rad_s must be a positive number, got {bandwidth_rad_s!r}")
        lim = float(limit_m_s2)
        if not (math.isfinite(lim) and lim > 0.0):
            raise ValueError(f"limit_m_s2 must be a positive number, got {limit_m_s2!r}")
        self.bandwidth_rad_s = w
        self.limit_m_s2 = lim
        self.g = float(g)
        self.min_height_m = float(min_height_m)
        self.reset()

    def reset(self) -> None:
        """Forget everything (on the switch into offboard): d_hat = 0, d_dot_hat = 0, no velocity yet."""
        self.d_hat_m_s2 = np.zeros(3)  #: estimated specific force, world, m/s^2
        self.d_dot_hat_m_s3 = np.zeros(3)  #: its rate, world, m/s^3
        self.updates = 0  #: intervals integrated
        self._v_hat: np.ndarray | None = None
        self._last: tuple[float, float, np.ndarray] | None = None  # (t, tau, q) of the last command
        self._skip = True

    def observe(self, t: float, v_world: np.ndarray, height_m: float | None = None) -> None:
        """Step the observer over the interval since the last :meth:`sent` to time t with the measured velocity.

        v_world : (3,) m/s, world z up; height_m : the measured height (world z, m), or None.
        The first call, any call after :meth:`skip` and any below ``min_height_m`` only set
        v_hat to the measurement.
        """
        v = np.asarray(v_world, dtype=float)
        last, skip = self._last, self._skip
        self._skip = False
        if height_m is not None and not height_m >= self.min_height_m:
            skip = True
        if last is None or skip or self._v_hat is None or not np.all(np.isfinite(v)):
            self._v_hat = v.copy() if np.all(np.isfinite(v)) else None
            return
        t0, tau, q = last
        dt = float(t) - t0
        if not (0.0 < dt <= MAX_STEP_S):
            self._v_hat = v.copy()
            return
        w = self.bandwidth_rad_s
        a_model = tau * quat.z_body(q) - np.array([0.0, 0.0, self.g])
        v_pred = self._v_hat + dt * (a_model + self.d_hat_m_s2)
        d_pred = self.d_hat_m_s2 + dt * self.d_dot_hat_m_s3
        r = v - v_pred
        self._v_hat = v_pred + 3.0 * w * dt * r
        lim = self.limit_m_s2
        self.d_hat_m_s2 = np.clip(d_pred + 3.0 * w * w * dt * r, -lim, lim)
        self.d_dot_hat_m_s3 = self.d_dot_hat_m_s3 + w**3 * dt * r
        at_limit = np.abs(self.d_hat_m_s2) >= lim  # anti-windup: no rate pushing further out
        self.d_dot_hat_m_s3[at_limit & (np.sign(self.d_dot_hat_m_s3) == np.sign(self.d_hat_m_s2))] = 0.0
        self.updates += 1

    def sent(self, t: float, tau_m_s2: float, q: np.ndarray) -> None:
        """The command held from time t: specific thrust (m/s^2) and the attitude measured then ([w, x, y, z])."""
        self._last = (float(t), float(tau_m_s2), np.asarray(q, dtype=float).copy())

    def skip(self) -> None:
        """The last command was clipped downstream: its interval is not integrated (v_hat restarts)."""
        self._skip = True

    def as_dict(self) -> dict:
        """The estimate as plain floats (for a summary)."""
        return {
            "d_hat_m_s2": [float(x) for x in self.d_hat_m_s2],
            "d_dot_hat_m_s3": [float(x) for x in self.d_dot_hat_m_s3],
            "bandwidth_rad_s": self.bandwidth_rad_s,
            "updates": int(self.updates),
        }


def shifted_nominal(
    x_nom: np.ndarray, u_nom: np.ndarray, d_m_s2: np.ndarray, d_dot_m_s3: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """X*, U* shifted to fly the thrust vector f* - d (module docstring), shapes (10,), (4,) (copies).

    x_nom : (10,) [p*, v*, q*]; u_nom : (4,) [tau* (m/s^2), w* (rad/s, body)];
    d_m_s2 : (3,) world; d_dot_m_s3 : (3,) world. p* and v* are unchanged; q' and tau'
    are exact for any d (the attitude is the smallest rotation of z_B* onto z_B'); the
    rates add the first-order term of d_dot. With d = d_dot = 0 the inputs are returned (copied).
    """
    x = np.array(x_nom, dtype=float)
    u = np.array(u_nom, dtype=float)
    d = np.asarray(d_m_s2, dtype=float)
    q0 = x[Q]
    z0 = quat.z_body(q0)
    f = u[0] * z0 - d
    tau = float(np.linalg.norm(f))
    if tau <= 0.0 or not math.isfinite(tau):
        return x, u
    z1 = f / tau
    axis = np.cross(z0, z1)
    s = float(np.linalg.norm(axis))
    if s > 1e-15:
        angle = math.atan2(s, float(z0 @ z1))
        half = 0.5 * angle
        q_rot = np.concatenate([[math.cos(half)], math.sin(half) * axis / s])
        x[Q] = quat.quat_mul(q_rot, q0)
    u[0] = tau
    d_dot = np.asarray(d_dot_m_s3, dtype=float)
    if np.any(d_dot):
        r = quat.quat_to_rot(x[Q])
        u[1] += float(r[:, 1] @ d_dot) / tau
        u[2] -= float(r[:, 0] @ d_dot) / tau
    return x, u
