"""forcedist.exact_vector: the vectorised dual Newton against an independent oracle and the
mathematics of its certificates.

Oracle: solve_batch with the dual path disabled (phase one, interior point and KKT polish, the
Clarabel bisection where those fail; itself checked against cvxpy in test_exact_vs_cvxpy.py).
Tolerances: s* within 1e-8 of the oracle's exact path and 1e-6 of its Clarabel bracket;
equilibrium residual <= 1e-9 x load; U(f) = s* to 1e-12 relative; active forces on their
intermediate cone to 1e-9 relative; L(y) >= s* - 1e-10 (the dual wrench proves optimality);
separating wrenches pass general.lower_bound = +inf (Farkas) in the units of the inputs.
"""

from __future__ import annotations

import numpy as np
import pytest
from _stances import random_stances as _random_stances

from forcedist.batch import solve_batch
from forcedist.bounds import lower_bound, upper_bound
from forcedist.exact import solve_exact
from forcedist.exact_vector import INFEASIBLE, OPTIMAL, UNDECIDED, ZERO, solve_vector
from forcedist.paper_example import paper_problem
from forcedist.problem import ContactProblem


def random_stances(N, seed):
    """Three feet, normals tilted up to 0.6 rad (parabolic and hyperbolic sections occur), mixed
    priorities, loads from 1 to 30 and a rigid motion per stance; a third of the stances with
    the load pushed off the support and narrower cones (infeasible ones of both kinds)."""
    pos, nrm, mu, force, moment, P = _random_stances(
        N, 3, seed, jitter=0.35, max_tilt=0.6, weight=(1.0, 30.0), com_sigma=0.2, offset=3.0
    )
    rng = np.random.default_rng(seed + 1000)
    off = rng.random(N) < 1 / 3
    shift = rng.uniform(-1.2, 1.2, (N, 3)) * np.array([1.0, 1.0, 0.0])
    moment = moment + off[:, None] * np.cross(shift, force)
    mu = mu * np.where(off, rng.choice([1.0, 0.3], N), 1.0)[:, None]
    nrm = nrm / np.linalg.norm(nrm, axis=-1, keepdims=True)
    return pos, nrm, mu, force, moment, P


def _problem(arrays, i):
    pos, nrm, mu, force, moment, P = arrays
    return ContactProblem.from_arrays(pos[i], nrm[i], mu[i], force[i], moment[i], P[i])


@pytest.mark.parametrize("opening", ["angle", "friction"])
def test_agrees_with_the_oracle_and_certifies_every_answer(opening):
    N = 600
    arrays = random_stances(N, 5 if opening == "angle" else 6)
    pos, nrm, mu, force, moment, P = arrays
    sol = solve_vector(pos, nrm, mu, P, force, moment, opening)
    oracle = solve_batch(pos, nrm, mu, force, moment, P, opening=opening, use_dual=False)
    # (almost) every stance decided, the verdicts all agree
    assert np.sum(sol.status == UNDECIDED) <= 0.01 * N
    decided = sol.status != UNDECIDED
    feasible = (sol.status == OPTIMAL) | (sol.status == ZERO)
    assert np.array_equal(feasible[decided], oracle.feasible[decided])
    ds = np.abs(sol.opening_scale - oracle.opening_scale)
    exact = feasible & (oracle.method != "general")
    assert np.max(ds[exact]) <= 1e-8
    assert np.all(ds[feasible & (oracle.method == "general")] <= 1e-6)
    n_inactive = n_saturated = 0
    for i in np.nonzero(sol.status == OPTIMAL)[0]:
        problem = _problem(arrays, i)
        F, s = sol.forces[i], sol.opening_scale[i]
        assert np.max(np.abs(problem.residual(F))) <= 1e-9 * problem.load_scale
        assert abs(upper_bound(problem, F, opening) - s) <= 1e-12 * max(1.0, s)
        lam = sol.cone_multipliers[i]
        assert np.all(lam >= 0.0) and np.sum(lam == 0.0) <= 1
        assert (sol.inactive[i] >= 0) == np.any(lam == 0.0)
        # active forces on their intermediate cone at s* (Eq. 15), an inactive one inside
        frac = np.minimum(s / problem.priorities, 1.0)
        phi = np.arctan(problem.mu)
        mu_star = np.tan(phi * frac) if opening == "angle" else problem.mu * frac
        N_ = np.sum(F * problem.normals, axis=1)
        tang = np.linalg.norm(F - N_[:, None] * problem.normals, axis=1)
        on = lam > 0
        assert np.allclose(tang[on], mu_star[on] * N_[on], rtol=1e-9)
        assert np.all(tang[~on] < mu_star[~on] * N_[~on])
        n_inactive += int(np.any(~on))
        n_saturated += int(np.any(s >= problem.priorities))
        # the dual wrench proves s* >= L(y) = s*
        y = sol.dual_wrench[i]
        assert lower_bound(problem, y, None, opening, strict=False) >= s - 1e-10 * max(1.0, s)
        assert abs(sol.lower[i] - s) <= 1e-9 * max(1.0, s)
    n_separated = 0
    for i in np.nonzero(sol.status == INFEASIBLE)[0]:
        problem = _problem(arrays, i)
        y = sol.dual_wrench[i]
        assert float(y @ problem.wrench) > 0.0
        assert lower_bound(problem, y, None, opening) == np.inf  # Farkas: no solution
        n_separated += 1
    assert n_inactive >= 30 and n_saturated >= 20 and n_separated >= 60


