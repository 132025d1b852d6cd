"""Is this schedule the one planned for this mission, and is it safe for its vehicle?

``fly --schedule`` and ``sitl --schedule`` fly a gain schedule from a file; the
file may be stale, planned for another mission (``plan_reference`` writes no
mission hash), or edited. :func:`check_schedule_for` is the one gate, called
after :meth:`gameflight.core.schedule.Schedule.load` (which already bounds the
file's sizes and refuses non-finite values).

Two kinds of check:

*Identity* (overridden by ``force=True``, the CLI's ``--force-schedule``): the
mission's content hash (``meta.mission_sha256``, present and equal), the
vehicle name, the horizon (within one sample), the rate, the number of
samples, and the nominal staying in a box around the mission's reference
(its extent plus :data:`POSITION_MARGIN_M` / :data:`VELOCITY_MARGIN_M_S`).

*Vehicle limits* (never overridden: no mission makes them safe): u_nom's
specific thrust inside the vehicle's thrust band and its rates inside the
vehicle's body-rate limits (the planner refuses references that need more,
:func:`gameflight.core.flatness.check_feasible`), unit quaternions in x_nom,
and every gain |K| at most :data:`MAX_GAIN_ABS`.
"""

from __future__ import annotations

import math

import numpy as np

from gameflight.core.controller import CommandLimits
from gameflight.core.schedule import Schedule
from gameflight.core.state import Q
from gameflight.errors import InputError

__all__ = ["check_schedule_for", "MAX_GAIN_ABS", "POSITION_MARGIN_M", "VELOCITY_MARGIN_M_S", "FORCE_OPTION"]

#: the CLI option that overrides the identity checks (named in every message)
FORCE_OPTION = "--force-schedule"

#: Largest |K| entry accepted. The game's gains grow like 1/sqrt(alpha) (an LQR with unit
#: state weights: K = R^-1 B^T P, R = alpha I); the planner's largest |K| entry at alpha = 1e-6,
#: beta = inf on missions/viviani.yaml is 1.05e3 (tests/test_schedule_hardening.py recomputes it),
#: so 1e5 is about 100 times the gain of a tuning a thousand times tighter than the paper's
#: alpha = 1e-3. A gain above it turns a centimetre of error into a command far beyond any
#: vehicle's limits: it is a corrupt or hostile file, not a tuning.
MAX_GAIN_ABS = 1.0e5
#: how far the nominal position may leave the box spanned by the mission's reference, m
POSITION_MARGIN_M = 1.0
#: how far the nominal velocity may leave the box spanned by the reference's velocity, m/s
VELOCITY_MARGIN_M_S = 1.0
_MAX_BOX_SAMPLES = 200_000  #: the reference is sampled at most this many times for its box
_QUAT_NORM_TOL = 1e-3
_LIMIT_TOL = 1e-9  #: relative slack on the thrust band and rate limits (rounding)


def _mismatch(what: str) -> InputError:
    return InputError(f"{what}; plan it again for this mission, or give {FORCE_OPTION} to fly it anyway")


def _unsafe(what: str) -> InputError:
    return InputError(f"{what}; the schedule is refused ({FORCE_OPTION} does not override the vehicle's limits)")


def check_schedule_for(schedule: Schedule, mission, *, force: bool = False) -> None:
    """Refuse a schedule that was not planned for ``mission`` or exceeds its vehicle's limits.

    Parameters
    ----------
    schedule : a loaded :class:`~gameflight.core.schedule.Schedule`
    mission : a :class:`~gameflight.config.mission.Mission` from ``load_mission`` (with its
        ``source_sha256`` and ``vehicle_config``)
    force : skip the identity checks (hash, vehicle, rate, horizon, samples, reference box);
        the vehicle-limit checks still apply

    Raises
    ------
    InputError
        Naming the first mismatch (exit 2), and saying whether ``--force-schedule`` overrides it.
    """
    name = schedule.meta.get("mission")
    label = f"schedule (mission {name!r})" if name else "schedule"
    vehicle = mission.vehicle_config
    if not force:
        _check_identity(schedule, mission, label)
    _check_limits(schedule, mission, vehicle, label)


