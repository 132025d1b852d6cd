"""Controller specs: which controller flies (``--controller`` of ``sitl`` and ``sweep``); each builds itself.

The discriminated union :data:`ControllerSpec` is the registry: a new
controller is one spec class here (its mathematics in :mod:`gameflight.core`).
"""

from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from gameflight.core.baselines import CascadeController, CascadeGains, GeometricController, GeometricGains
from gameflight.core.controller import GameController
from gameflight.core.disturbance_observer import DisturbanceObserver
from gameflight.core.schedule import Schedule
from gameflight.errors import InputError

__all__ = [
    "GameControllerSpec",
    "GeometricControllerSpec",
    "CascadeControllerSpec",
    "ControllerSpec",
    "controller_spec",
]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class GameControllerSpec(_Strict):
    """The game controller of eq. (23): u = U*(t) - K(t) (X - X*(t)) from the schedule's gains."""

    kind: Literal["game"] = "game"

    def build(
        self, schedule: Schedule, *, dt: float | None = None, disturbance_observer: DisturbanceObserver | None = None
    ) -> GameController:
        """``dt``: the control period (s) the integrator steps with (default: the schedule's grid step);
        ``disturbance_observer``: shift the nominal by its estimate (docs/robustness.md; default none)."""
        return GameController(schedule, dt=dt, disturbance_observer=disturbance_observer)


class GeometricControllerSpec(_Strict):
    """Lee et al. (2010) geometric tracking with body-rate output (a baseline; the schedule's feed-forward only)."""

    kind: Literal["geometric"] = "geometric"

    def build(self, schedule: Schedule, *, dt: float | None = None) -> GeometricController:
        return GeometricController(schedule, GeometricGains())


class CascadeControllerSpec(_Strict):
    """A PX4-style cascade (a baseline; the schedule's feed-forward only)."""

    kind: Literal["cascade"] = "cascade"

    def build(self, schedule: Schedule, *, dt: float | None = None) -> CascadeController:
        return CascadeController(schedule, CascadeGains())


ControllerSpec = Annotated[
    Union[GameControllerSpec, GeometricControllerSpec, CascadeControllerSpec], Field(discriminator="kind")
]
_ADAPTER = TypeAdapter(ControllerSpec)


def controller_spec(name: str) -> ControllerSpec:
    """The spec of the controller called ``name``; raises InputError naming the choices."""
    try:
        return _ADAPTER.validate_python({"kind": name})
    except ValidationError:
        raise InputError(f"unknown controller {name!r}; choose game, geometric or cascade") from None
