"""The SITL plant against closed forms and an independent integration of eq. (1)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gameflight.config.disturbance import DisturbanceConfig, DragConfig, GustConfig, RateBiasConfig, preset
from gameflight.config.plant import PlantConfig
from gameflight.config.vehicle import Vehicle
from gameflight.core.dynamics import Disturbance
from gameflight.core.quat import quat_exp_step, quat_from_yaw, quat_normalize, xi_matrix, z_body
from gameflight.core.state import G_STANDARD, Command, Q, State, V
from gameflight.core.terms.bias import RateBias, ThrustBias
from gameflight.core.terms.drag import RotorDrag, WindField
from gameflight.sim.plant import Plant

G = G_STANDARD
FREE = PlantConfig(ground=False)


def fly_const(plant: Plant, command: Command, duration: float, dt: float = 0.005) -> State:
    for _ in range(int(round(duration / dt))):
        plant.step(command, dt)
    return plant.state


def test_hover_with_tau_g_stays_put():
    start = State.at_rest((0.3, -0.2, 1.5), yaw=0.7)
    plant = Plant(FREE, start)
    end = fly_const(plant, Command(G, np.zeros(3)), 5.0)
    assert np.allclose(end.p, start.p, atol=1e-12)
    assert np.allclose(end.v, 0.0, atol=1e-12)
    assert np.allclose(end.q, start.q, atol=1e-14)
    assert plant.t == pytest.approx(5.0)


def test_free_fall_closed_form():
    v0 = np.array([1.0, -2.0, 3.0])
    start = State(p=np.array([0.0, 0.0, 10.0]), v=v0, q=np.array([1.0, 0, 0, 0]))
    plant = Plant(FREE, start)
    t = 2.5
    end = fly_const(plant, Command(0.0, np.zeros(3)), t, dt=0.01)
    expect_p = start.p + v0 * t - 0.5 * G * t**2 * np.array([0, 0, 1.0])
    assert np.allclose(end.p, expect_p, atol=1e-10)
    assert np.allclose(end.v, v0 - G * t * np.array([0, 0, 1.0]), atol=1e-10)


def test_ground_stops_sinking_without_bounce():
    plant = Plant(PlantConfig(), State.at_rest((0.0, 0.0, 0.2)))
    end = fly_const(plant, Command(0.0, np.zeros(3)), 1.0)
    assert end.p[2] == 0.0
    assert end.v[2] == 0.0


def test_pure_rotation_matches_exponential_map():
    q0 = quat_normalize(np.array([0.9, 0.1, -0.3, 0.2]))
    omega = np.array([0.7, -0.4, 1.1])
    plant = Plant(FREE, State(p=np.zeros(3), v=np.zeros(3), q=q0))
    end = fly_const(plant, Command(0.0, omega), 3.0)
    expect = quat_exp_step(q0, omega, 3.0)
    assert np.allclose(end.q, expect, atol=1e-11)
    assert np.linalg.norm(end.q) == pytest.approx(1.0, abs=1e-14)


def _reference_rhs(disturbance: Disturbance, tau: float, omega: np.ndarray):
    """Eq. (1) written again with the quaternion helpers and the terms' vectorised forms, numpy, for solve_ivp."""

    def rhs(t, x):
        q = x[Q]
        a = -G * np.array([0, 0, 1.0]) + (tau + disturbance.thrust_bias_m_s2) * z_body(q)
        a = a + disturbance.acceleration(t, x[V], q)
        qd = 0.5 * xi_matrix(q) @ (omega + np.asarray(disturbance.rate_bias_rad_s))
        return np.concatenate([x[V], a, qd])

    return rhs


def test_rk4_against_solve_ivp_on_smooth_command_with_every_disturbance():
    rng = np.random.default_rng(7)
    config = DisturbanceConfig(
        drag=DragConfig(),
        body_rate_bias=RateBiasConfig(rad_s=(0.02, -0.01, 0.03)),
        thrust_bias_m_s2=0.3,
    )
    dist = config.build() + preset("wind").build(rng=rng)
    start = State(p=np.array([0.0, 0.0, 2.0]), v=np.array([0.5, -0.3, 0.1]), q=quat_from_yaw(0.4))
    plant = Plant(FREE, start, disturbance=dist)
    c = rng.normal(size=(4, 3))
    dt = 0.01
    x = start.as_vector()
    for k in range(300):
        t = k * dt
        tau = G + 0.5 * np.sin(1.3 * t + c[0, 0])
        omega = 0.6 * np.sin(np.array([0.9, 1.4, 0.5]) * t + c[1])
        cmd = Command(tau, omega)
        plant.step(cmd, dt)
        sol = solve_ivp(_reference_rhs(dist, tau, omega), (t, t + dt), x, method="DOP853", rtol=1e-12, atol=1e-13)
        x = sol.y[:, -1]
        x[Q] /= np.linalg.norm(x[Q])
    got = plant.state.as_vector()
    assert np.max(np.abs(got - x)) < 1e-9
    assert np.linalg.norm(got[:3] - start.p) > 1.0  # the vehicle did move: the comparison is not trivial


