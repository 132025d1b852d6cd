"""Scores of a flight (simulated or logged): the figures of the paper's section V.

All inputs are time series on the controller's ticks ``t`` (N,), s:

- ISE, the integral of the squared position error (trapezoid rule), m^2 s::

      ISE = int_0^T ||p(t) - p*(t)||^2 dt

- control effort, the integral of u^T u with u = U - U* the deviation of the
  command from the nominal input (the paper's Fig. 5 axis). The command is
  held over each tick (zero-order hold), so the integral is the exact sum
  ``sum_k u_k^T u_k (t_{k+1} - t_k)``; units mixed as in the paper
  ((m/s^2)^2 s + (rad/s)^2 s);
- RMS and max of ||p - p*|| (m) and max |psi - psi*| (deg) over the
  after-convergence window [t_a, t_b] (default [6 s, T - 2 s]); None (JSON null)
  when no tick lies in the window (a flight shorter than 8 s with the default window),
  and :attr:`FlightSummary.window_note` then says why;
- convergence time: the first tick after which ||p - p*|| stays below
  ``tol`` (default 0.05 m) up to the end of the window; None if it never does;
- time in saturation: held time of the ticks whose command the plant
  clipped (any channel), s.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Optional

import numpy as np

__all__ = [
    "FlightSummary",
    "score",
    "wrap_angle",
    "resolve_window",
    "DEFAULT_WINDOW_S",
    "DEFAULT_TOL_M",
    "OUTCOMES",
    "too_far_time",
    "hover_failsafe_time",
    "flight_outcome",
    "wilson_interval",
]

DEFAULT_WINDOW_S: tuple[float, Optional[float]] = (6.0, None)
DEFAULT_TOL_M = 0.05


@dataclass(frozen=True)
class FlightSummary:
    """The scores of one flight (see the module docstring for definitions)."""

    duration_s: float
    ise_m2s: float
    effort: float
    rms_error_m: Optional[float]  #: None when the window holds no tick
    max_error_m: Optional[float]  #: None when the window holds no tick
    max_yaw_error_deg: Optional[float]  #: None when the window holds no tick
    convergence_time_s: Optional[float]
    saturation_time_s: float
    final_error_m: float
    window_s: tuple[float, float]
    convergence_tol_m: float

    @property
    def window_note(self) -> Optional[str]:
        """Why the window scores are undefined (the window holds no tick of the flight), or None."""
        if self.rms_error_m is not None:
            return None
        a, b = self.window_s
        why = "t_b < t_a" if b < a else "no tick of the flight lies in it"
        return (
            f"the window [{a:g}, {b:g}] s holds no part of the {self.duration_s:.2f} s flight ({why}): "
            "RMS, max and yaw error are undefined; fly longer or give a window inside the flight"
        )

    def as_dict(self) -> dict:
        d = asdict(self)
        d["window_s"] = list(self.window_s)
        return d


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles (rad) to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def resolve_window(window: tuple[float, Optional[float]] | None, t_end: float) -> tuple[float, float]:
    """The window [t_a, t_b] in s; t_b None means t_end - 2 s."""
    a, b = window if window is not None else DEFAULT_WINDOW_S
    b = t_end - 2.0 if b is None else b
    return float(a), float(b)


def score(
    t: np.ndarray,
    p: np.ndarray,
    p_ref: np.ndarray,
    yaw: np.ndarray,
    yaw_ref: np.ndarray,
    u: np.ndarray,
    u_ref: np.ndarray,
    saturated: np.ndarray | None = None,
    *,
    window: tuple[float, Optional[float]] | None = None,
    tol_m: float = DEFAULT_TOL_M,
) -> FlightSummary:
    """Score a flight.

    Parameters
    ----------
    t : (N,) tick times, s, increasing.
    p, p_ref : (N, 3) position and reference position, m, world z up.
    yaw, yaw_ref : (N,) yaw and reference yaw, rad.
    u, u_ref : (N, 4) command [tau, wx, wy, wz] and nominal input U*.
    saturated : (N,) or (N, C) booleans, the command of tick k was clipped.
    window : after-convergence window (t_a, t_b or None), s.
    tol_m : convergence tolerance, m.
    """
    t = np.asarray(t, dtype=float)
    err = np.linalg.norm(np.asarray(p) - np.asarray(p_ref), axis=1)
    dt_hold = np.diff(t)
    ise = float(np.sum(0.5 * (err[1:] ** 2 + err[:-1] ** 2) * dt_hold))
    du = np.asarray(u) - np.asarray(u_ref)
    effort = float(np.sum(np.einsum("ij,ij->i", du[:-1], du[:-1]) * dt_hold))
    a, b = resolve_window(window, float(t[-1]))
    in_win = (t >= a - 1e-9) & (t <= b + 1e-9)
    yaw_err = np.abs(wrap_angle(np.asarray(yaw) - np.asarray(yaw_ref)))
    if np.any(in_win):
        rms: Optional[float] = float(np.sqrt(np.mean(err[in_win] ** 2)))
        emax: Optional[float] = float(np.max(err[in_win]))
        ymax: Optional[float] = float(np.degrees(np.max(yaw_err[in_win])))
    else:
        rms = emax = ymax = None
    upto = t <= b + 1e-9
    bad = np.nonzero((err >= tol_m) & upto)[0]
    if len(bad) == 0:
        conv: Optional[float] = float(t[0])
    elif bad[-1] + 1 < len(t) and upto[bad[-1] + 1]:
        conv = float(t[bad[-1] + 1])
    else:
        conv = None
    sat_time = 0.0
    if saturated is not None:
        s = np.asarray(saturated, dtype=bool)
        if s.ndim == 2:
            s = np.any(s, axis=1)
        sat_time = float(np.sum(dt_hold[s[:-1]]))
    return FlightSummary(
        duration_s=float(t[-1] - t[0]),
        ise_m2s=ise,
        effort=effort,
        rms_error_m=rms,
        max_error_m=emax,
        max_yaw_error_deg=ymax,
        convergence_time_s=conv,
        saturation_time_s=sat_time,
        final_error_m=float(err[-1]),
        window_s=(a, b),
        convergence_tol_m=float(tol_m),
    )


# ---- outcomes (Monte Carlo campaigns: docs/campaigns.md) --------------------------------------------------------
#: what became of a flight, from best to worst but for the failsafes (which are what ``fly`` would have done)
OUTCOMES = ("tracked", "degraded", "diverged", "failsafe: too far", "failsafe: hover estimate")


def too_far_time(t: np.ndarray, error_m: np.ndarray, limit_m: Optional[float]) -> Optional[float]:
    """When ``fly``'s distance limit would have ended the flight: the first tick whose error exceeds ``limit_m``
    after the error has once been at most ``limit_m`` (the limit arms then: flight/session.py); None if never
    (or ``limit_m`` None: the limit is off). ``t`` (N,) s, ``error_m`` (N,) m."""
    if limit_m is None:
        return None
    err = np.asarray(error_m, dtype=float)
    below = np.nonzero(err <= limit_m)[0]
    if len(below) == 0:
        return None
    over = np.nonzero((err > limit_m) | ~np.isfinite(err))[0]
    over = over[over > below[0]]
    return float(t[over[0]]) if len(over) else None


def hover_failsafe_time(t: np.ndarray, status: list, pinned_s: float) -> Optional[float]:
    """When ``fly``'s hover-estimate failsafe would have ended the flight (ThrustMap.failsafe on the tick series):
    the first tick whose status is ``never_converged``, or which has been ``pinned_low`` / ``pinned_high`` for
    ``pinned_s`` (s) without a break; None if never. ``status`` holds the estimator's status value per tick."""
    since = None
    for k, s in enumerate(status):
        if s == "never_converged":
            return float(t[k])
        if s in ("pinned_low", "pinned_high"):
            since = float(t[k]) if since is None else since
            if float(t[k]) - since >= pinned_s - 1e-9:
                return float(t[k])
        else:
            since = None
    return None


