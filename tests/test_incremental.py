"""The incremental margin-against-slip strategy with contact point priority (Section 4.1)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from forcedist.errors import DegenerateContactsError, ParameterError
from forcedist.exact import solve_exact, verify_certificate
from forcedist.incremental import solve_incremental
from forcedist.opening import intermediate_mu, margins_from_mu_star
from forcedist.paper_example import paper_problem
from forcedist.problem import ContactProblem
from forcedist.solution_space import SolutionSpace

PROPERTY = settings(
    max_examples=12,
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)


def random_stance(seed: int) -> ContactProblem:
    """Three feet around the origin, tilted normals, gravity at a centre of mass above them."""
    rng = np.random.default_rng(seed)
    angles = np.sort(rng.uniform(0, 2 * np.pi, 3))
    radius = rng.uniform(0.4, 1.0, 3)
    positions = np.column_stack(
        [radius * np.cos(angles), radius * np.sin(angles), rng.uniform(-0.15, 0.15, 3)]
    )
    normals = np.column_stack([rng.normal(0, 0.35, 3), rng.normal(0, 0.35, 3), np.ones(3)])
    mu = rng.uniform(0.3, 1.0, 3)
    priorities = rng.uniform(0.5, 2.0, 3)
    com = np.array([*(positions[:, :2].mean(axis=0) + rng.normal(0, 0.1, 2)), 0.6])
    force = np.array([0.0, 0.0, -rng.uniform(5, 50)]) + rng.normal(0, 1.0, 3)
    return ContactProblem.from_arrays(
        positions, normals, mu, force, np.cross(com, force), priorities
    )


def _angles(problem: ContactProblem, forces: np.ndarray) -> np.ndarray:
    n = problem.normals
    normal = np.sum(forces * n, axis=1)
    tangential = np.linalg.norm(forces - normal[:, None] * n, axis=1)
    return np.arctan2(tangential, normal)


def assert_valid_solution(problem: ContactProblem, result) -> None:
    """Equilibrium to 1e-9 of the load, every force inside its intermediate cone."""
    forces = result.forces
    scale = problem.load_scale
    assert np.abs(problem.residual(forces)).max() <= 1e-9 * scale
    assert np.all(np.sum(forces * problem.normals, axis=1) > 0)
    assert np.all(_angles(problem, forces) <= np.arctan(result.mu_star) + 1e-9)
    np.testing.assert_allclose(result.margins, margins_from_mu_star(problem.mu, result.mu_star))


def test_paper_example_friction_opening():
    result = solve_incremental(paper_problem(), opening="friction", step=0.1)
    assert result.feasible and result.method == "incremental" and result.opening == "friction"
    assert result.opening_scale == pytest.approx(0.6)
    np.testing.assert_allclose(result.mu_star, [0.120, 0.192, 0.090], atol=1e-3)  # Eq. (16)
    np.testing.assert_allclose(result.margins, [0.395, 0.388, 0.397], atol=5e-3)  # Eq. (25)
    expected = [[-2.393, -2.336, 1.827], [1.997, -1.594, 1.872], [0.396, 3.830, 4.300]]
    np.testing.assert_allclose(result.forces, expected, atol=0.02)  # Eq. (23)
    assert_valid_solution(paper_problem(), result)
    extras = result.extras
    assert extras["sweep_interval"] == pytest.approx([0.779, 1.419], abs=2e-3)
    assert extras["first_intersection"][0] == pytest.approx(1.211, abs=2e-3)
    assert extras["components"]["F_C2a"] == pytest.approx(-1.259, abs=0.02)


def test_previous_opening_has_no_solution():
    """s* is the first grid value: one step less has no solution (checked with a fine sweep)."""
    problem = paper_problem()
    result = solve_incremental(problem, opening="angle", step=0.01)
    assert result.feasible
    before = intermediate_mu(problem.mu, problem.priorities, result.opening_scale - 0.01, "angle")
    assert not SolutionSpace(problem, before).check_existence(sweep_step=1e-3).exists
    assert_valid_solution(problem, result)
    # angle opening at equal priorities gives equal margins (Section 4.1.2)
    np.testing.assert_allclose(result.margins, result.margins[0], atol=1e-12)


def test_priorities_change_the_opening_rates():
    problem = ContactProblem.from_arrays(
        paper_problem().positions,
        paper_problem().normals,
        paper_problem().mu,
        paper_problem().force,
        paper_problem().moment,
        priorities=[3.0, 1.0, 2.0],
    )
    result = solve_incremental(problem, opening="angle", step=0.01)
    assert result.feasible
    assert_valid_solution(problem, result)
    s = result.opening_scale
    np.testing.assert_allclose(result.margins, 1 - np.minimum(1, s / problem.priorities))
    assert result.margins[0] > result.margins[2] > result.margins[1]


def test_saturation_gives_zero_margin():
    """A low-priority contact that must work hard saturates at its real cone (margin 0)."""
    base = paper_problem()
    problem = ContactProblem.from_arrays(
        base.positions,
        base.normals,
        [0.2, 0.195, 0.15],
        base.force,
        base.moment,
        priorities=[1.0, 0.05, 1.0],
    )
    result = solve_incremental(problem, opening="angle", step=0.01)
    assert result.feasible
    assert result.extras["saturated"][1]
    assert result.margins[1] == 0.0 and result.mu_star[1] == pytest.approx(0.195)
    assert result.margins[0] > 0 and result.margins[2] > 0
    assert_valid_solution(problem, result)


def test_infeasible_stance_is_a_result():
    base = paper_problem()
    problem = ContactProblem.from_arrays(
        base.positions, base.normals, [0.05, 0.05, 0.05], base.force, base.moment
    )
    result = solve_incremental(problem, step=0.05)
    assert not result.feasible
    assert result.forces is None and result.margins is None
    np.testing.assert_allclose(result.mu_star, problem.mu)
    assert result.to_dict()["feasible"] is False


def test_bad_parameters_and_mu_zero():
    with pytest.raises(ParameterError, match="opening"):
        solve_incremental(paper_problem(), opening="cone")
    with pytest.raises(ParameterError, match="step"):
        solve_incremental(paper_problem(), step=0.0)
    with pytest.raises(ParameterError, match="sweep_step"):
        solve_incremental(paper_problem(), sweep_step=float("nan"))
    base = paper_problem()
    zero = ContactProblem.from_arrays(
        base.positions, base.normals, [0.2, 0.0, 0.15], base.force, base.moment
    )
    with pytest.raises(ParameterError, match="C2 has mu = 0"):
        solve_incremental(zero)
    line = ContactProblem.from_arrays(
        [[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 0, 1]] * 3, [0.5] * 3, [0, 0, -1], [0] * 3
    )
    with pytest.raises(DegenerateContactsError):
        solve_incremental(line)


STEP = 0.02


def _exact(problem: ContactProblem, opening: str = "angle"):
    """The independent oracle: forcedist's exact solver, its certificate checked."""
    result = solve_exact(problem, opening=opening)
    assert verify_certificate(problem, result)
    return result


