"""Frame conversions between the paper's frames and PX4/MAVLink's, the only place a sign flips.

The paper's world frame is taken as **ENU** (x east, y north, z up) and its
body frame as **FLU** (x forward, y left, z up along the thrust). PX4 and
MAVLink use **NED** (x north, y east, z down) and **FRD** (x forward, y right,
z down). The conversions are the ones MAVROS uses:

- world vectors (positions, velocities, accelerations)::

      x_ned = y_enu,   y_ned = x_enu,   z_ned = -z_enu

  i.e. ``v_ned = R_NED_ENU v_enu`` with ``R_NED_ENU = [[0,1,0],[1,0,0],[0,0,-1]]``,
  a rotation by pi about (1, 1, 0)/sqrt(2) (symmetric: it is its own inverse);
- body vectors (body rates, body forces)::

      x_frd = x_flu,   y_frd = -y_flu,   z_frd = -z_flu

  i.e. ``omega_frd = (p, -q, -r)``, a rotation by pi about body x;
- attitudes, unit quaternions [w, x, y, z] body to world::

      q_ned_frd = q_NED_ENU (x) q_enu_flu (x) q_FLU_FRD

  so that ``R(q_ned_frd) = R_NED_ENU R(q_enu_flu) R_FLU_FRD``;
- yaw (heading of body x from world x, positive about world z)::

      yaw_ned = pi/2 - yaw_enu   (wrapped to (-pi, pi])

Every function takes one vector of shape (3,) (or quaternion (4,)) or a stack
(N, 3) / (N, 4) and returns the same shape. Each conversion is its own inverse
(an involution); the two names of a pair exist so that a call says its
direction. The quaternion algebra itself is :mod:`gameflight.core.quat`.
"""

from __future__ import annotations

import numpy as np

from gameflight.core.quat import quat_mul

__all__ = [
    "R_NED_ENU",
    "R_FRD_FLU",
    "Q_NED_ENU",
    "Q_FLU_FRD",
    "enu_to_ned",
    "ned_to_enu",
    "flu_to_frd",
    "frd_to_flu",
    "q_enu_flu_to_ned_frd",
    "q_ned_frd_to_enu_flu",
    "yaw_enu_to_ned",
    "yaw_ned_to_enu",
    "wrap_pi",
    "euler_ned_frd",
]

#: Rotation matrix taking ENU coordinates to NED coordinates (its own inverse and transpose).
R_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: Rotation matrix taking FLU coordinates to FRD coordinates (its own inverse and transpose).
R_FRD_FLU = np.diag([1.0, -1.0, -1.0])

_S = np.sqrt(0.5)
#: Quaternion [w, x, y, z] of R_NED_ENU: pi about (1, 1, 0)/sqrt(2).
Q_NED_ENU = np.array([0.0, _S, _S, 0.0])
#: Quaternion [w, x, y, z] taking FRD body vectors into FLU: pi about body x.
Q_FLU_FRD = np.array([0.0, 1.0, 0.0, 0.0])


