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
from gameflight.core.thrust_map import true_hover_throttle
from gameflight.errors import InputError
from gameflight.planner import plan
from gameflight.sim.plant import Plant
from gameflight.sim.rotorpy_plant import make_plant
from gameflight.sim.world import physical_vehicle

__all__ = ["VehiclePhysics", "build_physics"]


class VehiclePhysics:
    """The plant, and the ground under it.

    Parameters
    ----------
    plant_factory : callable ``State -> Plant``; the plant is rebuilt when the vehicle settles on the ground
    initial : initial state, paper frames (on the ground when ``p[2] <= 0``)
    thrust_to_tau : callable ``thrust_norm (0..1) -> tau (m/s^2)``, the vehicle's true thrust model; or None:
        the linear model with the true hover throttle ``hover_throttle`` rising ``hover_sag_per_s`` per second
        of armed time (battery sag), :meth:`true_hover_throttle`
    g : gravity, m/s^2
    on_event : callable ``(t, text)`` told of takeoff and touchdown
    hover_throttle, hover_sag_per_s : the true hover throttle at arming and its rise per second (1/s)
    """

    def __init__(
        self,
        plant_factory: Callable[[State], Any],
        initial: State,
        thrust_to_tau: Callable[[float], float] | None = None,
        *,
        g: float = G_STANDARD,
        on_event: Callable[[float, str], None] = lambda t, text: None,
        hover_throttle: float = 0.5,
        hover_sag_per_s: float = 0.0,
    ):
        self._plant_factory = plant_factory
        self.g = float(g)
        self.hover_throttle0 = float(hover_throttle)
        self.hover_sag_per_s = float(hover_sag_per_s)
        self.armed_since_s: float | None = None  #: physics time of the last arming (the sag counts from it)
        self.thrust_to_tau = thrust_to_tau if thrust_to_tau is not None else self._linear_thrust_to_tau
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

    def true_hover_throttle(self) -> float:
        """The hover throttle now: ``min(h0 + sag * (t - t_armed), 1)`` while armed, h0 before (dimensionless)."""
        if self.armed_since_s is None:
            return self.hover_throttle0
        return true_hover_throttle(self.hover_throttle0, self.hover_sag_per_s, self.t_s - self.armed_since_s)

    def _linear_thrust_to_tau(self, thrust_norm: float) -> float:
        """tau = g throttle / h(t), the throttle clipped to 0..1 (PX4 clips there), m/s^2."""
        return min(max(float(thrust_norm), 0.0), 1.0) * self.g / self.true_hover_throttle()

    def step(self, command: Command, h: float, *, armed: bool) -> None:
        """Advance ``h`` seconds under ``command`` (ignored while disarmed); the ground holds a landed vehicle."""
        if armed and self.armed_since_s is None:
            self.armed_since_s = self.t_s
        elif not armed:
            self.armed_since_s = None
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
    ``options`` are taken with the mission's ``sitl.vehicle_truth`` filling what they leave None
    (:meth:`VehicleSimOptions.with_truth`). The thrust is ``tau = g throttle / h(t)``, the TRUE hover throttle
    ``h(t)`` (``true_hover_throttle``, default the vehicle file's, rising ``hover_sag_per_s`` per second
    after arming); the plant saturates at thrust 0..1 (PX4 clips there) mapped with the
    true hover throttle at arming, and at the vehicle file's body-rate limits. A disturbance given
    as a fraction of the nominal peak rates needs the schedule, so the
    mission is planned for it.
    """
    vehicle = mission.vehicle_config
    if vehicle is None:
        raise InputError("the mission has no resolved vehicle (load it with gameflight.config.mission.load_mission)")
    g = mission.g
    sitl = mission.sitl
    options = options.with_truth(sitl.vehicle_truth)
    hover_assumed = vehicle.thrust.hover()
    hover_true = options.true_hover_throttle or hover_assumed
    true_vehicle = physical_vehicle(vehicle, hover_true)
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

    def plant_factory(state: State) -> Plant:  # gameflight's plant or RotorPy's, as sitl.plant says
        return make_plant(sitl.plant, state, g=g, vehicle=true_vehicle, disturbance=dist, rng=rng)

    physics = VehiclePhysics(
        plant_factory,
        initial,
        g=g,
        on_event=on_event,
        hover_throttle=float(hover_true),
        hover_sag_per_s=float(options.hover_sag_per_s or 0.0),
    )
    return physics, initial, float(hover_true)
