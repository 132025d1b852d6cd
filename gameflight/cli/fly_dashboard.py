"""The live Rich dashboard of ``gameflight fly`` (a renderer of the command line): time, position error,
loop rate, link statistics.

Shown only on a terminal and without ``--no-dashboard``; otherwise the flight
prints one line per phase change. Updates are throttled (5 Hz) so the
real-time loop pays for a table build only every 200 ms.
"""

from __future__ import annotations

import time

import numpy as np
from rich.live import Live
from rich.table import Table

from gameflight.core.state import P

__all__ = ["Dashboard", "PhasePrinter"]


class Dashboard:
    """A Rich ``Live`` table fed from the loop's ``on_tick`` callback."""

    def __init__(self, console, title: str, link, pose_source, refresh_hz: float = 5.0):
        self.console, self.title, self.link, self.pose_source = console, title, link, pose_source
        self.interval = 1.0 / refresh_hz
        self._next = 0.0
        self._err = float("nan")
        self._max_err = 0.0
        self._ticks_at = (time.monotonic(), 0)
        self._rate = float("nan")
        self._live = Live(self._render(None, None), console=console, auto_refresh=False, transient=False)

    def __enter__(self):
        self._live.__enter__()
        return self

    def __exit__(self, *exc):
        self._live.__exit__(*exc)

    def __call__(self, session, out, stats) -> None:
        if out.t_flight is not None and out.pose is not None:
            self._err = float(np.linalg.norm(out.pose.p - out.x_nom[P]))
            self._max_err = max(self._max_err, self._err)
        now = time.monotonic()
        if now < self._next:
            return
        t_prev, n_prev = self._ticks_at
        if now > t_prev:
            self._rate = (stats.ticks - n_prev) / (now - t_prev)
        self._ticks_at = (now, stats.ticks)
        self._next = now + self.interval
        self._live.update(self._render(session, out), refresh=True)

    def _render(self, session, out):
        table = Table(title=self.title, show_header=False, expand=False)
        table.add_column(style="bold")
        table.add_column()
        if session is None:
            table.add_row("phase", "connecting")
            return table
        t = f"{out.t_flight:7.2f} s / {session.horizon:.2f} s" if out.t_flight is not None else "-"
        table.add_row("phase", session.phase.value)
        table.add_row("time", t)
        table.add_row("position error", f"{100 * self._err:6.1f} cm (max {100 * self._max_err:.1f} cm)")
        table.add_row("loop rate", f"{self._rate:6.1f} Hz (target {session.config.rate_hz or 0:.0f} Hz)")
        sat = session.shaper.counts
        table.add_row("saturated", f"{sat.any} of {sat.setpoints} setpoints")
        ls = self.link.stats_dict()
        table.add_row("link", f"sent {ls['sent']}  received {ls['received']}  bad {ls['bad']}")
        ps = self.pose_source.stats
        age = f"{1e3 * (time.monotonic() - session.pose.t):.0f} ms" if session.pose is not None else "-"
        table.add_row("pose", f"{self.pose_source.name}: {ps.received} ok, {ps.dropped_total} dropped, age {age}")
        return table


class PhasePrinter:
    """Without a dashboard: one line per phase change."""

    def __init__(self, console):
        self.console = console
        self._phase = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        pass

    def __call__(self, session, out, stats) -> None:
        if session.phase is not self._phase:
            self._phase = session.phase
            t = f" at t = {out.t_flight:.2f} s" if out.t_flight is not None else ""
            self.console.print(f"fly: {session.phase.value}{t}")
