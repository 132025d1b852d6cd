"""Pydantic fields from the mission parameters a core class declares (:mod:`gameflight.core.parameters`).

The markers map to pydantic constraints: ``Positive`` to ``gt=0`` and finite,
``NonNegative`` to ``ge=0`` and finite, ``Finite`` to finite, a ``Vec3`` to
three finite numbers; an unmarked ``float``, ``int``, ``bool`` or ``str`` is
taken as it is. :class:`~gameflight.core.parameters.CoreOnly` fields are not
mission keys. The messages are pydantic's, the same as for the hand-written
specs that use the same constraints.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import Field

from gameflight.core import parameters as markers

__all__ = ["Finite", "Positive", "NonNegative", "Vec3", "field_annotation", "mission_fields"]

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Vec3 = tuple[Finite, Finite, Finite]

#: the pydantic type of each constraint marker on a float
_CONSTRAINED = {markers.Finite: Finite, markers.Positive: Positive, markers.NonNegative: NonNegative}


def field_annotation(p: markers.Parameter) -> Any:
    """The pydantic type of one core parameter."""
    if p.type == markers.Vec3:
        return Vec3
    if p.type is float and p.constraint is not None:
        return _CONSTRAINED[p.constraint]
    if p.type in (float, int, bool, str) and p.constraint is None:
        return p.type
    raise TypeError(f"parameter {p.name}: no mission form for {p.type!r} with {p.constraint!r}")


def mission_fields(core_class: type) -> dict[str, tuple[Any, Any]]:
    """``{name: (annotation, default or ...)}`` of the mission parameters of ``core_class``, in field order."""
    return {p.name: (field_annotation(p), ... if p.required else p.default) for p in markers.parameters(core_class)}
