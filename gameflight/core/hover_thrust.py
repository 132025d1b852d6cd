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

import numpy as np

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


#: the filter's state (one float array, :attr:`HoverThrustEstimator.state`): Th, P, the measurement variance,
#: the residual's and the signed test ratio's low-pass, the fused running time (s), since when validity is
#: pending (s; nan: not pending), valid, ever valid, the last test ratio
HT_TH = 0
HT_VAR = 1
HT_ACC_VAR = 2
HT_RES_LPF = 3
HT_SR_LPF = 4
HT_RUN = 5
HT_VALID_SINCE = 6
HT_VALID = 7
HT_EVER_VALID = 8
HT_LAST_RATIO = 9
N_HT = 10

#: the filter's parameters (one float array, :func:`hover_parameters`): :class:`HoverThrustConfig`'s numbers
#: and the bounds Th_min, Th_max
HP_HT_NOISE = 0
HP_ACC_GATE = 1
HP_VXY_THR = 2
HP_VZ_THR = 3
HP_G = 4
HP_ACC_VAR_MIN = 5
HP_ACC_VAR_MAX = 6
HP_ADAPTIVE = 7
HP_NOISE_TC = 8
HP_LPF_TC = 9
HP_RECOVERY_RATIO = 10
HP_RECOVERY_FACTOR = 11
HP_VAR_MIN = 12
HP_VAR_MAX = 13
HP_VALID_VAR = 14
HP_VALID_HYST = 15
HP_CONVERGE_TIMEOUT = 16
HP_DT_MIN = 17
HP_DT_MAX = 18
HP_BOUND_TOL = 19
HP_TH_MIN = 20
HP_TH_MAX = 21
N_HP = 22

#: :func:`hover_status`'s codes, in the order of :class:`HoverThrustStatus` (0: no estimator)
_STATUS_BY_CODE = (
    None,
    HoverThrustStatus.CONVERGING,
    HoverThrustStatus.VALID,
    HoverThrustStatus.PINNED_LOW,
    HoverThrustStatus.PINNED_HIGH,
    HoverThrustStatus.NEVER_CONVERGED,
)


def hover_parameters(config: HoverThrustConfig, th_min: float, th_max: float) -> np.ndarray:
    """The parameter array (N_HP,) of a configuration and its bounds: the one place it is built."""
    c = config
    hp = np.empty(N_HP)
    hp[HP_HT_NOISE], hp[HP_ACC_GATE], hp[HP_VXY_THR], hp[HP_VZ_THR], hp[HP_G] = (
        c.ht_noise, c.acc_gate, c.vxy_thr, c.vz_thr, c.g,
    )  # fmt: skip
    hp[HP_ACC_VAR_MIN], hp[HP_ACC_VAR_MAX], hp[HP_ADAPTIVE] = c.acc_var_min, c.acc_var_max, float(c.adaptive_noise)
    hp[HP_NOISE_TC], hp[HP_LPF_TC] = c.noise_learning_time_constant_s, c.lpf_time_constant_s
    hp[HP_RECOVERY_RATIO], hp[HP_RECOVERY_FACTOR] = c.recovery_ratio, c.recovery_factor
    hp[HP_VAR_MIN], hp[HP_VAR_MAX], hp[HP_VALID_VAR] = c.var_min, c.var_max, c.valid_var
    hp[HP_VALID_HYST], hp[HP_CONVERGE_TIMEOUT] = c.valid_hysteresis_s, c.converge_timeout_s
    hp[HP_DT_MIN], hp[HP_DT_MAX], hp[HP_BOUND_TOL] = c.dt_min, c.dt_max, c.bound_tolerance
    hp[HP_TH_MIN], hp[HP_TH_MAX] = th_min, th_max
    return hp


def hover_status(st, hp):
    """The status of the state st (N_HT,) as a code: 1 converging, 2 valid, 3 pinned low, 4 pinned high,
    5 never converged (:class:`HoverThrustStatus`, module docstring)."""
    th = st[HT_TH]
    if th <= hp[HP_TH_MIN] + hp[HP_BOUND_TOL]:
        return 3
    if th >= hp[HP_TH_MAX] - hp[HP_BOUND_TOL]:
        return 4
    if st[HT_VALID] != 0.0:
        return 2
    if st[HT_RUN] >= hp[HP_CONVERGE_TIMEOUT] and st[HT_EVER_VALID] == 0.0:
        return 5
    return 1