def _plane_normal_forces(pos, nrm, force, moment):
    """d_i = F_i . e (Eq. 5: fixed by equilibrium for three contacts), e the contact plane's
    normal oriented so that sum_i n_i . e > 0: the force along e and the moments about two
    in-plane axes through the centre, a 3 x 3 linear system per stance."""
    c = pos.mean(axis=1)
    r = pos - c[:, None, :]
    M = moment - np.cross(c, force)
    e = np.cross(r[:, 1] - r[:, 0], r[:, 2] - r[:, 0])
    e /= np.linalg.norm(e, axis=-1, keepdims=True)
    e = np.where((np.sum(nrm @ e[..., None], axis=(1, 2)) < 0)[:, None], -e, e)
    b1 = r[:, 1] - r[:, 0]
    b1 /= np.linalg.norm(b1, axis=-1, keepdims=True)
    b2 = np.cross(e, b1)
    # sum_i d_i = -e . F and, about axis b (in-plane), sum_i (r_i x d_i e) . b = -M . b - the
    # in-plane forces' moment, which vanishes about in-plane axes through the plane (h = 0 here
    # only when the plane passes through c: it does, c is the centroid of the contact points)
    rows = [np.ones((len(pos), 3))]
    rhs = [-np.sum(e * force, axis=-1)]
    for b in (b1, b2):
        rows.append(np.sum(np.cross(r, e[:, None, :]) * b[:, None, :], axis=-1))
        rhs.append(-np.sum(M * b, axis=-1))
    A = np.stack(rows, axis=1)
    return np.linalg.solve(A, np.stack(rhs, axis=1)[..., None])[..., 0]


def test_infeasible_stances_of_both_kinds_are_separated():
    # an empty section (a foot would have to pull: some d_i < 0) and cones too narrow for the
    # load with every d_i > 0 (found by the directions and the ascent of u . T - H(u))
    arrays = random_stances(600, 9)
    pos, nrm, mu, force, moment, P = arrays
    sol = solve_vector(pos, nrm, mu, P, force, moment)
    pulls = np.any(_plane_normal_forces(pos, nrm, force, moment) < 0.0, axis=1)
    infeasible = sol.status == INFEASIBLE
    assert np.sum(infeasible & pulls) >= 30
    assert np.sum(infeasible & ~pulls) >= 10


def test_dual_wrench_is_the_kkt_multiplier():
    arrays = random_stances(200, 11)
    pos, nrm, mu, force, moment, P = arrays
    sol = solve_vector(pos, nrm, mu, P, force, moment)
    optimal = np.nonzero(sol.status == OPTIMAL)[0]
    assert optimal.size >= 80
    for i in optimal:
        y, F, lam = sol.dual_wrench[i], sol.forces[i], sol.cone_multipliers[i]
        v = y[:3] + np.cross(y[3:], pos[i])  # A_i^T y
        N_ = np.sum(F * nrm[i], axis=1)
        t = F - N_[:, None] * nrm[i]
        rho = np.linalg.norm(t, axis=1)
        grad = (N_[:, None] * t / rho[:, None] - rho[:, None] * nrm[i]) / (rho**2 + N_**2)[:, None]
        on = lam > 0
        assert np.allclose(v[on], -lam[on, None] * grad[on], atol=1e-9 * np.abs(v).max())
        assert np.all(np.linalg.norm(v[~on], axis=1) <= 1e-9 * np.abs(v).max())
        s = sol.opening_scale[i]
        tau_prime = np.where(s >= P[i], 0.0, np.arctan(mu[i]) / P[i])  # saturated: 0
        assert abs(np.sum(lam * tau_prime) - 1.0) <= 1e-12
        w = np.concatenate([force[i], moment[i]])
        assert abs(y @ w) <= 1e-9 * np.linalg.norm(y) * np.linalg.norm(w)


