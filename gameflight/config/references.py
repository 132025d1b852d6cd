"""Reference specs of a mission (``reference:`` and ``yaw:``): each builds its core object.

Every spec is a pydantic model with a ``kind`` tag and a ``build`` method that
returns the object of :mod:`gameflight.core.references` it describes. The
discriminated unions :data:`PathSpec` and :data:`YawSpec` are assembled from
the registered spec classes (each registers itself by subclassing
:class:`PathSpecBase` or :class:`YawSpecBase`), so they are the registries;
the mission loader's tags, the natural duration and the error messages read
off these classes.

Two sources of path specs:

- **derived** (:func:`derived_spec`): for every core path class that declares a
  ``kind`` (:data:`~gameflight.core.references.base.PATH_KINDS`), a model is
  made from its dataclass fields and their markers
  (:mod:`gameflight.core.parameters`): ``Positive`` becomes ``gt=0`` and finite,
  ``Finite`` finite, a ``Vec3`` three finite numbers, ``CoreOnly`` fields are
  left out; ``extra='forbid'``, frozen; ``build`` calls the class with the
  fields. A new kind is therefore its core module plus its test, and nothing here.
- **hand-written** (the classes below): the kinds whose mission form is not
  their core constructor (a CSV read from a file, nested waypoint models, a
  mission in degrees or periods for a core class in radians or rates).

The union lists the hand-written kinds in the order they are defined, then the
derived ones in the order of their ``kind`` (the order of the error messages' tags).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, Optional, Union, get_args

from pydantic import BaseModel, ConfigDict, Field, create_model, field_validator, model_validator

from gameflight.config.csv_reference import load_csv_reference
from gameflight.config.derive import Finite, NonNegative, Positive, Vec3, mission_fields
from gameflight.core.references.base import (
    PATH_KINDS,
    ConstantYaw,
    PositionPath,
    Reference,
    WithDuration,
    YawPolicy,
)
from gameflight.core.references.circle import Circle
from gameflight.core.references.figure_eight import FigureEight
from gameflight.core.references.hover import Hover
from gameflight.core.references.line import Line
from gameflight.core.references.terminal_hold import with_terminal_hold
from gameflight.core.references.viviani import Viviani
from gameflight.core.references.waypoints import Waypoints
from gameflight.core.references.yaw import GivenYaw, VelocityYaw

__all__ = [
    "PathSpecBase",
    "YawSpecBase",
    "PathSpec",
    "YawSpec",
    "PATH_SPECS",
    "YAW_SPECS",
    "kind_of",
    "build_reference",
    "derived_spec",
    "DerivedPathSpec",
]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def kind_of(spec_class: type[BaseModel]) -> str:
    """The ``kind`` tag of a spec class (its ``Literal``)."""
    return get_args(spec_class.model_fields["kind"].annotation)[0]


# ---- registries ---------------------------------------------------------------------------
_PATH_REGISTRY: list[type[PathSpecBase]] = []
_YAW_REGISTRY: list[type[YawSpecBase]] = []


class YawSpecBase(_Strict):
    """A ``yaw:`` spec; a subclass with a ``kind: Literal[...]`` field registers itself."""

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        _YAW_REGISTRY.append(cls)

    def build(self) -> YawPolicy:
        """The core yaw policy."""
        raise NotImplementedError


class PathSpecBase(_Strict):
    """A ``reference:`` spec; a subclass with a ``kind: Literal[...]`` field registers itself.

    A subclass defines :meth:`build` (the core path). It may override
    :meth:`natural_duration` (default: its ``period_s`` or ``duration_s``) and
    :meth:`build_reference` (default: the path with the mission's yaw).
    """

    #: the field that gives the natural duration (s), if any
    duration_field: ClassVar[Optional[str]] = None

    @classmethod
    def __pydantic_init_subclass__(cls, **kwargs):
        super().__pydantic_init_subclass__(**kwargs)
        if "kind" in cls.model_fields:  # a kind, not an intermediate base such as DerivedPathSpec
            _PATH_REGISTRY.append(cls)

    def build(self, base_dir: Path) -> PositionPath:
        """The core position path; ``base_dir`` resolves relative file names."""
        raise NotImplementedError

    def natural_duration(self) -> tuple[float, tuple] | None:
        """(s, field path) of the path's own duration (one period of a curve); None if unknown before it is built."""
        if self.duration_field is None:
            return None
        return float(getattr(self, self.duration_field)), ("reference", self.duration_field)

    def build_reference(self, yaw: Optional[YawSpecBase], base_dir: Path) -> Reference:
        """The path with its yaw (``yaw`` None: the mission gave none, constant 0)."""
        return Reference(self.build(base_dir), (yaw or ConstantYawSpec()).build())


# ---- yaw ------------------------------------------------------------------------------
class ConstantYawSpec(YawSpecBase):
    kind: Literal["constant"] = "constant"
    yaw_deg: Finite = 0.0  #: deg, about world z from world x (ENU: 0 = east, 90 = north)

    def build(self) -> YawPolicy:
        return ConstantYaw(math.radians(self.yaw_deg))


class VelocityYawSpec(YawSpecBase):
    kind: Literal["velocity"]
    offset_deg: Finite = 0.0  #: deg added to the direction of the horizontal velocity
    min_speed_m_s: Positive = 0.05  #: below this speed the yaw holds

    def build(self) -> YawPolicy:
        return VelocityYaw(offset_rad=math.radians(self.offset_deg), min_speed_m_s=self.min_speed_m_s)


class GivenYawSpec(YawSpecBase):
    kind: Literal["given"]
    times_s: list[NonNegative] = Field(..., min_length=2)
    yaw_deg: list[Finite] = Field(..., min_length=2)

    @model_validator(mode="after")
    def _same_length(self):
        if len(self.times_s) != len(self.yaw_deg):
            raise ValueError(f"times_s has {len(self.times_s)} entries but yaw_deg has {len(self.yaw_deg)}")
        if any(b <= a for a, b in zip(self.times_s, self.times_s[1:])):
            raise ValueError("times_s must be strictly increasing")
        return self

    def build(self) -> YawPolicy:
        return GivenYaw(times_s=list(self.times_s), yaw_rad=[math.radians(y) for y in self.yaw_deg])


# ---- position paths ---------------------------------------------------------------------
class VivianiSpec(PathSpecBase):
    """Table 1: x = a (1 + cos(pi t / 4)), y = a sin(pi t / 4), z = a sin(pi t / 8) + z0."""

    kind: Literal["viviani"]
    a: Positive = 1.0  #: m
    z0: Finite = 1.5  #: m
    period_s: Positive = 16.0  #: s for the whole curve (x, y repeat every period/2)
    duration_field: ClassVar[str] = "period_s"

    def build(self, base_dir: Path) -> PositionPath:
        return Viviani(a=self.a, z0=self.z0, omega=4.0 * math.pi / self.period_s, duration=self.period_s)


class CircleSpec(PathSpecBase):
    kind: Literal["circle"]
    center: Vec3  #: m
    radius_m: Positive
    period_s: Positive
    climb_rate_m_s: Finite = 0.0  #: a helix when not zero
    phase_deg: Finite = 0.0
    clockwise: bool = False
    duration_field: ClassVar[str] = "period_s"

    def build(self, base_dir: Path) -> PositionPath:
        return Circle(
            center=tuple(self.center),
            radius_m=self.radius_m,
            period_s=self.period_s,
            climb_rate_m_s=self.climb_rate_m_s,
            phase_rad=math.radians(self.phase_deg),
            clockwise=self.clockwise,
        )


class FigureEightSpec(PathSpecBase):
    kind: Literal["figure_eight"]
    center: Vec3
    size_x_m: Positive
    size_y_m: Positive
    period_s: Positive
    duration_field: ClassVar[str] = "period_s"

    def build(self, base_dir: Path) -> PositionPath:
        return FigureEight(
            center=tuple(self.center), size_x_m=self.size_x_m, size_y_m=self.size_y_m, period_s=self.period_s
        )


class HoverSpec(PathSpecBase):
    kind: Literal["hover"]
    position: Vec3
    duration_s: Positive
    duration_field: ClassVar[str] = "duration_s"

    def build(self, base_dir: Path) -> PositionPath:
        return Hover(position=tuple(self.position), duration_s=self.duration_s)


class LineSpec(PathSpecBase):
    kind: Literal["line"]
    start: Vec3
    end: Vec3
    duration_s: Positive
    duration_field: ClassVar[str] = "duration_s"

    def build(self, base_dir: Path) -> PositionPath:
        return Line(start=tuple(self.start), end=tuple(self.end), duration_s=self.duration_s)


class Waypoint(_Strict):
    t: NonNegative  #: s
    position: Vec3  #: m


class WaypointsSpec(PathSpecBase):
    """Minimum-snap polynomial through timed waypoints, starting and ending at rest."""

    kind: Literal["waypoints"]
    waypoints: list[Waypoint] = Field(..., min_length=2)

    @field_validator("waypoints")
    @classmethod
    def _increasing(cls, wps):
        for i in range(1, len(wps)):
            if wps[i].t <= wps[i - 1].t:
                raise ValueError(
                    f"waypoint times must be strictly increasing: waypoints[{i}].t = {wps[i].t} s "
                    f"is not after waypoints[{i - 1}].t = {wps[i - 1].t} s"
                )
        return wps

    def natural_duration(self) -> tuple[float, tuple]:
        return float(self.waypoints[-1].t), ("reference", "waypoints")

    def build(self, base_dir: Path) -> PositionPath:
        return Waypoints(times_s=[w.t for w in self.waypoints], positions=[tuple(w.position) for w in self.waypoints])


class CsvSpec(PathSpecBase):
    """A sampled reference: a CSV with columns t, x, y, z and yaw (rad) or yaw_deg, fitted with splines."""

    kind: Literal["csv"]
    file: str  #: path relative to the mission file

    def build(self, base_dir: Path) -> PositionPath:
        return self.build_reference(None, base_dir).path

    def build_reference(self, yaw: Optional[YawSpecBase], base_dir: Path) -> Reference:
        """The CSV's path and yaw; a yaw the mission gives replaces the CSV's."""
        reference = load_csv_reference((base_dir / self.file).resolve())
        return reference if yaw is None else Reference(reference.path, yaw.build())


# ---- specs derived from the core path classes ----------------------------------------------
class DerivedPathSpec(PathSpecBase):
    """A spec made from a core path class by :func:`derived_spec`: ``build`` calls the class with the fields."""

    #: the core class this spec builds
    core_class: ClassVar[type[PositionPath]]

    def build(self, base_dir: Path) -> PositionPath:
        return self.core_class(**{name: getattr(self, name) for name in type(self).model_fields if name != "kind"})


def derived_spec(core_class: type[PositionPath]) -> type[DerivedPathSpec]:
    """The mission spec of a core path class with a ``kind``: its fields, constraints and defaults."""
    fields: dict[str, Any] = {"kind": (Literal[core_class.kind], ...), **mission_fields(core_class)}
    base = type(
        f"_{core_class.__name__}SpecBase",
        (DerivedPathSpec,),
        {
            "__module__": __name__,
            "core_class": core_class,
            "duration_field": core_class.duration_field,
        },
    )
    return create_model(
        f"{core_class.__name__}Spec", __base__=base, __module__=__name__, __doc__=core_class.__doc__, **fields
    )


_HAND_WRITTEN = {kind_of(spec) for spec in _PATH_REGISTRY}
#: the derived specs, by kind (a kind with a hand-written spec above keeps it)
DERIVED_SPECS: dict[str, type[DerivedPathSpec]] = {
    kind: derived_spec(cls) for kind, cls in sorted(PATH_KINDS.items()) if kind not in _HAND_WRITTEN
}

#: the spec classes: the hand-written ones in the order they are defined, then the derived ones by kind
#: (the order of the error messages' tags)
PATH_SPECS: tuple[type[PathSpecBase], ...] = tuple(_PATH_REGISTRY)
YAW_SPECS: tuple[type[YawSpecBase], ...] = tuple(_YAW_REGISTRY)
PathSpec = Annotated[Union[PATH_SPECS], Field(discriminator="kind")]
YawSpec = Annotated[Union[YAW_SPECS], Field(discriminator="kind")]


def build_reference(
    path: PathSpecBase,
    yaw: Optional[YawSpecBase],
    base_dir: Path,
    *,
    horizon_s: float | None = None,
    terminal_hold_s: float = 0.0,
) -> Reference:
    """The reference a mission flies: its path and yaw, its horizon, then its terminal hold.

    ``yaw`` None means the mission named no yaw (a CSV then keeps its own).
    """
    reference = path.build_reference(yaw, base_dir)
    if horizon_s is not None:
        reference = Reference(WithDuration(reference.path, float(horizon_s)), reference.yaw_policy)
    if terminal_hold_s > 0:
        reference = with_terminal_hold(reference, float(terminal_hold_s))
    return reference
