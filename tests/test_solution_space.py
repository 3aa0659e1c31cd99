"""The solution space and the existence check of Section 4.2 (Eq. 20, Figs. 8-9)."""

from __future__ import annotations

import numpy as np
import pytest

from forcedist.errors import ParameterError, ShapeError
from forcedist.paper_example import PAPER_MU_STAR, paper_problem
from forcedist.problem import ContactProblem
from forcedist.solution_space import SolutionSpace


@pytest.fixture(scope="module")
def star() -> SolutionSpace:
    return SolutionSpace(paper_problem(), PAPER_MU_STAR)


def _brute_force_rectangle(space: SolutionSpace, t: float, n: int = 301):
    """Sample the rectangle of F_C1a = t and test every sample against all three conics."""
    rect = space.rectangle(t)
    if rect.empty:
        return np.zeros((0, 3))
    b = np.linspace(rect.F_C2b.lower, rect.F_C2b.upper, n)
    g = np.linspace(rect.F_C3g.lower, rect.F_C3g.upper, n)
    B, G = np.meshgrid(b, g, indexing="ij")
    p = np.stack([np.full_like(B, t), B, G], axis=-1).reshape(-1, 3)
    return p[space.contains(p, tol=0.0)]


def test_sweep_interval_of_eq20(star):
    interval = star.sweep_interval()
    assert interval.lower == pytest.approx(0.779, abs=0.002)
    assert interval.upper == pytest.approx(1.419, abs=0.002)
    assert not interval.clipped
    e1, e2, _ = star.conics
    assert e1.projection(1).lower == pytest.approx(0.476, abs=0.002)  # NOTES.md
    assert e2.projection(0).upper == pytest.approx(2.321, abs=0.002)


def test_fig8_sweep_value_has_no_solution(star):
    assert not star.intersect_rectangle(0.907).nonempty
    assert _brute_force_rectangle(star, 0.907).shape[0] == 0


@pytest.mark.parametrize("t", np.linspace(0.78, 1.41, 15))
def test_rectangle_test_agrees_with_sampling(star, t):
    hit = star.intersect_rectangle(t)
    samples = _brute_force_rectangle(star, t)
    if samples.shape[0]:
        assert hit.nonempty
    if hit.nonempty:
        p = np.array([t, *hit.point])
        assert star.contains(p, tol=1e-9)
        for v in hit.vertices:  # every reported vertex is in the intersection
            assert star.contains(np.array([t, *v]), tol=1e-9)


def test_rectangle_points_are_in_e1_and_e2(star):
    rect = star.rectangle(1.3)
    e1, e2, _ = star.conics
    for g in (rect.F_C3g.lower, rect.F_C3g.upper):
        assert abs(e1.evaluate(g, 1.3)) < 1e-9
    for b in (rect.F_C2b.lower, rect.F_C2b.upper):
        assert abs(e2.evaluate(1.3, b)) < 1e-9


def test_existence_check_on_the_paper_example(star):
    check = star.check_existence()
    assert check.exists
    assert check.sweep_value == pytest.approx(1.211, abs=0.002)  # Fig. 9
    assert star.contains(check.parameters, tol=1e-9)
    assert star.contains(check.first, tol=1e-9)
    np.testing.assert_allclose(check.parameters, check.first, atol=1e-5)
    # the first hit is preceded by sweep values without solution
    assert not star.intersect_rectangle(check.sweep_value - check.sweep_step).nonempty
    forces = star.forces(check.parameters)
    assert np.abs(star.problem.residual(forces)).max() < 1e-12


def test_finer_sweep_finds_an_earlier_first_intersection(star):
    coarse = star.check_existence()
    fine = star.check_existence(sweep_step=1e-3)
    assert fine.exists and fine.sweep_value <= coarse.sweep_value
    assert fine.sweep_value == pytest.approx(1.206, abs=0.002)  # the true first contact


def test_no_solution_with_narrow_cones():
    space = SolutionSpace(paper_problem(), 0.5 * paper_problem().mu)
    check = space.check_existence(sweep_step=1e-3)
    assert not check.exists and check.parameters is None


def test_solution_space_contains_is_vectorised(star):
    p = np.array([star.check_existence().parameters, [0.0, 0.0, 0.0]])
    inside = star.contains(p)
    assert inside.shape == (2,) and inside[0] and not inside[1]
    assert star.conic_values(p).shape == (2, 3)


def test_unbounded_conics_use_the_force_bound():
    # tilted normals: hyperbolic sections, projections cut by the force bound
    problem = ContactProblem.from_arrays(
        [[1, 0, 0], [-0.5, 0.87, 0], [-0.5, -0.87, 0]],
        [[1, 0, 0.35], [-0.5, 0.87, 0.35], [-0.5, -0.87, 0.35]],
        [0.8, 0.8, 0.8],
        [0, 0, -10],
        [0, 0, 0],
    )
    space = SolutionSpace(problem, force_bound=500.0)
    kinds = {c.kind.value for c in space.conics}
    assert "hyperbola" in kinds
    interval = space.sweep_interval()
    assert interval.clipped and interval.bounded
    assert max(abs(interval.lower), abs(interval.upper)) <= 500.0
    check = space.check_existence()
    assert check.exists
    assert space.contains(check.parameters, tol=1e-9)


def test_bad_arguments():
    with pytest.raises(ShapeError):
        SolutionSpace(paper_problem(), [0.1, 0.2])
    with pytest.raises(ParameterError):
        SolutionSpace(paper_problem(), [0.1, -0.2, 0.1])
    with pytest.raises(ParameterError):
        SolutionSpace(paper_problem(), force_bound=0.0)
    with pytest.raises(ParameterError):
        SolutionSpace(paper_problem()).check_existence(sweep_step=-1.0)
