"""The simulated vehicle: protocol, onboard control, physics and telemetry put together on one clock.

:class:`SimulatedVehicle` is fed messages and a clock (no sockets, so tests
drive it directly); :mod:`gameflight.vehicle_sim.serve` is the real-time
socket loop around it. Every public method takes ``now``, seconds since the
vehicle booted (monotonic), and returns the messages to send.
"""

from __future__ import annotations

from collections.abc import Hashable
from typing import Any, Optional

import numpy as np

from gameflight.config.vehicle_sim import VehicleSimOptions
from gameflight.core.state import Command, State
from gameflight.vehicle_sim.dialect import Role, Setpoint, SimDialect, SimParam
from gameflight.vehicle_sim.onboard import OnboardControl
from gameflight.vehicle_sim.physics import VehiclePhysics, build_physics
from gameflight.vehicle_sim.protocol import SimStats, VehicleProtocol
from gameflight.vehicle_sim.px4 import PX4
from gameflight.vehicle_sim.telemetry import Snapshot, TelemetryEncoder

__all__ = ["SimulatedVehicle", "build_vehicle_sim"]

#: integration steps :meth:`SimulatedVehicle.update` takes at most per call (a clock jump beyond is skipped)
_MAX_STEPS = 100_000


class SimulatedVehicle:
    """A simulated autopilot on top of the plant.

    Parameters
    ----------
    physics : :class:`VehiclePhysics` (the plant and the ground)
    initial : the initial state, paper frames (hold point; armed when it is in the air)
    mav : a pymavlink ``MAVLink`` object used only to encode messages (``mav.<name>_encode``); the caller sends them
    options : :class:`VehicleSimOptions`
    dialect : :class:`SimDialect` (default PX4)
    hover_throttle : the true hover throttle (0..1), what the hover parameter reports by default
    """

    def __init__(
        self,
        physics: VehiclePhysics,
        initial: State,
        *,
        mav: Any,
        options: VehicleSimOptions = VehicleSimOptions(),
        dialect: SimDialect = PX4,
        hover_throttle: float = 0.5,
    ):
        self.options = options
        self.mav = mav
        self.dialect = dialect
        self.events: list[tuple[float, str]] = []
        self.physics = physics
        physics.on_event = self._event
        self.onboard = OnboardControl(options, physics.g, initial)
        self.telemetry = TelemetryEncoder(mav, dialect, options)
        in_air = not physics.landed
        self.protocol = VehicleProtocol(
            dialect,
            options,
            mav,
            hover_throttle=hover_throttle,
            armed=in_air,
            landed=lambda: self.physics.landed,
            encode=self.build_message,
            on_event=self._event,
            on_hold=lambda: self.onboard.hold_here(self.physics.state),
        )
        if in_air:  # a mission that starts in the air: armed and holding there
            self._event(0.0, f"starts in the air at {initial.p[2]:.2f} m: armed, holding")
        self._command = Command(tau=0.0, omega=np.zeros(3))
        self._next_control = 0.0

    # ------------------------------------------------------------------ what it is now
    @property
    def state(self) -> State:
        """True state of the plant (paper frames)."""
        return self.physics.state

    @property
    def mode(self) -> Hashable:
        """The current mode, in the dialect's terms (PX4: a ``Px4Mode``)."""
        return self.protocol.mode

    @property
    def mode_name(self) -> str:
        return self.protocol.mode_name

    @property
    def armed(self) -> bool:
        return self.protocol.armed

    @property
    def landed(self) -> bool:
        return self.physics.landed

    @property
    def setpoint(self) -> Optional[Setpoint]:
        """The last accepted SET_ATTITUDE_TARGET."""
        return self.protocol.setpoint

    @property
    def stats(self) -> SimStats:
        return self.protocol.stats

    @property
    def params(self) -> dict[str, SimParam]:
        return self.protocol.params

    def setpoint_rate_hz(self, now: float) -> float:
        """Accepted setpoints per second over the last second."""
        return self.protocol.setpoint_rate_hz(now)

    def _event(self, now: float, text: str) -> None:
        self.events.append((now, text))

    def snapshot(self) -> Snapshot:
        return Snapshot(
            state=self.state,
            omega_flu=self.physics.omega_body_flu,
            armed=self.armed,
            mode=self.mode,
            landed=self.landed,
            setpoint=self.setpoint,
        )

    def build_message(self, msg_id: int, now: float):
        """Encode one telemetry message (None when this vehicle cannot produce it)."""
        return self.telemetry.encode(msg_id, now, self.snapshot())

    # ------------------------------------------------------------------ the clock
    def update(self, now: float) -> list:
        """Advance physics and mode logic to ``now``; return the telemetry that is due."""
        self._advance(now)
        return self.protocol.update(now)

    def handle(self, msg, now: float) -> list:
        """Process one received message at ``now``; return the replies."""
        self._advance(now)  # the old command held until this message arrived
        self.protocol.mode_logic(now)  # (an offboard loss is decided before a late setpoint can refresh it)
        before = self.protocol.setpoint
        replies = self.protocol.handle(msg, now)
        if self.protocol.setpoint is not before and self.protocol.role == Role.EXTERNAL and self.armed:
            # the new setpoint acts at once (PX4's rate controller picks it up on its next cycle)
            self._command = self._actuator_command()
        return replies

    def next_wakeup(self, now: float) -> float:
        """The next time (s since boot) something is due: a stream or a control tick."""
        return max(now, min(self._next_control, self.protocol.next_due(now)))

    def _actuator_command(self) -> Command:
        return self.onboard.actuator_command(
            role=self.protocol.role,
            armed=self.armed,
            landed=self.landed,
            setpoint=self.setpoint,
            state=self.state,
            omega_body_flu=self.physics.omega_body_flu,
            thrust_to_tau=self.physics.thrust_to_tau,
        )

    def _advance(self, now: float) -> None:
        """Integrate the plant to ``now`` in control periods, the actuator command held within each."""
        dt_ctrl = 1.0 / self.options.control_rate_hz
        phys = self.physics
        guard = 0
        while phys.t_s < now - 1e-9 and guard < _MAX_STEPS:
            guard += 1
            if phys.t_s >= self._next_control - 1e-12:
                self._command = self._actuator_command()
                self._next_control = phys.t_s + dt_ctrl
            h = min(self._next_control, now) - phys.t_s
            if h <= 0:
                h = min(dt_ctrl, now - phys.t_s)
            phys.step(self._command, h, armed=self.armed)
        if guard >= _MAX_STEPS:  # a clock jump far ahead: skip rather than spin
            phys.t_s = now


def build_vehicle_sim(
    mission,
    options: VehicleSimOptions,
    mav,
    *,
    disturbance: str | None = None,
    rng: np.random.Generator | None = None,
    dialect: SimDialect = PX4,
) -> SimulatedVehicle:
    """A :class:`SimulatedVehicle` for a loaded mission (its body from :func:`build_physics`), speaking ``dialect``."""
    options = options.with_truth(mission.sitl.vehicle_truth)  # the reported MPC_THR_HOVER, the sag
    physics, initial, hover_true = build_physics(mission, options, disturbance=disturbance, rng=rng)
    return SimulatedVehicle(physics, initial, mav=mav, options=options, dialect=dialect, hover_throttle=hover_true)