@pytest.mark.parametrize("opening", ["angle", "friction"])
def test_same_numbers_as_the_scalar_kernel(opening):
    arrays = random_stances(150, 13)
    pos, nrm, mu, force, moment, P = arrays
    sol = solve_vector(pos, nrm, mu, P, force, moment, opening)
    compared = 0
    for i in np.nonzero(sol.status == OPTIMAL)[0][:60]:
        single = solve_exact(_problem(arrays, i), opening)
        assert single.feasible
        s = sol.opening_scale[i]
        assert abs(single.opening_scale - s) <= 1e-10 * max(1.0, s)
        compared += 1
    assert compared >= 40


@pytest.mark.parametrize("opening,s_star", [("friction", 0.595540), ("angle", 0.603544)])
def test_paper_example(opening, s_star):
    problem = paper_problem()
    args = [problem.positions, problem.normals, problem.mu, problem.priorities]
    sol = solve_vector(*(a[None] for a in args), problem.force[None], problem.moment[None], opening)
    assert sol.status[0] == OPTIMAL
    assert abs(sol.opening_scale[0] - s_star) <= 5e-7
    assert abs(sol.opening_scale[0] - solve_exact(problem, opening).opening_scale) <= 1e-12


def test_zero_opening_scale_and_zero_load():
    # forces along the normals balance the load: s* = 0 exactly
    problem = paper_problem()
    lam = np.array([2.0, 3.0, 4.5])
    F = lam[:, None] * problem.normals
    zero_F = -F.sum(axis=0)
    zero_M = -np.cross(problem.positions, F).sum(axis=0)
    args = [problem.positions, problem.normals, problem.mu, problem.priorities]
    stacked = [np.stack([a, a, a]) for a in args]
    force = np.stack([zero_F, np.zeros(3), zero_F + np.array([0.05, 0.0, 0.0])])
    moment = np.stack([zero_M, np.zeros(3), zero_M])
    sol = solve_vector(*stacked, force, moment)
    assert list(sol.status[:2]) == [ZERO, ZERO]
    assert sol.opening_scale[0] == 0.0 and sol.opening_scale[1] == 0.0
    assert np.allclose(sol.forces[0], F, rtol=0, atol=1e-12 * np.max(np.abs(F)))
    assert np.all(sol.forces[1] == 0.0)
    # a slightly perturbed load needs an opening
    assert sol.status[2] == OPTIMAL and sol.opening_scale[2] > 0.0


def test_invariant_under_rigid_motion_and_load_scale():
    arrays = random_stances(120, 17)
    pos, nrm, mu, force, moment, P = arrays
    base = solve_vector(pos, nrm, mu, P, force, moment)
    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    R = q * np.sign(np.linalg.det(q))
    shift = np.array([10.0, -4.0, 2.5])
    scale = 1e3
    pos2 = pos @ R.T + shift
    force2 = scale * force @ R.T
    moment2 = scale * moment @ R.T + np.cross(shift, force2)
    moved = solve_vector(pos2, nrm @ R.T, mu, P, force2, moment2)
    assert np.array_equal(base.status, moved.status)
    ok = base.status == OPTIMAL
    assert np.allclose(moved.opening_scale[ok], base.opening_scale[ok], rtol=1e-9, atol=1e-12)
    assert np.allclose(
        moved.forces[ok], scale * base.forces[ok] @ R.T, rtol=0, atol=1e-7 * scale * 30
    )


def test_solve_batch_answers_three_contacts_through_it():
    arrays = random_stances(300, 19)
    pos, nrm, mu, force, moment, P = arrays
    batch = solve_batch(pos, nrm, mu, force, moment, P)
    sol = solve_vector(pos, nrm, mu, P, force, moment)
    decided = sol.status != UNDECIDED
    assert np.all(batch.via_dual[decided]) and np.all(batch.certified[decided])
    both = decided & batch.feasible
    assert np.array_equal(batch.opening_scale[both], sol.opening_scale[both])
    assert np.all(batch.method[sol.status == ZERO] == "zero")


