"""Stances of a few friction contacts (4 .. :data:`MAX_CONTACTS`, no cables, no force limits)
decided by one of their three-contact sub-stances, many stances at once:
:func:`solve_sub_stances`.

The certificates are those of :mod:`forcedist.dual_scalar` (read its module docstring), here
vectorised over the stances. For a dual wrench y (6,) with y . w >= 0 the Farkas bound over
ALL k contacts (:func:`forcedist.bounds.farkas_limits`)

    L(y) = min_i tau_i(y),   tau_i(y) = P_i room_i(y) / phi_i   (angle, Eq. 15)
                                     or P_i tan(room_i(y)) / mu_i  (friction)

is a lower bound on s*, and forces f in equilibrium give the upper bound U(f) = max_i
sigma_i(F_i) (:func:`forcedist.bounds.opening_demands`). A three-contact sub-stance S solved
exactly (:func:`forcedist.exact_vector.solve_vector`, the k = 3 batch kernel) gives forces on
its contacts (the others unloaded: equilibrium holds for the whole stance) and its KKT
multiplier y_S; where ``L(y_S) >= U(f) - 5e-8 max(1, U(f))`` over all k contacts the forces are
optimal, s* = U(f), with the ``"kkt"`` certificate (y_S, the sub-stance's cone multipliers,
zeros elsewhere). An infeasible sub-stance's separating wrench that passes the strict test over
all k contacts (y . w > 0, every A_i^T y in the dual of the real cone i: L = +inf) proves the
stance infeasible. Everything else is left ``UNDECIDED`` for the caller's interior point kernel.

Which sub-stances: ranked per stance by the minimum-norm equilibrium forces (the forces
f = -A^+ w of least sum_i |F_i|^2, :func:`min_norm_loads`): the contacts that carry most of
that load first (:func:`sub_stance_order`, the order of
:func:`forcedist.dual_scalar._sub_stance_order` vectorised). Round r solves the r-th ranked
sub-stance of every stance still undecided after round r - 1, in one call.

Checks, in the units of the inputs, per stance (the tests of
:func:`forcedist.exact.verify_certificate`, tighter; as :mod:`forcedist.dual_scalar`'s):
equilibrium residual <= 1e-10 of the load scale |F_O| + |M_O| / L, U(f) finite, every
lambda_i >= 0, the non-strict Farkas bound (y . w >= -1e-9 |y| |w|, L(y) >= U(f) - 5e-8
max(1, U(f))); infeasible: the strict separating test.
"""

from __future__ import annotations

from itertools import combinations
from typing import NamedTuple

import numpy as np

from forcedist.bounds import cone_angles, farkas_limits, opening_demands
from forcedist.errors import ShapeError
from forcedist.exact_vector import INFEASIBLE, OPTIMAL, UNDECIDED, solve_vector

__all__ = [
    "MAX_CONTACTS",
    "MIN_CONTACTS",
    "ROUNDS",
    "SubStanceSolution",
    "min_norm_loads",
    "solve_sub_stances",
    "spans_plane",
    "sub_stance_order",
]

#: The contact counts :func:`solve_sub_stances` takes.
MIN_CONTACTS = 4
MAX_CONTACTS = 6
#: Ranked sub-stances tried per stance by :func:`forcedist.batch.solve_batch`, by contact count
#: (0: the stage is skipped). Measured (stage and interior kernel timed apart on the same
#: stances, min of 4, CPU s, single-threaded BLAS, load 1.9-2.5; benchmarks/stance_families.py
#: seed 100 + k): k = 4, N = 2000, rounds 1 / 2 / 3 / 4 decide 44 / 63 / 66 / 67% (hard) and
#: 36 / 58 / 62 / 62% (standard) of the stances, the batch 1.06 / 1.09-1.20 / 0.93-1.14 / 1.12x
#: (hard) and 1.26 / 1.53-1.64 / 1.60-1.69 / 1.63x (standard) as fast as without the stage;
#: k = 5 (N = 1000) 0.95-1.02x, k = 6 (N = 500) 0.71-0.95x for 1 to 3 rounds: the interior
#: kernel's time falls far less than its share of stances (its steps with few stances left cost
#: the same), so the ~40 us a round costs each stance pays off only where most stances leave.
ROUNDS = {4: 2, 5: 0, 6: 0}
#: Tolerance of the Farkas bound against U(f), relative to max(1, U(f)) (as forcedist.dual_scalar).
BOUND_TOL = 5e-8
#: Equilibrium residual allowed, relative to the load scale (as forcedist.dual_scalar).
RESIDUAL_TOL = 1e-10


