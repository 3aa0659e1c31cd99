"""Dense LU factorisation with partial pivoting of a small square system, in plain Python floats:
:func:`lu_factor` and :func:`lu_solve`.

For the single-stance kernels (:mod:`forcedist.interior_scalar`'s 6 x 6 and 7 x 7 reduced
systems, :mod:`forcedist.dual_scalar`'s (7 + |W|)-square Newton systems), where one numpy call
on a matrix of this size costs more than the whole elimination in Python floats. Doolittle's
elimination with row pivoting::

    P K = L U,   L unit lower triangular, U upper triangular,

stored in one matrix (L below the diagonal, U on and above it) and the permutation as the
list of original row indices: row ``i`` of ``P K`` is row ``pivots[i]`` of ``K``. Solving
``K x = b`` is then ``L z = P b`` (forward) and ``U x = z`` (backward). The matrix is unitless
here; units are the caller's (x has the units of b over those of K).
"""

from __future__ import annotations

import math
from typing import NamedTuple

__all__ = ["LUFactors", "lu_factor", "lu_solve"]


class LUFactors(NamedTuple):
    """P K = L U of an n x n matrix K (module docstring)."""

    lu: list  # n rows of n floats: L (unit diagonal implied) below the diagonal, U on and above
    pivots: list  # row i of P K is row pivots[i] of K


def lu_factor(K) -> LUFactors | None:
    """The LU factors with partial pivoting of the square matrix ``K`` (a list of n rows of n
    floats; not modified), or None where it is singular: a zero or non-finite pivot (the largest
    |entry| left in a column is 0, inf or nan)."""
    n = len(K)
    A = [row[:] for row in K]
    piv = list(range(n))
    for j in range(n):
        p = j
        best = abs(A[j][j])
        for r in range(j + 1, n):
            v = abs(A[r][j])
            if v > best:
                p, best = r, v
        if best == 0.0 or not math.isfinite(best):
            return None
        if p != j:
            A[j], A[p] = A[p], A[j]
            piv[j], piv[p] = piv[p], piv[j]
        Aj = A[j]
        inv = 1.0 / Aj[j]
        for r in range(j + 1, n):
            Ar = A[r]
            f = Ar[j] * inv
            if f != 0.0:
                Ar[j] = f
                for c in range(j + 1, n):
                    Ar[c] -= f * Aj[c]
            else:
                Ar[j] = 0.0
    return LUFactors(A, piv)


def lu_solve(factors: LUFactors, rhs) -> list:
    """x (n floats) with K x = rhs, from the factors of :func:`lu_factor`: L z = P rhs forward,
    then U x = z backward. ``rhs`` is any sequence of n floats (not modified)."""
    A, piv = factors
    n = len(A)
    x = [rhs[p] for p in piv]
    for i in range(n):
        Ai = A[i]
        acc = x[i]
        for j in range(i):
            acc -= Ai[j] * x[j]
        x[i] = acc
    for i in range(n - 1, -1, -1):
        Ai = A[i]
        acc = x[i]
        for j in range(i + 1, n):
            acc -= Ai[j] * x[j]
        x[i] = acc / Ai[i]
    return x
