"""Mission reference specs -> :class:`gameflight.core.references.Reference` objects."""

from __future__ import annotations

import math
from dataclasses import dataclass

from gameflight.core import references as refs
from gameflight.errors import InputError, MissionError, Problem

__all__ = ["build_reference", "WithDuration"]


@dataclass(frozen=True)
class WithDuration(refs.PositionPath):
    """A path flown for a given time: periodic curves continue, rest-to-rest paths hold their end point."""

    inner: refs.PositionPath
    duration: float

    def derivatives(self, t):
        return self.inner.derivatives(t)


def _path(spec, base_dir):
    kind = spec.kind
    if kind == "viviani":
        return refs.Viviani(a=spec.a, z0=spec.z0, omega=4.0 * math.pi / spec.period_s, duration=spec.period_s)
    if kind == "circle":
        return refs.Circle(
            center=tuple(spec.center),
            radius_m=spec.radius_m,
            period_s=spec.period_s,
            climb_rate_m_s=spec.climb_rate_m_s,
            phase_rad=math.radians(spec.phase_deg),
            clockwise=spec.clockwise,
        )
    if kind == "figure_eight":
        return refs.FigureEight(center=tuple(spec.center), size_x_m=spec.size_x_m, size_y_m=spec.size_y_m, period_s=spec.period_s)
    if kind == "hover":
        return refs.Hover(position=tuple(spec.position), duration_s=spec.duration_s)
    if kind == "line":
        return refs.Line(start=tuple(spec.start), end=tuple(spec.end), duration_s=spec.duration_s)
    if kind == "waypoints":
        return refs.Waypoints(times_s=[w.t for w in spec.waypoints], positions=[tuple(w.position) for w in spec.waypoints])
    raise InputError(f"reference.kind {kind!r} is not supported")  # pragma: no cover (the model forbids it)


def _yaw(spec):
    if spec.kind == "constant":
        return refs.ConstantYaw(math.radians(spec.yaw_deg))
    if spec.kind == "velocity":
        return refs.VelocityYaw(offset_rad=math.radians(spec.offset_deg), min_speed_m_s=spec.min_speed_m_s)
    if spec.kind == "given":
        return refs.GivenYaw(times_s=list(spec.times_s), yaw_rad=[math.radians(y) for y in spec.yaw_deg])
    raise InputError(f"yaw.kind {spec.kind!r} is not supported")  # pragma: no cover


def build_reference(mission) -> "refs.Reference":
    """The reference a mission flies: its path and yaw, its horizon, then its terminal hold."""
    spec = mission.reference
    fname = mission.source_path
    try:
        if spec.kind == "csv":
            csv_path = (mission.base_dir / spec.file).resolve()
            reference = refs.load_csv_reference(csv_path)
            if "yaw" in mission.model_fields_set:
                reference = refs.Reference(reference.path, _yaw(mission.yaw))
        else:
            reference = refs.Reference(_path(spec, mission.base_dir), _yaw(mission.yaw))
    except MissionError:
        raise
    except InputError as exc:
        raise MissionError([Problem(path="reference", message=str(exc), file=fname)], file=fname) from None
    if mission.horizon_s is not None:
        reference = refs.Reference(WithDuration(reference.path, float(mission.horizon_s)), reference.yaw_policy)
    if mission.terminal_hold_s > 0:
        reference = refs.with_terminal_hold(reference, float(mission.terminal_hold_s))
    return reference
