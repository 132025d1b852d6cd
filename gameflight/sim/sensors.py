"""What the controller measures in SITL: a mocap-like pose feed (paper section V.B).

The pose is sampled from the true state at ``mocap_rate_hz`` (240 Hz in the
paper's experiment); Gaussian noise is added (position: per world axis, m;
attitude: a rotation vector per body axis, rad, ``q_meas = q (x) exp(dtheta/2)``);
the controller receives the newest sample whose stamp is at most
``t - latency_s``. Velocity is either the true one plus noise, or the
Savitzky-Golay derivative (scipy.signal.savgol_coeffs, evaluated at the newest
sample) of the last ``savgol_window`` noisy positions, as in the experiment.
Until the window is full, the derivative of a straight line through the
samples so far is used (zero with one sample).
"""

from __future__ import annotations

from collections import deque

import numpy as np
from scipy.signal import savgol_coeffs

from gameflight.core.quat import quat_exp_step
from gameflight.core.state import State
from gameflight.sim.config import SensorConfig

__all__ = ["PoseSensor"]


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
        keep = max(config.savgol_window, 2) + int(np.ceil(config.latency_s / self.period)) + 2
        self._samples: deque = deque(maxlen=keep)  # (stamp, p, v, q)
        self._coeffs = savgol_coeffs(
            config.savgol_window, config.savgol_polyorder, deriv=1, delta=self.period, pos=config.savgol_window - 1, use="dot"
        )

    def sample(self, t: float, state: State) -> None:
        """Take one pose sample of the true state at time t (s)."""
        c = self.config
        p = state.p + (self.rng.normal(0.0, c.pose_noise_m, 3) if c.pose_noise_m > 0 else 0.0)
        q = state.q
        if c.attitude_noise_rad > 0:
            q = quat_exp_step(q, self.rng.normal(0.0, c.attitude_noise_rad, 3), 1.0)
        v = state.v + (self.rng.normal(0.0, c.velocity_noise_m_s, 3) if c.velocity_noise_m_s > 0 else 0.0)
        self._samples.append((t, np.asarray(p, dtype=float), np.asarray(v, dtype=float), np.asarray(q, dtype=float)))

    def measure(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p, v, q) the controller sees at time t: the newest sample no younger than the latency."""
        cutoff = t - self.config.latency_s + 1e-9
        usable = [s for s in self._samples if s[0] <= cutoff]
        if not usable:
            usable = [self._samples[0]]
        _, p, v, q = usable[-1]
        if self.config.velocity_from_pose:
            v = self._velocity(usable)
        return p, v, q

    def _velocity(self, usable: list) -> np.ndarray:
        w = self.config.savgol_window
        if len(usable) >= w:
            pos = np.stack([s[1] for s in usable[-w:]])
            return self._coeffs @ pos
        if len(usable) == 1:
            return np.zeros(3)
        ts = np.array([s[0] for s in usable])
        pos = np.stack([s[1] for s in usable])
        return np.polyfit(ts - ts[-1], pos, 1)[0]
