"""What the controller measures in SITL: a mocap-like pose feed (paper section V.B).

The pose is sampled from the true state at ``mocap_rate_hz`` (240 Hz in the
paper's experiment); Gaussian noise is added (position: per world axis, m;
attitude: a rotation vector per body axis, rad, ``q_meas = q (x) exp(dtheta/2)``);
the controller receives the newest sample whose stamp is at most
``t - latency_s``. Velocity is either the true one plus noise, or, as in the
experiment, the Savitzky-Golay derivative of the last ``savgol_window`` noisy
positions that the controller may see: the estimator ``gameflight fly`` runs
on a udp or mocap pose (:class:`gameflight.core.estimation.SavitzkyGolayVelocity`,
its start-up included), fed each sample once it is old enough.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from gameflight.config.sitl import SensorConfig
from gameflight.core.estimation import SavitzkyGolayVelocity
from gameflight.core.state import State

__all__ = ["PoseSensor"]


def _rotate_body(q: np.ndarray, rx: float, ry: float, rz: float) -> np.ndarray:
    """q (x) exp([rx, ry, rz] / 2): q rotated by a body-frame rotation vector (rad); as quat_exp_step, for one q."""
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle < 1e-15:
        return np.array(q, dtype=float)
    c, k = math.cos(0.5 * angle), math.sin(0.5 * angle) / angle
    bx, by, bz = rx * k, ry * k, rz * k
    aw, ax, ay, az = (float(v) for v in q)
    return np.array(
        [
            aw * c - ax * bx - ay * by - az * bz,
            aw * bx + ax * c + ay * bz - az * by,
            aw * by - ax * bz + ay * c + az * bx,
            aw * bz + ax * by - ay * bx + az * c,
        ]
    )


class PoseSensor:
    """A noisy, late pose feed with an optional Savitzky-Golay velocity.

    Parameters
    ----------
    config : the ``sitl.sensors`` section.
    rng : Generator for the noise (seeded by the caller).
    """

    def __init__(self, config: SensorConfig, rng: np.random.Generator):
        self.config = config
        self.rng = rng
        self.period = 1.0 / config.mocap_rate_hz
        self._samples: deque = deque(maxlen=self.capacity(config))  # (stamp, p, v, q)
        self._block = np.empty((0, 9))
        self._block_i = 0
        self._velocity = SavitzkyGolayVelocity(config.savgol_window, config.savgol_polyorder)
        self._v_est = np.zeros(3)  #: the estimator's velocity at the newest sample fed to it (m/s, world)
        self._t_fed: float | None = None  #: stamp of the newest sample fed to the estimator (s)

    @staticmethod
    def capacity(config: SensorConfig) -> int:
        """How many samples are kept: the velocity window plus those the latency holds back, plus 2."""
        return max(config.savgol_window, 2) + int(np.ceil(config.latency_s / (1.0 / config.mocap_rate_hz))) + 2

    def _noise(self) -> np.ndarray:
        """Nine standard normal numbers (position, attitude, velocity), drawn in blocks of 512 samples."""
        if self._block_i >= len(self._block):
            self._block = self.rng.standard_normal((512, 9))
            self._block_i = 0
        row = self._block[self._block_i]
        self._block_i += 1
        return row

    def sample(self, t: float, state: State) -> None:
        """Take one pose sample of the true state at time t (s)."""
        c = self.config
        n = self._noise()
        p = state.p + c.pose_noise_m * n[0:3]
        q = state.q
        if c.attitude_noise_rad > 0:
            q = _rotate_body(q, c.attitude_noise_rad * n[3], c.attitude_noise_rad * n[4], c.attitude_noise_rad * n[5])
        v = state.v + c.velocity_noise_m_s * n[6:9]
        self._samples.append((t, p, v, np.asarray(q, dtype=float)))

    def measure(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p, v, q) the controller sees at time t: the newest sample no younger than the latency."""
        cutoff = t - self.config.latency_s + 1e-9
        usable = [s for s in self._samples if s[0] <= cutoff]
        if not usable:
            usable = [self._samples[0]]
        _, p, v, q = usable[-1]
        if self.config.velocity_from_pose:
            v = self._estimate(usable)
        return p, v, q

    def _estimate(self, usable: list) -> np.ndarray:
        """The velocity estimate at the newest usable sample: each sample is fed once, in stamp order."""
        for stamp, p, _, _ in usable:
            if self._t_fed is None or stamp > self._t_fed:
                self._v_est = self._velocity.update(stamp, p)
                self._t_fed = stamp
        return self._v_est.copy()
