"""In-flight hover-throttle estimation, after PX4's ``mc_hover_thrust_estimator``.

A one-state Kalman filter (PX4 ``ZeroOrderHoverThrustEkf``; facts in
/work/shared/reference/robust-flight.md section 1):

- state: ``Th``, the normalised hover throttle (0..1, dimensionless): the
  throttle that gives zero vertical acceleration when level. A random walk:
  the transition is the identity and the predict step is ``P += (sigma_q dt)^2``
  (``sigma_q`` in 1/s, HTE_HT_NOISE).
- input ``T``: the **upward world component** of the normalised thrust actually
  sent (the throttle times the z_W component of the body z axis, i.e.
  ``T = throttle * z_B(q)[2]`` in the paper's z-up frame), dimensionless.
- measurement ``z``: the vertical **kinematic** acceleration, world frame,
  positive **up**, m/s^2 (not the accelerometer's specific force).
- model: ``h(Th) = g T / Th - g`` (m/s^2), slope ``H = dh/dTh = -g T / Th^2``.
  It is PX4's linear thrust model ``tau = g T / Th`` (specific thrust, m/s^2).
- innovation ``r = z - h``, variance ``S = max(H^2 P + R, R)``, ``R = acc_var s^2``
  with ``s`` the speed scale; gain ``K = P H / S``; test ratio
  ``beta = r^2 / (gate^2 S)``: fused only if ``beta < 1``; then
  ``Th += K r``, ``P -= K H P``; ``Th`` clamped to ``[Th_min, Th_max]`` and ``P``
  to ``[1e-10, 1]``.
- recovery: the signed test ratio ``sign(r) min(beta, 1)`` is low-pass filtered
  (1 s); a rejected measurement while ``|lpf| > 0.2`` inflates
  ``P += 1000 (sigma_q dt)^2`` so that a real change of the hover throttle
  (a payload) is not gated out for ever.
- adaptive measurement noise (PX4, after Akhlaghi et al. 2017):
  ``acc_var <- (1 - a) acc_var + a ((res - lpf(res))^2 + H^2 P)``,
  ``a = dt / (2 s + dt)``, clamped to [1, 400] (m/s^2)^2, starting at 5.
- validity: ``P < 0.001`` and ``beta < 1``, the rising edge held 2 s.

Everything here is pure arithmetic on floats: no clock, no I/O. The caller
decides when the vehicle is in the air (PX4 runs the filter only when armed and
airborne) and time-aligns the thrust with the measurement.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from gameflight.core.state import G_STANDARD

__all__ = [
    "HoverThrustConfig",
    "HoverThrustEstimator",
    "HoverThrustStatus",
    "HoverThrustStep",
    "hover_thrust_bounds",
]


@dataclass(frozen=True)
class HoverThrustConfig:
    """Parameters of the estimator, PX4's defaults (hover_thrust_estimator_params.c).

    All fields are plain floats; the dataclass is frozen (immutable).
    """

    ht_noise: float = 0.0036  #: HTE_HT_NOISE, process-noise std sigma_q, 1/s
    acc_gate: float = 3.0  #: HTE_ACC_GATE, innovation gate, standard deviations
    ht_err_init: float = 0.1  #: HTE_HT_ERR_INIT, initial 1-sigma of Th (P0 = 0.01)
    thr_range: float = 0.2  #: HTE_THR_RANGE, estimate limited to seed +- range
    vxy_thr: float = 10.0  #: HTE_VXY_THR, m/s: R is inflated above this horizontal speed
    vz_thr: float = 2.0  #: HTE_VZ_THR, m/s: R is inflated above this vertical speed
    g: float = G_STANDARD  #: gravity, m/s^2
    acc_var_init: float = 5.0  #: initial measurement variance, (m/s^2)^2
    acc_var_min: float = 1.0  #: (m/s^2)^2
    acc_var_max: float = 400.0  #: (m/s^2)^2
    adaptive_noise: bool = True  #: learn acc_var from the residuals (PX4 does)
    noise_learning_time_constant_s: float = 2.0  #: s, the blend a = dt / (tc + dt)
    lpf_time_constant_s: float = 1.0  #: s, low-pass of the residual and of the signed test ratio
    recovery_ratio: float = 0.2  #: |lpf(signed test ratio)| above which a rejection inflates P
    recovery_factor: float = 1000.0  #: P += factor (sigma_q dt)^2 on such a rejection
    var_min: float = 1e-10  #: P clamp
    var_max: float = 1.0  #: P clamp
    valid_var: float = 1e-3  #: P below this (sigma < 0.032) is needed to be valid
    valid_hysteresis_s: float = 2.0  #: the rising edge of validity is held this long, s
    converge_timeout_s: float = (
        15.0  #: never valid after this much fused time: status NEVER_CONVERGED (gameflight's choice)
    )
    dt_min: float = 1e-3  #: s, a step with dt outside (dt_min, dt_max) is skipped, as PX4 does
    dt_max: float = 1.0  #: s
    bound_tolerance: float = 1e-9  #: Th within this of a bound counts as pinned there

    def __post_init__(self):
        for name in ("ht_noise", "acc_gate", "ht_err_init", "g", "acc_var_init", "acc_var_min", "valid_var"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"HoverThrustConfig.{name} must be a positive finite number, got {v!r}")
        if not (0.0 <= self.thr_range < 1.0):
            raise ValueError(f"HoverThrustConfig.thr_range must be in [0, 1), got {self.thr_range!r}")
        if not self.acc_var_min <= self.acc_var_init <= self.acc_var_max:
            raise ValueError("HoverThrustConfig: acc_var_min <= acc_var_init <= acc_var_max is needed")


def hover_thrust_bounds(seed: float, thr_range: float) -> tuple[float, float]:
    """PX4's bounds about the seed MPC_THR_HOVER: ``[clamp(seed - r, 0, 0.8), clamp(seed + r, 0.2, 0.9)]``."""
    lo = min(max(seed - thr_range, 0.0), 0.8)
    hi = min(max(seed + thr_range, 0.2), 0.9)
    return lo, hi


