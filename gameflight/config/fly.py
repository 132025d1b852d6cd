"""Typed configuration of the ``fly:`` section of a mission.

Every field has a default, so a mission without a ``fly:`` section flies with
these values; command-line options of ``gameflight fly`` override a few of
them (``--rate``, ``--hold-s``, ``--heartbeat-timeout``, ``--pose``, ``--land``).
Times are in seconds, rates in Hz.
"""

from __future__ import annotations

from typing import Literal, Optional

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class VelocityFilter(_Strict):
    """Savitzky-Golay velocity estimate from recent poses (used when a pose carries no velocity)."""

    window: int = Field(9, ge=3, le=101)  #: number of recent poses in the fit
    polyorder: int = Field(2, ge=1, le=5)  #: degree of the local polynomial

    @model_validator(mode="after")
    def _order_below_window(self):
        if self.polyorder >= self.window:
            raise ValueError(f"polyorder ({self.polyorder}) must be below window ({self.window})")
        return self


class FlyConfig(_Strict):
    """How ``gameflight fly`` flies the schedule on a real autopilot."""

    #: control loop rate (Hz): one SET_ATTITUDE_TARGET per period, monotonic deadlines; default: the mission's rate_hz
    rate_hz: Optional[float] = Field(None, ge=2.0, le=1000.0)
    #: ``clock``: compute at each deadline with the newest pose; ``pose``: at each deadline wait
    #: (up to one period) for a fresh pose and compute the moment it arrives (lowest latency)
    trigger: Literal["clock", "pose"] = "clock"
    #: a pose older than this ends tracking and commands hold (s)
    pose_timeout_s: float = Field(0.1, gt=0.0, le=5.0)
    #: waiting for the autopilot's first heartbeat longer than this is a LinkError (s)
    connect_timeout_s: float = Field(10.0, gt=0.0, le=300.0)
    #: no heartbeat from the autopilot for this long during the flight ends it (s)
    heartbeat_timeout_s: float = Field(3.0, gt=0.0, le=30.0)
    #: a vehicle farther than this from its reference ends tracking and commands hold (m); armed only once the
    #: error has been below it, so the initial convergence (2.5 m for the paper's Viviani start) cannot trip it;
    #: null: off (docs/safety.md)
    max_position_error_m: Optional[float] = Field(1.5, gt=0.0, le=100.0)
    #: a pose is refused ("position jump") when it lies farther from the last accepted one than
    #: this speed times the time between them, plus ``pose_jump_slack_m`` (m/s; udp and mavlink sources)
    pose_max_speed_m_s: float = Field(20.0, gt=0.0, le=1000.0)
    pose_jump_slack_m: float = Field(0.5, ge=0.0, le=100.0)
    #: a pose is refused ("clock jump") when its sender's clock ran ahead of ours by more than this since
    #: the last accepted one (s): one packet stamped in the future would otherwise make every later one "out of order"
    pose_max_clock_lead_s: float = Field(0.5, gt=0.0, le=60.0)
    #: setpoints streamed before the mode switch (PX4 wants >= 2 Hz proof of life first) (s)
    prestream_s: float = Field(1.0, ge=0.3, le=10.0)
    #: how long to wait for a COMMAND_ACK before retrying, and how many tries (s, count)
    ack_timeout_s: float = Field(0.5, gt=0.0, le=10.0)
    command_retries: int = Field(3, ge=1, le=10)
    #: after the schedule ends, keep commanding its final nominal point this long, then hand over (s)
    hold_s: float = Field(2.0, ge=0.0, le=600.0)
    #: what the autopilot is told at the end of a flight: AUTO.LOITER (Hold) or AUTO.LAND
    end_action: Literal["hold", "land"] = "hold"
    #: rate asked (SET_MESSAGE_INTERVAL) for LOCAL_POSITION_NED, ATTITUDE_QUATERNION and ODOMETRY (Hz)
    telemetry_rate_hz: float = Field(200.0, gt=0.0, le=1000.0)
    #: which MAVLink message(s) give the pose when ``pose: mavlink``
    mavlink_pose: Literal["local_position", "odometry"] = "local_position"
    #: Linux SCHED_FIFO priority of the flying process during the loop (1..99; 0: normal scheduling).
    #: Needs CAP_SYS_NICE (root); refused silently otherwise (the summary says which was used)
    realtime_priority: int = Field(0, ge=0, le=99)
    #: busy-wait this long before each deadline instead of sleeping (s): trades CPU for less wake-up jitter
    spin_s: float = Field(0.0, ge=0.0, le=0.002)
    #: with ``trigger: clock``: compute each setpoint this long before its deadline and send it on the
    #: deadline (s), so the compute time's jitter stays off the wire; the pose used is that much older
    send_lead_s: float = Field(0.0, ge=0.0, le=0.002)
    #: pose source: ``mavlink``, ``udp://HOST:PORT``, ``mocap:TYPE://HOST`` (docs/pose-feed.md)
    pose: str = "mavlink"
    #: rigid body name for a mocap source (default: the only body, or the first one seen)
    rigid_body: str | None = None
    #: world frame of a mocap system: ``enu`` (z up, the usual mocap set-up) or ``ned``
    mocap_frame: Literal["enu", "ned"] = "enu"
    #: forward an external pose (udp or mocap) to the autopilot as ODOMETRY (estimator VISION), Hz (0: off)
    forward_odometry_hz: float = Field(0.0, ge=0.0, le=250.0)
    velocity_filter: VelocityFilter = VelocityFilter()
    @field_validator("pose")
    @classmethod
    def _pose_spec(cls, v: str) -> str:
        from gameflight.pose.sources import parse_pose_spec

        parse_pose_spec(v)  # InputError is a ValueError: pydantic reports it at fly.pose
        return v

    #: our MAVLink identity (an onboard computer of system 255 by default)
    source_system: int = Field(255, ge=1, le=255)
    source_component: int = Field(191, ge=0, le=255)