class SubStanceSolution(NamedTuple):
    """Output of :func:`solve_sub_stances` (arrays over N stances of k contacts; units of the
    inputs).

    Attributes:
        status: (N,) int, :data:`~forcedist.exact_vector.OPTIMAL` (KKT certificate checked over
            all contacts), :data:`~forcedist.exact_vector.INFEASIBLE` (a separating wrench
            checked over all contacts) or :data:`~forcedist.exact_vector.UNDECIDED` (the other
            fields NaN).
        opening_scale: (N,) s* = U(f).
        forces: (N, k, 3) contact forces, in equilibrium, zero off the sub-stance.
        cone_multipliers: (N, k) lambda_i >= 0 (0 off the sub-stance).
        dual_wrench: (N, 6) the KKT multiplier y at an optimum, the separating wrench where
            infeasible.
        lower: (N,) the non-strict Farkas bound L(y) over all k contacts at an optimum.
        sub_stance: (N, 3) the contacts of the sub-stance that decided (-1: none).
    """

    status: np.ndarray
    opening_scale: np.ndarray
    forces: np.ndarray
    cone_multipliers: np.ndarray
    dual_wrench: np.ndarray
    lower: np.ndarray
    sub_stance: np.ndarray


def solve_sub_stances(
    positions,
    normals,
    mu,
    priorities,
    force,
    moment,
    opening: str = "angle",
    rounds: int | None = None,
) -> SubStanceSolution:
    """The stances that one of their first ``rounds`` ranked three-contact sub-stances decides
    (module docstring).

    Args:
        positions: (N, k, 3) contact points; normals: (N, k, 3) unit normals; mu (N, k), every
            mu_i > 0; priorities (N, k) > 0; force, moment: (N, 3), the external wrench about
            the origin, not zero. :data:`MIN_CONTACTS` <= k <= :data:`MAX_CONTACTS`. Inputs
            must already be validated (:func:`forcedist.batch.solve_batch`).
        opening: ``"angle"`` (Eq. 15) or ``"friction"``.
        rounds: ranked sub-stances tried per stance (default :data:`ROUNDS` of k, at least 1).

    Returns:
        :class:`SubStanceSolution`; ``UNDECIDED`` stances must be solved another way.
    """
    positions = np.asarray(positions, dtype=float)
    normals = np.asarray(normals, dtype=float)
    mu = np.asarray(mu, dtype=float)
    P = np.asarray(priorities, dtype=float)
    force = np.asarray(force, dtype=float)
    moment = np.asarray(moment, dtype=float)
    Nst, k, _ = positions.shape
    if not MIN_CONTACTS <= k <= MAX_CONTACTS:
        raise ShapeError(
            f"solve_sub_stances takes {MIN_CONTACTS}..{MAX_CONTACTS} contacts, got {k}"
        )
    rounds = max(ROUNDS[k], 1) if rounds is None else int(rounds)
    status = np.full(Nst, UNDECIDED, dtype=np.int8)
    s_out = np.full(Nst, np.nan)
    forces = np.full((Nst, k, 3), np.nan)
    lam_out = np.full((Nst, k), np.nan)
    y_out = np.full((Nst, 6), np.nan)
    lower_out = np.full(Nst, np.nan)
    tri_out = np.full((Nst, 3), -1)
    if Nst == 0 or rounds <= 0:
        return SubStanceSolution(status, s_out, forces, lam_out, y_out, lower_out, tri_out)
    triples = np.array(list(combinations(range(k), 3)))
    wrench = np.concatenate([force, moment], axis=-1)
    centre = positions.mean(axis=1)
    spread = np.max(np.linalg.norm(positions - centre[:, None, :], axis=-1), axis=-1)
    load_scale = np.linalg.norm(force, axis=-1) + np.linalg.norm(moment, axis=-1) / np.maximum(
        spread, 1e-12
    )
    with np.errstate(all="ignore"):
        order = sub_stance_order(positions, force, moment)[:, :rounds]
        todo = np.arange(Nst)
        for r in range(min(rounds, order.shape[1])):
            if todo.size == 0:
                break
            tri = triples[order[todo, r]]  # (M, 3)
            rows = todo[:, None]
            pos3 = positions[rows, tri]
            ok3 = spans_plane(pos3)
            sub, tri, pos3 = todo[ok3], tri[ok3], pos3[ok3]
            rows = sub[:, None]
            vs = solve_vector(
                pos3,
                normals[rows, tri],
                mu[rows, tri],
                P[rows, tri],
                force[sub],
                moment[sub],
                opening,
            )
            # optima of the sub-stance: its forces (the others unloaded) and its y, checked
            # over all k contacts
            opt = vs.status == OPTIMAL
            g, tg = sub[opt], tri[opt]
            F = np.zeros((g.size, k, 3))
            F[np.arange(g.size)[:, None], tg] = vs.forces[opt]
            lam = np.zeros((g.size, k))
            lam[np.arange(g.size)[:, None], tg] = vs.cone_multipliers[opt]
            y = vs.dual_wrench[opt]
            res = (
                np.concatenate([F.sum(axis=1), np.cross(positions[g], F).sum(axis=1)], axis=-1)
                + wrench[g]
            )
            up = np.max(opening_demands(cone_angles(normals[g], F), mu[g], P[g], opening), axis=-1)
            low = farkas_limits(y, positions[g], normals[g], mu[g], P[g], opening)
            margin = np.sum(y * wrench[g], axis=-1)
            size = np.linalg.norm(y, axis=-1) * np.linalg.norm(wrench[g], axis=-1)
            low = np.where(margin >= -1e-9 * size, low, -np.inf)
            good = (
                (np.max(np.abs(res), axis=-1) <= RESIDUAL_TOL * load_scale[g])
                & np.isfinite(up)
                & (low >= up - BOUND_TOL * np.maximum(1.0, up))
                & np.all(lam >= 0.0, axis=-1)
            )
            d = g[good]
            status[d] = OPTIMAL
            s_out[d] = up[good]
            forces[d] = F[good]
            lam_out[d] = lam[good]
            y_out[d] = y[good]
            lower_out[d] = low[good]
            tri_out[d] = tg[good]
            # infeasible sub-stances: the separating wrench, strict test over all k contacts
            inf = vs.status == INFEASIBLE
            g, tg = sub[inf], tri[inf]
            y = vs.dual_wrench[inf]
            margin = np.sum(y * wrench[g], axis=-1)
            low = farkas_limits(y, positions[g], normals[g], mu[g], P[g], opening)
            good = (margin > 0.0) & (low == np.inf)
            d = g[good]
            status[d] = INFEASIBLE
            y_out[d] = y[good]
            tri_out[d] = tg[good]
            todo = todo[status[todo] == UNDECIDED]
    return SubStanceSolution(status, s_out, forces, lam_out, y_out, lower_out, tri_out)


