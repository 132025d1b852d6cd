"""The real-time loop of ``fly``: :func:`run_flight` drives a :class:`~gameflight.flight.session.Session` over a link.

Deadlines on a monotonic clock (injectable with ``clock`` and ``wait``, so the lockstep tests run it on a
simulated one), reading link and pose as they arrive, the setpoint sent each period, heartbeats, the CSV
row of each tracking period (:data:`FLY_EXTRA_COLUMNS`), and the guards around it: real-time priority
(:class:`_Realtime`), Hold on an exception (:class:`_HoldOnError`), SIGINT/SIGTERM as a stop request
(:class:`_Signals`). The result is a :class:`FlightResult` with the loop's timing (:class:`LoopStats`).
"""

from __future__ import annotations

import gc
import math
import os
import select
import signal
import threading
import time
from concurrent.futures import Future
from dataclasses import dataclass, field

import numpy as np

from gameflight.core.quat import yaw_of
from gameflight.core.state import P, Q
from gameflight.flight.failsafe import EndReason
from gameflight.flight.session import CommandRequest, Phase, Session, TickOutput
from gameflight.flight.watch import stall_late_s
from gameflight.pose.base import Pose

__all__ = ["FlightResult", "LoopStats", "run_flight", "run_in_thread", "wait_for_input", "FLY_EXTRA_COLUMNS"]


@dataclass
class LoopStats:
    """Timing of the real-time loop (monotonic clock)."""

    ticks: int = 0
    overruns: int = 0  #: deadlines missed by more than a period (skipped, not bursted)
    period_errors: list[float] = field(default_factory=list)  #: actual minus nominal period between sends (s)
    latencies: list[float] = field(default_factory=list)  #: setpoint send time minus pose arrival (s), fresh poses only
    compute: list[float] = field(default_factory=list)  #: time spent in Session.tick per period (s)
    realtime: bool = False  #: SCHED_FIFO was in force

    def summary(self) -> dict:
        out = {"ticks": self.ticks, "overruns": self.overruns, "realtime": self.realtime}
        if self.compute:
            c = np.asarray(self.compute)
            out.update(
                compute_p50_ms=1e3 * float(np.percentile(c, 50)), compute_p99_ms=1e3 * float(np.percentile(c, 99))
            )
        if self.period_errors:
            e = np.abs(np.asarray(self.period_errors))
            out.update(
                period_err_p50_ms=1e3 * float(np.percentile(e, 50)), period_err_p99_ms=1e3 * float(np.percentile(e, 99))
            )
        if self.latencies:
            lat = np.asarray(self.latencies)
            out.update(
                latency_p50_ms=1e3 * float(np.percentile(lat, 50)), latency_p99_ms=1e3 * float(np.percentile(lat, 99))
            )
        return out


@dataclass
class FlightResult:
    """How a flight went."""

    reason: EndReason
    detail: str
    handover_mode: str | None
    handover_acked: bool | None
    duration_s: float  #: schedule time flown (s)
    max_error_m: float  #: max position error over the tracking phase (m)
    final_error_m: float  #: position error at the last tracking period (m)
    loop: LoopStats
    saturation: dict
    pose_stats: dict
    link_stats: dict
    hover_throttle: float  #: the hover throttle in use at the end (the estimate, when one ran)
    log_paths: dict = field(default_factory=dict)
    #: :meth:`~gameflight.core.thrust_map.HoverEstimateSummary.as_dict`: seed, final, status, time to valid
    hover_estimate: dict = field(default_factory=dict)
    #: the planned entry (:attr:`~gameflight.flight.session.Session.entry_info`), None without one
    entry: dict | None = None
    horizon_s: float | None = None  #: the horizon of the schedule flown (entry + mission with an entry), s


class _Realtime:
    """During the loop: the garbage collector off (no pauses; the loop makes no reference cycles) and,
    if asked and allowed, SCHED_FIFO scheduling. Both restored on exit."""

    def __init__(self, priority: int):
        self.priority = int(priority)
        self.applied = False
        self._old = None

    def __enter__(self):
        self._gc = gc.isenabled()
        gc.collect()
        gc.freeze()
        gc.disable()
        if self.priority > 0 and hasattr(os, "sched_setscheduler"):
            try:
                self._old = (os.sched_getscheduler(0), os.sched_getparam(0))
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
                self.applied = True
            except (OSError, PermissionError):
                self._old = None
        return self

    def __exit__(self, *exc):
        if self.applied and self._old is not None:
            try:
                os.sched_setscheduler(0, self._old[0], self._old[1])
            except OSError:
                pass
        gc.unfreeze()
        if self._gc:
            gc.enable()


