"""Per-contact linear force limits G_i F_i <= b_i (e.g. joint torques): problem, solvers, oracle.

The optimum under the limits is checked against an independent conic oracle (cvxpy + Clarabel,
test-only, ``tests/_conic_oracle.py``; it knows nothing of the project's solvers): for an opening
scale s it asks whether forces in equilibrium exist inside the cones tan(phi_i min(1, s / P_i))
and inside the limit rows (the sign of the largest uniform cone slack, normal forces bounded by
100 x load). Bisection on
that verdict to 1e-8 brackets the oracle's s*; the solver's s* must agree to 1e-6 (relative to
max(1, s*)), the verdicts must agree, and every result must pass
:func:`forcedist.exact.verify_certificate` (forces in equilibrium inside cones and limits, the
dual certificate with the limit multipliers).
"""

from __future__ import annotations

import numpy as np
import pytest
from _conic_oracle import oracle_s_star

from forcedist.batch import solve_batch
from forcedist.bounds import lower_bound
from forcedist.errors import NonFiniteError, ProblemFormatError, ShapeError
from forcedist.exact import solve_exact, verify_certificate
from forcedist.problem import Contact, ContactProblem

TOL = 1e-6


def _stance(rng, k):
    base = np.linspace(0, 2 * np.pi, k, endpoint=False)
    ang = base + rng.uniform(-0.3, 0.3, k) + rng.uniform(0, 2 * np.pi)
    rad = rng.uniform(0.6, 1.2, k)
    pos = np.stack([rad * np.cos(ang), rad * np.sin(ang), -0.6 + 0.1 * rng.standard_normal(k)], 1)
    tilt = rng.uniform(0, 0.4, k)
    az = rng.uniform(0, 2 * np.pi, k)
    nrm = np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)], 1)
    mu = rng.uniform(0.4, 1.0, k)
    P = rng.choice([0.5, 1.0, 2.0, 3.0], k).astype(float)
    W = rng.uniform(5, 20)
    force = np.array([*(0.15 * W * rng.standard_normal(2)), -W])
    com = np.array([*(0.2 * rng.standard_normal(2)), 0.0])
    moment = np.cross(com, force) + 0.05 * W * rng.standard_normal(3)
    return pos, nrm, mu, P, force, moment


def _limited(rng, k, fraction):
    """A feasible stance with torque-like limits: per contact rows +-J_i (random 3 x 3 "leg
    Jacobian") bounded at what the unlimited optimum needs (+ 1% of the weight) times
    ``fraction`` on the first contact and times 3 on the others, so that fractions < 1 make the
    first contact's limits bind."""
    while True:
        pos, nrm, mu, P, force, moment = _stance(rng, k)
        free = ContactProblem.from_arrays(pos, nrm, mu, force, moment, P)
        result = solve_exact(free)
        if result.feasible:
            break
    mats, bounds = [], []
    for i in range(k):
        J = rng.standard_normal((3, 3))
        need = np.abs(J @ result.forces[i])
        mats.append(np.vstack([J, -J]))
        scale = fraction if i == 0 else 3.0
        bounds.append((np.concatenate([need, need]) + 0.01 * np.abs(force[2])) * scale)
    return ContactProblem.from_arrays(
        pos, nrm, mu, force, moment, P, limit_matrices=mats, limit_bounds=bounds
    )


@pytest.mark.parametrize("k", [3, 4, 6])
def test_optimum_under_limits_agrees_with_cvxpy(k):
    rng = np.random.default_rng(100 + k)
    binding = 0
    for case in range(8):
        fraction = (0.5, 0.85, 0.95, 3.0)[case % 4]
        problem = _limited(rng, k, fraction)
        result = solve_exact(problem)
        oracle = oracle_s_star(problem, tol=1e-8)
        assert result.feasible == (oracle is not None), (k, case)
        assert verify_certificate(problem, result), (k, case, result.extras["certificate"])
        if oracle is None:
            continue
        s = result.opening_scale
        assert abs(s - oracle) <= TOL * max(1.0, s), (k, case, s, oracle)
        assert problem.limit_violation(result.forces) <= 1e-9 * problem.load_scale
        assert np.max(np.abs(problem.residual(result.forces))) <= 1e-9 * problem.load_scale
        free = solve_exact(problem.without_limits())
        assert s >= free.opening_scale - 1e-9  # limits never open less
        binding += s > free.opening_scale + 1e-6
    assert binding >= 1  # the family makes some limits bind (else the test proves little)