def spans_plane(pos3) -> np.ndarray:
    """(M,) bool: the three contact points (M, 3, 3) span a plane, |(r2 - r1) x (r3 - r1)| >
    1e-12 l^2 with l the longest side (the test of :func:`forcedist.batch.solve_batch`'s
    validation of three-contact stances)."""
    r1, r2, r3 = pos3[:, 0], pos3[:, 1], pos3[:, 2]
    longest = np.max(np.linalg.norm(np.stack([r2 - r1, r3 - r2, r1 - r3], 1), axis=-1), axis=-1)
    area2 = np.linalg.norm(np.cross(r2 - r1, r3 - r1), axis=-1)
    return area2 > 1e-12 * np.maximum(longest, 1e-300) ** 2


def min_norm_loads(positions, force, moment) -> np.ndarray:
    """(N, k) |F_i| of the minimum-norm equilibrium forces (the least-squares solution of
    sum_i F_i = -F_O, sum_i r_i x F_i = -M_O, no cones): the vectorised
    :func:`forcedist.dual_scalar._min_norm_loads`, NaN for collinear contacts.

    About the centroid c (r_i' = r_i - c, M' = M_O - c x F_O) the normal matrix
    sum_i A_i A_i^T of A_i = [I; [r_i']x] is block diagonal, diag(k I, Q) with
    Q = sum_i (|r_i'|^2 I - r_i' r_i'^T), so F_i = -F_O / k + r_i' x (Q^{-1} M')."""
    k = positions.shape[1]
    c = positions.mean(axis=1)
    rel = positions - c[:, None, :]
    rr = np.sum(rel * rel, axis=(1, 2))
    Q = rr[:, None, None] * np.eye(3) - np.einsum("nka,nkb->nab", rel, rel)
    m = moment - np.cross(c, force)
    trace = np.trace(Q, axis1=1, axis2=2)
    regular = np.abs(np.linalg.det(Q)) > 1e-9 * trace**3
    Q[~regular] = np.eye(3)
    y = np.linalg.solve(Q, m[..., None])[..., 0]
    F = -force[:, None, :] / k + np.cross(rel, y[:, None, :])
    loads = np.linalg.norm(F, axis=-1)
    loads[~regular] = np.nan
    return loads


def sub_stance_order(positions, force, moment) -> np.ndarray:
    """(N, C(k, 3)) indices into the k-choose-3 sub-stances (lexicographic order of
    :func:`itertools.combinations`), the likeliest to prove the stance first: by decreasing sum
    of :func:`min_norm_loads` over the sub-stance's contacts, else (collinear contacts, a
    non-finite load) lexicographic; ties keep the lexicographic order (the order of
    :func:`forcedist.dual_scalar._sub_stance_order`)."""
    k = positions.shape[1]
    load = min_norm_loads(positions, force, moment)
    triples = np.array(list(combinations(range(k), 3)))
    score = load[:, triples].sum(axis=-1)  # (N, C)
    score[~np.all(np.isfinite(score), axis=-1)] = 0.0
    return np.argsort(-score, axis=-1, kind="stable")