class _HoldOnError:
    """An unexpected exception in the loop (a socket error, a bug): ask for Hold before it propagates."""

    def __init__(self, link, session: Session, target):
        self.link, self.session, self.target = link, session, target

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None or self.session.phase not in (
            Phase.SWITCHING,
            Phase.TRACKING,
            Phase.FINAL_HOLD,
            Phase.HANDOVER,
        ):
            return False
        dialect = self.session.dialect
        spec = dialect.mode_request(dialect.hold_mode, self.session.armed)
        hold = CommandRequest("hold", spec.command, spec.params)
        for attempt in range(3):
            try:
                self.link.send_command(CommandRequest(hold.name, hold.command, hold.params, attempt), self.target)
            except Exception:
                break
        return False


class _Signals:
    """SIGINT/SIGTERM handlers that tell the session to stop (restored on exit)."""

    def __init__(self, session: Session):
        self.session = session
        self._old = {}

    def __enter__(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread
                pass
        return self

    def _handle(self, signum, _frame):
        self.session.request_stop(signal.Signals(signum).name)

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)


def run_in_thread(fn) -> Future:
    """Run ``fn()`` on a daemon thread at normal scheduling priority; its :class:`Future` at once.

    The session's entry runner in ``fly`` (:class:`~gameflight.flight.session.Session`, ``entry_runner``):
    the entry is planned beside the loop, which goes on reading the link and streaming the prestream. The
    thread leaves SCHED_FIFO (inherited from a real-time loop) for SCHED_OTHER where it can, so the plan never
    competes with the loop; the compiled Riccati steps release the interpreter lock.
    """
    future: Future = Future()

    def work() -> None:
        if hasattr(os, "sched_setscheduler"):
            try:
                if os.sched_getscheduler(0) != os.SCHED_OTHER:
                    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))  # this thread only (Linux)
            except OSError:
                pass
        if not future.set_running_or_notify_cancel():
            return
        try:
            future.set_result(fn())
        except BaseException as exc:  # handed to whoever reads the result
            future.set_exception(exc)

    threading.Thread(target=work, name="gameflight-entry-plan", daemon=True).start()
    return future


def wait_for_input(fds: list[int], timeout_s: float) -> None:
    """Wait in real time until one of ``fds`` is readable or ``timeout_s`` passed (no fds: sleep at most 1 ms)."""
    if fds:
        select.select(fds, [], [], timeout_s)
    else:
        time.sleep(min(timeout_s, 0.001))


