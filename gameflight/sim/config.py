"""Typed configuration of the ``sitl:`` section of a mission (placeholder, extended by the sim)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class InitialState(_Strict):
    """Initial state of the plant in the paper's frames (Table 1: at rest at the origin)."""

    position: tuple[float, float, float] = (0.0, 0.0, 0.0)  #: m, world z up
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)  #: m/s
    quaternion: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)  #: [w, x, y, z] body->world


class SitlConfig(_Strict):
    """What ``gameflight sitl`` flies against."""

    initial_state: InitialState = InitialState()