@pytest.mark.parametrize("yaw", [0.0, np.pi / 2])
def test_drag_closed_form_level_flight(yaw):
    d = (0.544, 0.386, 0.0)
    v0 = np.array([1.2, -0.8, 0.0])
    start = State(p=np.zeros(3) + [0, 0, 5.0], v=v0, q=quat_from_yaw(yaw))
    plant = Plant(FREE, start, disturbance=Disturbance((RotorDrag(d),)))
    t = 2.0
    end = fly_const(plant, Command(G, np.zeros(3)), t)
    # level: body x along world (cos yaw, sin yaw); yaw = pi/2 swaps the coefficients of world x and y
    dw = np.array([d[0], d[1]]) if yaw == 0.0 else np.array([d[1], d[0]])
    expect_v = v0[:2] * np.exp(-dw * t)
    expect_p = v0[:2] / dw * (1 - np.exp(-dw * t))
    assert np.allclose(end.v[:2], expect_v, atol=1e-10)
    assert np.allclose(end.p[:2], expect_p, atol=1e-10)


def test_wind_drives_velocity_to_wind():
    d = 0.5
    wind = np.array([2.0, -1.0, 0.0])
    dist = Disturbance((RotorDrag((d, d, 0.0), WindField(tuple(wind))),))
    plant = Plant(FREE, State.at_rest((0, 0, 5.0)), disturbance=dist)
    t = 3.0
    end = fly_const(plant, Command(G, np.zeros(3)), t)
    assert np.allclose(end.v[:2], wind[:2] * (1 - np.exp(-d * t)), atol=1e-10)


def test_rate_lag_step_response():
    tc = 0.05
    plant = Plant(PlantConfig(ground=False, rate_time_constant_s=tc), State.at_rest((0, 0, 5.0)))
    w = 1.0
    for t_end in (0.02, 0.05, 0.2):
        fly_const(plant, Command(G, np.array([w, 0.0, 0.0])), t_end - plant.t, dt=0.001)
        assert plant.omega_body[0] == pytest.approx(w * (1 - np.exp(-t_end / tc)), abs=1e-9)
    # the roll angle is the integral of the lagged rate
    angle = 2 * np.arctan2(plant.state.q[1], plant.state.q[0])
    t = plant.t
    assert angle == pytest.approx(w * (t - tc * (1 - np.exp(-t / tc))), abs=1e-9)


def test_thrust_lag_step_response():
    tc = 0.03
    plant = Plant(PlantConfig(ground=False, thrust_time_constant_s=tc), State.at_rest((0, 0, 5.0)))
    step = 2.0
    t = 0.1
    fly_const(plant, Command(G + step, np.zeros(3)), t, dt=0.001)
    # RK4 at h / T = 1/30 is accurate to a few 1e-9 on an exponential
    assert plant.tau_actual == pytest.approx(G + step * (1 - np.exp(-t / tc)), abs=1e-8)
    assert plant.state.v[2] == pytest.approx(step * (t - tc * (1 - np.exp(-t / tc))), abs=1e-8)


def test_biases_act_on_rate_and_thrust():
    bias = np.array([0.01, -0.02, 0.005])
    dist = Disturbance((RateBias(tuple(bias)), ThrustBias(0.4)))
    plant = Plant(FREE, State.at_rest((0, 0, 5.0)), disturbance=dist)
    end = fly_const(plant, Command(G, np.zeros(3)), 0.5)
    assert np.allclose(plant.omega_body, bias)
    assert np.allclose(end.q, quat_exp_step(np.array([1.0, 0, 0, 0]), bias, 0.5), atol=1e-12)


