"""Options of the lossy relay (``gameflight relay``): the faults and the blackout windows.

The relay itself (:class:`gameflight.link.relay.LossyRelay`) reads these
models; ``--blackout START:DURATION[:DIRECTION[:IDS]]`` is parsed here by
:func:`parse_blackout`.
"""

from __future__ import annotations

from typing import Literal, Optional

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from gameflight.errors import InputError

__all__ = ["Blackout", "RelayOptions", "parse_blackout"]


class Blackout(BaseModel):
    """A window in which a direction (or some MAVLink message ids of it) is dropped."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    start_s: float = Field(..., ge=0.0, allow_inf_nan=False)  #: s after the first datagram
    duration_s: float = Field(..., gt=0.0, allow_inf_nan=False)  #: s
    direction: Literal["forward", "back", "both"] = "both"
    msg_ids: Optional[tuple[int, ...]] = None  #: only these MAVLink message ids; None: whole datagrams

    def active(self, t: float, direction: str) -> bool:
        return self.start_s <= t < self.start_s + self.duration_s and self.direction in (direction, "both")


class RelayOptions(BaseModel):
    """The faults of a relay (probabilities per datagram, times in ms or s as named)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    loss: float = Field(0.0, ge=0.0, le=1.0)
    duplicate: float = Field(0.0, ge=0.0, le=1.0)
    reorder: float = Field(0.0, ge=0.0, le=1.0)
    delay_ms: float = Field(0.0, ge=0.0, le=10_000.0)
    jitter_ms: float = Field(0.0, ge=0.0, le=10_000.0)
    blackouts: tuple[Blackout, ...] = ()
    #: time origin of the blackouts: the first datagram, or the first PX4 HEARTBEAT that reports OFFBOARD
    origin: Literal["first", "offboard"] = "first"


def parse_blackout(text: str) -> Blackout:
    """``START:DURATION[:DIRECTION[:IDS]]`` (s, s, forward|back|both, ids comma-separated) -> :class:`Blackout`."""
    parts = str(text).split(":")
    if not 2 <= len(parts) <= 4:
        raise InputError(f"--blackout {text!r}: expected START:DURATION[:DIRECTION[:IDS]], e.g. 8:0.5 or 8:4:forward:0")
    try:
        start, duration = float(parts[0]), float(parts[1])
        ids = tuple(int(x) for x in parts[3].split(",") if x != "") if len(parts) == 4 else None
    except ValueError:
        raise InputError(f"--blackout {text!r}: START and DURATION are seconds, IDS integers") from None
    try:
        return Blackout(
            start_s=start, duration_s=duration, direction=parts[2] if len(parts) >= 3 else "both", msg_ids=ids or None
        )
    except ValidationError as exc:
        raise InputError(f"--blackout {text!r}: {exc.errors(include_url=False)[0]['msg']}") from None
