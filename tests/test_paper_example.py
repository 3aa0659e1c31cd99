"""Every printed number of the paper's example (Eqs. 5-11, 16-25) within its tolerance."""

from __future__ import annotations

import pytest

from forcedist.paper_example import (
    PAPER_VALUES,
    compare_with_paper,
    paper_problem,
    paper_solution,
)

TOLERANCES = {  # the "Must show" tolerances, by equation
    **{f"Eq. ({n})": 0.002 for n in (5, 6, 7, 8, 9, 10, 11, 17, 18, 19, 20)},
    "Eq. (16)": 0.001,
    "Eq. (25)": 0.005,
    **{f"Eq. ({n})": 0.02 for n in (21, 22, 23)},
}


@pytest.fixture(scope="module")
def rows():
    return compare_with_paper(paper_problem(), paper_solution())


def test_every_equation_is_covered():
    equations = {value.equation for value in PAPER_VALUES}
    assert equations == set(TOLERANCES)
    assert len(PAPER_VALUES) == 65
    for value in PAPER_VALUES:
        assert value.tolerance == TOLERANCES[value.equation]


@pytest.mark.parametrize("index", range(len(PAPER_VALUES)))
def test_paper_value(rows, index):
    row = rows[index]
    assert abs(row.ours - row.paper) <= TOLERANCES[row.equation], row
    assert row.ok


def test_paper_solution_is_the_s_06_grid_point():
    solution = paper_solution()
    assert solution.opening_scale == pytest.approx(0.6)
    assert solution.extras["steps"] == 6


@pytest.mark.parametrize("opening,s_star", [("friction", 0.595540), ("angle", 0.603544)])
def test_exact_optimum_is_confirmed_by_an_independent_cvxpy_program(opening, s_star):
    """The exact optimum of the paper's example (friction opening 0.595540, angle opening
    0.603544; the paper's incremental grid stops at 0.6): solve_exact's s* to 5e-7 and its
    certificate, confirmed by the cvxpy + Clarabel bisection of ``tests/_conic_oracle.py`` (its
    own frames, cones and equilibrium matrix; none of forcedist's solvers, not forcedist.general)
    to 1e-7, both openings."""
    from _conic_oracle import oracle_s_star

    from forcedist.exact import solve_exact, verify_certificate

    problem = paper_problem()
    result = solve_exact(problem, opening)
    assert result.feasible and result.extras["certified"]
    assert abs(result.opening_scale - s_star) <= 5e-7
    assert verify_certificate(problem, result, tol=1e-10)
    oracle = oracle_s_star(problem, opening, tol=1e-10)
    assert oracle is not None and abs(oracle - s_star) <= 5e-7
    assert abs(oracle - result.opening_scale) <= 1e-7