def _check_identity(schedule: Schedule, mission, label: str) -> None:
    got = schedule.meta.get("mission_sha256")
    want = mission.source_sha256
    if not isinstance(got, str) or not got:
        raise _mismatch(
            f"{label} carries no mission hash (meta.mission_sha256 is {got!r}): it was not planned from a mission file "
            "(plan_reference writes none), so nothing says it fits this mission"
        )
    if not want:
        raise _mismatch(
            f"mission {mission.name!r} has no content hash (it was not loaded from a file), "
            f"so the {label} cannot be matched to it"
        )
    if got != want:
        raise _mismatch(
            f"{label} was planned for another version of mission {mission.name!r} "
            f"(hash {got[:12]}..., the mission's is {want[:12]}...)"
        )
    vehicle = mission.vehicle_config
    v_got = schedule.meta.get("vehicle")
    if vehicle is not None and v_got != vehicle.name:
        raise _mismatch(f"{label} was planned for vehicle {v_got!r}, the mission flies {vehicle.name!r}")
    rate = float(mission.rate_hz)
    reference = mission.build_reference()
    horizon = float(reference.duration)
    if abs(schedule.horizon - horizon) > 1.0 / rate:
        raise _mismatch(
            f"{label} has a horizon of {schedule.horizon:g} s, the mission's is {horizon:g} s "
            f"(more than one sample, {1.0 / rate:g} s, apart)"
        )
    meta_rate = schedule.meta.get("rate_hz")
    if not isinstance(meta_rate, (int, float)) or not math.isclose(float(meta_rate), rate, rel_tol=1e-9):
        raise _mismatch(f"{label} says rate_hz {meta_rate!r}, the mission's is {rate:g} Hz")
    if not math.isclose(schedule.rate_hz, rate, rel_tol=1e-6):
        raise _mismatch(f"{label} is sampled at {schedule.rate_hz:.6g} Hz, the mission's rate is {rate:g} Hz")
    n_want = int(round(horizon * rate)) + 1
    if len(schedule) != n_want:
        raise _mismatch(f"{label} has {len(schedule)} samples, the mission's horizon and rate give {n_want}")
    meta_h = schedule.meta.get("horizon_s")
    if meta_h is not None and (not isinstance(meta_h, (int, float)) or abs(float(meta_h) - horizon) > 1.0 / rate):
        raise _mismatch(f"{label} says horizon_s {meta_h!r}, the mission's horizon is {horizon:g} s")
    # the nominal stays near the reference: a box spanned by the reference, plus a margin
    t = schedule.t
    if len(t) > _MAX_BOX_SAMPLES:
        t = np.linspace(t[0], t[-1], _MAX_BOX_SAMPLES)
    ref = reference.sample(t)
    for what, cols, values, margin, unit in (
        ("position", slice(0, 3), ref.pos, POSITION_MARGIN_M, "m"),
        ("velocity", slice(3, 6), ref.vel, VELOCITY_MARGIN_M_S, "m/s"),
    ):
        lo, hi = values.min(axis=0) - margin, values.max(axis=0) + margin
        x = schedule.x_nom[:, cols]
        out = (x < lo) | (x > hi)
        if out.any():
            i, j = (int(v) for v in np.argwhere(out)[0])
            raise _mismatch(
                f"{label}: nominal {what} {'xyz'[j]} = {x[i, j]:.6g} {unit} at t = {schedule.t[i]:.3f} s "
                "is outside the mission "
                f"reference's box [{lo[j]:.6g}, {hi[j]:.6g}] {unit} (its extent plus {margin:g} {unit})"
            )


def _check_limits(schedule: Schedule, mission, vehicle, label: str) -> None:
    q_norm = np.linalg.norm(schedule.x_nom[:, Q], axis=1)
    bad = np.abs(q_norm - 1.0) > _QUAT_NORM_TOL
    if bad.any():
        i = int(np.argmax(bad))
        raise _unsafe(f"{label}: nominal quaternion at t = {schedule.t[i]:.3f} s has norm {q_norm[i]:.6g}, not 1")
    k_abs = np.abs(schedule.K)
    k_max = float(k_abs.max())
    if k_max > MAX_GAIN_ABS:
        i = int(np.unravel_index(int(np.argmax(k_abs)), k_abs.shape)[0])
        raise _unsafe(
            f"{label}: gain |K| = {k_max:.3g} at t = {schedule.t[i]:.3f} s, "
            f"above the {MAX_GAIN_ABS:g} no planned tuning reaches"
        )
    if vehicle is None:
        return
    lim = CommandLimits.from_vehicle(vehicle, mission.g)
    tau = schedule.u_nom[:, 0]
    lo, hi = lim.tau_min * (1 - _LIMIT_TOL) - _LIMIT_TOL, lim.tau_max * (1 + _LIMIT_TOL)
    out = (tau < lo) | (tau > hi)
    if out.any():
        i = int(np.argmax(out))
        raise _unsafe(
            f"{label}: nominal thrust {tau[i]:.6g} m/s^2 at t = {schedule.t[i]:.3f} s "
            f"is outside vehicle {vehicle.name!r}'s "
            f"thrust band [{lim.tau_min:.6g}, {lim.tau_max:.6g}] m/s^2"
        )
    omega_max = np.asarray(lim.omega_max) * (1 + _LIMIT_TOL)
    rates = np.abs(schedule.u_nom[:, 1:4])
    out = rates > omega_max
    if out.any():
        i, j = (int(v) for v in np.argwhere(out)[0])
        raise _unsafe(
            f"{label}: nominal body rate {'xyz'[j]} = {schedule.u_nom[i, 1 + j]:.6g} rad/s "
            f"at t = {schedule.t[i]:.3f} s exceeds "
            f"vehicle {vehicle.name!r}'s limit {lim.omega_max[j]:g} rad/s"
        )
