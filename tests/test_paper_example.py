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