def hover_update(st, hp, dt, thrust_up, acc_up, v_xy, v_z, out):
    """One predict + fuse step of the filter (module docstring) on the state st (N_HT,) with the parameters hp
    (N_HP,); out (6,) gets [fused, innovation, innovation variance, test ratio, gain, H] of the step. Returns
    whether it ran (dt within (dt_min, dt_max) and finite inputs)."""
    if not (hp[HP_DT_MIN] < dt < hp[HP_DT_MAX]) or not (math.isfinite(thrust_up) and math.isfinite(acc_up)):
        return False
    g = hp[HP_G]
    var_min, var_max = hp[HP_VAR_MIN], hp[HP_VAR_MAX]
    st[HT_RUN] += dt
    st[HT_VAR] = min(max(st[HT_VAR] + (hp[HP_HT_NOISE] * dt) ** 2, var_min), var_max)  # predict
    th = st[HT_TH]
    p = st[HT_VAR]
    hh = -g * thrust_up / (th * th)
    s = max(1.0, abs(v_z) - hp[HP_VZ_THR] + 1.0, abs(v_xy) - hp[HP_VXY_THR] + 1.0)  # the speed scale of R
    r_noise = st[HT_ACC_VAR] * s * s
    innov_var = max(hh * hh * p + r_noise, r_noise)
    innov = acc_up - (g * thrust_up / th - g)
    gain = p * hh / innov_var
    ratio = innov * innov / (hp[HP_ACC_GATE] ** 2 * innov_var)
    fused = ratio < 1.0
    residual = innov
    if fused:
        st[HT_TH] = min(max(th + gain * innov, hp[HP_TH_MIN]), hp[HP_TH_MAX])
        st[HT_VAR] = min(max(p - gain * hh * p, var_min), var_max)
        residual = acc_up - (g * thrust_up / st[HT_TH] - g)  # Th changed: residual != innovation
    elif abs(st[HT_SR_LPF]) > hp[HP_RECOVERY_RATIO]:
        st[HT_VAR] = min(max(p + hp[HP_RECOVERY_FACTOR] * (hp[HP_HT_NOISE] * dt) ** 2, var_min), var_max)
    a_lpf = dt / (hp[HP_LPF_TC] + dt)
    signed = math.copysign(min(ratio, 1.0), innov)
    st[HT_SR_LPF] += a_lpf * (signed - st[HT_SR_LPF])
    st[HT_RES_LPF] += a_lpf * (residual - st[HT_RES_LPF])
    if hp[HP_ADAPTIVE] != 0.0:
        a_r = dt / (hp[HP_NOISE_TC] + dt)
        res_nb = residual - st[HT_RES_LPF]
        target = res_nb * res_nb + hh * hh * st[HT_VAR]
        st[HT_ACC_VAR] = min(max((1.0 - a_r) * st[HT_ACC_VAR] + a_r * target, hp[HP_ACC_VAR_MIN]), hp[HP_ACC_VAR_MAX])
    st[HT_LAST_RATIO] = ratio
    # validity: P below valid_var with the measurement passing the gate, held valid_hysteresis_s; PX4 drops
    # validity only outside the run condition (a single gated sample keeps it)
    candidate = st[HT_VAR] < hp[HP_VALID_VAR] and ratio < 1.0
    if not candidate:
        st[HT_VALID_SINCE] = math.nan
        if st[HT_VAR] >= hp[HP_VALID_VAR]:
            st[HT_VALID] = 0.0
    elif st[HT_VALID] == 0.0:
        if math.isnan(st[HT_VALID_SINCE]):
            st[HT_VALID_SINCE] = st[HT_RUN]
        if st[HT_RUN] - st[HT_VALID_SINCE] >= hp[HP_VALID_HYST] - 1e-12:
            st[HT_VALID] = 1.0
            st[HT_EVER_VALID] = 1.0
    out[0], out[1], out[2], out[3], out[4], out[5] = 1.0 if fused else 0.0, innov, innov_var, ratio, gain, hh
    return True


