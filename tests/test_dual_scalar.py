"""The sub-stance / dual max-min kernel of one stance (forcedist.dual_scalar) against an oracle.

Oracle: ``tests/_conic_oracle.py`` (``oracle_s_star``: cvxpy + Clarabel bisection, its own frames
and cones). On random 4-, 5- and 6-contact stances of the standard and the hard family
(benchmarks/stance_families.py; seeds not used while the kernel was written), both openings,
saturated cones and priorities over decades, infeasible stances: the verdict must equal the
oracle's, s* agree to 1e-6 (relative to max(1, s*)), and every answer pass
forcedist.exact.verify_certificate in the problem's units (optimal: forces in exact equilibrium
inside their cones at s*, the KKT dual bound L(y) >= s* - 1e-7; infeasible: a separating wrench,
L = +inf). Stances the kernel does not cover (cables, force limits, fewer than 4 or more than
MAX_CONTACTS contacts) return None, and the dispatcher still answers them (8 contacts, cables:
against the oracle). The checks both single-stance kernels share (oracle agreement, separating
wrenches, priority scaling, rigid motion, saturated cones) are in ``tests/_kernel_checks.py``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from _conic_oracle import check_against_oracle as _check
from _conic_oracle import with_arrays as _with
from _kernel_checks import (
    check_answers,
    check_priority_scaling,
    check_rigid_motion,
    check_saturated_cones,
    check_separating_wrench,
    check_separating_wrenches,
    tagged,
)

from forcedist.dual_scalar import MAX_CONTACTS, MIN_CONTACTS, solve_dual_scalar
from forcedist.exact import solve_exact, verify_certificate
from forcedist.problem import ContactProblem

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from stance_families import hard, problems, standard

_tagged = tagged(solve_dual_scalar, "dual")


@pytest.mark.parametrize(
    ("family", "k", "count", "seed"),
    [
        (standard, 4, 10, 1401),
        (hard, 4, 14, 1402),
        (standard, 5, 6, 1503),
        (hard, 5, 10, 1504),
        (standard, 6, 6, 1605),
        (hard, 6, 10, 1606),
    ],
)
def test_kernel_agrees_with_the_oracle(family, k, count, seed):
    # (stances left to the interior point kernels: tests below, test_interior_scalar)
    decided, feasible = check_answers(_tagged, problems(family(count, k, seed)))
    assert decided >= 0.5 * count and feasible >= 1


def test_friction_opening_agrees_with_the_oracle():
    stances = problems(standard(6, 4, 1413)) + problems(hard(8, 5, 1513))
    decided, _feasible = check_answers(_tagged, stances, "friction")
    assert decided >= 7


def test_infeasible_stances_get_a_separating_wrench():
    """Farkas: v_i = A_i^T y in the dual of every real cone and y . w > 0 prove that no forces
    exist (L(y) = +inf); the oracle agrees."""
    stances = problems(hard(24, 4, 1417)) + problems(hard(14, 6, 1617))
    assert check_separating_wrenches(solve_dual_scalar, stances) >= 6


def test_infeasible_stances_no_sub_stance_separates():
    """Infeasible stances whose sub-stances' separating wrenches each fail at some other contact
    are decided by the nearest-point Newton (step 3): a wrench that separates every contact."""
    import forcedist.dual_scalar as kernel

    found = 0
    for problem in problems(hard(120, 4, 1421)):
        sub_only = kernel.START_TRIES
        try:
            kernel.START_TRIES = 0  # no Newton: step 1 alone
            first = solve_dual_scalar(problem)
        finally:
            kernel.START_TRIES = sub_only
        if first is not None:
            continue
        result = solve_dual_scalar(problem)
        if result is None or result.feasible:
            continue
        found += 1
        check_separating_wrench(problem, result)
    assert found >= 3


def test_both_steps_answer():
    """Optima with three loaded contacts (a sub-stance proves it, step 1) and with more (the
    active-set Newton, step 2) both occur, and the unloaded forces are exactly zero."""
    loaded = set()
    for problem in problems(hard(40, 4, 1431)) + problems(hard(20, 5, 1531)):
        result = solve_dual_scalar(problem)
        if result is None or not result.feasible:
            continue
        count = int(np.sum(np.linalg.norm(result.forces, axis=1) > 0.0))
        loaded.add(min(count, 4))
        assert verify_certificate(problem, result)
    assert loaded == {3, 4}
    for problem in problems(hard(3, 4, 1432)):
        result = solve_dual_scalar(problem)
        if result is not None and result.feasible:
            _check(problem, result)


def test_saturated_cones_and_extreme_priorities():
    """Priorities over four decades saturate the cones of the low-priority contacts (margin 0
    at the optimum); through solve_exact, which scales the priorities first."""

    def through_solve_exact(q, opening):
        result = solve_exact(q, opening)
        return result if result.extras.get("kernel") == "dual" else None

    stances = problems(hard(12, 4, 1441)) + problems(standard(6, 6, 1641))
    decided, saturated = check_saturated_cones(
        through_solve_exact, stances, np.random.default_rng(1441)
    )
    assert decided >= 8 and saturated >= 1


@pytest.mark.parametrize("scale", [1e-2, 1e2])
def test_priorities_scaled_scale_s_star(scale):
    """s*(c P) = c s*(P), certified in the scaled problem's units."""
    stances = problems(standard(6, 4, 1451)) + problems(hard(6, 5, 1452))
    assert check_priority_scaling(solve_dual_scalar, stances, scale) >= 8


