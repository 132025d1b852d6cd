"""Flatness (eqs. 4-16) and linearisation (eq. 17) against independent computations."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gameflight.core import quat
from gameflight.core.flatness import check_feasible, nominal_trajectory
from gameflight.core.game import linearize
from gameflight.core.references import ConstantYaw, PositionPath, Reference, YawPolicy
from gameflight.core.references.viviani import Viviani
from gameflight.core.state import G_STANDARD
from gameflight.errors import InfeasibleReference

G = G_STANDARD


@dataclass(frozen=True)
class SineYaw(YawPolicy):
    """psi = A sin(w t) + c: a yawing reference with a closed-form rate (test-local)."""

    amp: float = 1.2
    w: float = 0.7
    c: float = 0.3

    def yaw(self, t, vel, acc):
        t = np.asarray(t, dtype=float)
        return self.amp * np.sin(self.w * t) + self.c, self.amp * self.w * np.cos(self.w * t)


def dynamics(x, u, g=G):
    """Eq. (1) without disturbance: the nonlinear model, written out independently here."""
    q = x[6:10] / np.linalg.norm(x[6:10])
    w, a, b, c = q
    z_b = np.array([2 * (w * b + a * c), 2 * (b * c - w * a), w * w - a * a - b * b + c * c])
    wx, wy, wz = u[1:4]
    qdot = 0.5 * np.array(
        [-a * wx - b * wy - c * wz, w * wx - c * wy + b * wz, c * wx + w * wy - a * wz, -b * wx + a * wy + w * wz]
    )
    return np.concatenate([x[3:6], -g * np.array([0, 0, 1.0]) + u[0] * z_b, qdot])


@pytest.mark.parametrize("yaw", [ConstantYaw(0.0), SineYaw()], ids=["yaw0", "yawing"])
def test_open_loop_flatness_reproduces_reference(yaw):
    """Integrating U*(t) through eq. (1) from X*(0) retraces the reference within 1 mm over 16 s."""
    ref = Reference(Viviani(), yaw)

    def u_star(t):
        return nominal_trajectory(ref.sample(np.array([t])), G).u[0]

    x0 = nominal_trajectory(ref.sample(np.array([0.0])), G).x[0]
    sol = solve_ivp(
        lambda t, x: dynamics(x, u_star(t)), (0, 16), x0, method="DOP853", rtol=1e-10, atol=1e-10, dense_output=True
    )
    ts = np.linspace(0, 16, 161)
    xs = sol.sol(ts).T
    err = np.linalg.norm(xs[:, 0:3] - ref.sample(ts).pos, axis=1)
    assert err.max() < 1e-3
    # and the attitude too: the integrated quaternion stays on the nominal one (up to sign)
    q_nom = nominal_trajectory(ref.sample(ts), G).q
    dots = np.abs(np.einsum("ij,ij->i", xs[:, 6:10] / np.linalg.norm(xs[:, 6:10], axis=1, keepdims=True), q_nom))
    assert np.all(dots > 1 - 1e-8)


def test_body_rates_match_finite_differences_of_rotation():
    """Eqs. (12), (13), (16) equal vee(R^T R_dot) from central differences of R*(t) on a yawing reference."""
    ref = Reference(Viviani(), SineYaw())
    t = np.linspace(0.5, 15.5, 31)
    h = 1e-5
    r_plus = quat.quat_to_rot(nominal_trajectory(ref.sample(t + h), G).q)
    r_minus = quat.quat_to_rot(nominal_trajectory(ref.sample(t - h), G).q)
    r_0 = quat.quat_to_rot(nominal_trajectory(ref.sample(t), G).q)
    r_dot = (r_plus - r_minus) / (2 * h)
    omega_fd = quat.vee(np.einsum("nji,njk->nik", r_0, r_dot))
    omega = nominal_trajectory(ref.sample(t), G).omega
    assert np.abs(omega).max() > 0.5  # the reference really yaws
    np.testing.assert_allclose(omega, omega_fd, atol=1e-7, rtol=0)


def test_viviani_nominal_figures_match_field_notes():
    """tau* in 9.68-9.98 m/s^2 and peak |w_x|, |w_y| ~ 0.050 rad/s, w_z up to ~3 mrad/s (field.md)."""
    ref = Reference(Viviani())
    nom = nominal_trajectory(ref.sample(np.linspace(0, 16, 3201)), G)
    assert 9.66 < nom.tau.min() < 9.69 and 9.97 < nom.tau.max() < 9.99
    peak = np.abs(nom.omega).max(axis=0)
    assert 0.049 < peak[0] < 0.051 and 0.049 < peak[1] < 0.051
    assert 0.002 < peak[2] < 0.004
    # yaw held at zero: the body x axis has no world-y component
    r = quat.quat_to_rot(nom.q)
    np.testing.assert_allclose(r[:, 1, 0], 0.0, atol=1e-12)


def test_quaternion_series_is_continuous_in_sign():
    """A full turn of yaw takes q* through w = 0: the series must not jump to -q."""

    @dataclass(frozen=True)
    class Spin(YawPolicy):
        def yaw(self, t, vel, acc):
            return 2 * np.pi * t / 8.0, np.full_like(t, 2 * np.pi / 8.0)

    ref = Reference(Viviani(), Spin())
    nom = nominal_trajectory(ref.sample(np.linspace(0, 16, 1601)), G)
    dots = np.einsum("ij,ij->i", nom.q[1:], nom.q[:-1])
    assert dots.min() > 0.99
    assert nom.q[:, 0].min() < -0.5  # it did pass through the other hemisphere


def test_linearisation_matches_finite_difference_jacobian():
    """A(t), B(t) of eq. (17) against central differences of eq. (1) (NOTES.md items 2-3)."""
    ref = Reference(Viviani(), SineYaw())
    t = np.array([0.0, 3.3, 7.1, 12.9])
    nom = nominal_trajectory(ref.sample(t), G)
    a, b = linearize(nom.x, nom.u)

    def f_raw(x, u):  # eq. (1) without renormalising q: the Jacobian is taken in R^10
        w, qa, qb, qc = x[6:10]
        z_b = np.array([2 * (w * qb + qa * qc), 2 * (qb * qc - w * qa), w * w - qa * qa - qb * qb + qc * qc])
        return np.concatenate([x[3:6], -G * np.array([0, 0, 1.0]) + u[0] * z_b, 0.5 * quat.xi_matrix(x[6:10]) @ u[1:4]])

    eps = 1e-6
    for k in range(len(t)):
        x, u = nom.x[k], nom.u[k]
        a_fd = np.column_stack([(f_raw(x + eps * e, u) - f_raw(x - eps * e, u)) / (2 * eps) for e in np.eye(10)])
        b_fd = np.column_stack([(f_raw(x, u + eps * e) - f_raw(x, u - eps * e)) / (2 * eps) for e in np.eye(4)])
        np.testing.assert_allclose(a[k], a_fd, atol=1e-7)
        np.testing.assert_allclose(b[k], b_fd, atol=1e-7)
        # the paper's form of the velocity row: 2 tau* A_v with A_v = [W J3, -Q]
        qw, qx, qy, qz = x[6:10]
        w_mat = np.array([[qw, -qz, qy], [qz, qw, -qx], [-qy, qx, qw]])
        j3 = np.array([[0, 0, 1], [0, -1, 0], [1, 0, 0]])
        a_v = np.column_stack([w_mat @ j3, -np.array([-qx, -qy, -qz])])
        np.testing.assert_allclose(a[k, 3:6, 6:10], 2 * u[0] * a_v, atol=1e-12)


@dataclass(frozen=True)
class _Drop(PositionPath):
    """A path whose acceleration reaches -g at t = 1 s (free fall)."""

    duration: float = 2.0

    def derivatives(self, t):
        t = np.asarray(t, dtype=float)
        z = np.zeros_like(t)
        acc = np.stack([z, z, -G * np.exp(-((t - 1.0) ** 2) * 20)], -1)
        pos = np.stack([z, z, z], -1)
        return pos, pos, acc, pos, pos


@dataclass(frozen=True)
class _Sideways(PositionPath):
    """A path whose thrust must point along y_C (a 90 degree roll) at t = 1 s."""

    duration: float = 2.0

    def derivatives(self, t):
        t = np.asarray(t, dtype=float)
        z = np.zeros_like(t)
        bump = np.exp(-((t - 1.0) ** 2) * 20)
        acc = np.stack([z, 30.0 * bump, -G * bump], -1)
        pos = np.stack([z, z, z], -1)
        return pos, pos, acc, pos, pos


def test_free_fall_reference_is_refused_with_time():
    with pytest.raises(InfeasibleReference, match=r"t = 0\.9[0-9]{2} s.*free fall"):
        nominal_trajectory(Reference(_Drop()).sample(np.linspace(0, 2, 201)), G)


def test_heading_singularity_is_refused_with_time():
    with pytest.raises(InfeasibleReference, match=r"t = 0\.9[0-9]{2} s.*singular"):
        nominal_trajectory(Reference(_Sideways()).sample(np.linspace(0, 2, 201)), G)


def test_limits_refuse_too_fast_reference():
    """The Viviani curve flown 2x faster: tau* 9.52-10.71 m/s^2, |w_x|, |w_y| up to ~0.41 rad/s."""
    fast = Reference(Viviani(omega=np.pi / 2, duration=8.0))
    nom = nominal_trajectory(fast.sample(np.linspace(0, 8, 1601)), G)
    with pytest.raises(
        InfeasibleReference, match=r"thrust 10\.4[0-9] m/s\^2 is outside the usable band \[5\.60, 10\.40\]"
    ):
        check_feasible(nom, (5.0, 11.0), (4.0, 4.0, 2.0), margin=0.8)  # usable band [5.6, 10.4]
    with pytest.raises(InfeasibleReference, match="body rate w_[xy]"):
        check_feasible(nom, (0.5, 40.0), (0.3, 0.3, 2.0), margin=1.0)
    check_feasible(nom, (0.5, 40.0), (4.0, 4.0, 2.0), margin=0.8)  # feasible for a capable vehicle
