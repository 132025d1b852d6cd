"""Quaternion and rotation helpers in the paper's convention.

Quaternions are scalar first, ``q = [q0, q1, q2, q3] = [w, x, y, z]``, unit
norm, and rotate body vectors into the world: ``v_world = R(q) v_body``.
Body rates ``omega`` are in the body frame, rad/s. Every function accepts a
single quaternion of shape (4,) or a stack of shape (N, 4) (likewise (3,) or
(N, 3) for vectors) and returns the matching shape.

Kinematics (paper eq. 1c, with NOTES.md item 2)::

    q_dot = 1/2 [Q^T; W] omega = 1/2 Omega(omega) q

These are mathematical identities in one frame; conversions between the
paper's z-up frames and MAVLink's NED/FRD live in :mod:`gameflight.frames`.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "quat_mul",
    "quat_conj",
    "quat_normalize",
    "quat_to_rot",
    "rot_to_quat",
    "z_body",
    "xi_matrix",
    "omega_matrix",
    "quat_exp_step",
    "yaw_of",
    "quat_from_yaw",
    "hat",
    "vee",
    "make_continuous",
]


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a (x) b`` of scalar-first quaternions, shapes (..., 4)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape == (4,) and b.shape == (4,):  # one product (fly's tick, a pose): the same sums on Python floats,
        aw, ax, ay, az = a.tolist()  # bit for bit, without the array machinery's per-call cost (issue 19)
        bw, bx, by, bz = b.tolist()
        return np.array(
            [
                aw * bw - ax * bx - ay * by - az * bz,
                aw * bx + ax * bw + ay * bz - az * by,
                aw * by - ax * bz + ay * bw + az * bx,
                aw * bz + ax * by - ay * bx + az * bw,
            ]
        )
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conj(q: np.ndarray) -> np.ndarray:
    """Conjugate (the inverse of a unit quaternion), shape (..., 4)."""
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Scale to unit norm, shape (..., 4)."""
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """Rotation matrix R(q) (body to world), shape (..., 3, 3), columns x_B, y_B, z_B."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = np.moveaxis(q, -1, 0)
    r = np.empty(q.shape[:-1] + (3, 3))
    r[..., 0, 0] = w * w + x * x - y * y - z * z
    r[..., 0, 1] = 2 * (x * y - w * z)
    r[..., 0, 2] = 2 * (x * z + w * y)
    r[..., 1, 0] = 2 * (x * y + w * z)
    r[..., 1, 1] = w * w - x * x + y * y - z * z
    r[..., 1, 2] = 2 * (y * z - w * x)
    r[..., 2, 0] = 2 * (x * z - w * y)
    r[..., 2, 1] = 2 * (y * z + w * x)
    r[..., 2, 2] = w * w - x * x - y * y + z * z
    return r


def rot_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion of a rotation matrix, shape (..., 4), with w >= 0.

    Shepperd's method: the largest of the four diagonal combinations is taken
    as pivot, so the result is accurate for every rotation.
    """
    r = np.asarray(r, dtype=float)
    shape = r.shape[:-2]
    r = r.reshape(-1, 3, 3)
    n = r.shape[0]
    t = np.stack(
        [
            r[:, 0, 0] + r[:, 1, 1] + r[:, 2, 2],
            r[:, 0, 0] - r[:, 1, 1] - r[:, 2, 2],
            -r[:, 0, 0] + r[:, 1, 1] - r[:, 2, 2],
            -r[:, 0, 0] - r[:, 1, 1] + r[:, 2, 2],
        ],
        axis=1,
    )
    k = np.argmax(t, axis=1)
    q = np.empty((n, 4))
    idx = np.arange(n)
    s = np.sqrt(1.0 + t[idx, k]) * 2.0  # s = 4 * |component k|
    # pivot w
    m = k == 0
    q[m, 0] = 0.25 * s[m]
    q[m, 1] = (r[m, 2, 1] - r[m, 1, 2]) / s[m]
    q[m, 2] = (r[m, 0, 2] - r[m, 2, 0]) / s[m]
    q[m, 3] = (r[m, 1, 0] - r[m, 0, 1]) / s[m]
    m = k == 1
    q[m, 0] = (r[m, 2, 1] - r[m, 1, 2]) / s[m]
    q[m, 1] = 0.25 * s[m]
    q[m, 2] = (r[m, 0, 1] + r[m, 1, 0]) / s[m]
    q[m, 3] = (r[m, 0, 2] + r[m, 2, 0]) / s[m]
    m = k == 2
    q[m, 0] = (r[m, 0, 2] - r[m, 2, 0]) / s[m]
    q[m, 1] = (r[m, 0, 1] + r[m, 1, 0]) / s[m]
    q[m, 2] = 0.25 * s[m]
    q[m, 3] = (r[m, 1, 2] + r[m, 2, 1]) / s[m]
    m = k == 3
    q[m, 0] = (r[m, 1, 0] - r[m, 0, 1]) / s[m]
    q[m, 1] = (r[m, 0, 2] + r[m, 2, 0]) / s[m]
    q[m, 2] = (r[m, 1, 2] + r[m, 2, 1]) / s[m]
    q[m, 3] = 0.25 * s[m]
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    q = quat_normalize(q)
    return q.reshape(shape + (4,))