def test_ascent_finds_a_separating_wrench_from_a_poor_start():
    # the ascent of u . T - H(u) (step 7, the last resort of the infeasible stances) on its own:
    # every stance separated by the directions of solve_vector, started instead from -T / |T|
    # (u . T < 0 there: far from separating)
    from forcedist.exact_vector import _ascent, _stances

    arrays = random_stances(600, 23)
    pos, nrm, mu, force, moment, P = arrays
    sol = solve_vector(pos, nrm, mu, P, force, moment)
    st, ct = _stances(pos, nrm, mu, P, force, moment, True)
    rows = np.nonzero((sol.status == INFEASIBLE) & np.all(st.d > 0.0, axis=0))[0]
    assert rows.size >= 10
    st, ct = st.take(rows), ct.take(rows)
    T = np.stack([st.Gx, st.Gy, st.m])
    u0 = -T / np.linalg.norm(T, axis=0)
    ok, y = _ascent(st, ct, u0, "angle")
    assert np.sum(ok) >= 0.9 * rows.size
    for k in np.nonzero(ok)[0]:
        problem = _problem(arrays, rows[k])
        assert float(y[:, k] @ problem.wrench) > 0.0
        assert lower_bound(problem, y[:, k], None, "angle") == np.inf


def test_hyperbola_branches_on_the_far_nappe():
    # steep normals (up to 1.2 rad) and wide cones: the contact plane cuts some cones below
    # their apex (d_i < 0, a hyperbola branch; the other root of the support point, S -> -S)
    from forcedist.exact_vector import _stances

    arrays = _random_stances(1500, 3, 29, max_tilt=1.2, mu=(0.05, 3.0), priorities=(0.1, 1.0, 10.0))
    pos, nrm, mu, force, moment, P = arrays
    nrm = nrm / np.linalg.norm(nrm, axis=-1, keepdims=True)
    arrays = (pos, nrm, mu, force, moment, P)
    sol = solve_vector(pos, nrm, mu, P, force, moment)
    st, _ct = _stances(pos, nrm, mu, P, force, moment, True)
    far = np.nonzero((sol.status == OPTIMAL) & np.any(st.d < 0.0, axis=0))[0]
    assert far.size >= 15
    oracle = solve_batch(*(a[far] for a in (pos, nrm, mu, force, moment)), P[far], use_dual=False)
    assert np.all(oracle.feasible)
    ds = sol.opening_scale[far] - oracle.opening_scale
    exact = oracle.method != "general"
    assert np.all(np.abs(ds[exact]) <= 1e-8)
    # the Clarabel bisection's answer is an upper bound: never below the certified optimum
    assert np.all(ds[~exact] <= 1e-9)
    for i in far:
        problem = _problem(arrays, i)
        F, s = sol.forces[i], sol.opening_scale[i]
        assert np.max(np.abs(problem.residual(F))) <= 1e-9 * problem.load_scale
        assert abs(upper_bound(problem, F, "angle") - s) <= 1e-12 * max(1.0, s)
        y = sol.dual_wrench[i]
        assert lower_bound(problem, y, None, "angle", strict=False) >= s - 1e-10 * max(1.0, s)


@pytest.mark.parametrize("opening", ["angle", "friction"])
def test_feet_on_walls(opening):
    # one normal almost in the plane of the feet (a foot on a wall): its section is unbounded
    # in many directions and the least-squares start can leave its support function's domain
    # (the kernel then starts from the sections' outward normals). Nearly every stance is
    # decided (383 and 396 of 400 when this was written) and every decision agrees with the
    # oracle.
    rng = np.random.default_rng(51 if opening == "angle" else 52)
    N = 400
    pos = np.array([[0.5, 0.0, 0.0], [-0.3, 0.45, 0.0], [-0.3, -0.45, 0.0]])
    pos = pos + 0.05 * rng.standard_normal((N, 3, 3))
    tilt = rng.uniform(0.0, 0.4, (N, 3))
    tilt[:, 0] = 0.5 * np.pi - 10.0 ** rng.uniform(-5.0, -0.5, N)
    az = rng.uniform(0.0, 2.0 * np.pi, (N, 3))
    nrm = np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)], -1)
    mu = rng.uniform(0.5, 1.2, (N, 3))
    P = rng.choice([0.5, 1.0, 2.0], (N, 3))
    force = np.concatenate([0.2 * rng.standard_normal((N, 2)), np.full((N, 1), -10.0)], 1)
    moment = np.cross(0.05 * rng.standard_normal((N, 3)), force)
    sol = solve_vector(pos, nrm, mu, P, force, moment, opening)
    oracle = solve_batch(pos, nrm, mu, force, moment, P, opening=opening, use_dual=False)
    decided = sol.status != UNDECIDED
    assert np.sum(decided) >= 0.94 * N
    feasible = (sol.status == OPTIMAL) | (sol.status == ZERO)
    assert np.array_equal(feasible[decided], oracle.feasible[decided])
    assert np.sum(feasible) >= 0.2 * N
    exact = feasible & (oracle.method != "general")
    assert np.max(np.abs(sol.opening_scale - oracle.opening_scale)[exact]) <= 1e-8