class HoverThrustStatus(enum.Enum):
    """What a flight may conclude from the estimate.

    ``failsafe`` is True for PINNED_LOW, PINNED_HIGH and NEVER_CONVERGED: the
    hover throttle is then not known and a thrust mapping built on it is wrong.
    """

    CONVERGING = "converging"  #: P not yet below valid_var (or hysteresis pending), within the timeout
    VALID = "valid"  #: P < valid_var, test ratio < 1 held valid_hysteresis_s
    PINNED_LOW = "pinned_low"  #: Th sits at Th_min: the true value is probably lower (seed wrong or vehicle changed)
    PINNED_HIGH = "pinned_high"  #: Th sits at Th_max: the true value is probably higher (payload, low battery)
    NEVER_CONVERGED = "never_converged"  #: not valid after converge_timeout_s of running time

    @property
    def failsafe(self) -> bool:
        return self in (HoverThrustStatus.PINNED_LOW, HoverThrustStatus.PINNED_HIGH, HoverThrustStatus.NEVER_CONVERGED)


@dataclass(frozen=True)
class HoverThrustStep:
    """The numbers of one update (for logs and tests); units as in the module docstring."""

    ran: bool  #: False if the step was skipped (dt out of range, non-finite input)
    fused: bool  #: the measurement passed the gate and updated Th
    innovation: float  #: r = z - h(Th_prior), m/s^2
    innovation_var: float  #: S, (m/s^2)^2
    test_ratio: float  #: r^2 / (gate^2 S)
    gain: float  #: K = P H / S, 1/(m/s^2)
    H: float  #: -g T / Th^2, m/s^2
    hover_thrust: float  #: Th after the step
    var: float  #: P after the step
    status: HoverThrustStatus