@PROPERTY
@given(st.integers(0, 2**31 - 1), st.sampled_from(["angle", "friction"]))
def test_random_stances_agree_with_the_exact_solver(seed, opening):
    """About half of these stances have no solution: every branch is checked against the exact
    solver. A feasible result is a valid solution whose s is the exact s* rounded up to the
    grid (never below s*; at most three steps above it, the existence check's sweep being
    discrete); an infeasible one is either certified infeasible by the exact solver or a thin
    solution set the existence check's 40-step sweep missed, which a fine sweep then finds."""
    problem = random_stance(seed)
    result = solve_incremental(problem, opening=opening, step=STEP)
    exact = _exact(problem, opening)
    if result.feasible:
        assert_valid_solution(problem, result)
        assert exact.feasible
        assert exact.opening_scale - 1e-9 <= result.opening_scale
        assert result.opening_scale <= exact.opening_scale + 3 * STEP + 1e-9
    elif exact.feasible:
        fine = solve_incremental(
            problem, opening=opening, step=STEP, sweep_step=1e-4 * problem.load_scale
        )
        assert fine.feasible
        assert_valid_solution(problem, fine)
        assert fine.opening_scale >= exact.opening_scale - 1e-9


def test_a_thin_solution_set_needs_a_fine_sweep():
    """The case behind the second branch above (seed 94 of ``random_stance``): the exact
    optimum s* = 0.636 exists, the default 40-step sweep of Eq. (20)'s interval misses it at
    every grid opening, a sweep of 1e-4 of the load finds it at the next grid value."""
    problem = random_stance(94)
    exact = _exact(problem)
    assert exact.opening_scale == pytest.approx(0.636251187, abs=1e-6)
    assert not solve_incremental(problem, step=STEP).feasible
    fine = solve_incremental(problem, step=STEP, sweep_step=1e-4 * problem.load_scale)
    assert fine.feasible and fine.opening_scale == pytest.approx(0.64)
    assert_valid_solution(problem, fine)


