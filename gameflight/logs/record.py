"""One flight read from any log: :class:`FlightRecord`, what ``gameflight report`` draws and ``identify`` fits.

Every series carries its own time base (a ULog's topics run at different rates), in seconds from the
record's zero (the schedule's start for gameflight logs, the log's start for a ULog). Frames as everywhere in
gameflight: world ENU (z up), body FLU. A series a log does not hold is None.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from gameflight.frames import wrap_pi

_trapezoid = getattr(np, "trapezoid", None) or np.trapz  # numpy < 2 has only trapz

__all__ = [
    "Series",
    "Interval",
    "FlightRecord",
    "PhaseMetrics",
    "phase_metrics",
    "hold_interp",
]


@dataclass
class Series:
    """Samples ``values`` (n,) or (n, k) at times ``t_s`` (n,), s."""

    t_s: np.ndarray
    values: np.ndarray

    def __len__(self) -> int:
        return len(self.t_s)

    def at(self, t_s: np.ndarray) -> np.ndarray:
        """Linear interpolation at ``t_s`` (NaN outside the samples)."""
        v = np.asarray(self.values, float)
        if v.ndim == 1:
            return np.interp(t_s, self.t_s, v, left=np.nan, right=np.nan)
        return np.column_stack(
            [np.interp(t_s, self.t_s, v[:, i], left=np.nan, right=np.nan) for i in range(v.shape[1])]
        )


def hold_interp(t_src: np.ndarray, v_src: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """Zero-order hold: the last sample of ``v_src`` at or before each ``t_s`` (the first one before it)."""
    idx = np.clip(np.searchsorted(t_src, t_s, side="right") - 1, 0, len(t_src) - 1)
    return np.asarray(v_src)[idx]


@dataclass(frozen=True)
class Interval:
    """A labelled time interval ``[t0_s, t1_s]`` (a phase, a mode, armed, a failsafe)."""

    t0_s: float
    t1_s: float
    label: str


@dataclass
class FlightRecord:
    """A flight from a log (module docstring). ``source``: ``sitl``, ``fly`` or ``ulog``."""

    source: str
    path: Path
    meta: dict = field(default_factory=dict)
    g_m_s2: float = 9.81
    #: position of the vehicle, m ENU (n, 3)
    position: Optional[Series] = None
    #: reference position p*, m ENU (n, 3), on the position's times where it exists
    position_ref: Optional[Series] = None
    yaw: Optional[Series] = None  #: rad
    yaw_ref: Optional[Series] = None  #: rad
    rates_cmd: Optional[Series] = None  #: commanded body rates, rad/s FLU (n, 3)
    rates_meas: Optional[Series] = None  #: measured body rates, rad/s FLU (n, 3)
    thrust_sent: Optional[Series] = None  #: normalised thrust sent, 0..1
    hover_estimate: Optional[Series] = None  #: the hover throttle estimate in use (or PX4's hover_thrust_estimate)
    hover_true: Optional[Series] = None  #: nature's hover throttle (sitl logs only)
    a_up: Optional[Series] = None  #: world-up kinematic acceleration, m/s^2
    tilt_cos: Optional[Series] = None  #: R(q)[2, 2], the cosine of the tilt of the thrust axis
    motor_signal: Optional[Series] = None  #: mean motor signal 0..1 after the thrust curve's inverse (ULog)
    saturation: Optional[Series] = None  #: flags (n, m), 1 = clipped
    saturation_names: tuple = ()
    loop_period: Optional[Series] = None  #: time between controller ticks, s
    pose_age: Optional[Series] = None  #: age of the pose the controller used, s
    modes: list = field(default_factory=list)  #: Interval per autopilot mode
    armed: list = field(default_factory=list)  #: Interval per armed stretch
    failsafes: list = field(default_factory=list)  #: Interval (or instant: t0 = t1) per failsafe / end reason
    phases: list = field(default_factory=list)  #: Interval per phase: entry, tracking, hold
    in_air: list = field(default_factory=list)  #: Interval per stretch the autopilot's land detector says airborne
    window_s: Optional[tuple] = None  #: the scored window (t_a, t_b), s
    parameters: dict = field(default_factory=dict)  #: autopilot parameters the log holds (ULog)
    notes: list = field(default_factory=list)  #: sentences on what the log lacks

    @property
    def t_span_s(self) -> tuple[float, float]:
        ts = [s.t_s for s in (self.position, self.rates_cmd, self.thrust_sent) if s is not None and len(s)]
        if not ts:
            return (0.0, 0.0)
        return (float(min(t[0] for t in ts)), float(max(t[-1] for t in ts)))

    def position_error(self) -> Optional[Series]:
        """``||p - p*||`` (m) on the position's times, where a reference exists."""
        if self.position is None or self.position_ref is None:
            return None
        e = np.linalg.norm(self.position.values - self.position_ref.values, axis=1)
        return Series(self.position.t_s, e)

    def yaw_error(self) -> Optional[Series]:
        """``wrap(psi - psi*)`` (rad) on the yaw's times."""
        if self.yaw is None or self.yaw_ref is None:
            return None
        return Series(self.yaw.t_s, np.asarray(wrap_pi(self.yaw.values - self.yaw_ref.values)))


