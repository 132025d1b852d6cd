"""Mission parameters declared by core classes: typed dataclass fields with constraint markers.

A core class that a mission can name (a reference kind, a disturbance term)
declares its mission parameters as the fields of a frozen dataclass, each
annotated with plain markers of this module::

    center: Annotated[Vec3, Unit("m")]
    radius_m: Annotated[float, Positive, Unit("m")] = 1.0
    turns: Annotated[float, Positive, CoreOnly, Unit("turns")] = 1.0   # not a mission key

:func:`parameters` reads them off the class (in field order, :class:`CoreOnly`
ones left out) and :func:`check_parameters` enforces them on an instance (an
:class:`~gameflight.errors.InputError` naming the field), so the core object
refuses what the mission would. The markers are plain classes: the
configuration layer (:mod:`gameflight.config`) maps them to its own validators
(pydantic), which core never imports.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass
from typing import Annotated, Any, Optional

import numpy as np

from gameflight.errors import InputError

__all__ = [
    "Marker",
    "Finite",
    "Positive",
    "NonNegative",
    "CoreOnly",
    "Unit",
    "Vec3",
    "Parameter",
    "parameters",
    "check_parameters",
]

#: a 3-vector parameter (three finite numbers, e.g. a point in m, world z up)
Vec3 = tuple[float, float, float]


class Marker:
    """Base of the constraint markers (used as the class itself: ``Annotated[float, Positive]``)."""


class Finite(Marker):
    """A finite number (no inf, no NaN)."""


class Positive(Marker):
    """A finite number > 0."""


class NonNegative(Marker):
    """A finite number >= 0."""


class CoreOnly(Marker):
    """A field of the core class that is not a mission key (it keeps its default in a mission)."""


@dataclass(frozen=True)
class Unit:
    """The unit of a parameter, as the messages and the docs write it (``Unit("m/s")``)."""

    symbol: str


#: the constraint markers, by the one a parameter may carry
CONSTRAINTS = (Finite, Positive, NonNegative)


@dataclass(frozen=True)
class Parameter:
    """One mission parameter of a core class."""

    name: str
    type: Any  #: float, int, bool or Vec3
    constraint: Optional[type[Marker]]  #: Finite, Positive, NonNegative or None (any value of the type)
    unit: str  #: "" if none was declared
    default: Any = dataclasses.MISSING  #: MISSING: the key is required
    core_only: bool = False

    @property
    def required(self) -> bool:
        return self.default is dataclasses.MISSING


_CACHE: dict[type, tuple[Parameter, ...]] = {}


def _all_parameters(cls: type) -> tuple[Parameter, ...]:
    if cls in _CACHE:
        return _CACHE[cls]
    hints = typing.get_type_hints(cls, include_extras=True)
    out = []
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        base, extras = hint, ()
        if typing.get_origin(hint) is Annotated:
            base, *extras = typing.get_args(hint)
        constraints = [m for m in extras if isinstance(m, type) and issubclass(m, CONSTRAINTS)]
        if len(constraints) > 1:
            raise TypeError(f"{cls.__name__}.{f.name}: at most one of Finite, Positive, NonNegative")
        units = [m.symbol for m in extras if isinstance(m, Unit)]
        default = f.default
        if default is dataclasses.MISSING and f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        out.append(
            Parameter(
                name=f.name,
                type=base,
                constraint=constraints[0] if constraints else None,
                unit=units[0] if units else "",
                default=default,
                core_only=CoreOnly in extras,
            )
        )
    _CACHE[cls] = tuple(out)
    return _CACHE[cls]


def parameters(cls: type) -> tuple[Parameter, ...]:
    """The mission parameters of a dataclass ``cls``, in field order (:class:`CoreOnly` fields left out)."""
    return tuple(p for p in _all_parameters(cls) if not p.core_only)


def _number(what: str, value, unit: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be a number ({unit}), got {value!r}") from None
    if not np.isfinite(x):
        raise InputError(f"{what} must be finite ({unit}), got {value!r}")
    return x


def _checked(what: str, p: Parameter, value):
    unit = p.unit or "no unit"
    if p.type == Vec3:
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            arr = None
        if arr is None or arr.shape != (3,) or not np.all(np.isfinite(arr)):
            raise InputError(f"{what} must be three finite numbers [x, y, z] in {unit}, got {value!r}")
        return tuple(arr)
    if p.type is float and p.constraint is not None:
        x = _number(what, value, unit)
        if p.constraint is Positive and x <= 0.0:
            raise InputError(f"{what} must be > 0 ({unit}), got {value!r}")
        if p.constraint is NonNegative and x < 0.0:
            raise InputError(f"{what} must be >= 0 ({unit}), got {value!r}")
        return x
    return value


def check_parameters(obj, what: str) -> None:
    """Check (and normalise: floats, tuples) every marked field of the frozen dataclass ``obj``.

    ``what`` names the object in the messages (``"lissajous"``: ``lissajous period_s must be > 0 (s), got 0``).
    """
    for p in _all_parameters(type(obj)):
        value = getattr(obj, p.name)
        object.__setattr__(obj, p.name, _checked(f"{what} {p.name}", p, value))
