"""Typed configuration of the ``sitl:`` section of a mission.

Every field has a default, so a mission without a ``sitl:`` section flies the
paper's simulation case 1 (no disturbance, perfect state, at rest at the
origin). The full form, with the defaults (documented in docs/paper-reproduction.md)::

    sitl:
      initial_state: {position: [0, 0, 0], velocity: [0, 0, 0], quaternion: [1, 0, 0, 0]}
      disturbance: none            # a preset name, or a section:
      # disturbance:
      #   drag: {d_per_s: [0.544, 0.386, 0.0]}
      #   body_rate_bias: {fraction_of_peak: 0.1}   # or {rad_s: [wx, wy, wz]}
      #   thrust_bias_m_s2: 0.0
      #   wind: {velocity_m_s: [1, 0, 0], gusts: {rms_m_s: 0.5, modes: 6, min_hz: 0.05, max_hz: 1.0}}
      #   force: {per_mass_m_s2: [0, 0, 0]}          # constant world-frame force / mass, m/s^2
      plant: {physics_rate_hz: 1000, rate_time_constant_s: 0, thrust_time_constant_s: 0, ground: true, saturate: true}
      # rate_time_constant_s: one number, or one per body axis [x, y, z]
      sensors: {pose_noise_m: 0, attitude_noise_rad: 0, velocity_noise_m_s: 0, latency_s: 0,
                velocity_from_pose: false, mocap_rate_hz: 240, savgol_window: 9, savgol_polyorder: 2}
      duration_s: null             # default: the schedule's horizon
      seed: 0                      # seeds gusts and sensor noise (overridden by --seed)
      metrics: {window_s: [6.0, null], convergence_tol_m: 0.05}   # null: t_end - 2 s
      vehicle_truth: null          # the vehicle as it really is (null: as the vehicle file says), e.g.
      # vehicle_truth: {hover_throttle: 0.5, reported_hover_throttle: 0.42, hover_sag_per_s: 0.004}
      hover_estimator: null        # null: the estimator runs when vehicle_truth is given (fly.hover_estimator);
                                   # true / false: always / never
      disturbance_observer: null   # null: the observer runs when the vehicle is not the model (vehicle_truth given,
                                   # or the RotorPy plant) and fly.disturbance_observer.enabled; true / false
"""

from __future__ import annotations

import math
from typing import Optional, Union

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from gameflight.config.disturbance import PRESETS, DisturbanceConfig
from gameflight.config.plant import PlantConfig, PlantSection


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class InitialState(_Strict):
    """Initial state of the plant in the paper's frames (Table 1: at rest at the origin)."""

    position: tuple[float, float, float] = (0.0, 0.0, 0.0)  #: m, world z up
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)  #: m/s
    quaternion: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)  #: [w, x, y, z] body->world

    @field_validator("quaternion")
    @classmethod
    def _unit(cls, q):
        n = math.sqrt(sum(c * c for c in q))
        if not (math.isfinite(n) and abs(n - 1.0) < 1e-3):
            raise ValueError(f"quaternion must have unit norm (has {n:.6g})")
        return q


class SensorConfig(_Strict):
    """What the controller sees (all off by default: the true state at each controller tick).

    With any option on, the pose is sampled at ``mocap_rate_hz`` (the paper's
    experiment: 240 Hz), noise is added, and the controller gets the newest
    sample older than ``latency_s``. ``velocity_from_pose`` replaces the
    velocity by a Savitzky-Golay derivative of the last ``savgol_window``
    noisy positions (the paper's experiment); otherwise the true velocity plus
    ``velocity_noise_m_s`` noise is used.
    """

    pose_noise_m: float = Field(0.0, ge=0.0, description="position noise std per axis, m")
    attitude_noise_rad: float = Field(0.0, ge=0.0, description="attitude noise std per body axis, rad")
    velocity_noise_m_s: float = Field(0.0, ge=0.0, description="velocity noise std per axis, m/s")
    latency_s: float = Field(0.0, ge=0.0, le=1.0, description="age of the pose when the controller uses it, s")
    velocity_from_pose: bool = False
    mocap_rate_hz: float = Field(240.0, gt=0.0, le=10000.0)
    savgol_window: int = Field(9, ge=3, le=101)
    savgol_polyorder: int = Field(2, ge=1, le=5)

    @model_validator(mode="after")
    def _order(self):
        if self.savgol_polyorder >= self.savgol_window:
            raise ValueError("savgol_polyorder must be below savgol_window")
        return self

    @property
    def active(self) -> bool:
        return (
            self.pose_noise_m > 0
            or self.attitude_noise_rad > 0
            or self.velocity_noise_m_s > 0
            or self.latency_s > 0
            or self.velocity_from_pose
        )


