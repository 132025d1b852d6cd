"""Schedule files and the controller of eq. (23)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gameflight.core.controller import CommandLimits, GameController
from gameflight.core.references import Reference
from gameflight.core.references.viviani import Viviani
from gameflight.core.schedule import Schedule
from gameflight.errors import ScheduleError
from gameflight.planner import plan_reference


@pytest.fixture(scope="module")
def sched():
    s, _ = plan_reference(
        Reference(Viviani(duration=4.0)), alpha=0.01, beta=math.inf, rate_hz=100.0, meta={"mission": "unit"}
    )
    return s


def test_round_trip_is_exact(sched, tmp_path):
    path = sched.save(tmp_path / "s.npz")
    back = Schedule.load(path)
    for name in ("t", "K", "x_nom", "u_nom"):
        np.testing.assert_array_equal(getattr(back, name), getattr(sched, name))
    assert back.meta == json.loads(json.dumps(sched.meta))
    assert back.meta["format"] == "gameflight-schedule" and back.meta["mission"] == "unit"
    assert back.meta["units"]["tau"] == "m/s^2"
    # the documented contract: plain numpy can read it without gameflight
    with np.load(path, allow_pickle=False) as raw:
        assert raw["K"].shape == (len(sched), 4, 10) and raw["x_nom"].shape == (len(sched), 10)
        assert json.loads(str(raw["meta"][()]))["alpha"] == 0.01


def test_save_leaves_no_partial_file_on_failure(sched, tmp_path, monkeypatch):
    target = tmp_path / "s.npz"

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", boom)
    with pytest.raises(OSError):
        sched.save(target)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("damage", ["missing", "notzip", "nometa", "badversion", "nan"])
def test_load_refuses_bad_files(sched, tmp_path, damage):
    path = tmp_path / "s.npz"
    if damage == "notzip":
        path.write_bytes(b"not a zip at all")
    elif damage == "nometa":
        np.savez(path, t=sched.t, K=sched.K, x_nom=sched.x_nom, u_nom=sched.u_nom)
    elif damage == "badversion":
        meta = dict(sched.meta, format_version=99)
        np.savez(path, t=sched.t, K=sched.K, x_nom=sched.x_nom, u_nom=sched.u_nom, meta=np.array(json.dumps(meta)))
    elif damage == "nan":
        k = sched.K.copy()
        k[3, 0, 0] = np.nan
        np.savez(path, t=sched.t, K=k, x_nom=sched.x_nom, u_nom=sched.u_nom, meta=np.array(json.dumps(sched.meta)))
    with pytest.raises(ScheduleError, match=str(path) if damage != "nan" else "NaN"):
        Schedule.load(path)


def test_interpolation_is_linear_between_samples(sched):
    i = 37
    tm = 0.5 * (sched.t[i] + sched.t[i + 1])
    k, x, u = sched.at(tm)
    np.testing.assert_allclose(k, 0.5 * (sched.K[i] + sched.K[i + 1]))
    np.testing.assert_allclose(u, 0.5 * (sched.u_nom[i] + sched.u_nom[i + 1]))
    assert abs(np.linalg.norm(x[6:10]) - 1) < 1e-15
    k0, _, _ = sched.at(-1.0)
    ke, _, _ = sched.at(1e9)
    np.testing.assert_array_equal(k0, sched.K[0])
    np.testing.assert_array_equal(ke, sched.K[-1])


def test_controller_on_the_nominal_returns_the_nominal_input(sched):
    ctrl = GameController(sched)
    for i in (0, 50, 200):
        x = sched.x_nom[i]
        cmd = ctrl.command(sched.t[i], x[0:3], x[3:6], x[6:10])
        np.testing.assert_allclose(cmd.as_vector(), sched.u_nom[i], atol=1e-12)
        # -q is the same attitude: the controller flips it into q*'s hemisphere
        cmd2 = ctrl.command(sched.t[i], x[0:3], x[3:6], -x[6:10])
        np.testing.assert_allclose(cmd2.as_vector(), sched.u_nom[i], atol=1e-12)


def test_controller_is_u_star_minus_k_e(sched):
    ctrl = GameController(sched)
    i = 120
    x = sched.x_nom[i]
    e = np.array([0.1, -0.2, 0.05, 0.3, 0.0, -0.1, 0.01, 0.02, -0.01, 0.0])
    q = x[6:10] + e[6:10]
    cmd = ctrl.command(sched.t[i], x[0:3] + e[0:3], x[3:6] + e[3:6], q)
    np.testing.assert_allclose(cmd.as_vector(), sched.u_nom[i] - sched.K[i] @ e, atol=1e-12)
    # a position error to the +x side makes the vehicle pitch so as to accelerate towards -x
    tau, omega = ctrl.command(sched.t[i], x[0:3] + np.array([0.5, 0, 0]), x[3:6], x[6:10])
    assert omega[1] < sched.u_nom[i, 2]


def test_limits_clip_and_count(sched):
    lim = CommandLimits(tau_min=1.0, tau_max=12.0, omega_max=(0.5, 0.5, 0.2))
    ctrl = GameController(sched, limits=lim)
    x = sched.x_nom[0]
    tau, omega = ctrl.command(0.0, x[0:3] + np.array([5.0, 5.0, -5.0]), x[3:6], x[6:10])
    assert 1.0 <= tau <= 12.0 and np.all(np.abs(omega) <= [0.5, 0.5, 0.2])
    assert ctrl.saturation_count == 1 and ctrl.last_saturated
    ctrl.command(0.0, x[0:3], x[3:6], x[6:10])
    assert ctrl.saturation_count == 1 and not ctrl.last_saturated


def test_vectorised_sample_equals_at(sched):
    """Schedule.sample (the plant's reference) is Schedule.at at every time, inside and outside the grid."""
    times = np.array([-0.5, 0.0, 0.013, 1.2345, sched.horizon - 1e-9, sched.horizon, sched.horizon + 2.0])
    x, u = sched.sample(times)
    for k, tk in enumerate(times):
        _, xk, uk = sched.at(float(tk))
        np.testing.assert_allclose(x[k], xk, rtol=0, atol=1e-14)
        np.testing.assert_allclose(u[k], uk, rtol=0, atol=1e-14)
