"""The plain-float kernel of one stance (forcedist.interior_scalar) against an independent oracle.

Oracle: ``tests/_conic_oracle.py`` (``oracle_s_star``: cvxpy + Clarabel bisection, its own frames,
cones and rows). On random 4-, 5-, 6- and 8-contact stances of the standard and the hard family
(benchmarks/stance_families.py; seeds not used while the kernel was written), with cables and
linear force limits (also at three contacts, where the three-contact kernels do not apply),
saturated cones and priorities over decades: the verdict must equal the oracle's, s* agree to
1e-6 (relative to max(1, s*)), and every answer pass forcedist.exact.verify_certificate in the
problem's units (optimal: forces in exact equilibrium inside their cones at s* and inside every
limit, the KKT dual bound L(y) >= s* - 1e-7; infeasible: a separating wrench, L = +inf). The
vectorised kernel (forcedist.interior) is a second reference for s* (same formulation, other
arithmetic). The checks both single-stance kernels share (oracle agreement, separating
wrenches, priority scaling, rigid motion, saturated cones) are in ``tests/_kernel_checks.py``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from _conic_oracle import check_against_oracle as _check
from _conic_oracle import oracle_s_star
from _conic_oracle import with_arrays as _with
from _kernel_checks import (
    check_answers,
    check_priority_scaling,
    check_rigid_motion,
    check_saturated_cones,
    check_separating_wrenches,
    tagged,
)

from forcedist.exact import solve_exact, verify_certificate
from forcedist.interior import OPTIMAL, solve_interior
from forcedist.interior_scalar import MAX_CONTACTS, MIN_CONTACTS, solve_interior_scalar
from forcedist.problem import ContactProblem

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from stance_families import hard, problems, standard

_tagged = tagged(solve_interior_scalar, "scalar")

TOL = 1e-6


@pytest.mark.parametrize(
    ("family", "k", "count", "seed"),
    [
        (standard, 4, 8, 401),
        (hard, 4, 10, 402),
        (standard, 5, 6, 503),
        (hard, 5, 8, 504),
        (standard, 6, 6, 605),
        (hard, 6, 8, 606),
        (standard, 8, 4, 807),
        (hard, 8, 6, 808),
    ],
)
def test_kernel_agrees_with_the_oracle(family, k, count, seed):
    # (stances left to the vectorised kernel: test_exact, test_interior)
    decided, feasible = check_answers(_tagged, problems(family(count, k, seed)))
    assert decided >= 0.75 * count and feasible >= 1  # (infeasible ones: test below)


@pytest.mark.parametrize("opening", ["angle", "friction"])
def test_same_s_star_as_the_vectorised_kernel(opening):
    """Both kernels solve the same formulation: s* to 1e-9, the same verdicts."""
    stances = hard(24, 6, 611)
    batch = solve_interior(*stances[:2], stances.mu, stances.priorities, *stances[3:5], opening)
    compared = 0
    for i, problem in enumerate(problems(stances)):
        result = solve_interior_scalar(problem, opening)
        if result is None or batch.status[i] not in (OPTIMAL, 2):
            continue
        compared += 1
        assert result.feasible == (batch.status[i] == OPTIMAL), i
        assert verify_certificate(problem, result), i
        if result.feasible:
            s = result.opening_scale
            assert abs(s - batch.opening_scale[i]) <= 1e-9 * max(1.0, s), i
    assert compared >= 18


def test_friction_opening_agrees_with_the_oracle():
    stances = problems(standard(5, 4, 413)) + problems(hard(5, 6, 613))
    decided, _feasible = check_answers(_tagged, stances, "friction")
    assert decided >= 8


def test_infeasible_stances_get_a_separating_wrench():
    """Farkas: v_i = A_i^T y in the dual of every real cone and y . w > 0 prove that no forces
    exist (L(y) = +inf); the oracle agrees."""
    stances = problems(hard(16, 4, 417)) + problems(hard(10, 8, 817))
    assert check_separating_wrenches(solve_interior_scalar, stances) >= 6


def test_zero_opening_stances_of_many_contacts():
    """Eight contacts whose forces along the normals alone carry the load: s* = 0 (the oracle's
    bisection starts with s = 0), a ``"zero"`` certificate with forces in equilibrium."""
    found = 0
    for problem in problems(hard(30, 8, 872)):
        result = solve_interior_scalar(problem)
        if result is None or result.extras["certificate"]["kind"] != "zero":
            continue
        found += 1
        assert _check(problem, result) and result.opening_scale == 0.0
        F, n = result.forces, problem.normals
        along = np.sum(F * n, axis=-1)
        assert np.allclose(F, along[:, None] * n, atol=1e-9 * problem.load_scale)
    assert found >= 2


def test_cables():
    rng = np.random.default_rng(421)
    decided = feasible = 0
    for k, cables in ((3, 1), (4, 1), (5, 1), (6, 2), (8, 3)):
        for problem in problems(standard(4, k, 420 + k)):
            mu = problem.mu.copy()
            mu[rng.choice(k, cables, replace=False)] = 0.0
            q = _with(problem, mu=mu)
            result = solve_interior_scalar(q)
            if result is None:
                continue
            decided += 1
            if _check(q, result):
                feasible += 1
                cab = q.mu == 0
                F = result.forces[cab]
                n = q.normals[cab]
                along = np.sum(F * n, axis=-1)
                assert np.all(along >= -1e-9 * q.load_scale)  # n . F >= 0, along n only
                assert np.allclose(F, along[:, None] * n, atol=1e-9 * q.load_scale)
    assert decided >= 16 and feasible >= 5


def test_force_limits():
    from test_force_limits import _limited

    rng = np.random.default_rng(431)
    decided = binding = 0
    for case in range(10):
        k = (3, 4, 5, 6, 8)[case % 5]
        fraction = (0.5, 0.85, 0.95, 3.0)[case % 4]
        problem = _limited(rng, k, fraction)
        result = solve_interior_scalar(problem)
        if result is None:
            continue
        decided += 1
        oracle = oracle_s_star(problem, tol=1e-8)
        assert result.feasible == (oracle is not None), case
        assert verify_certificate(problem, result), case
        if oracle is None:
            continue
        assert abs(result.opening_scale - oracle) <= TOL * max(1.0, oracle), case
        assert problem.limit_violation(result.forces) <= 1e-9 * problem.load_scale
        free = solve_exact(problem.without_limits())
        binding += int(result.opening_scale > free.opening_scale + 1e-6)
    assert decided >= 8 and binding >= 1


def test_max_force_caps():
    rng = np.random.default_rng(437)
    decided = 0
    for problem in problems(standard(6, 5, 437)):
        free = solve_exact(problem)
        if not free.feasible:
            continue
        need = np.sum(free.forces * problem.normals, axis=-1)
        caps = need * rng.uniform(0.8, 3.0, need.size) + 0.05 * problem.load_scale
        q = ContactProblem.from_arrays(
            problem.positions,
            problem.normals,
            problem.mu,
            problem.force,
            problem.moment,
            problem.priorities,
            max_forces=caps,
        )
        result = solve_interior_scalar(q)
        if result is None:
            continue
        decided += 1
        _check(q, result)
        assert np.all(np.sum(result.forces * q.normals, axis=-1) <= caps * (1 + 1e-9))
    assert decided >= 3


def test_saturated_cones_and_extreme_priorities():
    """Priorities over four decades saturate the cones of the low-priority contacts (their
    margin is 0 at the optimum: they are at their real cone)."""
    stances = problems(hard(12, 4, 441)) + problems(standard(6, 6, 641))
    decided, saturated = check_saturated_cones(
        solve_interior_scalar, stances, np.random.default_rng(441)
    )
    assert decided >= 12 and saturated >= 1


@pytest.mark.parametrize("k", [6, 8])
def test_priorities_over_three_decades_are_decided(k):
    """Priorities in {0.01, 1, 30}: s* << 1 while t_max = 30; the search hands over to the polish
    relative to s* (interior_scalar.CLOSE_FLOOR), so most such stances are decided here."""
    rng = np.random.default_rng(7106 + k)
    decided = 0
    for problem in problems(standard(10, k, 7106 + k)):
        q = _with(problem, priorities=rng.choice([0.01, 1.0, 30.0], k))
        result = solve_interior_scalar(q)
        if result is None:
            continue
        decided += 1
        _check(q, result)
    assert decided >= 7


@pytest.mark.parametrize("scale", [1e-2, 1e2])
def test_priorities_scaled_scale_s_star(scale):
    """sigma_i = P_i theta_i / phi_i and the saturation t >= P_i scale with the priorities:
    s*(c P) = c s*(P), certified in the scaled problem's units."""
    stances = problems(standard(6, 4, 451)) + problems(hard(6, 5, 452))
    assert check_priority_scaling(solve_interior_scalar, stances, scale) >= 8


