"""Watching the vehicle for what fly did not ask for: whom a COMMAND_ACK addresses, a loop that stalled, and one that
runs below its rate (:class:`RateWatch`).

Pure decisions, no I/O; :class:`~gameflight.flight.autopilot.AutopilotLink` and
:func:`~gameflight.flight.loop.run_flight` apply them (docs/safety.md, "The flight watches the vehicle").

COMMAND_ACK addressing is :func:`gameflight.link.connection.ack_addressed_to` (the wire's rule, in the link
layer). What fly makes of an ACK addressed to it for a command it never sent (another controller using its
ids) is :meth:`~gameflight.flight.session.Session.on_intruder`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

__all__ = ["RateEpisode", "RateWatch", "stall_late_s"]


def stall_late_s(now: float, deadline: float, max_stall_s: float | None) -> float | None:
    """How late (s) a period started after its ``deadline`` (monotonic s) when that exceeds ``max_stall_s``, else None.

    A loop that wakes up that late (the process was stopped, starved or swapped) steers from poses and a
    link state that aged while it slept; the autopilot kept the last setpoint all that time.
    """
    if max_stall_s is None:
        return None
    late = now - deadline
    return late if late > max_stall_s else None


@dataclass
class RateEpisode:
    """One stretch of the loop running below its rate (monotonic s)."""

    start: float  #: when the windowed rate first fell below the threshold
    end: float | None = None  #: when it had been back above it for ``recover_s`` (None: still below, or flight over)
    lowest_hz: float = math.inf  #: the lowest windowed rate seen in it


class RateWatch:
    """Is the loop keeping its rate? The rate measured over the last ``window_s`` of sends against ``target_hz``.

    Fed every send instant (:meth:`sent`, monotonic s); an *episode* starts when the windowed rate falls below
    ``fraction * target_hz`` (once a whole window has been seen) and ends when it has stayed at or above that for
    ``recover_s``. ``below_s`` is the time the windowed rate spent below the threshold (summed over the sends, each
    counting the interval since the previous one). Pure: no clock, no I/O; :func:`~gameflight.flight.loop.run_flight`
    feeds it while the controller flies (tracking and the final hold) and says each new episode once.

    A 200 Hz loop that runs at 100 Hz (a period skipped every other tick: the overruns of a starved process) reads
    100 Hz here after ``window_s``.
    """

    def __init__(self, target_hz: float, *, window_s: float = 0.5, fraction: float = 0.9, recover_s: float = 1.0):
        if not (target_hz > 0 and window_s > 0 and 0 < fraction <= 1 and recover_s >= 0):
            raise ValueError("RateWatch needs target_hz > 0, window_s > 0, 0 < fraction <= 1, recover_s >= 0")
        self.target_hz, self.window_s, self.fraction, self.recover_s = float(target_hz), window_s, fraction, recover_s
        self.threshold_hz = fraction * self.target_hz
        self.episodes: list[RateEpisode] = []
        self.below_s = 0.0  #: time spent below the threshold (s)
        self.watched_s = 0.0  #: time watched (s)
        self.rate_hz = math.nan  #: the newest windowed rate (nan until a whole window was seen)
        self._sends: deque = deque()
        self._first: float | None = None
        self._last: float | None = None
        self._above_since: float | None = None

    @property
    def below(self) -> bool:
        """An episode is on (the rate fell below the threshold and has not recovered for ``recover_s`` yet)."""
        return bool(self.episodes) and self.episodes[-1].end is None

    @property
    def current(self) -> RateEpisode | None:
        return self.episodes[-1] if self.below else None

    def reset(self) -> None:
        """Forget the window (a gap that is not the loop's, e.g. a phase where it does not watch)."""
        self._sends.clear()
        self._first = self._last = None

    def sent(self, t: float) -> RateEpisode | None:
        """A setpoint went out at ``t`` (s). Returns the episode that started with it, else None."""
        sends = self._sends
        sends.append(t)
        if self._first is None:
            self._first = t
        while t - sends[0] > self.window_s:
            sends.popleft()
        dt = 0.0 if self._last is None else t - self._last
        self._last = t
        self.watched_s += dt
        if t - self._first < self.window_s:
            return None  # not a whole window yet
        # sends in (t - window, t]: len - 1 intervals over the span they cover, at least the window
        span = max(self.window_s, t - sends[0])
        self.rate_hz = (len(sends) - 1) / span
        if self.rate_hz < self.threshold_hz:
            self.below_s += dt
            self._above_since = None
            ep = self.current
            if ep is None:
                ep = RateEpisode(start=t, lowest_hz=self.rate_hz)
                self.episodes.append(ep)
                return ep
            ep.lowest_hz = min(ep.lowest_hz, self.rate_hz)
            return None
        ep = self.current
        if ep is not None:
            if self._above_since is None:
                self._above_since = t
            if t - self._above_since >= self.recover_s:
                ep.end = self._above_since
                self._above_since = None
        return None

    def summary(self) -> dict:
        return {
            "rate_target_hz": self.target_hz,
            "rate_threshold_hz": self.threshold_hz,
            "below_rate_s": self.below_s,
            "watched_s": self.watched_s,
            "below_rate_episodes": len(self.episodes),
            "lowest_rate_hz": min((e.lowest_hz for e in self.episodes), default=None),
        }
