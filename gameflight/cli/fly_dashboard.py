"""The live Rich dashboard of ``gameflight fly`` (a renderer of the command line): the vehicle's mode and
armed state, the phase (with a countdown while waiting to be armed), time, position error, altitude,
thrust, loop rate (and, while the loop runs below it, how long and how slow), the scheduling the loop got,
link and pose statistics.

Shown only on a terminal and without ``--no-dashboard``; otherwise the flight
prints one line per phase change. Updates are throttled (5 Hz) so the
real-time loop pays for a table build only every 200 ms.
"""

from __future__ import annotations

import math
import time

import numpy as np
from rich.live import Live
from rich.table import Table

from gameflight.cli.console import styled
from gameflight.core.state import P
from gameflight.flight.session import Phase

__all__ = ["Dashboard", "PhasePrinter", "NONE"]

NONE = "—"  #: what a value not known yet shows (never "nan")


def _cm(x_m: float) -> str:
    return f"{100 * x_m:6.1f} cm" if math.isfinite(x_m) else NONE


class Dashboard:
    """A Rich ``Live`` table fed from the loop's ``on_tick`` callback.

    ``clock`` is the session's clock (``time.monotonic`` in a flight): the countdown while
    waiting to be armed and the pose age are read on it.
    """

    def __init__(self, console, title: str, link, pose_source, refresh_hz: float = 5.0, clock=time.monotonic):
        self.console, self.title, self.link, self.pose_source = console, title, link, pose_source
        self.clock = clock
        self.interval = 1.0 / refresh_hz
        self._next = 0.0
        self._err = float("nan")
        self._max_err = float("nan")
        self._ticks_at = (time.monotonic(), 0)
        self._rate = float("nan")
        self._live = Live(self._render(None, None), console=console, auto_refresh=False, transient=False)

    def __enter__(self):
        self._live.__enter__()
        return self

    def __exit__(self, *exc):
        self._live.__exit__(*exc)

    def __call__(self, session, out, stats) -> None:
        self.observe(out)
        now = time.monotonic()
        if now < self._next:
            return
        t_prev, n_prev = self._ticks_at
        if now > t_prev:
            self._rate = (stats.ticks - n_prev) / (now - t_prev)
        self._ticks_at = (now, stats.ticks)
        self._next = now + self.interval
        self._live.update(self._render(session, out, stats), refresh=True)

    def observe(self, out) -> None:
        """Take the position error of a tracking period (every period: the maximum misses none)."""
        if out is not None and out.t_flight is not None and out.pose is not None and out.x_nom is not None:
            self._err = float(np.linalg.norm(out.pose.p - out.x_nom[P]))
            self._max_err = self._err if not math.isfinite(self._max_err) else max(self._max_err, self._err)

    def _vehicle(self, session) -> str:
        if session.custom_mode is None:
            return f"{NONE} (no heartbeat yet)"
        try:
            mode = session.dialect.decode_mode(session.custom_mode).name
        except (ValueError, KeyError, AttributeError):
            mode = f"custom mode {session.custom_mode}"
        return f"{mode}, {'ARMED' if session.armed else 'disarmed'}"

    def _phase(self, session) -> str:
        text = session.phase.value
        if session.phase is Phase.WAIT_ARMED:
            left = max(0.0, session.arm_wait_s - (self.clock() - session.phase_since))
            text += f": arm the vehicle within {left:.0f} s (then the flight ends, nothing commanded)"
        elif session.phase is Phase.ARMING:
            text += ": arming"
        return text

    def _loop_rate(self, rate: str, session, stats):
        """The measured rate and the target; while the loop runs below its rate, that too (highlighted)."""
        text = f"{rate} (target {session.config.rate_hz or 0:.0f} Hz)"
        watch = stats.rate if stats is not None else None
        if watch is None:
            return text
        if watch.below:
            since = watch.current.start
            return styled(
                text + ", ",
                (
                    f"BELOW RATE: {watch.rate_hz:.0f} Hz over {watch.window_s:g} s for {self.clock() - since:.1f} s "
                    f"({stats.overruns} overruns)",
                    "bold yellow",
                ),
            )
        if watch.below_s > 0:
            text += f", {watch.below_s:.1f} s below rate so far"
        return text

    def _render(self, session, out, stats=None):
        table = Table(title=self.title, show_header=False, expand=False)
        table.add_column(style="bold")
        table.add_column()
        if session is None:
            table.add_row("phase", "connecting")
            return table
        t = f"{out.t_flight:7.2f} s / {session.horizon:.2f} s" if out is not None and out.t_flight is not None else NONE
        table.add_row("vehicle", self._vehicle(session))
        table.add_row("phase", self._phase(session))
        table.add_row("time", t)
        max_txt = _cm(self._max_err).strip()
        err = _cm(self._err)
        table.add_row("position error", err if err == NONE else f"{err} (max {max_txt})")
        pose = session.pose
        if pose is not None and np.isfinite(pose.p[2]):
            ref = ""
            if out is not None and out.x_nom is not None:
                ref = f" (reference {float(out.x_nom[P][2]):.2f} m)"
            table.add_row("altitude", f"{float(pose.p[2]):6.2f} m{ref}")
        else:
            table.add_row("altitude", NONE)
        sp = out.setpoint if out is not None else None
        if sp is not None and math.isfinite(sp.thrust_norm):
            tau = f", tau {out.tau:.2f} m/s^2" if out.tau is not None and math.isfinite(out.tau) else ""
            hover = session.shaper.hover_throttle
            table.add_row("thrust", f"{sp.thrust_norm:.3f} of 1{tau} (hover {hover:.3f})")
        else:
            table.add_row("thrust", NONE)
        rate = f"{self._rate:6.1f} Hz" if math.isfinite(self._rate) else NONE
        table.add_row("loop rate", self._loop_rate(rate, session, stats))
        if stats is not None and stats.scheduling is not None:
            table.add_row("scheduling", stats.scheduling.text())
        sat = session.shaper.counts
        table.add_row("saturated", f"{sat.any} of {sat.setpoints} setpoints")
        ls = self.link.stats_dict()
        table.add_row("link", f"sent {ls['sent']}  received {ls['received']}  bad {ls['bad']}")
        ps = self.pose_source.stats
        age = f"{1e3 * (self.clock() - pose.t):.0f} ms" if pose is not None else NONE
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
            extra = ""
            if session.phase is Phase.WAIT_ARMED:
                extra = f": arm the vehicle within {session.arm_wait_s:.0f} s"
            self.console.print(f"fly: {session.phase.value}{t}{extra}")
