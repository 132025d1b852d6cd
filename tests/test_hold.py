"""The hold game's algebraic Riccati equation, solved with numpy (core/hold.solve_care), against scipy's solver."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import solve_continuous_are

from gameflight.core import game, hold
from gameflight.core.state import Q


def _reduced_hover(alpha: float, beta: float, yaw: float):
    x_h, _, (a, b) = hold.hover_linearization(np.array([1.0, -2.0, 1.5]), yaw, 9.81)
    n = a.shape[0]
    d = np.zeros(n)
    d[Q] = x_h[Q]
    u, _, _ = np.linalg.svd(d[:, None], full_matrices=True)
    t = u[:, 1:]
    return t.T @ a @ t, t.T @ b, np.eye(n - 1), game.game_weight(alpha, beta)


@pytest.mark.parametrize(
    "alpha, beta, yaw", [(0.01, math.inf, 0.0), (0.0005, 0.001, 0.7), (1.0, 2.0, -2.5), (1e-4, 1e-3, 3.1)]
)
def test_solve_care_is_what_scipy_solves(alpha, beta, yaw):
    """The shipped games' range of weights (s = 0.5 ... 9000): the same P as scipy.linalg.solve_continuous_are
    (Schur method, an independent algorithm) to 1e-12 of its scale, and the residual of the equation ~0."""
    a, b, q, s = _reduced_hover(alpha, beta, yaw)
    p_ref = solve_continuous_are(a, b, q, np.eye(b.shape[1]) / s)
    g = s * b @ b.T
    p = hold.solve_care(a, g, q)
    scale = np.abs(p_ref).max()
    assert np.abs(p - p_ref).max() <= 1e-12 * scale
    residual = a.T @ p + p @ a - p @ g @ p + q
    assert np.abs(residual).max() <= 1e-9 * scale
    assert np.all(np.linalg.eigvals(a - g @ p).real < 0)  # the stabilising solution


def test_solve_care_refuses_an_equation_without_a_stabilising_solution():
    """A mode that is neither controllable nor damped (an integrator B cannot reach, Q = 0 on it): eigenvalues on
    the imaginary axis, a LinAlgError (as scipy's), not a wrong P."""
    a = np.array([[0.0, 0.0], [0.0, -1.0]])
    b = np.array([[0.0], [1.0]])
    with pytest.raises(np.linalg.LinAlgError):
        hold.solve_care(a, b @ b.T, np.diag([0.0, 1.0]))


def test_an_alpha_whose_weight_underflows_is_refused_by_plan_with_exit_2(tmp_path):
    """Issue 22 item 9: ``alpha: 1e300`` was a LinAlgError traceback from the hold game; now exit 2, the reason, and
    no schedule written."""
    from conftest import ROOT, run_gameflight

    text = (ROOT / "missions" / "viviani.yaml").read_text().replace("alpha: 0.01 ", "alpha: 1e300 ")
    text = text.replace("../configs/vehicles/", f"{ROOT}/configs/vehicles/")
    mission = tmp_path / "huge_alpha.yaml"
    mission.write_text(text)
    res = run_gameflight("plan", mission, "-o", tmp_path / "s.npz")
    assert res.returncode == 2, res.stdout + res.stderr
    assert "no stabilising gains for alpha = 1e+300" in " ".join(res.stderr.split())
    assert "Traceback" not in res.stderr and not (tmp_path / "s.npz").exists()
