"""Schedule format version 2 (augmented game) and the controller's integrator; version 1 unchanged."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from gameflight.core import quat
from gameflight.core.augment import Augmentation
from gameflight.core.controller import CommandLimits, GameController
from gameflight.core.references import Reference
from gameflight.core.references.hover import Hover
from gameflight.core.references.viviani import Viviani
from gameflight.core.schedule import Schedule
from gameflight.core.state import G_STANDARD
from gameflight.errors import ScheduleError
from gameflight.planner import plan_reference
from support.tolerances import assert_close_across_builds

G = G_STANDARD
LAG = (0.064, 0.064, 0.091)
#: written by gameflight at commit c6fcfc8 (before format version 2):
#: plan_reference(Reference(Viviani(duration=1.0)), alpha=0.01, beta=inf, rate_hz=50.0, meta={...}).save(...)
V1_FILE = Path(__file__).resolve().parent / "data" / "schedule_v1_c6fcfc8.npz"


@pytest.fixture(scope="module")
def sched_v2():
    s, _ = plan_reference(
        Reference(Viviani(duration=2.0)), alpha=0.01, beta=math.inf, rate_hz=100.0, integral=True, rate_lag=LAG
    )
    return s


def test_a_version_1_file_written_by_the_previous_code_loads_unchanged(tmp_path):
    old = Schedule.load(V1_FILE)
    assert old.meta["format_version"] == 1 and old.augmentation.empty and old.omega_nom is None
    assert old.K.shape == (51, 4, 10)
    # today's planner writes the same numbers: the same times exactly, the solution to rounding (the file was
    # written by another numpy / scipy / BLAS build, whose sums round otherwise: tests/support/tolerances.py)
    new, _ = plan_reference(Reference(Viviani(duration=1.0)), alpha=0.01, beta=math.inf, rate_hz=50.0)
    np.testing.assert_array_equal(new.t, old.t)
    for name in ("K", "x_nom", "u_nom"):
        assert_close_across_builds(getattr(new, name), getattr(old, name))
    assert new.meta["format_version"] == 1 and "augmentation" not in new.meta
    # the controller is eq. (23) on it, as before
    ctrl = GameController(old)
    i = 20
    x = old.x_nom[i]
    e = np.array([0.1, -0.2, 0.05, 0.3, 0.0, -0.1, 0.01, 0.02, -0.01, 0.0])
    cmd = ctrl.command(old.t[i], x[0:3] + e[0:3], x[3:6] + e[3:6], x[6:10] + e[6:10])
    np.testing.assert_allclose(cmd.as_vector(), old.u_nom[i] - old.K[i] @ e, atol=1e-12)
    # saving it again keeps version 1 and adds no array
    path = old.save(tmp_path / "again.npz")
    with np.load(path, allow_pickle=False) as raw:
        assert sorted(raw.files) == ["K", "meta", "t", "u_nom", "x_nom"]
        assert json.loads(str(raw["meta"][()]))["format_version"] == 1


def test_version_2_round_trip_and_layout(sched_v2, tmp_path):
    s = sched_v2
    assert s.meta["format_version"] == 2
    aug = s.augmentation
    assert aug == Augmentation(integral_weight=1.0, rate_lag_s=LAG)
    assert s.K.shape == (len(s), 4, 16) and s.omega_nom.shape == (len(s), 3)
    m = s.meta["augmentation"]
    assert m["blocks"] == ["integral", "rate_lag"] and m["rate_lag_s"] == list(LAG) and m["integral_weight"] == 1.0
    assert m["layout"][10:] == ["xi_x", "xi_y", "xi_z", "ewx_a", "ewy_a", "ewz_a"]
    # u_nom is the command at zero error: omega_c* = omega* + T omega*_dot (differs from omega* where omega* turns)
    assert np.abs(s.u_nom[:, 1:4] - s.omega_nom).max() > 1e-3
    from gameflight.core.flatness import nominal_trajectory

    nom = nominal_trajectory(Reference(Viviani(duration=2.0)).sample(s.t), G)
    np.testing.assert_array_equal(s.u_nom[:, 0], nom.tau)  # the thrust nominal is untouched
    np.testing.assert_array_equal(s.omega_nom, nom.omega)
    back = Schedule.load(s.save(tmp_path / "v2.npz"))
    for name in ("t", "K", "x_nom", "u_nom", "omega_nom"):
        np.testing.assert_array_equal(getattr(back, name), getattr(s, name))
    assert back.augmentation == aug
    with np.load(tmp_path / "v2.npz", allow_pickle=False) as raw:  # plain numpy reads it
        assert raw["K"].shape == (len(s), 4, 16) and raw["omega_nom"].shape == (len(s), 3)


def test_integral_only_schedule_has_no_omega_nom_and_keeps_u_nom():
    s, _ = plan_reference(Reference(Viviani(duration=1.0)), alpha=0.01, beta=math.inf, rate_hz=50.0, integral=0.5)
    v1, _ = plan_reference(Reference(Viviani(duration=1.0)), alpha=0.01, beta=math.inf, rate_hz=50.0)
    assert s.K.shape == (51, 4, 13) and s.omega_nom is None and s.augmentation.integral_weight == 0.5
    np.testing.assert_array_equal(s.u_nom, v1.u_nom)


@pytest.mark.parametrize(
    "damage", ["v2-without-augmentation", "v1-with-augmentation", "wrong-K", "lag-without-omega", "bad-blocks"]
)
def test_inconsistent_version_2_files_are_refused(sched_v2, tmp_path, damage):
    s = sched_v2
    meta = dict(s.meta)
    arrays = {"t": s.t, "K": s.K, "x_nom": s.x_nom, "u_nom": s.u_nom, "omega_nom": s.omega_nom}
    if damage == "v2-without-augmentation":
        del meta["augmentation"]
    elif damage == "v1-with-augmentation":
        meta["format_version"] = 1
    elif damage == "wrong-K":
        arrays["K"] = s.K[:, :, :13]
    elif damage == "lag-without-omega":
        del arrays["omega_nom"]
    elif damage == "bad-blocks":
        meta["augmentation"] = dict(meta["augmentation"], blocks=["integral", "thrust_lag"])
    path = tmp_path / "bad.npz"
    np.savez(path, meta=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(ScheduleError, match=str(path)):
        Schedule.load(path)


def test_augmented_controller_is_u_star_minus_k_e_a(sched_v2):
    s = sched_v2
    ctrl = GameController(s)
    i = 70
    x = s.x_nom[i]
    w_nom = s.omega_nom[i]
    # on the nominal, with xi = 0 and the measured rates on omega*, the command is u_nom
    cmd = ctrl.command(s.t[i], x[0:3], x[3:6], x[6:10], omega=w_nom)
    np.testing.assert_allclose(cmd.as_vector(), s.u_nom[i], atol=1e-12)
    e = np.array([0.1, -0.2, 0.05, 0.3, 0.0, -0.1, 0.01, 0.02, -0.01, 0.0])
    xi = np.array([0.02, -0.01, 0.03])
    dw = np.array([0.05, -0.1, 0.02])
    ctrl.xi = xi.copy()
    cmd = ctrl.command(s.t[i], x[0:3] + e[0:3], x[3:6] + e[3:6], x[6:10] + e[6:10], omega=w_nom + dw)
    np.testing.assert_allclose(cmd.as_vector(), s.u_nom[i] - s.K[i] @ np.concatenate([e, xi, dw]), atol=1e-12)
    np.testing.assert_allclose(ctrl.xi, xi + s.dt * e[0:3], rtol=1e-15)  # integrated after the command
    with pytest.raises(ValueError, match="measured body rates"):
        ctrl.command(s.t[i], x[0:3], x[3:6], x[6:10])


def test_integrator_clamps_freezes_while_saturated_and_resets():
    s, _ = plan_reference(
        Reference(Hover(position=(0.0, 0.0, 1.0), duration_s=2.0)),
        alpha=0.01,
        beta=math.inf,
        rate_hz=100.0,
        integral=True,
    )
    x = s.x_nom[0]
    ctrl = GameController(s, dt=0.01, integral_limit=0.05)
    for _ in range(100):  # 1 s at 0.2 m error: xi would reach 0.2 m s; clamped at 0.05
        ctrl.command(0.0, x[0:3] + np.array([0.2, -0.2, 0.0]), x[3:6], x[6:10])
    np.testing.assert_allclose(ctrl.xi, [0.05, -0.05, 0.0], atol=0)
    ctrl.reset()
    np.testing.assert_array_equal(ctrl.xi, 0.0)
    tight = CommandLimits(tau_min=9.0, tau_max=10.6, omega_max=(0.01, 0.01, 0.01))
    sat = GameController(s, limits=tight, dt=0.01)
    sat.command(0.0, x[0:3] + np.array([0.5, 0.0, 0.0]), x[3:6], x[6:10])  # asks for more than 0.01 rad/s
    assert sat.last_saturated and sat.integrator_frozen_count == 1
    np.testing.assert_array_equal(sat.xi, 0.0)  # conditional integration: frozen
    sat.command(0.0, x[0:3] + np.array([0.0, 0.0, 0.001]), x[3:6], x[6:10])  # a small error, not saturated
    assert not sat.last_saturated
    np.testing.assert_allclose(sat.xi, [0.0, 0.0, 0.01 * 0.001])


def _fly_hover_with_bias(sched, d_tau, lag=None, seconds=20.0, rate=100.0, sub=10):
    """Nonlinear hover plant (paper frames) under the controller at `rate` Hz; thrust is tau_cmd + d_tau,
    the body rates follow the command through a first-order lag `lag` (s per axis) or at once."""
    ctrl = GameController(sched, dt=1.0 / rate)
    p, v, q = np.zeros(3), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
    p[2] = 1.0
    p[0] = 0.3  # an initial error as well
    w = np.zeros(3)
    h = 1.0 / rate / sub
    for k in range(int(seconds * rate)):
        tau, wc = ctrl.command(k / rate, p, v, q, omega=w)
        for _ in range(sub):
            if lag is not None:
                w = w + h * (wc - w) / np.asarray(lag)
            else:
                w = wc
            v = v + h * ((tau + d_tau) * quat.z_body(q) - np.array([0.0, 0.0, G]))
            p = p + h * v
            q = quat.quat_exp_step(q, w, h)
    return p - sched.x_nom[0, 0:3], ctrl


@pytest.mark.parametrize("blocks", ["integral", "integral+lag"])
def test_integral_controller_removes_a_thrust_bias_in_a_nonlinear_flight(blocks):
    """-0.5 m/s^2 of thrust bias at hover: the 10-state game settles ~5 cm low, the integral schedule
    (driven through GameController, with the lag in the plant and the schedule for the second case)
    ends within 2 mm after 20 s."""
    ref = Reference(Hover(position=(0.0, 0.0, 1.0), duration_s=40.0))
    lag = LAG if "lag" in blocks else None
    plain, _ = plan_reference(ref, alpha=0.01, beta=math.inf, rate_hz=100.0)
    aug, _ = plan_reference(ref, alpha=0.01, beta=math.inf, rate_hz=100.0, integral=True, rate_lag=lag)
    err_plain, _ = _fly_hover_with_bias(plain, -0.5, lag)
    err_aug, ctrl = _fly_hover_with_bias(aug, -0.5, lag)
    assert err_plain[2] < -0.04
    assert np.abs(err_aug).max() < 2e-3
    # the integrator holds what cancels the bias: -K_tau,xi_z xi_z + d = 0
    assert aug.K[0][0, 12] * ctrl.xi[2] == pytest.approx(-0.5, rel=1e-2)


def test_lag_aware_schedule_flies_the_high_gain_game_where_the_plain_one_diverges():
    """The SITL plant with a 64 ms first-order rate lag, the Viviani curve with the paper's
    alpha = 0.0005, beta = 0.001, from 1.5 m off the start. Measured: the 10-state schedule
    diverges (155 m after 16 s); the lag-aware schedule (fed the plant's actual rates) converges,
    with a position error under 1.3 cm (rms 2.5 mm) after 4 s."""
    from gameflight.core.state import State
    from gameflight.sim.plant import Plant, PlantConfig

    lag = 0.064
    ref = Reference(Viviani())
    errors = {}
    for name, kw in (("plain", {}), ("lag-aware", {"rate_lag": (lag, lag, lag)})):
        s, _ = plan_reference(ref, alpha=0.0005, beta=0.001, rate_hz=200.0, **kw)
        plant = Plant(
            PlantConfig(rate_time_constant_s=lag),
            State(np.array([1.5, 0.0, 1.2]), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])),
        )
        ctrl = GameController(s)
        err = []
        for k in range(len(s) - 1):
            st = plant.state
            err.append(np.linalg.norm(st.p - s.x_nom[k, 0:3]))
            plant.step(ctrl.command(s.t[k], st.p, st.v, st.q, omega=plant.omega_body), s.dt)
        errors[name] = np.array(err)
    assert errors["plain"][-1] > 10.0
    late = errors["lag-aware"][800:]  # after 4 s
    assert late.max() < 0.015 and np.sqrt(np.mean(late**2)) < 0.004