def run_flight(
    link,
    pose_source,
    session: Session,
    *,
    target: tuple[int, int],
    csv_log=None,
    on_tick=None,
    clock=time.monotonic,
    wait=wait_for_input,
) -> FlightResult:
    """Drive ``session`` at the configured rate over ``link`` until it is done.

    Parameters
    ----------
    link : gameflight.flight.autopilot.AutopilotLink (or gameflight.flight.mavsdk_backend.MavsdkLink)
        ``poll()`` reads what is pending and hands it to the session,
        ``fileno()``, ``send_setpoint(Setpoint, target)``,
        ``send_command(CommandRequest, target)``, ``send_heartbeat()``,
        ``forward_pose(Pose, rate_hz)``, ``stats_dict()``.
    pose_source : a :class:`gameflight.pose.base.PoseSource`
    session : Session
    target : (system, component) of the autopilot
    csv_log : a CsvLogWriter (sim/log.py) or None; one row per tracking period
    on_tick : callable(session, TickOutput, LoopStats) for the dashboard, or None
    clock : callable () -> float, the monotonic clock (s)
    wait : callable (fds, timeout_s) -> None
        How the loop waits between deadlines for input on ``fds`` (at most
        ``timeout_s``): :func:`wait_for_input` (``select``, real time) by default.
        A simulated clock passes its own, which advances the clock instead of sleeping
        (tests/support/lockstep.py); it must then have ``spin_s = send_lead_s = 0``.

    Deadlines are ``t_start + k / rate_hz`` on the monotonic clock (no drift);
    between deadlines the loop sleeps in ``select`` on the link's and the pose
    source's descriptors, so messages are read (and stamped) as they arrive.
    With ``trigger: pose`` each period waits, after its deadline, up to one
    period for a fresh pose and computes the moment it arrives. With
    ``send_lead_s`` (clock trigger) the setpoint is computed that long before
    its deadline and released on it. ``spin_s`` busy-waits the last stretch.
    """
    cfg = session.config
    period = 1.0 / cfg.rate_hz
    stats = LoopStats()
    fds = [fd for fd in (link.fileno(), pose_source.fileno()) if fd is not None]
    max_err = 0.0
    last_err = math.nan
    last_hb_sent = -math.inf
    last_send: float | None = None
    last_pose_used: Pose | None = None
    lead = cfg.send_lead_s if cfg.trigger == "clock" else 0.0
    feeds_on_link = pose_source.feeds_on_link
    forward_hz = cfg.forward_odometry_hz if not feeds_on_link else 0.0

    def pump(deadline: float, pose_after: float | None = None) -> None:
        """Read everything until ``deadline``; with ``pose_after``, return early on a pose that arrived after it."""
        spin = cfg.spin_s
        while True:
            link.poll()
            try:
                got = pose_source.poll()
            except Exception as exc:  # a mocap SDK that died: end in hold like any other failure
                session.pose_failed(clock(), str(exc))
                return
            if got is not None:
                session.on_pose(got)
                if forward_hz > 0:
                    link.forward_pose(got, forward_hz)
                if pose_after is not None and got.t >= pose_after:
                    return
            remaining = deadline - clock()
            if remaining <= 0:
                return
            if remaining <= spin:
                continue  # busy-wait the last stretch
            wait(fds, remaining - spin)

    rt = _Realtime(cfg.realtime_priority)
    with _Signals(session), rt, _HoldOnError(link, session, target):
        t_start = clock()
        k = 0
        while not session.done:
            deadline = t_start + k * period
            pump(deadline - lead)
            now = clock()
            late = stall_late_s(now, deadline, cfg.max_stall_s)
            if late is not None:  # stopped or starved: the poses and the autopilot's state aged meanwhile
                session.on_stall(now, late)
            if now - deadline > period:  # late by more than a period: skip the missed deadlines
                skipped = int((now - deadline) / period)
                stats.overruns += skipped
                k += skipped
            if cfg.trigger == "pose" and session.phase in (Phase.TRACKING, Phase.FINAL_HOLD):
                pump(deadline + period, pose_after=deadline)  # compute on the first pose after the deadline
            k += 1
            now = clock()
            # with a lead, the setpoint is computed for its deadline and released on it
            out = session.tick(max(now, deadline) if lead > 0 else now)
            t_computed = clock()
            while lead > 0 and clock() < deadline:
                pass  # at most `lead` seconds
            if out.command is not None:
                link.send_command(out.command, target)
            if out.setpoint is not None:
                link.send_setpoint(out.setpoint, target)
                t_sent = clock()
                stats.ticks += 1
                stats.compute.append(t_computed - now)
                if last_send is not None:
                    stats.period_errors.append((t_sent - last_send) - period)
                last_send = t_sent
                if out.pose is not None and out.pose is not last_pose_used:
                    stats.latencies.append(t_sent - out.pose.t)
                    last_pose_used = out.pose
            if now - last_hb_sent >= 1.0:
                link.send_heartbeat()
                last_hb_sent = now
                if csv_log is not None:
                    csv_log.flush()  # at least once a second, rows or not
            if out.t_flight is not None and out.pose is not None:
                session.describe(out)
                err = float(np.linalg.norm(out.pose.p - out.x_nom[P]))
                max_err = max(max_err, err)
                last_err = err
                if csv_log is not None:
                    _write_row(csv_log, out, now, session)
            if on_tick is not None:
                on_tick(session, out, stats)
    stats.realtime = rt.applied
    t_flown = (session.phase_since - session.t0) if session.t0 is not None else 0.0
    return FlightResult(
        reason=session.reason or EndReason.COMPLETED,
        detail=session.detail,
        handover_mode=session.handover_mode,
        handover_acked=session.handover_acked,
        duration_s=float(t_flown),
        max_error_m=max_err,
        final_error_m=last_err,
        loop=stats,
        saturation=session.shaper.counts.as_dict(),
        pose_stats={"received": pose_source.stats.received, "dropped": dict(pose_source.stats.dropped)},
        link_stats=link.stats_dict(),
        hover_throttle=session.shaper.hover_throttle,
        hover_estimate=session.shaper.thrust_map.summary().as_dict(),
        entry=session.entry_info,
        horizon_s=session.horizon,
    )


#: extra CSV columns of a fly log beyond the sitl ones (docs/flying.md)
FLY_EXTRA_COLUMNS = (
    "thrust_norm",
    "vx",
    "vy",
    "vz",
    "pose_age_s",
    "t_mono",
    "saturated",
    "phase",
    "hover_throttle_est",
    "hover_status",
)


def _write_row(csv_log, out: TickOutput, now: float, session: Session) -> None:
    pose, x_nom = out.pose, out.x_nom
    yaw_ref = float(yaw_of(x_nom[Q]))
    csv_log.write_row(
        {
            "t": out.t_flight,
            "x": pose.p[0],
            "y": pose.p[1],
            "z": pose.p[2],
            "yaw": float(yaw_of(pose.q)),
            "x_ref": x_nom[0],
            "y_ref": x_nom[1],
            "z_ref": x_nom[2],
            "yaw_ref": yaw_ref,
            "tau": out.tau,
            "wx": out.omega_flu[0],
            "wy": out.omega_flu[1],
            "wz": out.omega_flu[2],
            "thrust_norm": out.setpoint.thrust_norm,
            "vx": pose.v[0],
            "vy": pose.v[1],
            "vz": pose.v[2],
            "pose_age_s": now - pose.t,
            "t_mono": now,
            "saturated": int(session.shaper.last_saturated),
            "phase": 1 if session.phase is Phase.TRACKING else 2,
            "hover_throttle_est": session.shaper.thrust_map.hover_throttle,
            "hover_status": session.shaper.thrust_map.status_code,
        }
    )