def test_binding_limit_has_limit_multipliers_in_its_certificate():
    rng = np.random.default_rng(7)
    for _ in range(20):
        problem = _limited(rng, 4, 0.5)
        result = solve_exact(problem)
        free = solve_exact(problem.without_limits())
        if result.feasible and result.opening_scale > free.opening_scale + 1e-6:
            break
    else:  # pragma: no cover - the seed gives one
        pytest.fail("no binding stance")
    cert = result.extras["certificate"]
    zeta = cert["limit_multipliers"]
    assert any(z is not None and max(z) > 0 for z in zeta)
    assert verify_certificate(problem, result)
    # the same certificate without its limit multipliers proves much less
    y = np.asarray(cert["dual_wrench"])
    strict = cert["kind"] != "kkt"
    assert (
        lower_bound(problem, y, cert.get("cap_multipliers"), strict=strict)
        < result.opening_scale - 1e-6
    )


def test_inactive_limits_keep_the_free_optimum_and_its_certificate():
    rng = np.random.default_rng(3)
    problem = _limited(rng, 3, 3.0)  # generous limits
    result = solve_exact(problem)
    free = solve_exact(problem.without_limits())
    assert result.extras["limits"] == "inactive"
    assert result.opening_scale == pytest.approx(free.opening_scale, abs=1e-12)
    assert verify_certificate(problem, result)


def _level_four(rows_bound: float) -> ContactProblem:
    """Four feet on level ground (mu 0.8), 20 N weight over (0.02, -0.01): forces along the
    normals carry it (s* = 0). Each foot's limit rows +-J_i F_i <= b (J_i a fixed "leg
    Jacobian") with b = ``rows_bound`` N."""
    pos = [[0.2, 0.15, 0.0], [0.2, -0.15, 0.0], [-0.2, 0.15, 0.0], [-0.2, -0.15, 0.0]]
    nrm = [[0.0, 0.0, 1.0]] * 4
    force = np.array([0.0, 0.0, -20.0])
    moment = np.cross([0.02, -0.01, 0.0], force)
    J = np.array([[0.3, 0.0, 0.1], [0.0, 0.2, 0.0], [0.1, 0.0, 0.25]])
    return ContactProblem.from_arrays(
        pos, nrm, [0.8] * 4, force, moment, [1.0] * 4,
        limit_matrices=[np.vstack([J, -J])] * 4, limit_bounds=[np.full(6, rows_bound)] * 4,
    )  # fmt: skip


def test_four_feet_whose_normal_forces_fit_the_limits_are_optimal_at_zero_opening():
    """s* = 0 (the smallest opening there is) with the relaxation's normal-only forces inside
    the limits: the optimum, certified, as the cvxpy oracle says (margin 1 on every foot)."""
    problem = _level_four(10.0)
    result = solve_exact(problem)
    assert result.extras["limits"] == "inactive"
    assert result.extras["certificate"]["kind"] == "zero"
    assert result.opening_scale == 0.0
    np.testing.assert_allclose(result.margins, 1.0, atol=1e-12)
    assert problem.limit_violation(result.forces) <= 1e-9
    assert verify_certificate(problem, result)
    assert oracle_s_star(problem, tol=1e-8) == pytest.approx(0.0, abs=TOL)  # bisection to 1e-8


def test_four_feet_whose_normal_forces_break_the_limits_take_the_limited_path():
    """Rows tighter than the normal-only forces need (each foot ~5 N, J's rows up to 0.35 x
    that): not answered at zero opening; the answer agrees with the oracle."""
    problem = _level_four(1.5)
    free = solve_exact(problem.without_limits())
    assert free.opening_scale == 0.0 and problem.limit_violation(free.forces) > 0
    result = solve_exact(problem)
    assert result.extras["limits"] != "inactive"
    expected = oracle_s_star(problem, tol=1e-8)
    if expected is None:
        assert not result.feasible
    else:
        assert result.feasible and verify_certificate(problem, result)
        assert result.opening_scale == pytest.approx(expected, abs=TOL * max(1.0, expected))


def test_verify_certificate_rejects_forces_outside_the_limits():
    rng = np.random.default_rng(11)
    problem = _limited(rng, 4, 0.5)
    free = solve_exact(problem.without_limits())
    assert problem.limit_violation(free.forces) > 0
    assert not verify_certificate(problem, free)  # a fine certificate, of the relaxation


def test_infeasible_under_limits_has_a_separating_certificate():
    # the load needs 10 N of normal force in total; every contact may take 1 N at most
    pos = [[1.0, 0.0, 0.0], [-0.5, 0.8, 0.0], [-0.5, -0.8, 0.0], [0.1, 0.1, 0.0]]
    nrm = [[0.0, 0.0, 1.0]] * 4
    rows = [np.array([[0.0, 0.0, 1.0]])] * 4
    problem = ContactProblem.from_arrays(
        pos,
        nrm,
        [0.5] * 4,
        [0.0, 0.0, -10.0],
        [0.0, 0.0, 0.0],
        limit_matrices=rows,
        limit_bounds=[[1.0]] * 4,
    )
    result = solve_exact(problem)
    assert not result.feasible
    assert verify_certificate(problem, result)
    assert result.extras["certificate"]["limit_multipliers"] is not None


