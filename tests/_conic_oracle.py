"""An independent conic oracle for s* (cvxpy + Clarabel, test-only): cables, caps, linear limits.

It knows nothing of forcedist's solvers. For an opening scale s it builds the cones
mu*_i = tan(phi_i min(1, s / P_i)) (angle) or mu_i min(1, s / P_i) (friction) in each contact's
local frame (g_i = (t1, t2, N), F_i = R_i g_i), a cable (mu_i = 0) as the ray t = 0, N >= 0, the
limit rows G_i R_i g_i <= b_i and n_i . F_i <= max_force_i, and asks for the largest uniform slack
t of the friction cones (normal forces bounded by 100 x the load so that it always has an
optimum): the stance is feasible at s iff t* >= 0 (or, without friction contacts, iff the
program is feasible). Feasibility is monotone in s, so bisection to ``tol`` brackets s*.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from forcedist.problem import ContactProblem


def oracle_s_star(problem: ContactProblem, opening: str = "angle", tol: float = 1e-9):
    """The oracle's s* (upper end of a bracket of width ``tol``), or None if infeasible."""
    k = problem.num_contacts
    positions = problem.positions
    centre = positions.mean(axis=0)
    length = float(np.max(np.linalg.norm(positions - centre, axis=1)))
    r = (positions - centre) / length
    moment = problem.moment - np.cross(centre, problem.force)
    scale = np.linalg.norm(problem.force) + np.linalg.norm(moment) / length
    g = cp.Variable(3 * k)
    t = cp.Variable()
    c = cp.Parameter(k, nonneg=True)
    A = np.zeros((6, 3 * k))
    cons = [t <= 1.0]
    for i, contact in enumerate(problem.contacts):
        n = contact.normal
        e1 = np.cross(n, np.eye(3)[np.argmin(np.abs(n))])
        e1 /= np.linalg.norm(e1)
        R = np.column_stack([e1, np.cross(n, e1), n])
        x, y, z = r[i]
        A[:3, 3 * i : 3 * i + 3] = R
        A[3:, 3 * i : 3 * i + 3] = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]]) @ R
        gi = g[3 * i : 3 * i + 3]
        if contact.mu == 0:
            cons += [gi[:2] == 0, gi[2] >= 0]
        else:
            cons.append(cp.SOC(c[i] * gi[2] - t, gi[:2]))
        cons.append(gi[2] <= 100.0)
        if contact.limit_matrix is not None:
            cons.append(contact.limit_matrix @ R @ gi <= contact.limit_bounds / scale)
        if contact.max_force is not None:
            cons.append(gi[2] <= contact.max_force / scale)
    w = np.concatenate([problem.force, moment / length]) / scale
    cons.append(A @ g + w == 0)
    program = cp.Problem(cp.Maximize(t), cons)
    mu, P = problem.mu, problem.priorities
    friction = mu > 0

    def feasible(s: float) -> bool:
        fraction = np.clip(s / P, 0.0, 1.0)
        open_ = np.tan(np.arctan(mu) * fraction) if opening == "angle" else mu * fraction
        c.value = np.where(friction, open_, 0.0)
        program.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
        if program.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
            return False
        assert program.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE), program.status
        return not np.any(friction) or float(t.value) >= 0.0

    hi = float(np.max(np.where(friction, P, 0.0))) if np.any(friction) else 0.0
    if not feasible(hi):
        return None
    if feasible(0.0):
        return 0.0
    lo = 0.0
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if feasible(mid) else (mid, hi)
    return hi


def check_against_oracle(
    problem: ContactProblem, result, opening: str = "angle", tol: float = 1e-6
):
    """A kernel's ``result`` (not None) against :func:`oracle_s_star`: the same verdict, a
    certificate that passes ``verify_certificate`` (``extras["certified"]`` True), s* within
    ``tol`` x max(1, s*) and forces balancing the load to 1e-9 of its scale. Returns whether the
    stance is feasible."""
    from forcedist.exact import verify_certificate

    assert result is not None
    oracle = oracle_s_star(problem, opening)
    cert = result.extras["certificate"]
    assert result.feasible == (oracle is not None), (oracle, cert)
    assert verify_certificate(problem, result), cert
    assert result.extras["certified"] is True
    if oracle is not None:
        s = result.opening_scale
        assert abs(s - oracle) <= tol * max(1.0, s), (s, oracle)
        assert np.max(np.abs(problem.residual(result.forces))) <= 1e-9 * problem.load_scale
    return oracle is not None


def with_arrays(problem: ContactProblem, **changes) -> ContactProblem:
    """``problem`` rebuilt by ``ContactProblem.from_arrays`` with some arrays replaced
    (``positions``, ``normals``, ``mu``, ``force``, ``moment``, ``priorities``)."""
    arrays = {
        "positions": problem.positions,
        "normals": problem.normals,
        "mu": problem.mu,
        "force": problem.force,
        "moment": problem.moment,
        "priorities": problem.priorities,
    }
    arrays.update(changes)
    return ContactProblem.from_arrays(**arrays)