class MetricsConfig(_Strict):
    """How a flight is scored (see gameflight.sim.metrics)."""

    #: [start, end] of the after-convergence window, s; end null means 2 s before the end of the flight
    window_s: tuple[float, Optional[float]] = (6.0, None)
    #: convergence time: first time after which the position error stays below this, m
    convergence_tol_m: float = Field(0.05, gt=0.0)


class VehicleTruth(_Strict):
    """``sitl.vehicle_truth``: the simulated vehicle as it really is, where it differs from the vehicle file.

    Read by both simulators: the in-process ``sitl`` and the simulated autopilot of ``sitl --mavlink``
    (whose command-line options override it). The thrust is ``tau = g throttle / h(t)`` with
    ``h(t) = min(hover_throttle + hover_sag_per_s * t, 1)``, t from the start of the flight (in-process) or
    from arming (the simulated autopilot).
    """

    #: the true hover throttle (normalised thrust that holds hover); null: the vehicle file's
    hover_throttle: Optional[float] = Field(None, gt=0.0, lt=1.0)
    #: what the hover parameter (PX4: MPC_THR_HOVER) reports, a stale value; null: the true hover throttle.
    #: Used where the vehicle file says ``hover_throttle: auto``
    reported_hover_throttle: Optional[float] = Field(None, gt=0.0, lt=1.0)
    #: battery sag: the true hover throttle rises this much per second (1/s)
    hover_sag_per_s: float = Field(0.0, ge=0.0, le=0.1)


class SitlConfig(_Strict):
    """What ``gameflight sitl`` flies against."""

    initial_state: InitialState = InitialState()
    #: a preset name (none, drag, rate_bias, paper, wind, thrust_bias) or a disturbance section
    disturbance: Union[str, DisturbanceConfig] = "none"
    plant: PlantSection = PlantConfig()
    sensors: SensorConfig = SensorConfig()
    duration_s: Optional[float] = Field(None, gt=0.0, description="flight length, s (default: the schedule's horizon)")
    seed: int = Field(0, ge=0)
    metrics: MetricsConfig = MetricsConfig()
    #: the vehicle as it really is (thrust); null: exactly the vehicle file (the thrust map is then exact)
    vehicle_truth: Optional[VehicleTruth] = None
    #: whether the in-process sitl flies the hover-throttle estimator (``fly.hover_estimator``'s settings);
    #: null: when ``vehicle_truth`` is given (and ``fly.hover_estimator.enabled``), as ``fly`` would
    hover_estimator: Optional[bool] = None
    #: whether the in-process sitl flies the disturbance observer (``fly.disturbance_observer``'s settings);
    #: null: when the simulated vehicle is not the model (``vehicle_truth`` given, or ``plant: rotorpy``), as
    #: ``fly`` would (docs/robustness.md); the paper's section V missions have neither and fly without it
    disturbance_observer: Optional[bool] = None

    @field_validator("disturbance")
    @classmethod
    def _known_preset(cls, v):
        if isinstance(v, str) and v not in PRESETS:
            raise ValueError(f"unknown disturbance {v!r}; presets: {', '.join(PRESETS)}")
        return v

    def disturbance_config(self) -> DisturbanceConfig:
        """The disturbance section, a preset resolved."""
        return PRESETS[self.disturbance] if isinstance(self.disturbance, str) else self.disturbance