class HoverThrustEstimator:
    """One-state hover-throttle Kalman filter (see the module docstring for every equation).

    Parameters
    ----------
    hover_throttle : the seed, e.g. the vehicle's configured hover throttle (PX4's MPC_THR_HOVER);
        normalised 0..1. The bounds are ``hover_thrust_bounds(seed, config.thr_range)``.
    config : :class:`HoverThrustConfig` (PX4 defaults if omitted)
    """

    def __init__(self, hover_throttle: float, config: HoverThrustConfig | None = None):
        self.config = config or HoverThrustConfig()
        if not (math.isfinite(hover_throttle) and 0.0 < hover_throttle < 1.0):
            raise ValueError(f"the hover throttle seed must be in (0, 1), got {hover_throttle!r}")
        self.seed = float(hover_throttle)
        self.th_min, self.th_max = hover_thrust_bounds(self.seed, self.config.thr_range)
        self.reset()

    # ---- state ----------------------------------------------------------------
    def reset(self) -> None:
        """Back to the seed (PX4 does this on disarm): Th = clamp(seed, 0.1, 0.9), P = ht_err_init^2."""
        c = self.config
        self.hover_thrust = min(max(self.seed, 0.1), 0.9)
        self.var = c.ht_err_init**2
        self.acc_var = c.acc_var_init
        self.residual_lpf = 0.0
        self.signed_ratio_lpf = 0.0
        self.run_time_s = 0.0
        self._valid_since: float | None = None
        self.valid = False
        self.ever_valid = False
        self.last_test_ratio = math.inf

    @property
    def std(self) -> float:
        """1-sigma of Th (sqrt P), dimensionless."""
        return math.sqrt(self.var)

    def specific_thrust(self, throttle: float) -> float:
        """tau = g T / Th, m/s^2: the thrust model the estimate implies (T normalised)."""
        return self.config.g * throttle / self.hover_thrust

    def throttle_for(self, tau: float) -> float:
        """T = tau Th / g: the normalised thrust for a specific thrust tau (m/s^2)."""
        return tau * self.hover_thrust / self.config.g

    @property
    def status(self) -> HoverThrustStatus:
        c = self.config
        if self.hover_thrust <= self.th_min + c.bound_tolerance:
            return HoverThrustStatus.PINNED_LOW
        if self.hover_thrust >= self.th_max - c.bound_tolerance:
            return HoverThrustStatus.PINNED_HIGH
        if self.valid:
            return HoverThrustStatus.VALID
        if self.run_time_s >= c.converge_timeout_s and not self.ever_valid:
            return HoverThrustStatus.NEVER_CONVERGED
        return HoverThrustStatus.CONVERGING

    # ---- the filter -------------------------------------------------------------
    def predict(self, dt: float) -> None:
        """P += (sigma_q dt)^2 (random walk; Th unchanged), dt in s."""
        self.var = min(max(self.var + (self.config.ht_noise * dt) ** 2, self.config.var_min), self.config.var_max)

    def speed_scale(self, v_xy: float, v_z: float) -> float:
        """s = max(1, |v_z| - VZ_THR + 1, |v_xy| - VXY_THR + 1); R is multiplied by s^2 (speeds in m/s)."""
        c = self.config
        return max(1.0, abs(v_z) - c.vz_thr + 1.0, abs(v_xy) - c.vxy_thr + 1.0)

    def update(
        self, dt: float, thrust_up: float, acc_up: float, v_xy: float = 0.0, v_z: float = 0.0
    ) -> HoverThrustStep:
        """One predict + fuse step.

        Parameters
        ----------
        dt : time since the last step, s (skipped unless dt_min < dt < dt_max)
        thrust_up : T, upward world component of the normalised thrust sent, dimensionless
        acc_up : z, measured kinematic vertical acceleration, world z up, m/s^2
        v_xy, v_z : horizontal speed and vertical velocity, m/s (for the speed scale of R)
        """
        c = self.config
        if not (c.dt_min < dt < c.dt_max) or not (math.isfinite(thrust_up) and math.isfinite(acc_up)):
            return HoverThrustStep(
                False, False, math.nan, math.nan, math.nan, math.nan, math.nan, self.hover_thrust, self.var, self.status
            )
        self.run_time_s += dt
        self.predict(dt)
        th = self.hover_thrust
        p = self.var
        H = -c.g * thrust_up / (th * th)
        s = self.speed_scale(v_xy, v_z)
        r_noise = self.acc_var * s * s
        innov_var = max(H * H * p + r_noise, r_noise)
        innov = acc_up - (c.g * thrust_up / th - c.g)
        gain = p * H / innov_var
        ratio = innov * innov / (c.acc_gate**2 * innov_var)
        fused = ratio < 1.0
        residual = innov
        if fused:
            self.hover_thrust = min(max(th + gain * innov, self.th_min), self.th_max)
            self.var = min(max(p - gain * H * p, c.var_min), c.var_max)
            residual = acc_up - (c.g * thrust_up / self.hover_thrust - c.g)  # Th changed: residual != innovation
        elif abs(self.signed_ratio_lpf) > c.recovery_ratio:
            self.var = min(max(p + c.recovery_factor * (c.ht_noise * dt) ** 2, c.var_min), c.var_max)
        a_lpf = dt / (c.lpf_time_constant_s + dt)
        signed = math.copysign(min(ratio, 1.0), innov)
        self.signed_ratio_lpf += a_lpf * (signed - self.signed_ratio_lpf)
        self.residual_lpf += a_lpf * (residual - self.residual_lpf)
        if c.adaptive_noise:
            a_r = dt / (c.noise_learning_time_constant_s + dt)
            res_nb = residual - self.residual_lpf
            target = res_nb * res_nb + H * H * self.var
            self.acc_var = min(max((1.0 - a_r) * self.acc_var + a_r * target, c.acc_var_min), c.acc_var_max)
        self.last_test_ratio = ratio
        self._update_validity(ratio)
        return HoverThrustStep(True, fused, innov, innov_var, ratio, gain, H, self.hover_thrust, self.var, self.status)

    def _update_validity(self, ratio: float) -> None:
        c = self.config
        candidate = self.var < c.valid_var and ratio < 1.0
        if not candidate:
            self._valid_since = None
            # PX4 drops validity only outside the run condition; a single gated sample keeps it
            if self.var >= c.valid_var:
                self.valid = False
            return
        if self.valid:
            return
        if self._valid_since is None:
            self._valid_since = self.run_time_s
        if self.run_time_s - self._valid_since >= c.valid_hysteresis_s - 1e-12:
            self.valid = True
            self.ever_valid = True
