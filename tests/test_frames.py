"""Frame conversions against the MAVLink definitions, hand-built rotation matrices and round trips."""

from __future__ import annotations

import numpy as np
import pytest

from gameflight import frames
from gameflight.core.quat import quat_exp_step, quat_from_yaw, quat_normalize, quat_to_rot, yaw_of


def _same_attitude(a, b, tol=1e-12):
    """q and -q are the same attitude."""
    a, b = np.asarray(a), np.asarray(b)
    return min(np.max(np.abs(a - b)), np.max(np.abs(a + b))) < tol


def _random_quats(n, seed=0):
    rng = np.random.default_rng(seed)
    return quat_normalize(rng.normal(size=(n, 4)))


def test_world_vectors_follow_mavros():
    # east 1, north 2, up 3 -> north 2, east 1, down -3
    assert np.allclose(frames.enu_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    assert np.allclose(frames.ned_to_enu([2.0, 1.0, -3.0]), [1.0, 2.0, 3.0])
    # flying north in ENU is +x in NED; climbing is -z in NED
    assert np.allclose(frames.enu_to_ned([0.0, 1.0, 0.0]), [1.0, 0.0, 0.0])
    assert np.allclose(frames.enu_to_ned([0.0, 0.0, 1.0]), [0.0, 0.0, -1.0])
    # the matrix constant is a proper rotation
    assert np.isclose(np.linalg.det(frames.R_NED_ENU), 1.0)
    assert np.allclose(quat_to_rot(frames.Q_NED_ENU), frames.R_NED_ENU)
    assert np.allclose(quat_to_rot(frames.Q_FLU_FRD), frames.R_FRD_FLU.T)


def test_body_vectors_and_rates():
    # omega_frd = (p, -q, -r)
    assert np.allclose(frames.flu_to_frd([0.1, 0.2, 0.3]), [0.1, -0.2, -0.3])
    # a positive FRD roll rate (right wing down) is a positive FLU x rate
    assert frames.frd_to_flu([0.5, 0.0, 0.0])[0] == pytest.approx(0.5)
    # a positive FRD yaw rate (clockwise from above) is a negative FLU z rate
    assert frames.frd_to_flu([0.0, 0.0, 0.5])[2] == pytest.approx(-0.5)
    # thrust axis: FLU +z is FRD -z
    assert np.allclose(frames.flu_to_frd([0.0, 0.0, 1.0]), [0.0, 0.0, -1.0])


def test_level_north_in_ned_is_yaw_90_in_enu():
    q_enu_flu = frames.q_ned_frd_to_enu_flu(np.array([1.0, 0.0, 0.0, 0.0]))
    assert _same_attitude(q_enu_flu, quat_from_yaw(np.pi / 2))
    assert yaw_of(q_enu_flu) == pytest.approx(np.pi / 2)
    # the sign chosen in frames maps it back to exactly +identity
    assert np.allclose(frames.q_enu_flu_to_ned_frd(quat_from_yaw(np.pi / 2)), [1, 0, 0, 0])


def test_facing_east_in_ned_is_identity_in_enu():
    # yaw +90 deg about NED down = heading east
    q_ned_frd = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
    assert _same_attitude(frames.q_ned_frd_to_enu_flu(q_ned_frd), [1.0, 0.0, 0.0, 0.0])


def test_right_roll_30_deg_by_hand():
    """30 deg right roll facing north: q_ned_frd = [cos 15, sin 15, 0, 0] (MAVLink: roll about FRD x)."""
    a = np.radians(30.0)
    q_ned_frd = np.array([np.cos(a / 2), np.sin(a / 2), 0.0, 0.0])
    r = quat_to_rot(frames.q_ned_frd_to_enu_flu(q_ned_frd))  # columns: body x, y, z in ENU
    # nose still north; left wing (FLU +y) points west and up; thrust axis leans east
    assert np.allclose(r[:, 0], [0.0, 1.0, 0.0])
    assert np.allclose(r[:, 1], [-np.cos(a), 0.0, np.sin(a)])
    assert np.allclose(r[:, 2], [np.sin(a), 0.0, np.cos(a)])
    # the same from the NED side: right wing (FRD +y) points east and down
    r_ned = quat_to_rot(q_ned_frd)
    assert np.allclose(r_ned[:, 1], [0.0, np.cos(a), np.sin(a)])


def test_pymavlink_euler_reads_our_quaternion_as_mavlink_means_it():
    """pymavlink's own Quaternion (q1..q4 = w, x, y, z as in ATTITUDE_QUATERNION) gives roll, pitch, yaw in NED/FRD."""
    from pymavlink.quaternion import Quaternion

    roll, pitch, yaw_enu = np.radians([20.0, -10.0, 30.0])
    # build the ENU/FLU attitude: yaw about world z, then pitch, then roll about body axes (FLU)
    qz = np.array([np.cos(yaw_enu / 2), 0, 0, np.sin(yaw_enu / 2)])
    # FLU pitch about +y (left) is nose down; FRD pitch is about +y (right): nose up = -pitch_flu
    qy = np.array([np.cos(-pitch / 2), 0, np.sin(-pitch / 2), 0])
    # FLU roll about +x (forward) = FRD roll about +x
    qx = np.array([np.cos(roll / 2), np.sin(roll / 2), 0, 0])
    from gameflight.core.quat import quat_mul

    q_enu_flu = quat_mul(quat_mul(qz, qy), qx)
    q_ned_frd = frames.q_enu_flu_to_ned_frd(q_enu_flu)
    euler = Quaternion(list(q_ned_frd)).euler  # [roll, pitch, yaw] in rad, MAVLink convention
    assert euler[0] == pytest.approx(roll, abs=1e-9)
    assert euler[1] == pytest.approx(pitch, abs=1e-9)
    assert euler[2] == pytest.approx(frames.yaw_enu_to_ned(yaw_enu), abs=1e-9)
    # and our own euler extraction agrees with pymavlink's
    assert np.allclose(frames.euler_ned_frd(q_ned_frd), euler, atol=1e-9)


def test_quaternion_matches_matrix_composition_vectorised():
    q = _random_quats(200, seed=1)
    q_ned = frames.q_enu_flu_to_ned_frd(q)
    assert q_ned.shape == (200, 4)
    expected = frames.R_NED_ENU @ quat_to_rot(q) @ frames.R_FRD_FLU.T
    assert np.allclose(quat_to_rot(q_ned), expected, atol=1e-12)
    assert np.allclose(np.linalg.norm(q_ned, axis=1), 1.0)


def test_thrust_axis_in_world_agrees():
    q = _random_quats(50, seed=2)
    z_enu = quat_to_rot(q)[:, :, 2]  # FLU +z in ENU
    down_frd_in_ned = quat_to_rot(frames.q_enu_flu_to_ned_frd(q))[:, :, 2]  # FRD +z in NED
    assert np.allclose(frames.enu_to_ned(z_enu), -down_frd_in_ned, atol=1e-12)


def test_round_trips():
    rng = np.random.default_rng(3)
    v = rng.normal(size=(100, 3))
    assert np.allclose(frames.ned_to_enu(frames.enu_to_ned(v)), v)
    assert np.allclose(frames.frd_to_flu(frames.flu_to_frd(v)), v)
    q = _random_quats(100, seed=4)
    assert np.allclose(frames.q_ned_frd_to_enu_flu(frames.q_enu_flu_to_ned_frd(q)), q)
    yaw = rng.uniform(-np.pi, np.pi, size=100)
    assert np.allclose(frames.yaw_ned_to_enu(frames.yaw_enu_to_ned(yaw)), yaw)


def test_continuity_is_preserved():
    """A fixed sign convention: a continuous series of q stays continuous after conversion."""
    q = np.array([quat_from_yaw(y) for y in np.linspace(0, 2 * np.pi, 50)])
    q_ned = frames.q_enu_flu_to_ned_frd(q)
    assert np.all(np.einsum("ij,ij->i", q_ned[1:], q_ned[:-1]) > 0.9)


def test_yaw_conversion_and_wrapping():
    assert frames.yaw_enu_to_ned(0.0) == pytest.approx(np.pi / 2)  # facing east
    assert frames.yaw_enu_to_ned(np.pi / 2) == pytest.approx(0.0)  # facing north
    assert frames.yaw_enu_to_ned(np.pi) == pytest.approx(-np.pi / 2)  # facing west
    assert frames.yaw_enu_to_ned(-np.pi / 2) == pytest.approx(np.pi)  # south, wrapped into (-pi, pi]
    yaw = np.linspace(-np.pi + 1e-6, np.pi, 37)
    got = frames.yaw_enu_to_ned(yaw)
    assert np.all(got > -np.pi) and np.all(got <= np.pi)
    # against the quaternions' own yaw (level attitudes)
    assert np.allclose(yaw_of(frames.q_enu_flu_to_ned_frd(quat_from_yaw(yaw))), got, atol=1e-12)


def test_body_rate_kinematics_commute_with_the_conversion():
    """Rotating by omega_flu in ENU, then converting, equals converting, then rotating by omega_frd in NED."""
    q = _random_quats(20, seed=5)
    omega_flu = np.random.default_rng(6).normal(size=(20, 3))
    dt = 0.05
    lhs = frames.q_enu_flu_to_ned_frd(quat_exp_step(q, omega_flu, dt))
    rhs = quat_exp_step(frames.q_enu_flu_to_ned_frd(q), frames.flu_to_frd(omega_flu), dt)
    assert np.allclose(lhs, rhs, atol=1e-12)


def test_bad_shapes_raise():
    with pytest.raises(ValueError):
        frames.enu_to_ned([1.0, 2.0])
    with pytest.raises(ValueError):
        frames.q_enu_flu_to_ned_frd([1.0, 0.0, 0.0])