def test_saturation_clips_and_counts_time():
    vehicle = Vehicle(name="t", mass_kg=1.0, max_body_rate_rad_s=(1.0, 1.0, 0.5))
    lo, hi = vehicle.thrust.tau_limits(G)
    plant = Plant(FREE, State.at_rest((0, 0, 5.0)), vehicle=vehicle)
    fly_const(plant, Command(100.0, np.array([0.0, 0.0, -3.0])), 0.4)
    assert plant.state.v[2] == pytest.approx((hi - G) * 0.4, abs=1e-9)
    assert plant.omega_body[2] == pytest.approx(-0.5)
    assert plant.saturation_time_s["tau_high"] == pytest.approx(0.4)
    assert plant.saturation_time_s["rate_z"] == pytest.approx(0.4)
    assert plant.saturation_time_s["rate_x"] == 0.0
    fly_const(plant, Command(G, np.zeros(3)), 0.2)
    assert plant.saturation_time_s["tau_high"] == pytest.approx(0.4)
    assert plant.saturated == (False,) * 5


def test_rate_bias_fraction_of_peak_uses_each_axis_peak():
    u_nom = np.zeros((5, 4))
    u_nom[:, 1] = [0.0, 0.05, -0.08, 0.02, 0.0]
    u_nom[:, 3] = [0.001, -0.003, 0.0, 0.0, 0.0]
    dist = DisturbanceConfig(body_rate_bias=RateBiasConfig(fraction_of_peak=0.1)).build(u_nom=u_nom)
    assert np.allclose(dist.rate_bias_rad_s, [0.008, 0.0, 0.0003])


def test_gusts_are_seeded_and_have_the_configured_rms():
    cfg = GustConfig(rms_m_s=0.5, modes=8, min_hz=0.05, max_hz=1.0)
    a = cfg.build(np.random.default_rng(11))
    b = cfg.build(np.random.default_rng(11))
    c = cfg.build(np.random.default_rng(12))
    t = np.linspace(0.0, 2000.0, 400_001)
    np.testing.assert_array_equal(a.velocity(t[:100]), b.velocity(t[:100]))
    assert not np.allclose(a.velocity(t[:100]), c.velocity(t[:100]))
    # one frequency per log band: distinct and inside the configured band
    assert np.all(np.diff(a.freq) > 0) and a.freq[0] >= 0.05 and a.freq[-1] <= 1.0
    # a sum of K sinusoids of amplitude A has mean square K A^2 / 2 = rms^2; over 2000 s the
    # cross terms of the closest frequencies have not quite averaged out, hence 10 %
    assert np.sum(a.amp**2, axis=1) / 2 == pytest.approx([0.25, 0.25, 0.25], rel=1e-12)
    assert np.sqrt(np.mean(a.velocity(t) ** 2, axis=0)) == pytest.approx([0.5, 0.5, 0.5], rel=0.1)


def test_gusts_in_the_plant_match_the_vectorised_field():
    """The plant's unrolled gust sum against GustField.velocity, through the drag closed form."""
    gust = GustConfig(rms_m_s=1.0, modes=3).build(np.random.default_rng(5))
    d = 0.4
    dist = Disturbance((RotorDrag((d, d, d), WindField(gust=gust)),))
    plant = Plant(FREE, State.at_rest((0, 0, 5.0)), disturbance=dist)
    # level, hovering: v' = -d (v - w(t)), so v(T) = int_0^T d e^{-d (T - s)} w(s) ds
    t_end = 4.0
    fly_const(plant, Command(G, np.zeros(3)), t_end, dt=0.01)
    s = np.linspace(0.0, t_end, 40_001)
    integrand = d * np.exp(-d * (t_end - s))[:, None] * gust.velocity(s)
    from scipy.integrate import simpson

    expect = simpson(integrand, x=s, axis=0)
    np.testing.assert_allclose(plant.state.v, expect, atol=1e-8)


def test_rate_lag_per_axis_follows_each_closed_form():
    """``rate_time_constant_s: [x, y, z]``: a rate step on every axis, omega_i(t) = w_i (1 - exp(-t / T_i));
    an axis with 0 follows its command at once."""
    for tcs in ((0.03, 0.05, 0.08), (0.04, 0.0, 0.02)):
        plant = Plant(PlantConfig(ground=False, rate_time_constant_s=tcs), State.at_rest((0, 0, 5.0)))
        cmd = Command(tau=G_STANDARD, omega=np.array([0.2, -0.3, 0.1]))
        t = 0.0
        for _ in range(40):
            plant.step(cmd, 0.005)
            t += 0.005
            expected = [w * (1 - np.exp(-t / tc)) if tc > 0 else w for w, tc in zip(cmd.omega, tcs)]
            assert plant.omega_body == pytest.approx(expected, rel=1e-6, abs=1e-12)  # RK4 at 1 kHz
    with pytest.raises(ValueError):
        PlantConfig(rate_time_constant_s=(0.03, -0.01, 0.02))