def test_rigid_motion_and_order_do_not_change_the_answer():
    stances = problems(standard(4, 6, 461))
    compared = check_rigid_motion(solve_interior_scalar, stances, lambda k: [5, 3, 1, 0, 2, 4])
    assert compared >= 3  # (4 of 4 when written)


def test_declines_what_it_does_not_cover():
    two = problems(standard(1, 2, 471))[0]
    many = problems(standard(1, MAX_CONTACTS + 1, 472))[0]
    assert MIN_CONTACTS == 3
    assert solve_interior_scalar(two) is None
    assert solve_interior_scalar(many) is None
    four = problems(standard(1, 4, 473))[0]
    assert solve_interior_scalar(_with(four, mu=np.zeros(4))) is None  # no friction contact


def test_the_dispatcher_takes_the_kernel_for_few_contacts():
    """7 and 8 contacts (4 .. 6 friction contacts without limits take forcedist.dual_scalar
    first: tests/test_dual_scalar.py)."""
    taken = 0
    for problem in problems(hard(8, 7, 481)) + problems(hard(6, 8, 681)):
        result = solve_exact(problem)
        assert result.extras["certified"]
        taken += result.extras.get("kernel") == "scalar"
    assert taken >= 10
    for problem in problems(hard(2, MAX_CONTACTS + 1, 482)):
        assert solve_exact(problem).extras.get("kernel") != "scalar"