def test_max_force_and_the_equivalent_limit_row_agree():
    rng = np.random.default_rng(5)
    pos, nrm, mu, P, force, moment = _stance(rng, 4)
    free = solve_exact(ContactProblem.from_arrays(pos, nrm, mu, force, moment, P))
    normal = np.sum(free.forces * (nrm / np.linalg.norm(nrm, axis=1)[:, None]), axis=1)
    cap = 0.8 * float(np.max(normal))
    capped = ContactProblem.from_arrays(pos, nrm, mu, force, moment, P, [cap] * 4)
    unit = nrm / np.linalg.norm(nrm, axis=1)[:, None]
    rows = ContactProblem.from_arrays(
        pos,
        nrm,
        mu,
        force,
        moment,
        P,
        limit_matrices=[u[None] for u in unit],
        limit_bounds=[[cap]] * 4,
    )
    a, b = solve_exact(capped), solve_exact(rows)
    assert a.feasible and b.feasible
    assert a.opening_scale == pytest.approx(b.opening_scale, abs=1e-7)
    assert verify_certificate(capped, a) and verify_certificate(rows, b)


def test_limits_rotate_with_the_frame():
    rng = np.random.default_rng(9)
    problem = _limited(rng, 4, 0.7)
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    R = q * np.sign(np.linalg.det(q))
    moved = problem.transformed(R, [3.0, -2.0, 1.0])
    a, b = solve_exact(problem), solve_exact(moved)
    assert a.opening_scale == pytest.approx(b.opening_scale, abs=1e-7)
    assert moved.limit_violation(a.forces @ R.T) <= 1e-8 * problem.load_scale


def test_batch_with_limits_matches_single_stances():
    rng = np.random.default_rng(21)
    problems = [_limited(rng, 4, f) for f in (0.5, 1.5, 0.8, 3.0, 0.6)]
    m = 6
    G = np.zeros((len(problems), 4, m + 1, 3))  # one padding row
    b = np.zeros((len(problems), 4, m + 1))
    for s, p in enumerate(problems):
        for i, c in enumerate(p.contacts):
            G[s, i, :m] = c.limit_matrix
            b[s, i, :m] = c.limit_bounds
    batch = solve_batch(
        np.array([p.positions for p in problems]),
        np.array([p.normals for p in problems]),
        np.array([p.mu for p in problems]),
        np.array([p.force for p in problems]),
        np.array([p.moment for p in problems]),
        np.array([p.priorities for p in problems]),
        limit_matrices=G,
        limit_bounds=b,
    )
    for s, p in enumerate(problems):
        single = solve_exact(p)
        assert batch.feasible[s] == single.feasible
        if single.feasible:
            assert batch.opening_scale[s] == pytest.approx(single.opening_scale, abs=1e-7)
            assert p.limit_violation(batch.forces[s]) <= 1e-9 * p.load_scale


def test_contact_limits_are_checked_and_round_trip():
    c = Contact([0, 0, 0], [0, 0, 1], 0.5, limit_matrix=[1.0, 0.0, 0.0], limit_bounds=2.0)
    assert c.limit_matrix.shape == (1, 3) and c.num_limits == 1
    with pytest.raises(ShapeError, match="limit_bounds alone"):
        Contact([0, 0, 0], [0, 0, 1], 0.5, limit_bounds=[1.0])
    with pytest.raises(ShapeError, match=r"shape \(m, 3\)"):
        Contact([0, 0, 0], [0, 0, 1], 0.5, limit_matrix=[[1.0, 0.0]], limit_bounds=[1.0])
    with pytest.raises(ShapeError, match="like the matrix rows"):
        Contact([0, 0, 0], [0, 0, 1], 0.5, limit_matrix=[[1, 0, 0]], limit_bounds=[1.0, 2.0])
    with pytest.raises(NonFiniteError):
        Contact([0, 0, 0], [0, 0, 1], 0.5, limit_matrix=[[np.nan, 0, 0]], limit_bounds=[1.0])
    rng = np.random.default_rng(2)
    problem = _limited(rng, 3, 0.8)
    back = ContactProblem.from_dict(problem.to_dict())
    for a, b in zip(problem.contacts, back.contacts, strict=True):
        np.testing.assert_array_equal(a.limit_matrix, b.limit_matrix)
        np.testing.assert_array_equal(a.limit_bounds, b.limit_bounds)
    data = problem.to_dict()
    data["contacts"][0]["force_limits"] = {"matrix": [[1, 0, 0]]}
    with pytest.raises(ProblemFormatError, match="force_limits"):
        ContactProblem.from_dict(data)