def flight_outcome(
    result,
    summary: FlightSummary,
    *,
    tracked_max_error_m: float,
    diverged_error_m: float,
    max_position_error_m: Optional[float],
    hover_pinned_s: float,
) -> tuple[str, Optional[float]]:
    """(outcome, time s or None) of a flight flown to its end (a ``FlightResult``: ``t``, ``position_error``,
    ``throttle``), one of :data:`OUTCOMES`:

    1. the failsafe ``fly`` would have hit first: ``failsafe: too far`` (:func:`too_far_time` with the mission's
       ``fly.max_position_error_m``) or ``failsafe: hover estimate`` (:func:`hover_failsafe_time`, only when the
       estimator ran), with its time;
    2. ``diverged``: the final error is above ``diverged_error_m`` (m);
    3. ``tracked``: converged within the window and its max error at most ``tracked_max_error_m`` (m);
    4. else ``degraded``.

    A flight that could not be flown to the end (a non-finite command) is ``diverged`` too; the caller knows it.
    """
    t = result.t
    hits = []
    far = too_far_time(t, result.position_error, max_position_error_m)
    if far is not None:
        hits.append((far, "failsafe: too far"))
    series = getattr(result, "throttle", None)
    if series is not None and series.summary.get("enabled"):
        hover = hover_failsafe_time(t, series.status, hover_pinned_s)
        if hover is not None:
            hits.append((hover, "failsafe: hover estimate"))
    if hits:
        when, what = min(hits)
        return what, when
    if not summary.final_error_m <= diverged_error_m:
        return "diverged", None
    if (
        summary.max_error_m is not None
        and summary.convergence_time_s is not None
        and summary.max_error_m <= tracked_max_error_m
    ):
        return "tracked", None
    return "degraded", None


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a success rate (default 95 %, z = 1.96): for p = k/n,

        (p + z^2/(2n) -+ z sqrt(p(1-p)/n + z^2/(4n^2))) / (1 + z^2/n)

    ``(nan, nan)`` for n = 0."""
    if n <= 0:
        return (math.nan, math.nan)
    p = successes / n
    z2 = z * z
    centre = p + z2 / (2 * n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    den = 1 + z2 / n
    return (max(0.0, (centre - half) / den), min(1.0, (centre + half) / den))
