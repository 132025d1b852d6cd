"""The velocity estimator of gameflight.core.estimation, pinned to closed forms and to SciPy, and shared:
the fly pose path and the SITL sensor path give the same velocities bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import savgol_coeffs

from gameflight.config.fly import FlyConfig
from gameflight.config.sitl import SensorConfig
from gameflight.core.estimation import SavitzkyGolayVelocity, savgol_velocity
from gameflight.core.state import State
from gameflight.errors import InputError
from gameflight.link.pose_wire import pack_pose_packet
from gameflight.pose.udp import UdpPoseSource
from gameflight.sim.sensors import PoseSensor


def _poly(coef: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """p(t) = sum_j coef[j] t^j and its derivative, coef shape (d + 1, 3)."""
    j = np.arange(len(coef))
    p = (t**j) @ coef
    v = (j[1:] * t ** (j[1:] - 1)) @ coef[1:]
    return p, v


@pytest.mark.parametrize("window, polyorder", [(9, 2), (11, 3), (5, 1), (7, 4)])
def test_a_polynomial_of_degree_polyorder_is_differentiated_exactly_once_the_window_is_full(window, polyorder):
    rng = np.random.default_rng(window + polyorder)
    coef = rng.normal(size=(polyorder + 1, 3))
    f = SavitzkyGolayVelocity(window, polyorder)
    t = 0.3 + np.arange(3 * window) / 240.0
    for n, tk in enumerate(t, start=1):
        p, v_true = _poly(coef, tk)
        v = f.update(tk, p)
        assert f.degree(min(n, window)) == (0 if n == 1 else 1 if n < window else polyorder)
        if n >= window:
            np.testing.assert_allclose(v, v_true, rtol=1e-6, atol=1e-8)


def test_start_up_closed_forms():
    """Start-up: zero with one sample; then the least-squares line through the n samples so far, whose slope on
    p = p0 + v0 t + a t^2 / 2 is exactly v0 + a (t_1 + t_n) / 2 (the velocity at the middle of the samples):
    exact for a degree-1 trajectory, half a span late on constant acceleration."""
    window, dt = 9, 1.0 / 240.0
    p0, v0, a = np.array([0.1, -0.2, 1.5]), np.array([1.0, 0.5, -0.3]), np.array([0.8, -2.0, 0.4])
    line, quad = SavitzkyGolayVelocity(window, 2), SavitzkyGolayVelocity(window, 2)
    t = 2.0 + np.arange(window) * dt
    for n, tk in enumerate(t, start=1):
        v_line = line.update(tk, p0 + v0 * tk)
        v_quad = quad.update(tk, p0 + v0 * tk + 0.5 * a * tk**2)
        if n == 1:
            assert np.array_equal(v_line, np.zeros(3)) and np.array_equal(v_quad, np.zeros(3))
        elif n < window:
            np.testing.assert_allclose(v_line, v0, rtol=1e-9)
            np.testing.assert_allclose(v_quad, v0 + a * (t[0] + tk) / 2.0, rtol=1e-7)
        else:  # the window is full: order 2, exact
            np.testing.assert_allclose(v_quad, v0 + a * tk, rtol=1e-7)


@pytest.mark.parametrize("window, polyorder", [(9, 2), (11, 3), (5, 1)])
def test_uniform_samples_give_scipys_savgol_derivative_filter(window, polyorder):
    """On uniform samples the estimate is scipy.signal.savgol_coeffs(..., deriv=1, pos=last) @ p: with the
    window full at order polyorder; during start-up, with the n samples so far at order 1."""
    rng = np.random.default_rng(4)
    dt, n_total = 0.01, 40
    t = 5.0 + np.arange(n_total) * dt
    p = rng.normal(size=(n_total, 3)).cumsum(axis=0)
    f = SavitzkyGolayVelocity(window, polyorder)
    est = [f.update(tk, pk) for tk, pk in zip(t, p)]
    for k in range(1, n_total):
        n = min(k + 1, window)
        order = polyorder if n == window else 1
        c = savgol_coeffs(n, order, deriv=1, delta=dt, pos=n - 1, use="dot")
        np.testing.assert_allclose(est[k], c @ p[k - n + 1 : k + 1], rtol=1e-8, atol=1e-8)


def test_irregular_stamps_stay_the_exact_local_fit():
    rng = np.random.default_rng(5)
    t = np.cumsum(rng.uniform(0.002, 0.008, size=30))
    a, v0, p0 = np.array([0.3, -1.0, 2.0]), np.array([1.0, 0.5, -0.2]), np.array([0.1, 0.2, 0.3])
    f = SavitzkyGolayVelocity(7, 2)
    for tk in t:
        v = f.update(tk, p0 + v0 * tk + 0.5 * a * tk**2)
    np.testing.assert_allclose(v, v0 + a * t[-1], rtol=1e-6)
    # the same numbers as one call of the pure function on the last 7 samples
    p = p0 + np.outer(t, v0) + 0.5 * np.outer(t**2, a)
    assert np.array_equal(v, savgol_velocity(t[-7:], p[-7:], 2))


def test_a_repeated_stamp_replaces_the_newest_sample():
    f = SavitzkyGolayVelocity(5, 2)
    f.update(0.0, np.zeros(3))
    f.update(0.01, np.full(3, 1.0))
    v = f.update(0.01, np.full(3, 2.0))  # same stamp: replaces, the fit stays well posed
    assert len(f) == 2
    np.testing.assert_allclose(v, np.full(3, 200.0))
    f.reset()
    assert len(f) == 0 and np.array_equal(f.update(1.0, np.ones(3)), np.zeros(3))


def test_bad_orders_are_refused():
    with pytest.raises(InputError):
        SavitzkyGolayVelocity(window=2, polyorder=2)
    with pytest.raises(InputError):
        SavitzkyGolayVelocity(window=5, polyorder=0)


def test_fly_pose_path_and_sitl_sensor_path_give_identical_velocities():
    """One noisy position stream at 240 Hz, through the udp pose source as `fly` builds its estimator (packets
    without a velocity) and through the SITL sensor (velocity_from_pose, no latency): the same velocities, bit for
    bit, start-up included. Positions are float32 (the packet's) and stamps whole microseconds (the packet's)."""
    rng = np.random.default_rng(11)
    fly = FlyConfig(velocity_filter={"window": 9, "polyorder": 2})
    src = UdpPoseSource("127.0.0.1", 0, velocity=fly.velocity_filter.build())
    cfg = SensorConfig(velocity_from_pose=True, mocap_rate_hz=240.0, savgol_window=9, savgol_polyorder=2)
    sensor = PoseSensor(cfg, rng)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    try:
        p_true = np.array([0.0, 0.0, 1.5])
        v_fly, v_sitl = [], []
        for k in range(60):
            usec = round(k * 1e6 / 240.0)
            t = usec * 1e-6
            p_true = p_true + rng.normal(0.0, 0.002, 3)
            p = p_true.astype(np.float32).astype(float)
            pose = src.accept(pack_pose_packet(k, usec, p, q), t_recv=t)
            sensor.sample(t, State(p=p, v=np.zeros(3), q=q))
            _, v, _ = sensor.measure(t)
            assert not pose.velocity_measured and np.array_equal(pose.p, p)
            v_fly.append(pose.v)
            v_sitl.append(v)
        assert np.array_equal(np.array(v_fly), np.array(v_sitl))
        assert np.array_equal(v_fly[0], np.zeros(3)) and np.any(v_fly[1] != 0.0)  # the start-up is in the comparison
    finally:
        src.close()


def test_the_sitl_sensor_estimates_from_the_samples_the_latency_lets_through():
    """With a latency, the velocity is the estimator's at the newest sample old enough to be seen."""
    cfg = SensorConfig(
        velocity_from_pose=True, latency_s=0.02, mocap_rate_hz=100.0, savgol_window=5, savgol_polyorder=2
    )
    sensor = PoseSensor(cfg, np.random.default_rng(0))
    ref = SavitzkyGolayVelocity(5, 2)
    a = np.array([1.0, -2.0, 0.5])
    q = np.array([1.0, 0.0, 0.0, 0.0])
    expected = {}
    for j in range(12):
        t = j / 100.0
        p = 0.5 * a * t**2
        sensor.sample(t, State(p=p, v=np.zeros(3), q=q))
        expected[j] = ref.update(t, p)
        if j >= 2:
            _, v, _ = sensor.measure(t)
            assert np.array_equal(v, expected[j - 2])  # 20 ms at 100 Hz: two samples behind