@dataclass(frozen=True)
class PhaseMetrics:
    """Figures of one phase: duration (s), RMS / max position error (m), max yaw error (deg), ISE (m^2 s),
    time any channel saturated (s), mean thrust sent; None where the log has no data for it."""

    phase: str
    t0_s: float
    t1_s: float
    duration_s: float
    rms_error_m: Optional[float]
    max_error_m: Optional[float]
    max_yaw_error_deg: Optional[float]
    ise_m2s: Optional[float]
    saturation_s: Optional[float]
    mean_thrust: Optional[float]

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _in(series: Optional[Series], t0: float, t1: float, closed: bool = True):
    if series is None:
        return None, None
    m = (series.t_s >= t0) & ((series.t_s <= t1) if closed else (series.t_s < t1))
    v = np.asarray(series.values)
    m &= np.isfinite(v.reshape(len(v), -1)).all(axis=1)
    if not m.any():
        return None, None
    return series.t_s[m], np.asarray(series.values)[m]


def phase_metrics(record: FlightRecord) -> list[PhaseMetrics]:
    """:class:`PhaseMetrics` of each of ``record.phases`` (half-open ``[t0, t1)``, the last one closed) and of the
    scored window (closed, labelled ``scored window``)."""
    rows = []
    spans = [
        (iv, i == len(record.phases) - 1) for i, iv in enumerate(record.phases)
    ]  # phases [t0, t1), the last closed
    if record.window_s is not None:  # closed, as gameflight.sim.metrics.score
        spans.append((Interval(float(record.window_s[0]), float(record.window_s[1]), "scored window"), True))
    err = record.position_error()
    yerr = record.yaw_error()
    for iv, closed in spans:
        t, e = _in(err, iv.t0_s, iv.t1_s, closed)
        rms = mx = ise = None
        if e is not None:
            rms = float(math.sqrt(np.mean(e**2)))
            mx = float(np.max(e))
            ise = float(_trapezoid(e**2, t)) if len(t) > 1 else 0.0
        _, ye = _in(yerr, iv.t0_s, iv.t1_s, closed)
        myaw = float(np.degrees(np.max(np.abs(ye)))) if ye is not None else None
        ts, sv = _in(record.saturation, iv.t0_s, iv.t1_s, closed)
        sat = None
        if sv is not None and len(ts) > 1:
            anyflag = (sv.reshape(len(ts), -1) > 0.5).any(axis=1)
            sat = float(np.sum(np.diff(ts)[anyflag[:-1]]))
        _, thr = _in(record.thrust_sent, iv.t0_s, iv.t1_s, closed)
        mthr = float(np.nanmean(thr)) if thr is not None and np.isfinite(thr).any() else None
        rows.append(PhaseMetrics(iv.label, iv.t0_s, iv.t1_s, iv.t1_s - iv.t0_s, rms, mx, myaw, ise, sat, mthr))
    return rows
