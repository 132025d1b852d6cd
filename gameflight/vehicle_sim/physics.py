"""The simulated vehicle's body: the SITL plant of :mod:`gameflight.sim` with ground contact, built from a mission.

Paper frames (ENU world, FLU body); thrust ``tau`` in m/s^2 through the
vehicle's TRUE thrust model (which may differ from what the flyer assumes).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from gameflight.config.disturbance import build_disturbance, preset
from gameflight.config.vehicle_sim import VehicleSimOptions
from gameflight.core.quat import quat_from_yaw, quat_to_rot, yaw_of
from gameflight.core.state import G_STANDARD, Command, State
from gameflight.errors import InputError
from gameflight.planner import plan
from gameflight.sim.plant import Plant

__all__ = ["VehiclePhysics", "build_physics"]


class VehiclePhysics:
    """The plant, and the ground under it.

    Parameters
    ----------
    plant_factory : callable ``State -> Plant``; the plant is rebuilt when the vehicle settles on the ground
    initial : initial state, paper frames (on the ground when ``p[2] <= 0``)
    thrust_to_tau : callable ``thrust_norm (0..1) -> tau (m/s^2)``, the vehicle's true thrust model
    g : gravity, m/s^2
    on_event : callable ``(t, text)`` told of takeoff and touchdown
    """

    def __init__(
        self,
        plant_factory: Callable[[State], Any],
        initial: State,
        thrust_to_tau: Callable[[float], float],
        *,
        g: float = G_STANDARD,
        on_event: Callable[[float, str], None] = lambda t, text: None,
    ):
        self._plant_factory = plant_factory
        self.thrust_to_tau = thrust_to_tau
        self.g = float(g)
        self.on_event = on_event
        self.plant = plant_factory(initial)
        self.t_s = 0.0  #: physics time, s since boot
        self.landed = bool(initial.p[2] <= 1e-6)

    @property
    def state(self) -> State:
        """True state of the plant (paper frames)."""
        return self.plant.state

    @property
    def omega_body_flu(self) -> np.ndarray:
        """Actual body rates (rad/s, FLU, shape (3,))."""
        return self.plant.omega_body

    def step(self, command: Command, h: float, *, armed: bool) -> None:
        """Advance ``h`` seconds under ``command`` (ignored while disarmed); the ground holds a landed vehicle."""
        if self.landed:
            # on the ground: stays put until the vertical thrust beats gravity
            if not armed or command.tau <= self.g:
                self.t_s += h
                return
            self.landed = False
            self.on_event(self.t_s, "takeoff")
        if not armed:
            command = Command(tau=0.0, omega=np.zeros(3))
        self.plant.step(command, h)
        st = self.state
        if st.p[2] <= 1e-6 and st.v[2] <= 1e-6:
            zb_z = quat_to_rot(st.q)[2, 2]
            if (not armed) or command.tau * zb_z <= self.g:
                self._settle_on_ground(st)
        self.t_s += h

    def _settle_on_ground(self, st: State) -> None:
        """Touchdown: the ground holds the vehicle level and at rest (yaw kept)."""
        rest = State(p=np.array([st.p[0], st.p[1], 0.0]), v=np.zeros(3), q=quat_from_yaw(float(yaw_of(st.q))))
        self.plant = self._plant_factory(rest)
        self.landed = True
        self.on_event(self.t_s, "on the ground")


def build_physics(
    mission,
    options: VehicleSimOptions,
    *,
    disturbance: str | None = None,
    rng: np.random.Generator | None = None,
    on_event: Callable[[float, str], None] = lambda t, text: None,
) -> tuple[VehiclePhysics, State, float]:
    """The body of the simulated vehicle for a loaded mission: (physics, initial state, true hover throttle).

    The mission's vehicle, gravity, plant options, initial state and
    disturbance (``disturbance``: a preset name overriding the mission's).
    The plant saturates at thrust 0..1 (PX4 clips there) mapped with the TRUE
    hover throttle (``options.true_hover_throttle``, default the vehicle
    file's), and at the vehicle file's body-rate limits. A disturbance given
    as a fraction of the nominal peak rates needs the schedule, so the
    mission is planned for it.
    """
    vehicle = mission.vehicle_config
    if vehicle is None:
        raise InputError("the mission has no resolved vehicle (load it with gameflight.config.mission.load_mission)")
    g = mission.g
    hover_assumed = vehicle.thrust.hover()
    hover_true = options.true_hover_throttle or hover_assumed
    # physical limits: motors off to full thrust (the vehicle file's min/max throttle bound what a flyer sends)
    true_thrust = vehicle.thrust.model_copy(
        update={"hover_throttle": float(hover_true), "min_throttle": 0.0, "max_throttle": 1.0}
    )
    true_vehicle = vehicle.model_copy(update={"thrust": true_thrust})
    sitl = mission.sitl
    dcfg = preset(disturbance) if disturbance else sitl.disturbance_config()
    u_nom = None
    if dcfg.body_rate_bias is not None and dcfg.body_rate_bias.rad_s is None:
        u_nom = plan(mission).u_nom
    if rng is None:
        rng = np.random.default_rng(sitl.seed)
    dist = build_disturbance(dcfg, u_nom=u_nom, rng=rng)
    init = sitl.initial_state
    initial = State(
        p=np.array(init.position, float), v=np.array(init.velocity, float), q=np.array(init.quaternion, float)
    )

    def plant_factory(state: State) -> Plant:
        return Plant(sitl.plant, state, g=g, vehicle=true_vehicle, disturbance=dist, rng=rng)

    def thrust_to_tau(thrust_norm: float) -> float:
        return float(true_thrust.throttle_to_tau(thrust_norm, g))

    return VehiclePhysics(plant_factory, initial, thrust_to_tau, g=g, on_event=on_event), initial, float(hover_true)
