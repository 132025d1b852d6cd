"""Watching the vehicle for what fly did not ask for: whom a COMMAND_ACK addresses, and a loop that stalled.

Pure decisions, no I/O; :class:`~gameflight.flight.autopilot.AutopilotLink` and
:func:`~gameflight.flight.loop.run_flight` apply them (docs/safety.md, "The flight watches the vehicle").

COMMAND_ACK addressing is :func:`gameflight.link.connection.ack_addressed_to` (the wire's rule, in the link
layer). What fly makes of an ACK addressed to it for a command it never sent (another controller using its
ids) is :meth:`~gameflight.flight.session.Session.on_intruder`.
"""

from __future__ import annotations

__all__ = ["stall_late_s"]


def stall_late_s(now: float, deadline: float, max_stall_s: float | None) -> float | None:
    """How late (s) a period started after its ``deadline`` (monotonic s) when that exceeds ``max_stall_s``, else None.

    A loop that wakes up that late (the process was stopped, starved or swapped) steers from poses and a
    link state that aged while it slept; the autopilot kept the last setpoint all that time.
    """
    if max_stall_s is None:
        return None
    late = now - deadline
    return late if late > max_stall_s else None
