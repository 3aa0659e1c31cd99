"""Checks that every single-stance kernel must pass, shared by tests/test_interior_scalar.py and
tests/test_dual_scalar.py (forcedist.interior_scalar, forcedist.dual_scalar).

Each takes the kernel as ``solve(problem, opening) -> ForceDistribution | None`` (None: the
kernel leaves the stance to the caller) and the stances, asserts what must hold for every stance
the kernel decides, and returns how many it decided, so that each test states its own minimum:

* :func:`tagged`: the kernel, asserting that its answers say so (``extras["kernel"]``);
* :func:`check_answers`: every answer against the oracle (verdict, s*, certificate);
* :func:`check_separating_wrenches`: infeasible answers carry a separating wrench (Farkas:
  v_i = A_i^T y in the dual of every real cone and y . w > 0, L(y) = +inf), and the oracle agrees;
* :func:`check_priority_scaling`: s*(c P) = c s*(P), certified in the scaled problem's units;
* :func:`check_rigid_motion`: a rotation, a translation and a reordering of the contacts do
  not change the verdict or s* (to 1e-8);
* :func:`check_saturated_cones`: priorities over four decades, against the oracle, counting the
  answers where a cone is saturated (margin 0: at its real cone).
"""

from __future__ import annotations

import numpy as np
from _conic_oracle import check_against_oracle, oracle_s_star, with_arrays

from forcedist.bounds import lower_bound
from forcedist.exact import verify_certificate

#: The rigid motion of :func:`check_rigid_motion`: 0.7 rad about z, then a shift.
ROTATION = np.array(
    [[np.cos(0.7), -np.sin(0.7), 0.0], [np.sin(0.7), np.cos(0.7), 0.0], [0.0, 0.0, 1.0]]
)
SHIFT = (0.3, -2.0, 1.5)


def tagged(solve, kernel: str):
    """``solve`` that also asserts each answer is tagged as the kernel's
    (``extras["kernel"] == kernel``, ``extras["solver"] == "interior"``)."""

    def solve_tagged(problem, opening):
        result = solve(problem, opening)
        if result is not None:
            assert result.extras["kernel"] == kernel and result.extras["solver"] == "interior"
        return result

    return solve_tagged


def check_answers(solve, stances, opening: str = "angle") -> tuple[int, int]:
    """:func:`check_against_oracle` on every answer; returns (decided, feasible answers)."""
    decided = feasible = 0
    for problem in stances:
        result = solve(problem, opening)
        if result is None:
            continue
        decided += 1
        feasible += check_against_oracle(problem, result, opening)
    return decided, feasible


def check_separating_wrench(problem, result) -> None:
    """An infeasible ``result``: a ``"separating_wrench"`` certificate with y . w > 0 and
    L(y) = +inf (:func:`forcedist.bounds.lower_bound`), passing ``verify_certificate``, and the
    oracle finds no solution either."""
    cert = result.extras["certificate"]
    assert cert["kind"] == "separating_wrench"
    y = np.asarray(cert["dual_wrench"])
    assert float(y @ problem.wrench) > 0.0
    assert lower_bound(problem, y) == np.inf
    assert verify_certificate(problem, result)
    assert oracle_s_star(problem) is None


def check_separating_wrenches(solve, stances) -> int:
    """:func:`check_separating_wrench` on every infeasible answer; returns their count."""
    found = 0
    for problem in stances:
        result = solve(problem, "angle")
        if result is None or result.feasible:
            continue
        found += 1
        check_separating_wrench(problem, result)
    return found


def check_priority_scaling(solve, stances, scale: float) -> int:
    """Priorities times ``scale``: the same verdict, s* times ``scale`` (to 1e-6 x max(1, s*)),
    certified in the scaled problem; returns how many stances both calls decided."""
    decided = 0
    for problem in stances:
        q = with_arrays(problem, priorities=problem.priorities * scale)
        result, base = solve(q, "angle"), solve(problem, "angle")
        if result is None or base is None:
            continue
        decided += 1
        assert verify_certificate(q, result)
        assert result.feasible == base.feasible
        if result.feasible:
            s = result.opening_scale / scale
            assert abs(s - base.opening_scale) <= 1e-6 * max(1.0, s)
    return decided


def check_rigid_motion(solve, stances, order=None) -> int:
    """The stance moved by :data:`ROTATION` and :data:`SHIFT` and its contacts reordered
    (``order(k)``, default reversed): the same verdict and s* (to 1e-8); returns how many
    stances both calls decided."""
    compared = 0
    for problem in stances:
        k = problem.num_contacts
        perm = list(range(k))[::-1] if order is None else order(k)
        base = solve(problem, "angle")
        moved = solve(problem.transformed(ROTATION, list(SHIFT)).permuted(perm), "angle")
        if base is None or moved is None:
            continue
        compared += 1
        assert base.feasible == moved.feasible
        if base.feasible:
            assert abs(base.opening_scale - moved.opening_scale) <= 1e-8
    return compared


def check_saturated_cones(solve, stances, rng) -> tuple[int, int]:
    """Priorities drawn from {1e-2, 1, 10, 1e2} per contact (``rng``), every answer against the
    oracle (:func:`check_against_oracle`); returns (decided, feasible answers with a saturated
    friction cone: margin exactly 0)."""
    decided = saturated = 0
    for problem in stances:
        q = with_arrays(
            problem, priorities=rng.choice([1e-2, 1.0, 10.0, 1e2], problem.num_contacts)
        )
        result = solve(q, "angle")
        if result is None:
            continue
        decided += 1
        if check_against_oracle(q, result):
            saturated += int(np.any(result.margins[q.mu > 0] == 0.0))
    return decided, saturated
