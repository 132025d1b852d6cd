"""The ``fly`` session: a pure state machine (:class:`Session`) and the real-time loop that drives a link.

Phases (:class:`Phase`)::

    PRESTREAM -> [ARMING | WAIT_ARMED] -> SWITCHING -> TRACKING -> FINAL_HOLD -> HANDOVER -> DONE
                        any failure after the switch is asked ----------------> HANDOVER (hold)

Everything autopilot-specific (modes, their encoding, the commands that ask
for them, arming) comes from the session's dialect
(:class:`gameflight.link.dialect.AutopilotDialect`, chosen from the heartbeat);
the PX4 names below are what :class:`gameflight.link.px4.Px4Dialect` answers.

- PRESTREAM: stream the *safe setpoint* (hover thrust, zero body rates) for
  ``prestream_s`` and until a pose is there. The autopilot wants a setpoint
  stream (PX4: >= 2 Hz) before it accepts the offboard mode; it ignores the
  rates until it is in it, so this stream only matters in the instant of the switch, where
  hover thrust with zero rates is the least surprising thing to hold (no
  rotation, about the weight) until the first tracking setpoint, one period later.
- ARMING (``--arm``): the dialect's arm request; WAIT_ARMED (without
  ``--arm``): wait ``arm_wait_s`` for someone else to arm.
- SWITCHING: the dialect's request for its offboard mode (PX4:
  MAV_CMD_DO_SET_MODE(CUSTOM_MODE_ENABLED | SAFETY_ARMED, 6, 0)).
  The schedule clock starts at the arrival of its ACCEPTED ACK.
- TRACKING: U = GameController.command(t, p, v, q[, omega]), shaped and checked
  (:class:`~gameflight.flight.failsafe.SetpointShaper`); failsafes checked
  every period (:class:`~gameflight.flight.failsafe.FailsafeMonitor`). The shaper's
  :class:`~gameflight.core.thrust_map.ThrustMap` is fed each fresh pose (the hover-throttle
  estimate, ``fly.hover_estimator``) before the command is shaped, and the throttle sent after;
  an estimate pinned at its band or never valid ends the flight in Hold (``hover estimate``).
  An augmented game (schedule format 2) gets the pose's body rates, its
  integrator is reset at the OFFBOARD ACK and frozen while the shaper clips.
- FINAL_HOLD: past the schedule's horizon, for ``hold_s``, the controller brakes the
  vehicle to rest at the final point and holds it closed loop (the steady-state hover
  game, :mod:`gameflight.core.hold`; the schedule's own gains are zero at t_f because
  P(t_f) = 0). A planned terminal hold is part of the schedule and flown in TRACKING.
- HANDOVER: the dialect's hold mode (PX4: AUTO.LOITER), or its land mode
  (AUTO.LAND) after a completed flight with ``--land``; the stream goes on until it is ACKed.
  A failsafe always asks for Hold. When the autopilot itself left OFFBOARD
  (a pilot took over) nothing is asked: the pilot's choice stands.

:class:`Session` does no I/O: it is fed heartbeats, ACKs and poses with their
arrival times and answers each :meth:`Session.tick` with a setpoint to send
and, at times, a command to send. :func:`run_flight` is the loop around it.
"""

from __future__ import annotations

import gc
import math
import os
import select
import signal
import time
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from gameflight import frames
from gameflight.core.quat import yaw_of
from gameflight.flight.failsafe import EndReason, FailsafeMonitor, NonFiniteCommand, Setpoint, SetpointShaper
from gameflight.flight.watch import stall_late_s
from gameflight.link.dialect import AutopilotDialect, AutopilotMode, CommandResult, CommandSpec, command_result_name
from gameflight.pose.base import Pose

__all__ = [
    "Phase",
    "CommandRequest",
    "TickOutput",
    "Session",
    "FlightResult",
    "run_flight",
    "wait_for_input",
    "LoopStats",
]


class Phase(Enum):
    PRESTREAM = "prestream"
    ARMING = "arming"
    WAIT_ARMED = "wait armed"
    SWITCHING = "switching"
    TRACKING = "tracking"
    FINAL_HOLD = "final hold"
    HANDOVER = "handover"
    DONE = "done"


@dataclass(frozen=True)
class CommandRequest:
    """A COMMAND_LONG the session wants sent (to the autopilot's system and component)."""

    name: str  #: arm, offboard, hold, land
    command: int  #: MAV_CMD
    params: tuple[float, ...]
    attempt: int = 0  #: 0 for the first send (COMMAND_LONG.confirmation)


