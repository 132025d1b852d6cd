"""Tolerances for comparing a result computed here with one recorded elsewhere (another numpy, scipy or BLAS).

Bit-for-bit equality holds only between two results computed in the same process and environment. A figure or
an array recorded in a file, a doc or a constant was computed by some build of numpy / scipy / OpenBLAS; the
same code on another build differs in the last bits, because BLAS kernels (and numpy's pairwise sums, which
follow the SIMD width) add in another order. Measured: the gain schedule of tests/data/schedule_v1_c6fcfc8.npz
re-planned with numpy 2.4.6, scipy 1.17.1 and OpenBLAS 0.3.31 differs by 3.2e-14 absolute, 3.2e-12 relative.

The closed loop carries such a difference into the flown figures without growing it much (a stable loop
damps it; the max error is a max over ticks). 1e-9 relative leaves more than two orders of magnitude above
what a rebuild does and is still far below what any change of the law does (a changed weight, step or sign
moves these figures in their 3rd to 6th digit).
"""

from __future__ import annotations

import numpy as np

#: relative tolerance for a figure or an array recorded by another library build
ACROSS_BUILDS_REL = 1e-9


def assert_close_across_builds(actual, recorded, *, rel: float = ACROSS_BUILDS_REL) -> None:
    """``actual`` equals ``recorded`` to ``rel`` relative to the largest magnitude of ``recorded`` (so entries
    near zero are judged on the array's scale, not their own)."""
    recorded = np.asarray(recorded, dtype=float)
    actual = np.asarray(actual, dtype=float)
    assert actual.shape == recorded.shape, (actual.shape, recorded.shape)
    scale = float(np.max(np.abs(recorded))) if recorded.size else 0.0
    np.testing.assert_allclose(actual, recorded, rtol=rel, atol=rel * scale)
