"""Nominal states and inputs from the flat outputs (paper section III.A, eqs. 4-16).

Given the reference acceleration, jerk, yaw and yaw rate, the thrust direction,
the attitude R*(t) = [x_B*, y_B*, z_B*], the specific thrust tau*(t) and the
body rates omega*(t) follow in closed form:

- eq. (4): x_C = [cos psi, sin psi, 0], y_C = [-sin psi, cos psi, 0]
- eqs. (5), (9): tau* = ||a* + g z_W||, z_B* = (a* + g z_W) / tau*
- eqs. (6)-(8): x_B* = y_C x z_B* / ||y_C x z_B*||, y_B* = z_B* x x_B*
- eqs. (12)-(13): w_y* = x_B* . j* / tau*, w_x* = -y_B* . j* / tau*
- eq. (16): w_z* = (psi_dot x_C . x_B* + w_y* y_C . z_B*) / ||y_C x z_B*||

Everything is vectorised over N samples; the quaternion series q*(t) is made
continuous in sign (NOTES.md). Frames: the paper's (world z up).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gameflight.core import quat
from gameflight.core.references import RefSample
from gameflight.core.state import G_STANDARD, N_INPUT, N_STATE, P, Q, V
from gameflight.errors import InfeasibleReference

__all__ = ["Nominal", "nominal_trajectory", "check_feasible", "MIN_TAU", "MIN_HEADING_SINE"]

#: below this specific thrust (m/s^2) the reference is (near) free fall and the attitude undefined
MIN_TAU = 0.5
#: below this ||y_C x z_B|| the heading is undefined (y_C parallel to the thrust, eq. 6 singular)
MIN_HEADING_SINE = 0.05


@dataclass(frozen=True)
class Nominal:
    """Nominal state and input along a reference, shapes t (N,), x (N, 10), u (N, 4)."""

    t: np.ndarray  #: s
    x: np.ndarray  #: X* = [p*, v*, q*] (paper frames)
    u: np.ndarray  #: U* = [tau* (m/s^2), w* (rad/s, body)]
    heading_sine: np.ndarray  #: ||y_C x z_B*|| (N,), the distance from the singularity of eq. (6)

    @property
    def q(self) -> np.ndarray:
        return self.x[:, Q]

    @property
    def tau(self) -> np.ndarray:
        return self.u[:, 0]

    @property
    def omega(self) -> np.ndarray:
        return self.u[:, 1:4]


def nominal_trajectory(ref: RefSample, g: float = G_STANDARD) -> Nominal:
    """Eqs. (4)-(16): nominal X*(t), U*(t) from a sampled reference.

    Raises
    ------
    InfeasibleReference
        Where the specific thrust is below :data:`MIN_TAU` (free fall) or the
        heading is singular (y_C parallel to z_B*), naming the first such time.
    """
    t = ref.t
    n = t.shape[0]
    thrust_vec = ref.acc + np.array([0.0, 0.0, g])
    tau = np.linalg.norm(thrust_vec, axis=1)
    bad = (
        ~np.isfinite(tau) | ~np.all(np.isfinite(ref.jerk), axis=1) | ~np.isfinite(ref.yaw) | ~np.isfinite(ref.yaw_rate)
    )
    if np.any(bad):
        k = int(np.argmax(bad))
        raise InfeasibleReference("the reference is not finite (NaN or Inf in its derivatives)", t=float(t[k]))
    low = tau < MIN_TAU
    if np.any(low):
        k = int(np.argmax(low))
        raise InfeasibleReference(
            f"specific thrust {tau[k]:.3f} m/s^2 is below {MIN_TAU} m/s^2: the reference asks for free fall "
            "(acceleration close to -g), where the attitude is undefined",
            t=float(t[k]),
        )
    z_b = thrust_vec / tau[:, None]
    cy, sy = np.cos(ref.yaw), np.sin(ref.yaw)
    zero = np.zeros(n)
    x_c = np.stack([cy, sy, zero], axis=1)
    y_c = np.stack([-sy, cy, zero], axis=1)
    yc_x_zb = np.cross(y_c, z_b)
    sine = np.linalg.norm(yc_x_zb, axis=1)
    sing = sine < MIN_HEADING_SINE
    if np.any(sing):
        k = int(np.argmax(sing))
        raise InfeasibleReference(
            "the heading is singular: y_C is (nearly) parallel to the thrust axis z_B "
            f"(||y_C x z_B|| = {sine[k]:.3g}); "
            "eq. (6) has no solution (the reference asks for a 90 degree tilt about the heading axis)",
            t=float(t[k]),
        )
    x_b = yc_x_zb / sine[:, None]
    y_b = np.cross(z_b, x_b)
    rot = np.stack([x_b, y_b, z_b], axis=2)  # columns
    q = quat.make_continuous(quat.rot_to_quat(rot))

    w_y = np.einsum("ij,ij->i", x_b, ref.jerk) / tau
    w_x = -np.einsum("ij,ij->i", y_b, ref.jerk) / tau
    w_z = (ref.yaw_rate * np.einsum("ij,ij->i", x_c, x_b) + w_y * np.einsum("ij,ij->i", y_c, z_b)) / sine

    x = np.empty((n, N_STATE))
    x[:, P] = ref.pos
    x[:, V] = ref.vel
    x[:, Q] = q
    u = np.empty((n, N_INPUT))
    u[:, 0] = tau
    u[:, 1] = w_x
    u[:, 2] = w_y
    u[:, 3] = w_z
    return Nominal(t=t.copy(), x=x, u=u, heading_sine=sine)


def check_feasible(
    nominal: Nominal,
    tau_limits: tuple[float, float],
    max_body_rate: tuple[float, float, float] | np.ndarray,
    margin: float = 1.0,
) -> None:
    """Refuse a nominal whose thrust or body rates exceed ``margin`` times the vehicle's limits.

    ``tau_limits`` are (min, max) specific thrust in m/s^2; the usable band is
    shrunk about its middle by ``margin``. ``max_body_rate`` is per body axis, rad/s.

    Raises
    ------
    InfeasibleReference
        Naming the first time, the quantity, its value and the limit.
    """
    lo, hi = tau_limits
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo) * margin
    lo_m, hi_m = mid - half, mid + half
    tau = nominal.tau
    over = (tau > hi_m) | (tau < lo_m)
    if np.any(over):
        k = int(np.argmax(over))
        raise InfeasibleReference(
            f"nominal specific thrust {tau[k]:.2f} m/s^2 is outside the usable band [{lo_m:.2f}, {hi_m:.2f}] m/s^2 "
            f"({margin:.0%} of the vehicle's thrust range [{lo:.2f}, {hi:.2f}]): "
            "the reference is too aggressive for the vehicle",
            t=float(nominal.t[k]),
        )
    lim = np.asarray(max_body_rate, dtype=float) * margin
    rates = np.abs(nominal.omega)
    over = rates > lim[None, :]
    if np.any(over):
        k, axis = np.unravel_index(int(np.argmax(over)), over.shape)
        name = "xyz"[axis]
        raise InfeasibleReference(
            f"nominal body rate w_{name} = {nominal.omega[k, axis]:.2f} rad/s exceeds {lim[axis]:.2f} rad/s "
            f"({margin:.0%} of the vehicle's limit {lim[axis] / margin:.2f} rad/s)",
            t=float(nominal.t[k]),
        )