def test_rigid_motion_and_order_do_not_change_the_answer():
    stances = problems(standard(4, 6, 1461)) + problems(hard(6, 4, 1462))
    assert check_rigid_motion(solve_dual_scalar, stances) >= 5


def test_declines_what_it_does_not_cover():
    assert (MIN_CONTACTS, MAX_CONTACTS) == (4, 6)
    assert solve_dual_scalar(problems(standard(1, 3, 1471))[0]) is None
    assert solve_dual_scalar(problems(standard(1, MAX_CONTACTS + 1, 1472))[0]) is None
    four = problems(standard(1, 4, 1473))[0]
    mu = four.mu.copy()
    mu[1] = 0.0
    assert solve_dual_scalar(_with(four, mu=mu)) is None  # a cable
    capped = ContactProblem.from_arrays(
        four.positions,
        four.normals,
        four.mu,
        four.force,
        four.moment,
        four.priorities,
        max_forces=[100.0, 100.0, 100.0, 100.0],
    )
    assert solve_dual_scalar(capped) is None  # a force limit


def test_the_dispatcher_takes_the_kernel_and_the_rest_still_agrees():
    """solve_exact takes this kernel for 4 .. 6 friction contacts; 8 contacts and cables go to
    the interior point kernels, with the same answers as the oracle."""
    taken = 0
    for problem in problems(hard(8, 4, 1481)) + problems(hard(6, 6, 1681)):
        result = solve_exact(problem)
        assert result.extras["certified"]
        taken += result.extras.get("kernel") == "dual"
    assert taken >= 8
    for problem in problems(hard(4, 8, 1482)):
        result = solve_exact(problem)
        assert result.extras.get("kernel") != "dual"
        _check(problem, result)
    rng = np.random.default_rng(1483)
    for problem in problems(standard(3, 5, 1483)):
        mu = problem.mu.copy()
        mu[rng.integers(5)] = 0.0
        q = _with(problem, mu=mu)
        result = solve_exact(q)
        assert result.extras.get("kernel") != "dual"
        _check(q, result)


def test_sub_stances_are_ordered_by_the_minimum_norm_forces():
    """_min_norm_loads against numpy's minimum-norm least squares of the 6 x 3k equilibrium
    system (positions far from the origin), and the order it gives: every sub-stance once,
    by decreasing load kept; collinear contacts keep the lexicographic order."""
    from itertools import combinations, pairwise

    from forcedist.dual_scalar import _min_norm_loads, _sub_stance_order

    rng = np.random.default_rng(21)
    for k in (4, 5, 6, 8):
        for _ in range(10):
            pos = rng.normal(size=(k, 3)) + rng.normal(size=3) * 10
            force, moment = rng.normal(size=3) * 5, rng.normal(size=3) * 5
            A = np.zeros((6, 3 * k))
            for i, r in enumerate(pos):
                A[:3, 3 * i : 3 * i + 3] = np.eye(3)
                A[3:, 3 * i : 3 * i + 3] = [[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]]
            f = np.linalg.lstsq(A, -np.concatenate([force, moment]), rcond=None)[0]
            expected = np.linalg.norm(f.reshape(k, 3), axis=1)
            loads = _min_norm_loads(pos.tolist(), force.tolist(), moment.tolist())
            np.testing.assert_allclose(loads, expected, rtol=1e-9, atol=1e-9)
            order = _sub_stance_order(pos.tolist(), force.tolist(), moment.tolist())
            assert sorted(order) == list(combinations(range(k), 3))
            kept = [sum(expected[i] for i in t) for t in order]
            assert all(a >= b - 1e-9 for a, b in pairwise(kept))
    line = [[float(t), 2.0 * t, 0.5] for t in range(5)]
    assert _min_norm_loads(line, [0.0, 0.0, -1.0], [0.1, 0.0, 0.0]) is None
    assert _sub_stance_order(line, [0.0, 0.0, -1.0], [0.1, 0.0, 0.0]) == list(
        combinations(range(5), 3)
    )