def _rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else -q


@PROPERTY
@given(st.integers(0, 2**31 - 1))
def test_rigid_motion_invariance(seed):
    problem = random_stance(seed)
    rng = np.random.default_rng(seed + 1)
    R, t = _rotation(rng), rng.normal(0, 3.0, 3)
    a = solve_incremental(problem, step=0.02)
    b = solve_incremental(problem.transformed(R, t), step=0.02)
    assert a.feasible == b.feasible
    if a.feasible:
        assert a.opening_scale == pytest.approx(b.opening_scale)
        np.testing.assert_allclose(b.margins, a.margins, atol=1e-9)
        np.testing.assert_allclose(b.forces, a.forces @ R.T, atol=1e-6 * problem.load_scale)


@PROPERTY
@given(st.integers(0, 2**31 - 1), st.floats(0.01, 100.0))
def test_load_scaling(seed, k):
    problem = random_stance(seed)
    a = solve_incremental(problem, step=0.02)
    b = solve_incremental(problem.scaled_load(k), step=0.02)
    assert a.feasible == b.feasible
    if a.feasible:
        assert b.opening_scale == pytest.approx(a.opening_scale)
        np.testing.assert_allclose(b.margins, a.margins, atol=1e-9)
        np.testing.assert_allclose(b.forces, k * a.forces, atol=1e-6 * k * problem.load_scale)


@PROPERTY
@given(st.integers(0, 2**31 - 1), st.permutations([0, 1, 2]))
def test_permutation_invariance(seed, order):
    """The parametrisation depends on the order; the sweep is discrete, so s* may differ by a
    few steps. Feasibility with the cones fully open is checked at the real mu."""
    problem = random_stance(seed)
    permuted = problem.permuted(order)
    step = 0.02
    a = solve_incremental(problem, step=step)
    b = solve_incremental(permuted, step=step)
    if a.feasible and b.feasible:
        assert abs(a.opening_scale - b.opening_scale) <= 3 * step + 1e-9
        s = max(a.opening_scale, b.opening_scale)
        expected = margins_from_mu_star(
            problem.mu, intermediate_mu(problem.mu, problem.priorities, s, "angle")
        )
        late = a if a.opening_scale >= b.opening_scale else b
        late_margins = late.margins if late is a else late.margins[np.argsort(order)]
        np.testing.assert_allclose(late_margins, expected, atol=1e-9)
        assert_valid_solution(permuted, b)
    elif a.feasible != b.feasible:
        # only possible when the feasible set at full opening is thinner than the sweep step:
        # a fine sweep at the real cones must then agree with the feasible one
        fine_a = SolutionSpace(problem).check_existence(sweep_step=1e-4 * problem.load_scale)
        fine_b = SolutionSpace(permuted).check_existence(sweep_step=1e-4 * problem.load_scale)
        assert fine_a.exists and fine_b.exists
    elif _exact(problem).feasible:  # neither finds the thin set the fine sweep finds
        assert SolutionSpace(problem).check_existence(sweep_step=1e-4 * problem.load_scale).exists
    # else neither order finds a solution and the exact solver certifies there is none
