"""s* = 0: the forces along the normals alone carry the load (every cone closed to a ray).

Then every margin against slip is 1 (Eq. 24) and the exact optimum is s* = 0 with the forces
F_i = lambda_i n_i, lambda_i >= 0, of ``sum_i lambda_i n_i = -F_O``,
``sum_i lambda_i r_i x n_i = -M_O`` (6 equations in k unknowns).
"""

from __future__ import annotations

import numpy as np

__all__ = ["normal_only_solution"]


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
