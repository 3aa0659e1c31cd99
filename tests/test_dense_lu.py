"""The plain-float LU of small systems (forcedist.dense_lu) against numpy's LAPACK solve.

Oracle: ``numpy.linalg.solve`` and the definition P K = L U rebuilt from the factors. Random
matrices (fixed seeds) of the sizes the kernels factor (6, 7, up to 12), badly scaled rows, a
matrix that needs row exchanges at every step (zero leading entries), and singular or non-finite
matrices (None). Tolerances relative to the condition number where it matters (stated per test).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from forcedist.dense_lu import LUFactors, lu_factor, lu_solve


def _rebuild(fac: LUFactors, n: int):
    """(P K, L U) as arrays from the factors."""
    A = np.array(fac.lu)
    L = np.tril(A, -1) + np.eye(n)
    U = np.triu(A)
    return L, U


@pytest.mark.parametrize("n", [1, 2, 6, 7, 9, 12])
def test_solves_random_systems_like_lapack(n):
    rng = np.random.default_rng(70 + n)
    for _ in range(20):
        K = rng.standard_normal((n, n))
        b = rng.standard_normal(n)
        fac = lu_factor(K.tolist())
        assert fac is not None
        x = np.array(lu_solve(fac, b.tolist()))
        ref = np.linalg.solve(K, b)
        cond = np.linalg.cond(K)
        assert np.max(np.abs(x - ref)) <= 1e-13 * cond * max(1.0, np.max(np.abs(ref)))
        assert np.max(np.abs(K @ x - b)) <= 1e-12 * np.max(np.abs(K)) * np.max(np.abs(x)) * n


@pytest.mark.parametrize("n", [3, 7])
def test_factors_are_a_row_permutation_of_the_matrix(n):
    rng = np.random.default_rng(80 + n)
    K = rng.standard_normal((n, n))
    original = [row[:] for row in K.tolist()]
    fac = lu_factor(original)
    assert original == K.tolist()  # the input is not modified
    assert sorted(fac.pivots) == list(range(n))
    L, U = _rebuild(fac, n)
    assert np.allclose(L @ U, K[fac.pivots], rtol=0, atol=1e-14 * n * np.max(np.abs(K)))
    # partial pivoting: every multiplier is at most 1 in magnitude
    assert np.max(np.abs(np.tril(np.array(fac.lu), -1))) <= 1.0


def test_zero_leading_entries_need_row_exchanges():
    # a permutation matrix times a diagonal: no step can use its diagonal entry
    K = [[0.0, 0.0, 3.0], [2.0, 0.0, 0.0], [0.0, -5.0, 0.0]]
    fac = lu_factor(K)
    assert fac is not None
    assert fac.pivots == [1, 2, 0]
    assert lu_solve(fac, [6.0, 4.0, 10.0]) == [2.0, -2.0, 2.0]


def test_badly_scaled_rows():
    rng = np.random.default_rng(91)
    K = rng.standard_normal((7, 7)) * (10.0 ** rng.uniform(-8, 8, 7))[:, None]
    b = K @ rng.standard_normal(7)
    x = np.array(lu_solve(lu_factor(K.tolist()), b.tolist()))
    ref = np.linalg.solve(K, b)
    assert np.max(np.abs(x - ref)) <= 1e-12 * np.linalg.cond(K) * np.max(np.abs(ref))


@pytest.mark.parametrize(
    "K",
    [
        [[1.0, 2.0], [2.0, 4.0]],  # rank one
        [[0.0, 0.0], [0.0, 0.0]],
        [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [0.0, 0.0, 0.0]],  # a zero row
        [[math.inf, 1.0], [1.0, 1.0]],
        [[math.nan, 1.0], [1.0, 1.0]],
    ],
)
def test_singular_or_non_finite_matrices_give_none(K):
    assert lu_factor(K) is None


def test_a_factorisation_solves_many_right_hand_sides():
    rng = np.random.default_rng(95)
    K = rng.standard_normal((6, 6))
    fac = lu_factor(K.tolist())
    B = rng.standard_normal((6, 4))
    X = np.column_stack([lu_solve(fac, B[:, j].tolist()) for j in range(4)])
    assert np.allclose(K @ X, B, rtol=0, atol=1e-12 * np.linalg.cond(K))
