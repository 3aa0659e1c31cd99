"""Exact margin against slip for many stances at once: arrays in, arrays out (the batch
dispatcher).

:func:`solve_batch` takes N stances of k contacts each as stacked arrays and returns a
:class:`BatchForceDistribution` of arrays. The pipeline, vectorised over the stances, each step
only on the stances the previous ones leave:

0. Units (:mod:`forcedist.units`): loads and priorities far from O(1) are brought to O(1) by
   exact powers of two; stances with a ``max_force`` or linear limits are solved without them
   first and, where the limits bind, again with them (:func:`_with_limits`).
1. k = 3 (no cable): the vectorised dual Newton of :mod:`forcedist.exact_vector` decides
   nearly every stance (s* = 0, the optimum with its KKT certificate, or a separating wrench).
2. s* = 0 exactly when the cones, closed to rays, already carry the load
   (:func:`forcedist.zero_opening.normal_only_solution`).
3. k = 4, every mu_i > 0 (no cable, no limits), batches of at least
   :data:`forcedist.sub_stances.MIN_STANCES` such stances: a three-contact sub-stance whose exact
   optimum (or separating wrench) proves the whole stance's over all k contacts, else Newton
   with every contact active from the best sub-stance
   (:func:`forcedist.sub_stances.solve_sub_stances`, the best-ranked three sub-stances of every
   stance solved at once by :mod:`forcedist.exact_vector`; the contact counts and rounds of
   :data:`forcedist.sub_stances.ROUNDS`, where it was measured faster).
4. The conic interior point kernel (:func:`forcedist.interior.solve_interior`): any k,
   cables, limits; the optimum with its KKT (or bracket) certificate, or a separating wrench.
5. The rest (the kernel's undecided stances: unbounded squeeze, stalls) by the general conic
   path and its KKT polish, one stance at a time
   (:func:`forcedist.polish.solve_general_polished`); their number is ``fallbacks``.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from forcedist.errors import ShapeError
from forcedist.opening import check_opening, intermediate_mu, margins_from_mu_star
from forcedist.problem import ContactProblem
from forcedist.units import scale_stances, unit_factors
from forcedist.zero_opening import normal_only_solution

__all__ = [
    "BatchForceDistribution",
    "margin_at_least",
    "solve_batch",
    "solve_problems",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BatchForceDistribution:
    """Results of :func:`solve_batch` for N stances of k contacts (problem frame of each stance).

    Attributes:
        feasible: (N,) bool, a solution exists inside the real cones.
        opening_scale: (N,) s* (NaN where infeasible); for ``bounded = False`` the infimum.
        forces: (N, k, 3) contact forces (NaN where infeasible), in exact equilibrium.
        margins: (N, k) margins against slip, Eq. (24) (NaN where infeasible).
        mu_star: (N, k) intermediate friction coefficients at s* (real mu where infeasible).
        bounded: (N,) False where the optimum lies at infinite squeeze.
        certified: (N,) True where the answer's certificate was checked: a kernel's KKT (or
            bracket) certificate at the optimum, a separating wrench where infeasible, the
            general path's polished KKT certificate; False where the general conic path
            decided alone (an unbounded squeeze, or a bracket wider than its promise).
        method: (N,) str array, ``"zero"`` (s* = 0), ``"newton"`` (forcedist.exact_vector),
            ``"interior"`` (forcedist.interior), ``"general"`` (the conic fallback),
            ``"sub_stance"`` (forcedist.sub_stances: a three-contact sub-stance's certificate,
            or the Newton with every contact active from one),
            ``"reselected"`` (limits: optimal forces of the relaxation
            inside the limits).
        dual_wrench: (N, 6) the certificate's wrench (NaN where none): at an optimum the KKT
            multiplier y of the equilibrium equations (A_i^T y = -lambda_i grad theta_i(F_i))
            or a strict Farkas wrench; where infeasible, the separating wrench (y . w > 0,
            A_i^T y in the dual of every real cone).
        cone_multipliers: (N, k) lambda_i of the KKT certificate (NaN elsewhere).
        fallbacks: number of stances that went to the general path.
        opening: ``"angle"`` or ``"friction"``.
        via_dual: (N,) bool, the stances decided by the 3-contact dual Newton
            (:mod:`forcedist.exact_vector`, tried first): optima, s* = 0, and infeasible
            stances with a separating wrench (checked in the original units).
    """

    feasible: np.ndarray
    opening_scale: np.ndarray
    forces: np.ndarray
    margins: np.ndarray
    mu_star: np.ndarray
    bounded: np.ndarray
    certified: np.ndarray
    method: np.ndarray
    dual_wrench: np.ndarray
    cone_multipliers: np.ndarray
    fallbacks: int
    opening: str
    via_dual: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.feasible.shape[0])


def _check_arrays(positions, normals, mu, force, moment, priorities, max_force):
    try:
        positions = np.asarray(positions, dtype=float)
        normals = np.asarray(normals, dtype=float)
        mu = np.asarray(mu, dtype=float)
        force = np.asarray(force, dtype=float)
        moment = np.asarray(moment, dtype=float)
    except (TypeError, ValueError) as e:
        raise ShapeError(f"batch inputs must be numeric arrays: {e}") from e
    if positions.ndim != 3 or positions.shape[2] != 3:
        raise ShapeError(f"positions must have shape (N, k, 3), got {positions.shape}")
    Nst, k, _ = positions.shape
    if normals.shape != (Nst, k, 3):
        raise ShapeError(f"normals must have shape {(Nst, k, 3)}, got {normals.shape}")
    if mu.shape != (Nst, k):
        raise ShapeError(f"mu must have shape {(Nst, k)}, got {mu.shape}")
    if force.shape != (Nst, 3) or moment.shape != (Nst, 3):
        raise ShapeError(
            f"force and moment must have shape {(Nst, 3)}, got {force.shape}, {moment.shape}"
        )
    P = np.ones((Nst, k)) if priorities is None else np.asarray(priorities, dtype=float)
    if P.shape != (Nst, k):
        raise ShapeError(f"priorities must have shape {(Nst, k)}, got {P.shape}")
    caps = np.full((Nst, k), np.inf) if max_force is None else np.asarray(max_force, dtype=float)
    caps = np.where(np.isnan(caps), np.inf, caps)
    if caps.shape != (Nst, k):
        raise ShapeError(f"max_force must have shape {(Nst, k)}, got {caps.shape}")
    return positions, normals, mu, force, moment, P, caps


def solve_batch(
    positions,
    normals,
    mu,
    force,
    moment,
    priorities=None,
    max_force=None,
    opening: str = "angle",
    validate: bool = True,
    use_dual: bool = True,
    limit_matrices=None,
    limit_bounds=None,
    use_sub_stances: bool = True,
) -> BatchForceDistribution:
    """Exact s*, forces and margins of N stances of k >= 2 contacts (see the module docstring).

    Args:
        positions: (N, k, 3) contact points; normals: (N, k, 3) (any length > 0);
        mu: (N, k) friction coefficients (0: cable / frictionless); force, moment: (N, 3) the
            external wrench about the origin of each stance's frame.
        priorities: (N, k) P_i > 0 (default 1); max_force: (N, k) normal-force limits
            (inf or NaN: none).
        opening: ``"angle"`` (Eq. 15) or ``"friction"``.
        validate: check every stance like :class:`~forcedist.problem.ContactProblem` does
            (bad stances raise the same named errors).
        use_dual: k = 3: try the dual Newton of :mod:`forcedist.exact_vector` first. False:
            the interior point kernel alone (an independent path: the tests' oracle for the
            dual Newton).
        limit_matrices, limit_bounds: linear force limits G F_i <= b per contact, shapes
            (N, k, m, 3) and (N, k, m) (problem frame, load units; padding rows all zero with
            b >= 0). Stances with limits or a ``max_force`` are solved without them first;
            where those optimal forces satisfy the limits they are the answer, else the
            least-squeeze optimal forces inside the limits at the same s*
            (:func:`forcedist.general.reselect_within_limits`), else (the limits bind) the
            general conic path with the KKT polish
            (:func:`forcedist.polish.solve_general_polished`).
        use_sub_stances: the contact counts of :data:`forcedist.sub_stances.ROUNDS` (k = 4),
            at least :data:`~forcedist.sub_stances.MIN_STANCES` such stances:
            try the stances' best-ranked three-contact sub-stances (and the Newton from them) first
            (:mod:`forcedist.sub_stances`; stances without cables and limits), True for
            every stance or an (N,) bool mask of the stances that may.
            False: straight to the interior point kernel (the tests' oracle). Stances with a
            ``max_force`` or linear limits never take this stage (nor does their relaxation).
    """
    opening = check_opening(opening)
    positions, normals, mu, force, moment, P, caps = _check_arrays(
        positions, normals, mu, force, moment, priorities, max_force
    )
    Nst, k, _ = positions.shape
    G_lim, b_lim = _check_limits(limit_matrices, limit_bounds, Nst, k)
    sub_ok = np.asarray(use_sub_stances, dtype=bool)
    if sub_ok.shape not in ((), (Nst,)):
        raise ShapeError(f"use_sub_stances must be a bool or shape ({Nst},), got {sub_ok.shape}")
    sub_ok = np.broadcast_to(sub_ok, (Nst,))
    if validate:
        _validate(positions, normals, mu, force, moment, P, caps)
    load_f, prio_f = unit_factors(positions, force, moment, P)
    if np.any(load_f != 1.0) or np.any(prio_f != 1.0):
        # loads and priorities over many decades: solved in units where both are O(1)
        res = solve_batch(
            positions,
            normals,
            mu,
            force / load_f[:, None],
            moment / load_f[:, None],
            P / prio_f[:, None],
            caps / load_f[:, None],
            opening,
            False,
            use_dual,
            G_lim,
            None if b_lim is None else b_lim / load_f[:, None, None],
            sub_ok,
        )
        return BatchForceDistribution(
            res.feasible,
            res.opening_scale * prio_f,
            res.forces * load_f[:, None, None],
            res.margins,
            res.mu_star,
            res.bounded,
            res.certified,
            res.method,
            res.dual_wrench / load_f[:, None],
            res.cone_multipliers * prio_f[:, None],
            res.fallbacks,
            res.opening,
            res.via_dual,
        )
    limited = np.any(np.isfinite(caps), axis=-1)
    if G_lim is not None:
        limited |= np.any(np.any(G_lim != 0, axis=-1) | (b_lim < 0), axis=(1, 2))
    if np.any(limited):
        relaxed = solve_batch(
            positions,
            normals,
            mu,
            force,
            moment,
            P,
            None,
            opening,
            False,
            use_dual,
            use_sub_stances=sub_ok & ~limited,
        )
        return _with_limits(
            relaxed,
            positions,
            normals,
            mu,
            force,
            moment,
            P,
            caps,
            G_lim,
            b_lim,
            limited,
            use_dual,
        )
    normals = normals / np.linalg.norm(normals, axis=-1, keepdims=True)
    pos_s, _F_s, _M_s, w_s, _centre, _length, load = scale_stances(positions, force, moment)
    zero_load = ~np.any(force != 0, axis=-1) & ~np.any(moment != 0, axis=-1)

    feasible = np.zeros(Nst, dtype=bool)
    s_out = np.full(Nst, np.nan)
    forces = np.full((Nst, k, 3), np.nan)  # scaled by the load until the end
    bounded = np.ones(Nst, dtype=bool)
    certified = np.zeros(Nst, dtype=bool)
    method = np.full(Nst, "general", dtype=object)
    dual = np.full((Nst, 6), np.nan)
    lam_out = np.full((Nst, k), np.nan)
    via_dual = np.zeros(Nst, dtype=bool)
    friction = np.all(mu > 0, axis=-1)
    # 1. k = 3: the vectorised dual Newton (forcedist.exact_vector) decides most stances,
    # s* = 0 and the closed-form infeasible ones included
    if use_dual and k == 3:
        vi = np.nonzero(friction & ~zero_load)[0]
        if vi.size:
            from forcedist.exact_vector import INFEASIBLE, OPTIMAL, ZERO, solve_vector

            vs = solve_vector(
                positions[vi], normals[vi], mu[vi], P[vi], force[vi], moment[vi], opening
            )
            found = (vs.status == OPTIMAL) | (vs.status == ZERO)
            g = vi[found]
            feasible[g] = True
            s_out[g] = vs.opening_scale[found]
            forces[g] = vs.forces[found] / load[g, None, None]
            certified[g] = True
            method[g] = np.where(vs.status[found] == ZERO, "zero", "newton")
            lam_out[g] = vs.cone_multipliers[found]
            dual[g] = vs.dual_wrench[found]
            # infeasible: the separating wrench, checked by solve_vector in the units of the
            # inputs
            g_inf = vi[vs.status == INFEASIBLE]
            certified[g_inf] = True
            method[g_inf] = "newton"
            dual[g_inf] = vs.dual_wrench[vs.status == INFEASIBLE]
            via_dual[np.concatenate([g, g_inf])] = True
    # 2. s* = 0: forces along the normals carry the load (forcedist.zero_opening)
    rest = np.nonzero(~certified)[0]
    if rest.size:
        ok_r, lam0 = normal_only_solution(pos_s[rest], normals[rest], w_s[rest])
        ok_r &= np.all(lam0 <= caps[rest] / load[rest, None] * (1 + 1e-12), axis=-1)
        g = rest[ok_r]
        feasible[g] = True
        s_out[g] = 0.0
        forces[g] = lam0[ok_r][..., None] * normals[g]
        certified[g] = True
        method[g] = "zero"
    # 3. k = 4 friction contacts: a three-contact sub-stance that proves the stance's answer
    # (forcedist.sub_stances); 4. the conic interior point kernel (forcedist.interior): every
    # stance still undecided, cables included (k >= 4, and the 3-contact stances the dual
    # kernel left)
    stages = [("interior", np.ones(Nst, dtype=bool), 1)]
    if np.any(sub_ok):
        from forcedist.sub_stances import MIN_STANCES, ROUNDS

        if ROUNDS.get(k, 0) > 0:
            stages.insert(0, ("sub_stance", friction & sub_ok, MIN_STANCES))
    for kernel, eligible, fewest in stages:
        left = np.nonzero(~certified & ~zero_load & eligible)[0]
        if left.size >= fewest:
            _interior_stage(
                left,
                positions,
                normals,
                mu,
                P,
                force,
                moment,
                opening,
                None,
                None,
                feasible,
                s_out,
                forces,
                certified,
                method,
                dual,
                lam_out,
                load,
                kernel,
            )
    forces = forces * load[:, None, None]
    forces[zero_load & certified] = 0.0
    # 5. the general conic path (and its KKT polish), one stance at a time
    rest = np.nonzero(~certified)[0]
    if rest.size:
        from forcedist.polish import solve_general_polished

        for i in rest:
            problem = ContactProblem.from_arrays(
                positions[i], normals[i], mu[i], force[i], moment[i], P[i]
            )
            result = solve_general_polished(problem, opening)
            cert = result.extras.get("certificate", {})
            if result.feasible:
                feasible[i] = True
                s_out[i] = result.opening_scale
                forces[i] = result.forces
                bounded[i] = result.bounded
                certified[i] = result.bounded and cert.get("kind") == "kkt"
                if certified[i]:
                    dual[i] = cert["dual_wrench"]
                    lam_out[i] = cert["cone_multipliers"]
            else:
                certified[i] = bool(cert.get("verified", False))
                if cert.get("dual_wrench") is not None:
                    dual[i] = cert["dual_wrench"]
        log.info("%d of %d stances went to the general conic path", rest.size, Nst)
    mu_star = np.where(
        feasible[:, None], intermediate_mu(mu, P, np.where(feasible, s_out, 0.0), opening), mu
    )
    margins = np.where(feasible[:, None], margins_from_mu_star(mu, mu_star), np.nan)
    fallbacks = int(rest.size)
    return BatchForceDistribution(
        feasible,
        s_out,
        forces,
        margins,
        mu_star,
        bounded,
        certified,
        method.astype(str),
        dual,
        lam_out,
        fallbacks,
        opening,
        via_dual,
    )


def _interior_stage(
    rows,
    positions,
    normals,
    mu,
    P,
    force,
    moment,
    opening,
    G,
    b,
    feasible,
    s_out,
    forces,
    certified,
    method,
    dual,
    lam_out,
    scale,
    kernel="interior",
):
    """Solve the stances ``rows`` by :func:`forcedist.interior.solve_interior` (limit rows
    G, b of those stances or None; ``kernel="sub_stance"``: by
    :func:`forcedist.sub_stances.solve_sub_stances` instead, no limits) and record the decided
    ones in the output arrays (forces divided by ``scale`` of each stance, as the caller keeps
    them; ``method`` the kernel's name, ``"zero"`` where s* = 0)."""
    args = (positions[rows], normals[rows], mu[rows], P[rows], force[rows], moment[rows])
    if kernel == "sub_stance":
        from forcedist.exact_vector import INFEASIBLE, OPTIMAL, ZERO
        from forcedist.sub_stances import solve_sub_stances

        sol = solve_sub_stances(*args, opening)
    else:
        from forcedist.interior import INFEASIBLE, OPTIMAL, ZERO, solve_interior

        sol = solve_interior(*args, opening, G, b)
    opt = (sol.status == OPTIMAL) | (sol.status == ZERO)
    inf = sol.status == INFEASIBLE
    ro, ri = rows[opt], rows[inf]
    feasible[ro] = True
    s_out[ro] = sol.opening_scale[opt]
    forces[ro] = sol.forces[opt] / scale[ro, None, None]
    certified[ro] = True
    method[ro] = np.where(sol.status[opt] == ZERO, "zero", kernel)
    dual[ro] = sol.dual_wrench[opt]
    lam_out[ro] = sol.cone_multipliers[opt]
    feasible[ri] = False
    certified[ri] = True
    method[ri] = kernel
    dual[ri] = sol.dual_wrench[inf]
    return sol


def _check_limits(limit_matrices, limit_bounds, Nst: int, k: int):
    """(G (N, k, m, 3), b (N, k, m)) checked, or (None, None)."""
    from forcedist.errors import NonFiniteError

    if limit_matrices is None and limit_bounds is None:
        return None, None
    if limit_matrices is None or limit_bounds is None:
        raise ShapeError("limit_matrices and limit_bounds must be given together")
    try:
        G = np.asarray(limit_matrices, dtype=float)
        b = np.asarray(limit_bounds, dtype=float)
    except (TypeError, ValueError) as e:
        raise ShapeError(f"limit_matrices and limit_bounds must be numeric arrays: {e}") from e
    if G.ndim != 4 or G.shape[:2] != (Nst, k) or G.shape[3] != 3:
        raise ShapeError(f"limit_matrices must have shape ({Nst}, {k}, m, 3), got {G.shape}")
    if b.shape != G.shape[:3]:
        raise ShapeError(f"limit_bounds must have shape {G.shape[:3]}, got {b.shape}")
    if not (np.all(np.isfinite(G)) and np.all(np.isfinite(b))):
        raise NonFiniteError("limit_matrices and limit_bounds must be finite")
    return G, b


def _limited_problem(positions, normals, mu, force, moment, P, caps, G, b) -> ContactProblem:
    """One stance as a ContactProblem with its caps and (non-padding) limit rows."""
    k = positions.shape[0]
    mats: list = [None] * k
    bounds: list = [None] * k
    if G is not None:
        for i in range(k):
            keep = np.any(G[i] != 0, axis=-1) | (b[i] < 0)
            if np.any(keep):
                mats[i], bounds[i] = G[i][keep], b[i][keep]
    return ContactProblem.from_arrays(
        positions,
        normals,
        mu,
        force,
        moment,
        P,
        [None if not np.isfinite(c) else c for c in caps],
        limit_matrices=mats,
        limit_bounds=bounds,
    )


def _with_limits(
    relaxed, positions, normals, mu, force, moment, P, caps, G, b, limited, use_interior=True
):
    """The limited stances of a batch from its relaxation (see :func:`solve_batch`)."""
    from forcedist.general import reselect_within_limits
    from forcedist.polish import solve_general_polished

    opening = relaxed.opening
    feasible = relaxed.feasible.copy()
    s_out = relaxed.opening_scale.copy()
    forces = relaxed.forces.copy()
    bounded = relaxed.bounded.copy()
    certified = relaxed.certified.copy()
    method = relaxed.method.astype(object)
    dual = relaxed.dual_wrench.copy()
    lam = relaxed.cone_multipliers.copy()
    Nst, k = mu.shape
    # how far the relaxation's forces leave the limits (NaN rows: infeasible, nothing to check)
    with np.errstate(invalid="ignore"):
        over = np.where(np.isfinite(caps), np.sum(forces * normals, axis=-1) - caps, -np.inf)
        viol = np.max(over, axis=-1)
        if G is not None:
            rows = np.einsum("nkmd,nkd->nkm", G, forces) - b
            viol = np.maximum(viol, np.max(rows, axis=(1, 2)))
    tol = 1e-9 * np.maximum(_load_scales(positions, force, moment), 1e-300)
    ok = ~relaxed.feasible | (bounded & (viol <= tol))
    fixed = 0
    viol_rows = np.nonzero(limited & ~ok)[0]
    if viol_rows.size and use_interior:
        # the violating stances with their limit rows (max_force as the row n^T)
        m = 0 if G is None else G.shape[2]
        Gi = np.zeros((viol_rows.size, k, m + 1, 3))
        bi = np.ones((viol_rows.size, k, m + 1))
        capped = np.isfinite(caps[viol_rows])
        Gi[..., 0, :] = np.where(capped[..., None], normals[viol_rows], 0.0)
        bi[..., 0] = np.where(capped, caps[viol_rows], 1.0)
        if G is not None:
            Gi[..., 1:, :] = G[viol_rows]
            bi[..., 1:] = b[viol_rows]
        feasible[viol_rows] = False
        s_out[viol_rows] = np.nan
        forces[viol_rows] = np.nan
        certified[viol_rows] = False
        ones = np.ones(Nst)
        _interior_stage(
            viol_rows,
            positions,
            normals,
            mu,
            P,
            force,
            moment,
            opening,
            Gi,
            bi,
            feasible,
            s_out,
            forces,
            certified,
            method,
            dual,
            lam,
            ones,
        )
        bounded[viol_rows] = True
        ok[viol_rows] = certified[viol_rows]
    for i in np.nonzero(limited & ~ok)[0]:
        problem = _limited_problem(
            positions[i],
            normals[i],
            mu[i],
            force[i],
            moment[i],
            P[i],
            caps[i],
            None if G is None else G[i],
            None if b is None else b[i],
        )
        found = None
        if relaxed.bounded[i] and relaxed.feasible[i]:
            found = reselect_within_limits(problem, float(relaxed.opening_scale[i]), opening)
        if found is not None:
            forces[i], s_out[i] = found
            method[i] = "reselected"
            continue
        result = solve_general_polished(problem, opening)
        fixed += 1
        feasible[i] = result.feasible
        cert = result.extras.get("certificate", {})
        certified[i] = cert.get("kind") == "kkt" or (
            not result.feasible and bool(cert.get("verified", False))
        )
        method[i] = str(result.extras.get("solver", "general"))
        y = cert.get("dual_wrench")
        dual[i] = np.nan if y is None else y
        lam[i] = cert.get("cone_multipliers", np.full(k, np.nan)) if result.feasible else np.nan
        if result.feasible:
            s_out[i] = result.opening_scale
            forces[i] = result.forces
            bounded[i] = result.bounded
        else:
            s_out[i] = np.nan
            forces[i] = np.nan
    mu_star = np.where(
        feasible[:, None], intermediate_mu(mu, P, np.where(feasible, s_out, 0.0), opening), mu
    )
    margins = np.where(feasible[:, None], margins_from_mu_star(mu, mu_star), np.nan)
    return BatchForceDistribution(
        feasible,
        s_out,
        forces,
        margins,
        mu_star,
        bounded,
        certified,
        method.astype(str),
        dual,
        lam,
        relaxed.fallbacks + fixed,
        opening,
        relaxed.via_dual,
    )


def _load_scales(positions, force, moment) -> np.ndarray:
    """:attr:`~forcedist.problem.ContactProblem.load_scale` of every stance,
    |F_O| + |M_O| / L (L the contact spread), shape (N,)."""
    centre = positions.mean(axis=1)
    spread = np.max(np.linalg.norm(positions - centre[:, None, :], axis=-1), axis=-1)
    spread = np.maximum(spread, 1e-12)
    return np.linalg.norm(force, axis=-1) + np.linalg.norm(moment, axis=-1) / spread


def _validate(positions, normals, mu, force, moment, P, caps) -> None:
    from forcedist.errors import (
        DegenerateContactsError,
        ForceLimitError,
        FrictionError,
        NonFiniteError,
        PriorityError,
        ZeroNormalError,
    )

    for name, arr in (
        ("positions", positions),
        ("normals", normals),
        ("mu", mu),
        ("force", force),
        ("moment", moment),
        ("priorities", P),
    ):
        if not np.all(np.isfinite(arr)):
            bad = np.argwhere(~np.isfinite(arr))[0]
            raise NonFiniteError(
                f"{name} must be finite, got a non-finite value at index {tuple(bad)}"
            )
    lengths = np.linalg.norm(normals, axis=-1)
    if np.any(lengths <= 1e-12):
        bad = np.argwhere(lengths <= 1e-12)[0]
        raise ZeroNormalError(f"normal of stance {bad[0]} contact {bad[1]} has zero length")
    if np.any(mu < 0):
        bad = np.argwhere(mu < 0)[0]
        raise FrictionError(
            f"mu must be >= 0, got {mu[tuple(bad)]} at stance {bad[0]} contact {bad[1]}"
        )
    if np.any(P <= 0):
        bad = np.argwhere(P <= 0)[0]
        raise PriorityError(
            f"priority must be > 0, got {P[tuple(bad)]} at stance {bad[0]} contact {bad[1]}"
        )
    if np.any(caps <= 0):
        bad = np.argwhere(caps <= 0)[0]
        raise ForceLimitError(
            f"max_force must be > 0, got {caps[tuple(bad)]} at stance {bad[0]} contact {bad[1]}"
        )
    if positions.shape[1] == 3:
        from forcedist.sub_stances import spans_plane

        bad = ~spans_plane(positions)
        if np.any(bad):
            i = int(np.argmax(bad))
            raise DegenerateContactsError(
                f"stance {i}: contact points are collinear or coincident (no contact plane): "
                f"{positions[i].tolist()}"
            )


def solve_problems(
    problems: Sequence[ContactProblem], opening: str = "angle"
) -> BatchForceDistribution:
    """:func:`solve_batch` on a list of problems with the same number of contacts."""
    if not problems:
        raise ShapeError("solve_problems needs at least one problem")
    k = problems[0].num_contacts
    if any(p.num_contacts != k for p in problems):
        raise ShapeError("solve_problems needs problems with the same number of contacts")
    return solve_batch(
        np.array([p.positions for p in problems]),
        np.array([p.normals for p in problems]),
        np.array([p.mu for p in problems]),
        np.array([p.force for p in problems]),
        np.array([p.moment for p in problems]),
        np.array([p.priorities for p in problems]),
        np.array([p.max_forces for p in problems]),
        opening,
        validate=False,
    )


# -- threshold test for planners ---------------------------------------------------------------


def check_threshold(threshold) -> float:
    """``threshold`` (a margin T) as a finite float (parsed like every number of a
    :class:`~forcedist.problem.ContactProblem`), else :class:`ParameterError` naming it."""
    from forcedist.errors import NonFiniteError, ParameterError, ShapeError
    from forcedist.problem import _scalar

    try:
        return _scalar(threshold, "threshold")
    except (ShapeError, NonFiniteError) as e:
        raise ParameterError(f"threshold must be a finite number, got {threshold!r}") from e


def threshold_scale(mu, priorities, threshold: float, opening: str = "angle") -> np.ndarray:
    """s_T (N,): the largest opening scale at which every contact with mu_i > 0 keeps margin >= T.

    Margins at the optimum follow from s* alone (Eq. 24 with Eq. 15 and saturation)::

        angle:    m_i(s) = 1 - min(1, s / P_i)
        friction: m_i(s) = 1 - atan(mu_i min(1, s / P_i)) / atan(mu_i)

    Each m_i is non-increasing in s, and for 0 < T <= 1 ``m_i(s) >= T`` iff ``s <= s_i(T)`` with
    ``s_i(T) = P_i (1 - T)`` (angle) or ``P_i tan((1 - T) phi_i) / mu_i`` (friction). Hence
    ``min_i m_i(s*) >= T``  iff  ``s* <= s_T = min_i s_i(T)``, the minimum over contacts with
    mu_i > 0 (mu_i = 0 contacts have margin 0 by definition and are excluded). Only for equal
    priorities are the cones at s_T the uniformly shrunk cones phi_i (1 - T); with priorities
    the low-priority contacts (large P_i) are opened less than that (phi_i min(1, s_T / P_i)).
    NaN where no contact has mu_i > 0.
    """
    mu = np.asarray(mu, dtype=float)
    P = np.asarray(priorities, dtype=float)
    T = float(threshold)
    phi = np.arctan(mu)
    with np.errstate(divide="ignore", invalid="ignore"):
        tan_part = np.tan((1.0 - T) * phi) / mu
    si = P * (1.0 - T) + 0.0 * mu if opening == "angle" else P * tan_part
    si = np.where(mu > 0, si, np.inf)
    out = np.min(si, axis=-1)
    return np.where(np.isfinite(out), out, np.nan)


def margin_at_least(
    positions,
    normals,
    mu,
    force,
    moment,
    threshold: float,
    priorities=None,
    max_force=None,
    opening: str = "angle",
    validate: bool = True,
    limit_matrices=None,
    limit_bounds=None,
) -> np.ndarray:
    """Whether the exact optimal min margin of each stance is >= ``threshold``: (N,) bool.

    "Min margin" is ``min_i N_i`` over the contacts with mu_i > 0 of the margins against slip
    (Eq. 24) of the exact optimum of :func:`solve_batch` (the same priorities P_i, the same
    ``opening``): ``N_i = 1 - phi*_i(s*) / phi_i`` with ``phi*_i(s) = phi_i min(1, s / P_i)``
    (angle) or ``atan(mu_i min(1, s / P_i))`` (friction). Contacts with mu_i = 0 (cables,
    frictionless supports) have margin 0 by definition and are excluded from the min (a stance
    whose contacts all have mu_i = 0 counts as having the margin whenever it is feasible).
    An infeasible stance never has the margin. With priorities, a contact with a large P_i is
    allowed to have a smaller margin than the others at the optimum; the min is then usually
    attained at the contact with the smallest P_i (angle opening: ``min_i N_i = 1 - s*/min P``).

    Decision: ``min_i N_i(s*) >= T``  iff  ``s* <= s_T`` (:func:`threshold_scale`), i.e. iff the
    stance is feasible with every cone at ``phi*_i(s_T)`` (saturated cones at their real angle).
    That is ONE feasibility test (:func:`forcedist.interior.feasible_at`) on those cones: a
    feasible point proves True, a checked separating wrench proves False. T <= 0 asks for
    feasibility of the real cones (s_T = max P_i), T = 1 for s* = 0, T > 1 is always False.
    Stances the
    single test cannot decide (s* within round-off of s_T), and stances with a cable (mu = 0),
    a ``max_force``, k = 2 contacts or k = 3 contacts (whose full solve by
    :mod:`forcedist.exact_vector` is faster than the test), are decided by :func:`solve_batch`
    and its margins (so the verdict equals solve_batch's up to ~1e-9 in s near the threshold).

    Args: as :func:`solve_batch`, plus ``threshold`` T (dimensionless margin, 0..1). With
    ``limit_matrices`` / ``limit_bounds`` the decision is by :func:`solve_batch` under them.
    """
    opening = check_opening(opening)
    T = check_threshold(threshold)
    positions, normals, mu, force, moment, P, caps = _check_arrays(
        positions, normals, mu, force, moment, priorities, max_force
    )
    Nst, k, _ = positions.shape
    G_lim, b_lim = _check_limits(limit_matrices, limit_bounds, Nst, k)
    if validate:
        _validate(positions, normals, mu, force, moment, P, caps)
    out = np.zeros(Nst, dtype=bool)
    if T > 1.0 or Nst == 0:
        return out
    undecided = np.ones(Nst, dtype=bool)
    # k >= 4 without cables or limits: one feasibility test at s_T (forcedist.interior); k = 3
    # (its full solve by forcedist.exact_vector is faster) and the rest by solve_batch
    simple = np.all(mu > 0, axis=-1) & np.all(~np.isfinite(caps), axis=-1) & (k >= 4)
    simple &= G_lim is None
    idx = np.nonzero(simple)[0]
    if idx.size and T < 1.0:
        from forcedist.interior import feasible_at

        top = np.max(P[idx], axis=-1)
        s_T = top if T <= 0.0 else threshold_scale(mu[idx], P[idx], T, opening)
        unit = normals[idx] / np.linalg.norm(normals[idx], axis=-1, keepdims=True)
        verdict = feasible_at(
            positions[idx], unit, mu[idx], P[idx], force[idx], moment[idx], s_T, opening
        )
        out[idx[verdict == 1]] = True
        undecided[idx[verdict >= 0]] = False
    left = np.nonzero(undecided)[0]
    if left.size:
        res = solve_batch(
            positions[left],
            normals[left],
            mu[left],
            force[left],
            moment[left],
            P[left],
            caps[left],
            opening,
            False,
            True,
            None if G_lim is None else G_lim[left],
            None if b_lim is None else b_lim[left],
        )
        m = np.where(mu[left] > 0, res.margins, np.inf)
        mins = np.min(m, axis=-1)
        out[left] = res.feasible & (mins >= T - 1e-12)
        log.debug("margin_at_least: %d of %d stances decided by solve_batch", left.size, Nst)
    return out
