"""Matrix exponential of a stack of matrices, vectorised (scaling and squaring with Pade approximants).

Higham, "The scaling and squaring method for the matrix exponential revisited",
SIAM J. Matrix Anal. Appl. 26 (2005): the [m/m] Pade approximant is accurate to
double precision for ||A||_1 <= theta_m; larger norms are scaled by 2^-s and
squared back. One scaling serves the whole stack (the largest norm), so every
matrix is handled by the same few batched matmuls and one batched solve.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["expm_stack"]

_THETA = {
    3: 1.495585217958292e-2,
    5: 2.539398330063230e-1,
    7: 9.504178996162932e-1,
    9: 2.097847961257068,
    13: 5.371920351148152,
}
_PADE = {
    3: (120.0, 60.0, 12.0, 1.0),
    5: (30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0),
    7: (17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0),
    9: (17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0, 2162160.0, 110880.0, 3960.0, 90.0, 1.0),
}


def expm_stack(a: np.ndarray) -> np.ndarray:
    """exp(A) for A of shape (M, n, n) (or (n, n)), to double precision."""
    a = np.asarray(a, dtype=float)
    norm = float(np.abs(a).sum(axis=-2).max()) if a.size else 0.0
    eye = np.eye(a.shape[-1])
    if not math.isfinite(norm):
        return np.full_like(a, np.nan)
    if norm <= _TAYLOR_NORM:
        return _taylor(a, norm)
    for m in (3, 5, 7, 9):
        if norm <= _THETA[m]:
            return _pade(a, m, eye)
    s = max(0, math.ceil(math.log2(norm / _THETA[9])))
    r = _pade(a / 2.0**s, 9, eye)
    for _ in range(s):
        r = r @ r
    return r


#: ||A||_1 up to which a Taylor polynomial (degree 12 at most) is used instead of Pade
_TAYLOR_NORM = 0.35


def _taylor_degree(norm: float) -> int:
    """Smallest degree m in (4, 8, 12) whose truncation bound norm^(m+1)/(m+1)! is below 2^-53."""
    for m in (4, 8, 12):
        if norm ** (m + 1) / math.factorial(m + 1) < 1.1e-16:
            return m
    return 12


def _taylor(a: np.ndarray, norm: float) -> np.ndarray:
    """sum_{k<=m} A^k / k! by Paterson-Stockmeyer in blocks of A^4 (batched matmuls, no solve).

    The linear combinations c_k I + c_{k+1} A + c_{k+2} A^2 + c_{k+3} A^3 of all blocks are
    formed by one tensordot over the stacked powers, with the identity terms added on the
    diagonal only, so each matrix of the stack is touched a few times rather than per term.
    """
    m = _taylor_degree(norm)
    c = np.array([1.0 / math.factorial(k) for k in range(m + 1)])
    a2 = a @ a
    a3 = a2 @ a
    blocks = m // 4  # blocks of 4 coefficients: [0..3], [4..7], ...; c_m multiplies A^4 of the last
    coef = np.array([[c[4 * j + 1], c[4 * j + 2], c[4 * j + 3]] for j in range(blocks)])
    combos = np.tensordot(coef, np.stack([a, a2, a3]), axes=(1, 0))  # (blocks, M, n, n)
    diag = np.arange(a.shape[-1])
    for j in range(blocks):
        combos[j][..., diag, diag] += c[4 * j]
    a4 = a3 @ a
    r = c[m] * a4 + combos[blocks - 1]
    for j in range(blocks - 2, -1, -1):
        r = a4 @ r + combos[j]
    return r


def _pade(a: np.ndarray, m: int, eye: np.ndarray) -> np.ndarray:
    b = _PADE[m]
    a2 = a @ a
    powers = [eye, a2]
    for _ in range(2, (m + 1) // 2):
        powers.append(powers[-1] @ a2)
    u_inner = sum(b[2 * k + 1] * powers[k] for k in range(len(powers)))
    v = sum(b[2 * k] * powers[k] for k in range(len(powers)))
    u = a @ u_inner
    return np.linalg.solve(v - u, v + u)