def z_body(q: np.ndarray) -> np.ndarray:
    """Thrust axis z_B(q) in the world (NOTES.md conventions; B_tau of eq. 17), shape (..., 3)."""
    q = np.asarray(q, dtype=float)
    if q.shape == (4,):  # one quaternion: the same sums on Python floats, bit for bit (see quat_mul)
        w, x, y, z = q.tolist()
        return np.array([2 * (w * y + x * z), 2 * (y * z - w * x), w * w - x * x - y * y + z * z])
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([2 * (w * y + x * z), 2 * (y * z - w * x), w * w - x * x - y * y + z * z], axis=-1)


def xi_matrix(q: np.ndarray) -> np.ndarray:
    """The 4x3 matrix [Q^T; W] of eqs. (1c)-(2), shape (..., 4, 3); q_dot = 1/2 xi(q) omega."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = np.moveaxis(q, -1, 0)
    m = np.empty(q.shape[:-1] + (4, 3))
    m[..., 0, :] = np.stack([-x, -y, -z], axis=-1)
    m[..., 1, :] = np.stack([w, -z, y], axis=-1)
    m[..., 2, :] = np.stack([z, w, -x], axis=-1)
    m[..., 3, :] = np.stack([-y, x, w], axis=-1)
    return m


def omega_matrix(omega: np.ndarray) -> np.ndarray:
    """Omega(w) of NOTES.md item 2 (4x4, shape (..., 4, 4)); q_dot = 1/2 Omega(w) q."""
    omega = np.asarray(omega, dtype=float)
    wx, wy, wz = np.moveaxis(omega, -1, 0)
    zero = np.zeros_like(wx)
    rows = [
        [zero, -wx, -wy, -wz],
        [wx, zero, wz, -wy],
        [wy, -wz, zero, wx],
        [wz, wy, -wx, zero],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def quat_exp_step(q: np.ndarray, omega: np.ndarray, dt: float) -> np.ndarray:
    """Exact attitude update for a body rate held constant over dt: q (x) exp(omega dt / 2)."""
    omega = np.asarray(omega, dtype=float)
    angle = np.linalg.norm(omega, axis=-1, keepdims=True) * dt
    half = 0.5 * angle
    with np.errstate(invalid="ignore", divide="ignore"):
        axis = np.where(angle > 1e-12, omega * dt / np.where(angle > 0, angle, 1.0), 0.0)
    dq = np.concatenate([np.cos(half), axis * np.sin(half)], axis=-1)
    return quat_mul(q, dq)


def yaw_of(q: np.ndarray) -> np.ndarray:
    """Yaw angle (rad) of the body x axis projected on the world x-y plane, shape (...)."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def quat_from_yaw(yaw: np.ndarray | float) -> np.ndarray:
    """Level attitude with the given yaw (rad) about world z, shape (..., 4)."""
    yaw = np.asarray(yaw, dtype=float)
    zero = np.zeros_like(yaw)
    return np.stack([np.cos(yaw / 2), zero, zero, np.sin(yaw / 2)], axis=-1)


def hat(v: np.ndarray) -> np.ndarray:
    """Skew matrix of eq. (3): hat(a) b = a x b, shape (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    x, y, z = np.moveaxis(v, -1, 0)
    zero = np.zeros_like(x)
    return np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1), np.stack([-y, x, zero], -1)], axis=-2)


def vee(m: np.ndarray) -> np.ndarray:
    """Inverse of :func:`hat` (takes the skew part), shape (..., 3)."""
    m = np.asarray(m, dtype=float)
    return 0.5 * np.stack(
        [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], axis=-1
    )


def make_continuous(q: np.ndarray) -> np.ndarray:
    """Flip signs along a time series of quaternions (N, 4) so that q[k] . q[k-1] >= 0.

    q and -q are the same attitude; the error e = X - X* subtracts quaternions,
    so the nominal q*(t) must not jump in sign between samples (NOTES.md).
    """
    q = np.array(q, dtype=float, copy=True)
    if q.ndim != 2 or len(q) < 2:
        return q
    dots = np.einsum("ij,ij->i", q[1:], q[:-1])
    flips = np.cumprod(np.where(dots < 0, -1.0, 1.0))
    q[1:] *= flips[:, None]
    return q