def _world_swap(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.shape[-1] != 3:
        raise ValueError(f"expected a vector of shape (3,) or (N, 3), got shape {v.shape}")
    if v.ndim == 1:  # one vector (a pose, a setpoint): no stacking machinery, the same values
        return np.array([v[1], v[0], -v[2]])
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def _body_flip(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.shape[-1] != 3:
        raise ValueError(f"expected a vector of shape (3,) or (N, 3), got shape {v.shape}")
    if v.ndim == 1:
        return np.array([v[0], -v[1], -v[2]])
    return np.stack([v[..., 0], -v[..., 1], -v[..., 2]], axis=-1)


def enu_to_ned(v_enu: np.ndarray) -> np.ndarray:
    """World vector ENU -> NED: ``(x, y, z)_ned = (y, x, -z)_enu``.

    Parameters
    ----------
    v_enu : array, shape (3,) or (N, 3)
        Position (m), velocity (m/s) or acceleration (m/s^2) in ENU.

    Returns
    -------
    v_ned : array, same shape, same unit, in NED.
    """
    return _world_swap(v_enu)


def ned_to_enu(v_ned: np.ndarray) -> np.ndarray:
    """World vector NED -> ENU: ``(x, y, z)_enu = (y, x, -z)_ned``; shape (3,) or (N, 3)."""
    return _world_swap(v_ned)


def flu_to_frd(v_flu: np.ndarray) -> np.ndarray:
    """Body vector FLU -> FRD: ``(x, y, z)_frd = (x, -y, -z)_flu``.

    For body rates this is ``omega_frd = (p, -q, -r)`` with (p, q, r) the
    FLU rates in rad/s (the paper's ``U[1:4]``, eq. 1c). A thrust along FLU +z
    is along FRD -z.

    Parameters
    ----------
    v_flu : array, shape (3,) or (N, 3)

    Returns
    -------
    v_frd : array, same shape and unit.
    """
    return _body_flip(v_flu)


def frd_to_flu(v_frd: np.ndarray) -> np.ndarray:
    """Body vector FRD -> FLU: ``(x, y, z)_flu = (x, -y, -z)_frd``; shape (3,) or (N, 3)."""
    return _body_flip(v_frd)


def _q_swap(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape[-1] != 4:
        raise ValueError(f"expected a quaternion of shape (4,) or (N, 4), got shape {q.shape}")
    # The overall sign is a free choice (q and -q are one attitude); the minus
    # makes level-facing-north (ENU yaw +90 deg, w > 0) map to the identity.
    return -quat_mul(quat_mul(Q_NED_ENU, q), Q_FLU_FRD)


def q_enu_flu_to_ned_frd(q_enu_flu: np.ndarray) -> np.ndarray:
    """Attitude body FLU -> world ENU into body FRD -> world NED.

    ``q_ned_frd = q_NED_ENU (x) q_enu_flu (x) q_FLU_FRD``, hence
    ``R(q_ned_frd) = R_NED_ENU R(q_enu_flu) R_FLU_FRD``. In components this is
    ``q_ned_frd = (w + z, x + y, x - y, w - z) / sqrt(2)`` for
    ``q_enu_flu = (w, x, y, z)``; the sign is fixed (not re-normalised to
    w >= 0), so a continuous series stays continuous.

    Parameters
    ----------
    q_enu_flu : array, shape (4,) or (N, 4)
        Unit quaternions [w, x, y, z], FLU body to ENU world (the paper's q).

    Returns
    -------
    q_ned_frd : array, same shape; [w, x, y, z] as in ATTITUDE_QUATERNION q1..q4
        and SET_ATTITUDE_TARGET q.
    """
    return _q_swap(q_enu_flu)


def q_ned_frd_to_enu_flu(q_ned_frd: np.ndarray) -> np.ndarray:
    """Attitude body FRD -> world NED into the paper's FLU -> ENU (inverse of :func:`q_enu_flu_to_ned_frd`).

    ``q_enu_flu = q_ENU_NED (x) q_ned_frd (x) q_FRD_FLU``; shape (4,) or (N, 4).
    """
    return _q_swap(q_ned_frd)


def wrap_pi(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap an angle (rad) to (-pi, pi]; scalar or array."""
    a = np.asarray(angle, dtype=float)
    w = np.pi - np.mod(np.pi - a, 2.0 * np.pi)
    return float(w) if w.ndim == 0 else w


def yaw_enu_to_ned(yaw_enu: np.ndarray | float) -> np.ndarray | float:
    """Heading ENU -> NED: ``yaw_ned = pi/2 - yaw_enu``, wrapped to (-pi, pi] (rad).

    ENU yaw is measured from east, counter-clockwise seen from above; NED yaw
    from north, clockwise seen from above.
    """
    return wrap_pi(np.pi / 2 - np.asarray(yaw_enu, dtype=float))


def yaw_ned_to_enu(yaw_ned: np.ndarray | float) -> np.ndarray | float:
    """Heading NED -> ENU: ``yaw_enu = pi/2 - yaw_ned``, wrapped to (-pi, pi] (rad)."""
    return wrap_pi(np.pi / 2 - np.asarray(yaw_ned, dtype=float))


def euler_ned_frd(q_ned_frd: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad) of a body-FRD-to-NED attitude, the MAVLink ATTITUDE convention.

    Intrinsic Z-Y-X (yaw about NED down, then pitch about the new right axis,
    then roll about forward): ``R = Rz(yaw) Ry(pitch) Rx(roll)``. Positive roll
    is right wing down, positive pitch nose up, yaw from north towards east.

    Parameters
    ----------
    q_ned_frd : array, shape (4,) or (N, 4), [w, x, y, z].

    Returns
    -------
    euler : array, shape (3,) or (N, 3), [roll, pitch, yaw] in rad.
    """
    q = np.asarray(q_ned_frd, dtype=float)
    if q.shape[-1] != 4:
        raise ValueError(f"expected a quaternion of shape (4,) or (N, 4), got shape {q.shape}")
    w, x, y, z = np.moveaxis(q, -1, 0)
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)
