"""The SITL plant: the paper's nonlinear model (eq. 1) integrated with fixed-step RK4.

The right-hand side of eq. (1), with its disturbance terms, is
:class:`gameflight.core.dynamics.Dynamics` (written once, in core); this
module integrates it with the parts of a simulated vehicle that are not the
paper's model. Options (:class:`PlantConfig`), each off or at the paper's
value by default:

- first-order lags of the body rates and of the thrust (the "internal
  dynamics" of the autopilot's inner loops)::

      omega_a' = (sat(omega_c) - omega_a) / T_omega,   tau_a' = (sat(tau_c) - tau_a) / T_tau

  integrated inside the same RK4 step (T = 0 means the actual value equals
  the saturated command; T_omega may differ per body axis: ``rate_time_constant_s: [x, y, z]``);
- saturation from the vehicle file: tau clipped to ``vehicle.thrust.tau_limits(g)``
  and each body rate to ``+/- vehicle.max_body_rate_rad_s``; the time spent
  clipped is counted per channel (:attr:`Plant.saturation_time_s`);
- ground contact: the vehicle cannot sink below z = 0 (the vertical
  velocity is stopped, no bounce; horizontal motion is not restrained).

The command is held (zero-order hold) over each :meth:`Plant.step`, which
takes ``ceil(dt * physics_rate_hz)`` equal RK4 substeps and renormalises the
quaternion after every substep. The stages are unrolled on Python floats
(the layout of :mod:`gameflight.core.state`: p, v, q, then the actual body
rate omega_a and thrust tau_a): for a 10-state system this is several times
faster than small numpy arrays.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from gameflight.config.plant import PlantConfig
from gameflight.config.vehicle import Vehicle
from gameflight.core.dynamics import (
    Disturbance,
    Dynamics,
    pack_forms,
    plant_record,
    rk4_substeps_with,
)
from gameflight.core.state import G_STANDARD, N_STATE, Command, P, Q, State, V

__all__ = ["PlantConfig", "Plant", "SATURATION_CHANNELS"]

#: Names of the saturation counters, in order.
SATURATION_CHANNELS = ("tau_low", "tau_high", "rate_x", "rate_y", "rate_z")
#: the plant's internal state after X (N_STATE numbers): omega_a at _WX.._WX+2, tau_a at _TAU
_WX = N_STATE
_TAU = N_STATE + 3


def _python_rhs(rhs):
    """:meth:`Dynamics.rhs` with the signature of :func:`~gameflight.core.dynamics.forms_rhs` (the packed
    arguments unused: the terms are in ``rhs``)."""

    def packed(t, vx, vy, vz, qw, qx, qy, qz, tau, wx, wy, wz, g, pp, drag, gw, nd, osc, no):
        return rhs(t, vx, vy, vz, qw, qx, qy, qz, tau, wx, wy, wz)

    return packed


class Plant:
    """The simulated multicopter of eq. (1).

    Parameters
    ----------
    config : plant options.
    initial : initial state (paper frames); the quaternion is normalised.
    g : gravity, m/s^2.
    vehicle : source of the saturation limits; None means no limits.
    disturbance : the disturbance terms; None means none.
    rng : Generator reserved for stochastic plant terms (the disturbance's
        gusts are realised beforehand, by :meth:`~gameflight.config.disturbance.DisturbanceConfig.build`);
        stored as :attr:`rng`.
    warm : load the compiled RK4 now, when the plant is built (the default: a simulated vehicle must not pause
        at its take-off), or at the first step (a plant whose state the engine flies, never stepped itself).

    Attributes
    ----------
    t : float, s since the start.
    state : :class:`State`, the true state.
    omega_body : (3,) actual body rate (after lag, saturation and disturbance), rad/s, body FLU.
    tau_actual : actual specific thrust including the thrust bias, m/s^2.
    saturation_time_s : dict channel -> s spent clipped (channels in :data:`SATURATION_CHANNELS`).
    saturated : tuple of bools, the channels clipped during the last step.
    """

    def __init__(
        self,
        config: PlantConfig,
        initial: State,
        *,
        g: float = G_STANDARD,
        vehicle: Vehicle | None = None,
        disturbance: Disturbance | None = None,
        rng: np.random.Generator | None = None,
        warm: bool = True,
    ):
        self.config = config
        self._rate_tc = config.rate_time_constants_xyz()  #: rate lag per body axis (x, y, z), s
        self.g = float(g)
        self.vehicle = vehicle
        self.disturbance = disturbance if disturbance is not None else Disturbance()
        self.rng = rng
        self.t = 0.0
        q = np.asarray(initial.q, dtype=float)
        q = q / np.linalg.norm(q)
        # internal state: X = [p, v, q] (core.state layout), then omega_a (3) and tau_a
        # (omega_a starts at rest, tau_a at hover)
        self._x = np.concatenate([initial.p, initial.v, q, [0.0, 0.0, 0.0, self.g]]).astype(float)
        if vehicle is not None and config.saturate:
            lo, hi = vehicle.thrust.tau_limits(self.g)
            self._tau_lim: Optional[tuple[float, float]] = (float(lo), float(hi))
            self._rate_lim: Optional[tuple[float, float, float]] = tuple(float(r) for r in vehicle.max_body_rate_rad_s)
        else:
            self._tau_lim = None
            self._rate_lim = None
        self.saturation_time_s = {name: 0.0 for name in SATURATION_CHANNELS}
        self.saturated = (False,) * len(SATURATION_CHANNELS)
        self.dynamics = Dynamics(self.g, self.disturbance)
        forms = tuple(term.acceleration_forms() for term in self.disturbance.terms)
        if all(f is not None for f in forms):
            #: the disturbance's forms as the arrays of :func:`~gameflight.core.dynamics.forms_rhs`
            self.forms = pack_forms(tuple(f for group in forms for f in group))
            from gameflight.sim import compiled  # numba: loaded by the first plant, not by importing this module

            self._substeps = compiled.rk4_substeps
            self._warm = warm  # the first step loads the machine code (the step below, of no substep, at once)
        else:  # a term the compiled family does not know: the same RK4 in Python on the terms' own functions
            self.forms = pack_forms(())
            self._substeps = rk4_substeps_with(_python_rhs(self.dynamics.rhs))
            self._warm = False
        #: the plant's record (core.dynamics.plant_record; the engine's rows start with it)
        self.record = plant_record(
            config.physics_rate_hz,
            self._rate_tc,
            config.thrust_time_constant_s,
            config.ground,
            self.disturbance,
            self.forms.force,
        )
        self._gbuf = np.zeros((3, self.forms.drag.shape[0], 3))
        self._gsc = np.zeros((4, self.forms.gust.shape[0], 3, self.forms.gust.shape[2]))
        if self._warm:
            # numba loads the compiled RK4 (compiles it, in a fresh environment) at its first call: here, when the
            # plant is built, with the step's own argument types and no substep; not at the simulated vehicle's
            # take-off, where that pause (0.1-1 s) starved its telemetry and fly ended in a pose timeout
            self._rk4(self._x.copy(), 0, 0.0, self.g, 0.0, 0.0, 0.0)
        if config.ground and self._x[2] < 0.0:
            self._x[2] = 0.0

    # ------------------------------------------------------------------ properties
    @property
    def state(self) -> State:
        x = self._x
        return State(p=np.array(x[P]), v=np.array(x[V]), q=np.array(x[Q]))

    @property
    def x(self) -> np.ndarray:
        """The true state as one array X = [p, v, q], shape (10,) (a copy)."""
        return np.array(self._x[:N_STATE])

    @property
    def internal_state(self) -> list[float]:
        """The integrator's state [p, v, q, omega_a, tau_a] (14 floats, a copy), for the compiled engine."""
        return list(self._x)

    @property
    def omega_body(self) -> np.ndarray:
        b = self.disturbance.rate_bias_rad_s
        x = self._x
        return np.array([x[_WX] + b[0], x[_WX + 1] + b[1], x[_WX + 2] + b[2]])

    @property
    def tau_actual(self) -> float:
        return self._x[_TAU] + self.disturbance.thrust_bias_m_s2

    @property
    def total_saturation_time_s(self) -> float:
        return float(sum(self.saturation_time_s.values()))

    def limits(self) -> tuple[Optional[tuple[float, float]], Optional[tuple[float, float, float]]]:
        """(tau_min, tau_max) in m/s^2 and the body-rate limits in rad/s, or None where unlimited."""
        return self._tau_lim, self._rate_lim

    # ------------------------------------------------------------------ internals
    def clip(self, command: Command) -> tuple[float, float, float, float, tuple[bool, ...]]:
        """The command after the vehicle's limits: (tau, wx, wy, wz, flags per saturation channel)."""
        tau = float(command.tau)
        w = command.omega
        wx, wy, wz = float(w[0]), float(w[1]), float(w[2])
        flags = [False] * 5
        if self._tau_lim is not None:
            lo, hi = self._tau_lim
            if tau < lo:
                tau, flags[0] = lo, True
            elif tau > hi:
                tau, flags[1] = hi, True
        if self._rate_lim is not None:
            rx, ry, rz = self._rate_lim
            if wx > rx or wx < -rx:
                wx, flags[2] = math.copysign(rx, wx), True
            if wy > ry or wy < -ry:
                wy, flags[3] = math.copysign(ry, wy), True
            if wz > rz or wz < -rz:
                wz, flags[4] = math.copysign(rz, wz), True
        return tau, wx, wy, wz, tuple(flags)

    # ------------------------------------------------------------------ stepping
    def step(self, command: Command, dt: float) -> State:
        """Hold ``command`` for ``dt`` seconds and integrate eq. (1); returns the new true state.

        ``ceil(dt * physics_rate_hz)`` equal RK4 substeps, quaternion
        renormalised after each, ground contact applied after each.
        """
        dt = float(dt)
        if not dt > 0.0:
            return self.state
        tau_c, wxc, wyc, wzc, flags = self.clip(command)
        for name, hit in zip(SATURATION_CHANNELS, flags):
            if hit:
                self.saturation_time_s[name] += dt
        self.saturated = flags
        n = max(1, math.ceil(dt * self.config.physics_rate_hz - 1e-9))
        self._rk4(self._x, n, dt / n, tau_c, wxc, wyc, wzc)
        self.t = self.t + dt
        return self.state

    def _rk4(self, x: np.ndarray, n: int, h: float, tau_c: float, wxc: float, wyc: float, wzc: float) -> None:
        """``n`` RK4 substeps of length ``h`` of eq. (1) and the actuator lags, x in place:
        :func:`gameflight.core.dynamics.rk4_substeps` (compiled; in Python with :attr:`dynamics` for a term
        without compiled forms)."""
        f = self.forms
        self._substeps(
            x, self.t, n, h, tau_c, wxc, wyc, wzc, self.record, self.g, f.drag, f.gust, f.ngust, f.nd, f.osc, f.no,
            self._gbuf, self._gsc,
        )  # fmt: skip
