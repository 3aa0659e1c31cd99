"""The component frame and the affine parametrisation F_Ci = a_i + B_i p (Eqs. 5-8)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from forcedist.component_frame import CONIC_VARIABLES, component_frame
from forcedist.errors import DegenerateContactsError, ShapeError
from forcedist.paper_example import paper_problem
from forcedist.problem import ContactProblem


def _random_problem(seed: int) -> ContactProblem:
    rng = np.random.default_rng(seed)
    return ContactProblem.from_arrays(
        rng.normal(size=(3, 3)) * 3.0,
        rng.normal(size=(3, 3)),
        rng.uniform(0.1, 1.0, 3),
        rng.normal(size=3) * 5.0,
        rng.normal(size=3) * 5.0,
    )


def test_paper_delta_components_and_edge_sums():
    frame = component_frame(paper_problem())
    # Eq. (5) and Eqs. (6)-(8), to the digits of NOTES.md
    np.testing.assert_allclose(frame.delta, [1.9009, 1.8759, 4.2230], atol=1e-4)
    assert frame.S_gamma == pytest.approx(0.08833, abs=1e-5)
    assert frame.S_alpha == pytest.approx(-0.04785, abs=1e-5)
    assert frame.S_beta == pytest.approx(0.03275, abs=1e-5)


def test_paper_forces_of_eq23_from_eq21():
    frame = component_frame(paper_problem())
    forces = frame.forces([1.211, 1.721, 2.678])
    expected = [[-2.393, -2.336, 1.827], [1.997, -1.594, 1.872], [0.396, 3.830, 4.300]]
    np.testing.assert_allclose(forces, expected, atol=1.5e-3)
    c = frame.components([1.211, 1.721, 2.678])
    # Eq. (22)
    assert (c.F_C2a, c.F_C3b, c.F_C1g) == pytest.approx((-1.259, -1.688, -2.590), abs=1.5e-3)


@settings(max_examples=40, derandomize=True, deadline=None)
@given(st.integers(0, 10_000), st.lists(st.floats(-10, 10), min_size=3, max_size=3))
def test_every_parameter_point_is_in_equilibrium(seed, p):
    problem = _random_problem(seed)
    frame = component_frame(problem)
    forces = frame.forces(p)
    scale = problem.load_scale + np.abs(forces).max()
    assert np.abs(problem.residual(forces)).max() <= 1e-12 * scale
    np.testing.assert_allclose(frame.parameters_from_forces(forces), p, atol=1e-9 * scale)


@pytest.mark.parametrize("seed", range(5))
def test_frame_geometry_and_basis_reconstruction(seed):
    problem = _random_problem(seed)
    f = component_frame(problem)
    r1, r2, r3 = problem.positions
    for e in (f.e_alpha, f.e_beta, f.e_gamma, f.e_delta):
        assert np.linalg.norm(e) == pytest.approx(1.0)
    np.testing.assert_allclose(np.cross(f.e_alpha, r2 - r1), 0, atol=1e-12)
    np.testing.assert_allclose(np.cross(f.e_beta, r3 - r2), 0, atol=1e-12)
    np.testing.assert_allclose(np.cross(f.e_gamma, r1 - r3), 0, atol=1e-12)
    for e in (f.e_alpha, f.e_beta, f.e_gamma):
        assert abs(e @ f.e_delta) < 1e-12
    p = np.array([0.3, -1.2, 2.0])
    c = f.components(p)
    forces = f.forces(p)
    np.testing.assert_allclose(
        forces[0], c.F_C1a * f.e_alpha + c.F_C1g * f.e_gamma + c.F_C1d * f.e_delta, atol=1e-12
    )
    np.testing.assert_allclose(
        forces[1], c.F_C2a * f.e_alpha + c.F_C2b * f.e_beta + c.F_C2d * f.e_delta, atol=1e-12
    )
    np.testing.assert_allclose(
        forces[2], c.F_C3b * f.e_beta + c.F_C3g * f.e_gamma + c.F_C3d * f.e_delta, atol=1e-12
    )
    # edge sums (Eqs. 6-8) hold for every p
    assert c.F_C1a + c.F_C2a == pytest.approx(f.S_alpha)
    assert c.F_C2b + c.F_C3b == pytest.approx(f.S_beta)
    assert c.F_C3g + c.F_C1g == pytest.approx(f.S_gamma)


def test_delta_components_agree_with_the_full_linear_system():
    """Eq. (5) explicit formulas equal the delta components of any equilibrium solution."""
    problem = _random_problem(7)
    f = component_frame(problem)
    A = problem.equilibrium_matrix()
    particular = np.linalg.lstsq(A, -problem.wrench, rcond=None)[0].reshape(3, 3)
    np.testing.assert_allclose(particular @ f.e_delta, f.delta, atol=1e-10)


def test_jacobians_have_one_zero_column_and_conic_variables():
    f = component_frame(paper_problem())
    for i, (jx, jy) in enumerate(CONIC_VARIABLES):
        zero = 3 - jx - jy
        np.testing.assert_array_equal(f.jacobians[i][:, zero], 0.0)
        u, v = f.edge_vectors(i)
        np.testing.assert_array_equal(u, f.jacobians[i][:, jx])
        np.testing.assert_array_equal(v, f.jacobians[i][:, jy])


def test_graph_points_and_vectorised_maps():
    f = component_frame(paper_problem())
    p = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    g = f.graph_points(p)
    np.testing.assert_array_equal(g.P1, [[3, 1], [6, 4]])
    np.testing.assert_array_equal(g.P2, [[1, 2], [4, 5]])
    np.testing.assert_array_equal(g.P3, [[2, 3], [5, 6]])
    assert f.forces(p).shape == (2, 3, 3)
    np.testing.assert_allclose(f.forces(p)[1], f.forces(p[1]))
    assert f.components(p).F_C1g.shape == (2,)


def test_degenerate_problems_are_rejected():
    n = [[0, 0, 1]] * 3
    with pytest.raises(DegenerateContactsError):
        component_frame(
            ContactProblem.from_arrays(
                [[0, 0, 0], [1, 0, 0], [2, 0, 0]], n, [0.5] * 3, [0, 0, -1], [0] * 3
            )
        )
    with pytest.raises(ShapeError):
        component_frame(
            ContactProblem.from_arrays(np.eye(2, 3), n[:2], [0.5] * 2, [0, 0, -1], [0] * 3)
        )
