"""B flights of one mission and one schedule, each with its own ``sitl`` section.

This is the per-flight loop (one :func:`gameflight.sim.flight.simulate` after the other): the reference the
batched engine of issue 12 is measured against, and the API it keeps.
"""

from __future__ import annotations

from collections.abc import Sequence

from gameflight.config.sitl import SitlConfig
from gameflight.core.schedule import Schedule
from gameflight.sim.flight import FlightResult, make_controller, simulate
from gameflight.sim.metrics import FlightSummary

__all__ = ["simulate_batch"]


def simulate_batch(
    mission,
    schedule: Schedule,
    sitls: Sequence[SitlConfig],
    controller: str = "game",
    *,
    hover_estimator: bool | None = None,
    keep_series: bool = True,
) -> list[FlightResult | FlightSummary]:
    """Fly ``schedule`` once per ``sitls[b]`` with the controller called ``controller``; one result per flight.

    ``keep_series=False`` returns each flight's :meth:`FlightResult.summary` instead of the whole flight.
    A flight that cannot be flown to the end raises :class:`~gameflight.errors.FlightAborted`.
    """
    out: list[FlightResult | FlightSummary] = []
    for sitl in sitls:
        result = simulate(
            mission,
            schedule,
            make_controller(controller, schedule, mission),
            sitl=sitl,
            hover_estimator=hover_estimator,
        )
        out.append(result if keep_series else result.summary())
    return out
