"""s* = 0: the forces along the normals alone carry the load (every cone closed to a ray).

Then every margin against slip is 1 (Eq. 24) and the exact optimum is s* = 0 with the forces
F_i = lambda_i n_i, lambda_i >= 0, of ``sum_i lambda_i n_i = -F_O``,
``sum_i lambda_i r_i x n_i = -M_O`` (6 equations in k unknowns).

:func:`normal_only_solution` is the test itself (vectorised over stances);
:func:`normal_only_excluded` is a plain-float screen of one stance that proves the test fails
(the load is not even in the span of the normal wrenches, the generic case for k < 6), ~10x
cheaper than the vectorised test on a single stance.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["EXCLUDED_DISTANCE", "normal_only_excluded", "normal_only_solution"]

#: :func:`normal_only_excluded` proves the s* = 0 test fails when the load's distance to the
#: span of the normal wrenches exceeds this, relative to the load: 1e5 x the test's own
#: residual tolerance (1e-11), far above the error of the distance computed here.
EXCLUDED_DISTANCE = 1e-6
#: A normal wrench whose part orthogonal to the previous ones is below this fraction of its norm
#: makes the span ill-conditioned: the screen then decides nothing.
_CONDITIONED = 1e-4


def normal_only_excluded(positions, normals, force, moment) -> bool:
    """True when ONE stance provably fails :func:`normal_only_solution` (so s* > 0); False when
    undecided (run the test).

    In the units of :func:`forcedist.units.scale_stances` (positions p_i = (r_i - c) / L about
    their mean c, L the largest |r_i - c|; the load w = (F_O, (M_O - c x F_O) / L)), the normal
    wrenches g_i = (n_i, p_i x n_i) span a subspace S of R^6; the test's forces
    F_i = lambda_i n_i give the residual ``sum_i lambda_i g_i + w``, which for any lambda is at
    least dist(-w, S). That distance is computed by modified Gram-Schmidt, each column
    orthogonalised twice; when it exceeds :data:`EXCLUDED_DISTANCE` |w| (and every column keeps
    at least :data:`_CONDITIONED` of its norm, so the basis is accurate) no lambda passes the
    test's residual bound 1e-11 |w|. Zero loads and near-dependent normal wrenches (parallel
    normals of a level stance, where s* = 0 is likely) return False.

    Args:
        positions, normals: (k, 3) sequences of floats (problem units, unit normals); k >= 6
            is always undecided (six normal wrenches generically span R^6).
        force, moment: (3,) sequences of floats, the load F_O and M_O about the origin.
    """
    k = len(positions)
    if k >= 6:
        return False  # six or more normal wrenches generically span R^6: nothing to exclude
    c0 = sum(r[0] for r in positions) / k
    c1 = sum(r[1] for r in positions) / k
    c2 = sum(r[2] for r in positions) / k
    rel = [(r[0] - c0, r[1] - c1, r[2] - c2) for r in positions]
    length = max(math.sqrt(a * a + b * b + c * c) for a, b, c in rel)
    if not length > 0.0 or not math.isfinite(length):
        return False
    f0, f1, f2 = force
    m0 = moment[0] - (c1 * f2 - c2 * f1)
    m1 = moment[1] - (c2 * f0 - c0 * f2)
    m2 = moment[2] - (c0 * f1 - c1 * f0)
    w = [f0, f1, f2, m0 / length, m1 / length, m2 / length]
    w_norm = math.sqrt(_dot6(w, w))
    if not w_norm > 0.0 or not math.isfinite(w_norm):
        return False
    basis: list[tuple[float, ...]] = []
    for (p0, p1, p2), (n0, n1, n2) in zip(rel, normals, strict=True):
        p0, p1, p2 = p0 / length, p1 / length, p2 / length
        g = (n0, n1, n2, p1 * n2 - p2 * n1, p2 * n0 - p0 * n2, p0 * n1 - p1 * n0)
        g_norm = math.sqrt(_dot6(g, g))
        g = _orthogonalised(g, basis)
        rest = math.sqrt(_dot6(g, g))
        if not rest >= _CONDITIONED * g_norm or not g_norm > 0.0:
            return False
        basis.append(tuple(a / rest for a in g))
    w = _orthogonalised(tuple(w), basis)
    return math.sqrt(_dot6(w, w)) > EXCLUDED_DISTANCE * w_norm


def _dot6(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4] + a[5] * b[5]


def _orthogonalised(g, basis):
    """g minus its projection on the orthonormal ``basis`` (modified Gram-Schmidt, twice)."""
    g0, g1, g2, g3, g4, g5 = g
    for _ in range(2):
        for q0, q1, q2, q3, q4, q5 in basis:
            d = g0 * q0 + g1 * q1 + g2 * q2 + g3 * q3 + g4 * q4 + g5 * q5
            g0, g1, g2 = g0 - d * q0, g1 - d * q1, g2 - d * q2
            g3, g4, g5 = g3 - d * q3, g4 - d * q4, g5 - d * q5
    return g0, g1, g2, g3, g4, g5


def normal_only_solution(positions, normals, wrench, tol: float = 1e-11):
    """The exact s* = 0 test: forces F_i = lambda_i n_i, lambda_i >= 0, in equilibrium.

    Solves ``sum_i lambda_i n_i = -F_O``, ``sum_i lambda_i r_i x n_i = -M_O`` by least squares
    (minimum norm; when the 6 x k matrix has rank k - 1, the one-parameter family is searched
    for a nonnegative member, the middle of the admissible interval). Accepted when the residual
    is below ``tol`` relative to the load and lambda >= 0.

    Returns:
        ``(ok (N,), lam (N, k))``.
    """
    r = np.asarray(positions, dtype=float)
    n = np.asarray(normals, dtype=float)
    w = np.asarray(wrench, dtype=float)
    G = np.concatenate([n, np.cross(r, n)], axis=-1).transpose(0, 2, 1)  # (N, 6, k)
    scale = np.linalg.norm(w, axis=-1) + 1e-300
    U, S, Vt = np.linalg.svd(G, full_matrices=False)  # (N,6,k), (N,k), (N,k,k)
    cutoff = 1e-10 * S[:, :1]
    inv = np.where(cutoff < S, 1.0 / np.where(cutoff < S, S, 1.0), 0.0)
    coeff = np.einsum("nji,nj->ni", U, -w) * inv
    lam = np.einsum("ni,nil->nl", coeff, Vt)
    rank = np.sum(cutoff < S, axis=-1)
    k = G.shape[-1]
    # one-dimensional family lam + t z (rank k - 1): pick the middle of {t : lam + t z >= 0}
    z = Vt[:, -1, :]
    family = rank == k - 1
    if np.any(family):
        with np.errstate(divide="ignore", invalid="ignore"):
            bounds = -lam / z
        lower = np.max(np.where(z > 0, bounds, -np.inf), axis=-1)
        upper = np.min(np.where(z < 0, bounds, np.inf), axis=-1)
        zero_z = np.abs(z) <= 1e-14
        ok_zero = np.all(~zero_z | (lam >= -1e-14 * scale[:, None]), axis=-1)
        good = family & (lower <= upper) & ok_zero
        t = np.where(
            np.isfinite(lower) & np.isfinite(upper),
            0.5 * (lower + upper),
            np.where(np.isfinite(lower), lower, np.where(np.isfinite(upper), upper, 0.0)),
        )
        t = np.where(good, t, 0.0)
        lam = lam + t[:, None] * z
    residual = np.linalg.norm(np.einsum("njk,nk->nj", G, lam) + w, axis=-1)
    ok = (residual <= tol * scale) & np.all(lam >= -1e-13 * scale[:, None], axis=-1)
    ok |= scale <= 1e-290  # zero load: all forces zero
    lam = np.maximum(lam, 0.0)
    return ok, lam
