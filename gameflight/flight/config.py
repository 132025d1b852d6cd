"""Typed configuration of the ``fly:`` section of a mission (placeholder, extended by the flight session)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class FlyConfig(_Strict):
    """How ``gameflight fly`` flies the schedule on a real autopilot."""

    pose_timeout_s: float = 0.1  #: a pose older than this ends tracking and commands hold