@dataclass
class TickOutput:
    """What one period produced."""

    setpoint: Setpoint | None  #: to send now (None: nothing, e.g. DONE)
    command: CommandRequest | None = None  #: to send now, if any
    t_flight: float | None = None  #: schedule time (s) when tracking
    x_nom: np.ndarray | None = None  #: X*(t) used, (10,)
    tau: float | None = None  #: command sent, m/s^2 (after clipping)
    omega_flu: np.ndarray | None = None  #: command sent, rad/s FLU (after clipping)
    pose: Pose | None = None  #: pose the command was computed from


@dataclass
class _Pending:
    request: CommandRequest
    sent_at: float


class Session:
    """The flight's state machine (see the module docstring). No I/O, no clock of its own.

    Parameters
    ----------
    controller : object with ``command(t, p, v, q) -> Command`` (paper frames)
    horizon : float
        Last time of the schedule (s).
    shaper : SetpointShaper
    monitor : FailsafeMonitor
    config : gameflight.config.fly.FlyConfig
    arm : bool
        Arm the vehicle (``--arm``); otherwise wait for it to be armed.
    land : bool
        End a completed flight in the dialect's land mode instead of its hold mode.
    now : float
        Monotonic time (s) the session starts (PRESTREAM begins).
    dialect : AutopilotDialect
        The autopilot's modes and commands (:func:`gameflight.link.dialects.dialect_for`).
    arm_wait_s : float
        How long to wait for someone else to arm without ``--arm``.
    """

    def __init__(
        self,
        controller,
        horizon: float,
        shaper: SetpointShaper,
        monitor: FailsafeMonitor,
        config,
        *,
        arm: bool,
        land: bool,
        now: float,
        dialect: AutopilotDialect,
        arm_wait_s: float = 30.0,
    ):
        self.controller, self.horizon = controller, float(horizon)
        self.dialect = dialect
        self.shaper, self.monitor, self.config = shaper, monitor, config
        self.arm, self.land, self.arm_wait_s = bool(arm), bool(land), float(arm_wait_s)
        self.phase = Phase.PRESTREAM
        self.phase_since = now
        self.t0: float | None = None  #: monotonic time of the OFFBOARD ACK (schedule time 0)
        self.reason: EndReason | None = None
        self.detail = ""
        self.handover_mode: str | None = (
            None  #: name of the mode asked at the end (PX4: AUTO.LOITER / AUTO.LAND) or None
        )
        self.handover_acked: bool | None = None
        self.armed = False
        self.offboard: bool | None = None
        self.last_heartbeat_t: float | None = None
        self.last_mode_t: float | None = None  #: arrival of the newest heartbeat (mode known since)
        self.pose: Pose | None = None
        self.stop_signal: str | None = None
        self._pending: _Pending | None = None
        self._last_setpoint: Setpoint = shaper.hover()
        self.converged = False  #: the position error has been below max_position_error_m (the distance limit is armed)

    # ------------------------------------------------------------------ events
    def on_heartbeat(self, now: float, base_mode: int, custom_mode: int) -> None:
        self.last_heartbeat_t = now
        self.last_mode_t = now
        self.armed = self.dialect.is_armed(base_mode)
        self.offboard = self.dialect.in_offboard(custom_mode)

    def on_pose(self, pose: Pose) -> None:
        self.pose = pose

    def on_ack(self, now: float, command: int, result: int) -> None:
        pend = self._pending
        if pend is None or pend.request.command != command:
            return
        name = pend.request.name
        if result == CommandResult.IN_PROGRESS:
            return
        self._pending = None
        ok = result == CommandResult.ACCEPTED
        if name == "arm":
            if ok:
                self.armed = True
                self._enter(Phase.SWITCHING, now)
            else:
                self._end(now, EndReason.ARM_REFUSED, f"arm: {command_result_name(result)}", ask_hold=False)
        elif name == "offboard":
            if ok:
                self.t0 = now
                if hasattr(self.controller, "reset"):
                    self.controller.reset()  # schedule time 0: the integrator starts from zero
                self.offboard = True
                self.last_mode_t = None  # the next heartbeat must confirm OFFBOARD; older ones do not count
                self._enter(Phase.TRACKING, now)
            elif (
                result == CommandResult.TEMPORARILY_REJECTED and pend.request.attempt + 1 < self.config.command_retries
            ):
                self._pending = _Pending(pend.request, now - self.config.ack_timeout_s)  # retry at once, counted
            else:
                self._end(
                    now,
                    EndReason.OFFBOARD_REFUSED,
                    f"{self._offboard_spec().label}: {command_result_name(result)}",
                    ask_hold=True,
                )
        elif name in ("hold", "land"):
            self.handover_acked = ok
            if not ok:
                self.detail += f"; {name} answered {command_result_name(result)}"
                self._handover_failed()
            self._enter(Phase.DONE, now)

    def on_intruder(self, now: float, detail: str) -> None:
        """Evidence of another controller (a COMMAND_ACK addressed to fly for a command it never sent): stop,
        in Hold once offboard was asked (docs/safety.md)."""
        ask = self.phase in (Phase.SWITCHING, Phase.TRACKING, Phase.FINAL_HOLD)
        self._end(now, EndReason.ANOTHER_CONTROLLER, detail, ask_hold=ask)

    def on_stall(self, now: float, late_s: float) -> None:
        """The loop woke up ``late_s`` after its deadline (more than ``fly.max_stall_s``): once offboard was asked,
        end in Hold instead of steering from stale data (before that nothing is commanded: no harm)."""
        if self.phase in (Phase.SWITCHING, Phase.TRACKING, Phase.FINAL_HOLD):
            limit = self.config.max_stall_s
            self._end(
                now, EndReason.STALLED, f"the loop woke up {1e3 * late_s:.0f} ms late (fly.max_stall_s = {limit:g} s)"
            )

    def pose_failed(self, now: float, detail: str) -> None:
        """The pose source raised: end (in hold once offboard was asked)."""
        ask = self.phase in (Phase.SWITCHING, Phase.TRACKING, Phase.FINAL_HOLD)
        self._end(now, EndReason.POSE_SOURCE_FAILED, detail, ask_hold=ask)

    def request_stop(self, signame: str) -> None:
        """A signal arrived: end with hold at the next tick."""
        self.stop_signal = signame

    # ------------------------------------------------------------------ helpers
    def _enter(self, phase: Phase, now: float) -> None:
        self.phase, self.phase_since = phase, now

    def _end(self, now: float, reason: EndReason, detail: str = "", ask_hold: bool = True) -> None:
        if self.phase in (Phase.HANDOVER, Phase.DONE):
            return
        self.reason = reason
        self.detail = detail or reason.message
        self._pending = None
        if not ask_hold:
            self._enter(Phase.DONE, now)
            return
        use_land = self.land and reason is EndReason.COMPLETED
        self.handover_mode = (self.dialect.land_mode if use_land else self.dialect.hold_mode).name
        self._enter(Phase.HANDOVER, now)

    def _offboard_spec(self) -> CommandSpec:
        return self.dialect.mode_request(self.dialect.offboard_mode, self.armed)

    def _mode_request(self, name: str, mode: AutopilotMode) -> CommandRequest:
        spec = self.dialect.mode_request(mode, self.armed)
        return CommandRequest(name, spec.command, spec.params)

    def _want(self, now: float, request: CommandRequest) -> CommandRequest | None:
        """Send ``request`` now if nothing is pending; re-send after the ACK timeout; give up after the retries."""
        pend = self._pending
        if pend is None or pend.request.name != request.name:
            self._pending = _Pending(request, now)
            return request
        if now - pend.sent_at < self.config.ack_timeout_s:
            return None
        attempt = pend.request.attempt + 1
        if attempt >= self.config.command_retries:
            self._pending = None
            self._give_up(now, request.name)
            return None
        retry = CommandRequest(request.name, request.command, request.params, attempt)
        self._pending = _Pending(retry, now)
        return retry

    def _give_up(self, now: float, name: str) -> None:
        tries = self.config.command_retries
        if name == "arm":
            self._end(now, EndReason.ARM_REFUSED, f"no ACK to the arm command after {tries} tries", ask_hold=False)
        elif name == "offboard":
            self._end(now, EndReason.OFFBOARD_REFUSED, f"no ACK to {self._offboard_spec().label} after {tries} tries")
        else:
            self.handover_acked = False
            self.detail += f"; no ACK to {name} after {tries} tries (the autopilot's offboard-loss failsafe takes over)"
            self._handover_failed()
            self._enter(Phase.DONE, now)

    def _handover_failed(self) -> None:
        """A completed flight whose Hold (Land) was refused or never acknowledged is not exit 0 (docs/flying.md)."""
        if self.reason is EndReason.COMPLETED:
            self.reason = EndReason.HANDOVER_UNACKED
            self.detail = EndReason.HANDOVER_UNACKED.message + self.detail.removeprefix(EndReason.COMPLETED.message)

    def _pose_fresh(self, now: float) -> bool:
        return self.pose is not None and now - self.pose.t <= self.monitor.pose_timeout_s

    def _track(self, now: float, t: float, estimate: bool = False) -> TickOutput:
        pose = self.pose
        tmap = self.shaper.thrust_map
        if estimate:  # tracking: the pose (if new) is a measurement of the throttle sent before it
            tmap.measure(pose.t, pose.p, pose.v)
        if getattr(self.controller, "needs_body_rates", False):
            if pose.omega_flu is None:
                raise NonFiniteCommand("the schedule models the rate-loop lag but the pose carries no body rates")
            cmd = self.controller.command(t, pose.p, pose.v, pose.q, omega=pose.omega_flu)
        else:
            cmd = self.controller.command(t, pose.p, pose.v, pose.q)
        sp = self.shaper.shape(cmd)  # NonFiniteCommand propagates to the caller
        if hasattr(self.controller, "note_clipped"):
            self.controller.note_clipped(self.shaper.last_saturated)  # anti-windup: xi frozen while clipped
        if estimate:
            tmap.sent(now, sp.thrust_norm, pose.q)
        self._last_setpoint = sp
        return TickOutput(sp, None, t, pose=pose)

    def _hover_failed(self, now: float) -> bool:
        """The hover-estimate failsafe: True (and the flight ended in Hold) when the estimate is pinned at its
        band or never converged (:meth:`~gameflight.core.thrust_map.ThrustMap.failsafe`; docs/safety.md)."""
        tmap = self.shaper.thrust_map
        status = tmap.failsafe(now)
        if status is None:
            return False
        est = tmap.estimator
        self._end(
            now,
            EndReason.HOVER_ESTIMATE,
            f"hover throttle estimate {est.hover_thrust:.3f} is {status.value.replace('_', ' ')} "
            f"(band [{est.th_min:.3f}, {est.th_max:.3f}] about the seed {tmap.seed:.3f})",
        )
        return True

    def _too_far(self, now: float) -> bool:
        """The distance limit: True (and the flight ended) when the position error exceeds
        ``max_position_error_m`` after it has once been below it (docs/safety.md)."""
        limit = self.config.max_position_error_m
        e = getattr(self.controller, "last_error", None)
        if limit is None or e is None:
            return False
        err = float(np.linalg.norm(e[0:3]))
        if err <= limit:
            self.converged = True
            return False
        if not self.converged:
            return False  # still converging from the start: not armed yet
        self._end(now, EndReason.TOO_FAR, f"position error {err:.2f} m exceeds fly.max_position_error_m = {limit:g} m")
        return True

    def describe(self, out: TickOutput) -> TickOutput:
        """Fill in the logging fields of a tracking output (X*, tau and omega FLU as sent); done after the send."""
        if out.t_flight is not None and out.x_nom is None:
            nominal = getattr(self.controller, "nominal", self.controller.schedule.at)
            out.x_nom = nominal(out.t_flight)[1]
            sp = out.setpoint
            out.tau = float(self.shaper.thrust_map.tau_for(sp.thrust_norm))
            out.omega_flu = frames.frd_to_flu(sp.omega_frd)
        return out

    # ------------------------------------------------------------------ the period
    def tick(self, now: float) -> TickOutput:
        """One loop period at monotonic time ``now``: the setpoint (and maybe a command) to send."""
        if self.stop_signal is not None and self.phase not in (Phase.HANDOVER, Phase.DONE):
            ask = self.phase in (Phase.SWITCHING, Phase.TRACKING, Phase.FINAL_HOLD)
            self._end(now, EndReason.INTERRUPTED, f"stopped by {self.stop_signal}", ask_hold=ask)
        ph = self.phase
        cfg = self.config
        if ph in (Phase.PRESTREAM, Phase.ARMING, Phase.WAIT_ARMED, Phase.SWITCHING):
            if self.last_heartbeat_t is None or now - self.last_heartbeat_t > self.monitor.heartbeat_timeout_s:
                self._end(now, EndReason.HEARTBEAT_LOST, ask_hold=ph is Phase.SWITCHING)
                return self.tick(now) if self.phase is Phase.HANDOVER else TickOutput(None)
        if ph is Phase.PRESTREAM:
            if now - self.phase_since >= cfg.prestream_s and self._pose_fresh(now):
                if self.armed:
                    self._enter(Phase.SWITCHING, now)
                elif self.arm:
                    self._enter(Phase.ARMING, now)
                else:
                    self._enter(Phase.WAIT_ARMED, now)
                return self.tick(now)
            if now - self.phase_since > cfg.prestream_s + cfg.connect_timeout_s:
                self._end(
                    now,
                    EndReason.NO_POSE,
                    f"no pose from the pose source within {cfg.connect_timeout_s:g} s",
                    ask_hold=False,
                )
                return TickOutput(None)
            return TickOutput(self.shaper.hover())
        if ph is Phase.ARMING:
            arm = self.dialect.arm_request()
            req = self._want(now, CommandRequest("arm", arm.command, arm.params))
            if self.phase is Phase.DONE:
                return TickOutput(None)
            return TickOutput(self.shaper.hover(), req)
        if ph is Phase.WAIT_ARMED:
            if self.armed:
                self._enter(Phase.SWITCHING, now)
                return self.tick(now)
            if now - self.phase_since > self.arm_wait_s:
                self._end(now, EndReason.NOT_ARMED, ask_hold=False)
                return TickOutput(None)
            return TickOutput(self.shaper.hover())
        if ph is Phase.SWITCHING:
            req = self._want(now, self._mode_request("offboard", self.dialect.offboard_mode))
            if self.phase is Phase.HANDOVER:
                return self.tick(now)
            return TickOutput(self.shaper.hover(), req)
        if ph in (Phase.TRACKING, Phase.FINAL_HOLD):
            if self.last_mode_t is not None and not self.armed:  # a heartbeat since the switch says disarmed
                self._end(now, EndReason.DISARMED, ask_hold=False)  # no more setpoints: a re-arm must not fly them
                return TickOutput(None)
            offboard = self.offboard if self.last_mode_t is not None else None
            reason = self.monitor.check(now, self.pose.t if self.pose else None, self.last_heartbeat_t, offboard)
            if reason is not None:
                detail = reason.message
                if reason is EndReason.POSE_TIMEOUT and self.pose is not None:
                    detail = (
                        f"newest pose is {1e3 * (now - self.pose.t):.0f} ms old "
                        f"(timeout {1e3 * self.monitor.pose_timeout_s:.0f} ms)"
                    )
                self._end(now, reason, detail, ask_hold=reason is not EndReason.LEFT_OFFBOARD)
                return self.tick(now) if self.phase is Phase.HANDOVER else TickOutput(None)
            t = now - self.t0
            if ph is Phase.TRACKING and t >= self.horizon:
                self._enter(Phase.FINAL_HOLD, now)
            if self.phase is Phase.FINAL_HOLD and now - self.phase_since >= cfg.hold_s:
                self._end(now, EndReason.COMPLETED)
                return self.tick(now)
            try:
                out = self._track(now, t, estimate=True)  # past the horizon: the controller's hold
            except NonFiniteCommand as exc:
                self._end(now, EndReason.NON_FINITE, str(exc))
                return self.tick(now)
            if self._too_far(now) or self._hover_failed(now):  # this setpoint is not sent: Hold instead
                return self.tick(now)
            return out
        if ph is Phase.HANDOVER:
            land = self.handover_mode == self.dialect.land_mode.name
            mode = self.dialect.land_mode if land else self.dialect.hold_mode
            req = self._want(now, self._mode_request("land" if land else "hold", mode))
            sp = self.shaper.hover()
            if self.reason is EndReason.COMPLETED and self._pose_fresh(now) and self.t0 is not None:
                try:  # keep the final point under control until the autopilot takes over
                    sp = self._track(now, max(now - self.t0, self.horizon)).setpoint
                except NonFiniteCommand:
                    sp = self.shaper.hover()
            if self.phase is Phase.DONE:
                return TickOutput(None, req)
            return TickOutput(sp, req)
        return TickOutput(None)

    @property
    def done(self) -> bool:
        return self.phase is Phase.DONE


# ============================================================================ the loop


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
                err = float(np.linalg.norm(out.pose.p - out.x_nom[0:3]))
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
    yaw_ref = float(yaw_of(x_nom[6:10]))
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