def _state_field(index: int, doc: str, kind=float):
    def get(self):
        return kind(self.state[index])

    def put(self, value):
        self.state[index] = float(value)

    return property(get, put, doc=doc)


class HoverThrustEstimator:
    """One-state hover-throttle Kalman filter (see the module docstring for every equation).

    Parameters
    ----------
    hover_throttle : the seed, e.g. the vehicle's configured hover throttle (PX4's MPC_THR_HOVER);
        normalised 0..1. The bounds are ``hover_thrust_bounds(seed, config.thr_range)``.
    config : :class:`HoverThrustConfig` (PX4 defaults if omitted)

    Its state is one array, :attr:`state` (the ``HT_*`` layout), stepped by :func:`hover_update` with the
    parameters :attr:`params` (the compiled engine steps the same function on its own copy).
    """

    hover_thrust = _state_field(HT_TH, "Th, the hover throttle estimate (normalised)")
    var = _state_field(HT_VAR, "P, its variance")
    acc_var = _state_field(HT_ACC_VAR, "the measurement variance, (m/s^2)^2")
    residual_lpf = _state_field(HT_RES_LPF, "the residual's low-pass, m/s^2")
    signed_ratio_lpf = _state_field(HT_SR_LPF, "the signed test ratio's low-pass")
    run_time_s = _state_field(HT_RUN, "fused running time, s")
    valid = _state_field(HT_VALID, "the estimate is valid", bool)
    ever_valid = _state_field(HT_EVER_VALID, "it was valid once", bool)
    last_test_ratio = _state_field(HT_LAST_RATIO, "the last step's test ratio")

    def __init__(self, hover_throttle: float, config: HoverThrustConfig | None = None):
        self.config = config or HoverThrustConfig()
        if not (math.isfinite(hover_throttle) and 0.0 < hover_throttle < 1.0):
            raise ValueError(f"the hover throttle seed must be in (0, 1), got {hover_throttle!r}")
        self.seed = float(hover_throttle)
        self.th_min, self.th_max = hover_thrust_bounds(self.seed, self.config.thr_range)
        self.params = hover_parameters(self.config, self.th_min, self.th_max)
        self.state = np.zeros(N_HT)
        self._out = np.zeros(6)
        self.reset()

    # ---- state ----------------------------------------------------------------
    def reset(self) -> None:
        """Back to the seed (PX4 does this on disarm): Th = clamp(seed, 0.1, 0.9), P = ht_err_init^2."""
        c = self.config
        self.state[:] = 0.0
        self.hover_thrust = min(max(self.seed, 0.1), 0.9)
        self.var = c.ht_err_init**2
        self.acc_var = c.acc_var_init
        self.state[HT_VALID_SINCE] = math.nan
        self.last_test_ratio = math.inf

    @property
    def _valid_since(self) -> float | None:
        v = float(self.state[HT_VALID_SINCE])
        return None if math.isnan(v) else v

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
        return _STATUS_BY_CODE[hover_status(self.state, self.params)]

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
        """One predict + fuse step (:func:`hover_update`).

        Parameters
        ----------
        dt : time since the last step, s (skipped unless dt_min < dt < dt_max)
        thrust_up : T, upward world component of the normalised thrust sent, dimensionless
        acc_up : z, measured kinematic vertical acceleration, world z up, m/s^2
        v_xy, v_z : horizontal speed and vertical velocity, m/s (for the speed scale of R)
        """
        out = self._out
        ran = hover_update(
            self.state, self.params, float(dt), float(thrust_up), float(acc_up), float(v_xy), float(v_z), out
        )
        if not ran:
            return HoverThrustStep(
                False, False, math.nan, math.nan, math.nan, math.nan, math.nan, self.hover_thrust, self.var, self.status
            )
        fused, innov, innov_var, ratio, gain, hh = (float(c) for c in out)
        return HoverThrustStep(
            True, fused != 0.0, innov, innov_var, ratio, gain, hh, self.hover_thrust, self.var, self.status
        )
