"""Section 5 criteria: inscribed sphere, bounding box and inscribed box of the solution volume.

Oracles: the cone inequalities of the Cartesian forces (not the conic code), an independent
cvxpy model of the volume, an independent distance function (exact ray exits on 3600 directions)
maximised by scipy, dense sphere sampling, equilibrium residuals, rigid motions and load scaling.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from forcedist.component_frame import CONIC_VARIABLES, component_frame
from forcedist.criteria import (
    BoxRatioError,
    bounding_box,
    inscribed_box,
    inscribed_sphere,
    parse_box_ratio,
    slip_margins,
    solve_box,
    solve_sphere,
    sphere_margin,
)
from forcedist.errors import ShapeError
from forcedist.exact import solve_exact
from forcedist.paper_example import paper_problem
from forcedist.problem import Contact, ContactProblem
from forcedist.solution_space import SolutionSpace
from planner.cli import main

CONTRACT_KEYS = {"feasible", "forces", "margins", "mu_star", "method", "opening", "opening_scale"}

#: Cone membership slack of sampled forces, relative to |F| (the sphere radius is optimal to a
#: relative bracket of 1e-8, so its surface may exceed the boundary by that much).
CONE_TOL = 1e-7


def cone_slack(problem: ContactProblem, forces) -> np.ndarray:
    """mu_i n_i . F_i - |F_i - (n_i . F_i) n_i| per contact, over |F_i| (>= 0 inside), (..., 3)."""
    forces = np.asarray(forces, dtype=float)
    normals = problem.normals
    fn = np.sum(forces * normals, axis=-1)
    ft = np.linalg.norm(forces - fn[..., None] * normals, axis=-1)
    size = np.maximum(np.linalg.norm(forces, axis=-1), 1e-300)
    return np.minimum(problem.mu * fn - ft, fn) / size


def inside_all(problem, frame, points, tol=CONE_TOL) -> np.ndarray:
    return np.all(cone_slack(problem, frame.forces(points)) >= -tol, axis=-1)


def fibonacci_sphere(count: int) -> np.ndarray:
    k = np.arange(count) + 0.5
    z = 1.0 - 2.0 * k / count
    phi = np.pi * (1.0 + 5**0.5) * k
    r = np.sqrt(1.0 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def random_stance(rng, walls: bool = False) -> ContactProblem:
    """A random 3-contact stance with a solution (tilted normals; walls: opposing normals)."""
    while True:
        angles = np.sort(rng.uniform(0.0, 2.0 * np.pi, 3))
        radii = rng.uniform(0.5, 1.5, 3)
        positions = np.column_stack(
            [radii * np.cos(angles), radii * np.sin(angles), rng.uniform(-0.2, 0.2, 3)]
        )
        if walls:
            normals = np.column_stack(
                [-positions[:, 0], -positions[:, 1], rng.uniform(0.0, 0.6, 3)]
            )
        else:
            normals = np.column_stack([rng.normal(0, 0.4, 3), rng.normal(0, 0.4, 3), np.ones(3)])
        mu = rng.uniform(0.3, 1.0, 3)
        force = np.array([rng.normal(0.0, 1.0), rng.normal(0.0, 1.0), -10.0])
        problem = ContactProblem.from_arrays(positions, normals, mu, force, rng.normal(0.0, 1.0, 3))
        if solve_exact(problem).feasible:
            return problem


def _stances():
    rng = np.random.default_rng(20060501)
    stances = [("paper", paper_problem())]
    stances += [(f"random{i}", random_stance(rng)) for i in range(5)]
    return stances


STANCES = _stances()


@pytest.fixture(scope="module")
def spheres():
    return {name: inscribed_sphere(p) for name, p in STANCES}


# -- the inscribed sphere -------------------------------------------------------------------------


@pytest.mark.parametrize(("name", "problem"), STANCES)
def test_sphere_lies_inside_the_volume(name, problem, spheres):
    sphere = spheres[name]
    assert sphere.feasible and sphere.radius > 0.0 and not sphere.bound_active
    frame = component_frame(problem)
    surface = sphere.centre + sphere.radius * fibonacci_sphere(2000)
    assert np.all(inside_all(problem, frame, surface))
    assert np.all(
        inside_all(problem, frame, sphere.centre + 0.5 * sphere.radius * fibonacci_sphere(500))
    )
    # certified bracket of the radius
    assert sphere.radius <= sphere.radius_upper_bound <= sphere.radius * (1.0 + 1e-8)


@pytest.mark.parametrize(("name", "problem"), STANCES)
def test_sphere_is_maximal_at_its_centre(name, problem, spheres):
    sphere = spheres[name]
    frame = component_frame(problem)
    surface = sphere.centre + sphere.radius * (1.0 + 1e-3) * fibonacci_sphere(200_000)
    assert not np.all(inside_all(problem, frame, surface, tol=0.0))
    # it touches at least two cylinders (three-cylinder intersection) or one with sliding room
    assert np.sum(sphere.distances <= sphere.radius * (1 + 1e-6)) >= 1


def _independent_distance(problem, frame, i, points, rays: int = 3600) -> np.ndarray:
    """Distance of p's projection to cylinder i's boundary: min over rays in the (jx, jy) plane
    of the exact exit distance, from the cone inequality of the Cartesian force."""
    jx, jy = CONIC_VARIABLES[i]
    theta = np.linspace(0.0, 2.0 * np.pi, rays, endpoint=False)
    W = np.zeros((rays, 3))
    W[:, jx], W[:, jy] = np.cos(theta), np.sin(theta)
    n, mu = problem.normals[i], problem.mu[i]
    Bw = W @ frame.jacobians[i].T  # dF/dt per ray (rays, 3)
    out = np.empty(points.shape[0])
    for k, p in enumerate(points):
        F = frame.forces(p)[i]
        # g(t) = mu^2 (n.F(t))^2 - |F(t)|^2 + (n.F(t))^2 (1 + 0) ... inside: g >= 0, n.F >= 0
        fn, dn = F @ n, Bw @ n
        c2 = (1 + mu**2) * dn**2 - np.sum(Bw * Bw, axis=1)
        c1 = 2 * ((1 + mu**2) * fn * dn - Bw @ F)
        c0 = (1 + mu**2) * fn**2 - F @ F
        if c0 < 0 or fn < 0:
            out[k] = -np.inf
            continue
        disc = np.maximum(c1 * c1 - 4 * c2 * c0, 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            roots = np.stack([(-c1 - np.sqrt(disc)) / (2 * c2), (-c1 + np.sqrt(disc)) / (2 * c2)])
        roots = np.where(roots >= 0, roots, np.inf)
        # the branch plane n.F(t) = 0 also bounds the physical region
        with np.errstate(divide="ignore", invalid="ignore"):
            plane = np.where(dn < 0, -fn / dn, np.inf)
        out[k] = float(np.min(np.minimum(roots.min(axis=0), plane)))
    return out


@pytest.mark.parametrize(("name", "problem"), STANCES[:4])
def test_no_larger_sphere_found_by_an_independent_optimiser(name, problem, spheres):
    from scipy.optimize import minimize

    sphere = spheres[name]
    frame = component_frame(problem)

    def radius(p):
        p = np.atleast_2d(p)
        return min(_independent_distance(problem, frame, i, p)[0] for i in range(3))

    # the independent distance agrees at the centre (sampling error ~ 4e-7 relative)
    assert radius(sphere.centre) == pytest.approx(sphere.radius, rel=1e-5)
    rng = np.random.default_rng(7)
    best = -np.inf
    starts = [sphere.centre] + [
        sphere.centre + 0.3 * sphere.radius * rng.standard_normal(3) for _ in range(3)
    ]
    for start in starts:
        res = minimize(
            lambda p: -radius(p),
            start,
            method="Nelder-Mead",
            options={"xatol": 1e-9 * sphere.radius, "fatol": 1e-12, "maxiter": 400},
        )
        best = max(best, -res.fun)
    assert best <= sphere.radius * (1.0 + 1e-5)


def test_paper_example_sphere_values(spheres):
    # the paper prints no sphere; pin our value (three cylinders touch) for regressions
    sphere = spheres["paper"]
    assert sphere.radius == pytest.approx(0.5054164640, rel=1e-7)
    np.testing.assert_allclose(sphere.distances, sphere.radius, rtol=1e-8)


# -- the bounding box -----------------------------------------------------------------------------


def _cvxpy_extreme(problem, j: int, sign: float, bound: float) -> float:
    import cvxpy as cp

    frame = component_frame(problem)
    p = cp.Variable(3)
    constraints = [cp.abs(p) <= bound]
    for i in range(3):
        F = frame.offsets[i] + frame.jacobians[i] @ p
        n = problem.normals[i]
        constraints.append(cp.norm(F - (n @ F) * n) <= problem.mu[i] * (n @ F))
    cp.Problem(cp.Minimize(sign * p[j]), constraints).solve(
        solver=cp.SCS, eps=1e-10, max_iters=200000
    )
    return float(p.value[j])


@pytest.mark.parametrize(("name", "problem"), STANCES[:4])
def test_bounding_box_contains_the_volume_and_touches_every_face(name, problem):
    box = bounding_box(problem)
    assert box.feasible and not np.any(box.clipped)
    frame = component_frame(problem)
    scale = np.max(box.upper - box.lower)
    # sampled volume points lie inside the box
    rng = np.random.default_rng(3)
    pad = 0.2 * (box.upper - box.lower)
    samples = rng.uniform(box.lower - pad, box.upper + pad, (100_000, 3))
    inside = samples[inside_all(problem, frame, samples, tol=0.0)]
    assert inside.shape[0] > 1000
    assert np.all(inside >= box.lower - 1e-9 * scale) and np.all(inside <= box.upper + 1e-9 * scale)
    # each face is touched: the extreme point is in the volume and on the face
    for j in range(3):
        for points, value in ((box.lower_points, box.lower), (box.upper_points, box.upper)):
            assert inside_all(problem, frame, points[j][None, :], tol=1e-7)[0]
            assert points[j][j] == pytest.approx(value[j], abs=1e-12 * scale)
    # an independent model (cvxpy + SCS) finds the same extremes
    for j in range(3):
        assert _cvxpy_extreme(problem, j, 1.0, box.force_bound) == pytest.approx(
            box.lower[j], abs=1e-5 * scale
        )
        assert -_cvxpy_extreme(problem, j, -1.0, box.force_bound) == pytest.approx(
            -box.upper[j], abs=1e-5 * scale
        )
    # the inside flag agrees with an independent membership test
    assert box.centre_inside == bool(inside_all(problem, frame, box.centre[None, :], tol=1e-9)[0])
    np.testing.assert_allclose(box.centre, 0.5 * (box.lower + box.upper))


# -- the largest inscribed box --------------------------------------------------------------------


@pytest.mark.parametrize(("name", "problem"), STANCES[:4])
@pytest.mark.parametrize("ratio", [(1, 1, 1), (1, 2, 3)])
def test_inscribed_box_fits_and_is_maximal(name, problem, ratio):
    box = inscribed_box(problem, ratio)
    assert box.feasible and not box.bound_active
    frame = component_frame(problem)
    np.testing.assert_allclose(
        box.sides / box.sides.max(), np.array(ratio) / max(ratio), rtol=1e-12
    )
    assert np.all(inside_all(problem, frame, box.vertices, tol=1e-7))
    # the whole box (a grid on it) lies inside, V being convex
    grid = np.stack(np.meshgrid(*[np.linspace(-0.5, 0.5, 5)] * 3, indexing="ij"), -1).reshape(-1, 3)
    assert np.all(inside_all(problem, frame, box.centre + grid * box.sides, tol=1e-7))
    bigger = box.centre + (box.vertices - box.centre) * (1.0 + 1e-3)
    assert not np.all(inside_all(problem, frame, bigger, tol=0.0))


def test_inscribed_box_agrees_with_cvxpy():
    import cvxpy as cp

    problem = STANCES[1][1]
    ratio = np.array([1.0, 2.0, 3.0]) / 3.0
    frame = component_frame(problem)
    c, t = cp.Variable(3), cp.Variable()
    constraints = []
    for sign in np.array([[a, b, d] for a in (-1, 1) for b in (-1, 1) for d in (-1, 1)]):
        v = c + cp.multiply(0.5 * sign * ratio, t)
        for i in range(3):
            F = frame.offsets[i] + frame.jacobians[i] @ v
            n = problem.normals[i]
            constraints.append(cp.norm(F - (n @ F) * n) <= problem.mu[i] * (n @ F))
    cp.Problem(cp.Maximize(t), constraints).solve(solver=cp.SCS, eps=1e-10, max_iters=200000)
    box = inscribed_box(problem, ratio)
    assert box.sides.max() == pytest.approx(float(t.value), rel=1e-5)


# -- ForceDistribution results --------------------------------------------------------------------


@pytest.mark.parametrize(("name", "problem"), STANCES[:3])
def test_results_balance_and_report_eq14_margins(name, problem):
    for result in (solve_sphere(problem), solve_box(problem), solve_box(problem, "1,1,2")):
        assert result.feasible and result.bounded
        assert result.method in ("sphere", "box") and result.opening == "angle"
        np.testing.assert_array_equal(result.mu_star, problem.mu)
        residual = np.abs(problem.residual(result.forces)).max()
        assert residual <= 1e-9 * problem.load_scale
        # Eq. (14): N_i = 1 - theta_i / phi_i from the forces themselves
        F, n = result.forces, problem.normals
        theta = np.arccos(np.clip(np.sum(F * n, 1) / np.linalg.norm(F, axis=1), -1, 1))
        np.testing.assert_allclose(result.margins, 1 - theta / np.arctan(problem.mu), atol=1e-7)
        assert np.all(result.margins > 0.0)
        out = json.loads(json.dumps(result.to_dict()))
        assert set(out) >= CONTRACT_KEYS | {"criterion", "centre", "force_bound"}
        np.testing.assert_allclose(out["centre"], out["parameters"])
    sphere = solve_sphere(problem)
    assert sphere.extras["sphere_margin"] == 1.0 and sphere.extras["radius"] > 0


def test_sphere_margin_definition():
    assert sphere_margin([1.0, 2.0, 3.0], [1.0, 2.0, 3.0], 0.5) == 1.0
    assert sphere_margin([1.5, 2.0, 3.0], [1.0, 2.0, 3.0], 0.5) == pytest.approx(0.0)
    assert sphere_margin([1.25, 2.0, 3.0], [1.0, 2.0, 3.0], 0.5) == pytest.approx(0.5)


def test_rigid_motion_and_load_scaling_invariance(spheres):
    problem = STANCES[1][1]
    sphere = spheres["random0"]
    angle = 0.7
    R = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    moved = inscribed_sphere(problem.transformed(R, [0.3, -1.0, 2.0]))
    assert moved.radius == pytest.approx(sphere.radius, rel=1e-7)
    np.testing.assert_allclose(moved.centre, sphere.centre, rtol=1e-6, atol=1e-7 * sphere.radius)
    scaled = inscribed_sphere(problem.scaled_load(3.0))
    assert scaled.radius == pytest.approx(3.0 * sphere.radius, rel=1e-7)
    box, box3 = bounding_box(problem), bounding_box(problem.scaled_load(3.0))
    np.testing.assert_allclose(box3.lower, 3.0 * box.lower, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(box3.upper, 3.0 * box.upper, rtol=1e-7, atol=1e-9)


def test_solution_volume_figure_overlays_the_criterion():
    from forcedist.figures import solution_volume

    problem = paper_problem()
    space = SolutionSpace(problem)
    for result, gid in (
        (solve_sphere(problem), "criterion-sphere"),
        (solve_box(problem), "criterion-box"),
        (solve_box(problem, (1, 2, 3)), "criterion-box"),
    ):
        fig = solution_volume(space, result, resolution=8)
        gids = {artist.get_gid() for artist in fig.axes[0].get_children()}
        assert gid in gids and "solution-point" in gids


# -- unbounded, degenerate, infeasible, bad input -------------------------------------------------


def test_opposing_contacts_use_the_force_bound():
    rng = np.random.default_rng(11)
    finite = random_stance(rng, walls=True)  # unbounded volume, finite sphere
    infinite = random_stance(rng, walls=True)  # unbounded volume containing any sphere
    for problem in (finite, infinite):
        assert {c.kind.value for c in SolutionSpace(problem).conics} == {"hyperbola"}
    frame = component_frame(finite)
    sphere = inscribed_sphere(finite, force_bound=50.0)
    assert not sphere.bound_active and solve_sphere(finite).bounded
    assert inscribed_sphere(finite).radius == pytest.approx(sphere.radius, rel=1e-8)
    box = solve_box(finite, force_bound=50.0)
    assert box.feasible and any(box.extras["clipped"]) and not box.bounded
    assert max(abs(v) for v in box.extras["lower"] + box.extras["upper"]) == pytest.approx(50.0)
    # the infinite sphere is limited by the bound: it grows with it and touches it
    small = inscribed_sphere(infinite, force_bound=50.0)
    large = inscribed_sphere(infinite, force_bound=500.0)
    assert small.bound_active and large.bound_active
    assert large.radius > 5.0 * small.radius
    assert np.max(np.abs(small.centre)) + small.radius == pytest.approx(50.0, rel=1e-6)
    result = solve_sphere(infinite, force_bound=50.0)
    assert result.feasible and not result.bounded and result.extras["bound_active"]
    frame = component_frame(infinite)
    surface = small.centre + small.radius * fibonacci_sphere(2000)
    assert np.all(inside_all(infinite, frame, surface))
    assert np.all(np.abs(surface) <= 50.0 * (1 + 1e-9))
    inner = inscribed_box(infinite, (1, 2, 3), force_bound=50.0)
    assert inner.bound_active and np.all(np.abs(inner.vertices) <= 50.0 * (1 + 1e-7))
    assert np.all(inside_all(infinite, frame, inner.vertices, tol=1e-7))


def test_infeasible_stance_gives_infeasible_results():
    p = paper_problem()
    contacts = tuple(Contact(c.position, c.normal, 0.01) for c in p.contacts)
    problem = ContactProblem(contacts, p.force, p.moment)
    assert not solve_exact(problem).feasible
    for result in (solve_sphere(problem), solve_box(problem), solve_box(problem, (1, 1, 1))):
        assert not result.feasible and result.forces is None and result.margins is None
        assert result.to_dict()["feasible"] is False


def test_volume_without_interior_has_radius_zero():
    # a frictionless foot on flat ground: the volume is a single point or segment
    problem = ContactProblem.from_arrays(
        [[1, 0, 0], [-0.5, 0.8, 0], [-0.5, -0.8, 0]],
        [[0, 0, 1]] * 3,
        [0.0, 0.5, 0.5],
        [0, 0, -10],
        [0, 0, 0],
    )
    result = solve_sphere(problem)
    assert result.feasible and result.extras["radius"] == pytest.approx(0.0, abs=1e-9)
    assert result.margins[0] == 0.0
    assert np.abs(problem.residual(result.forces)).max() <= 1e-12


def test_bad_parameters_raise_named_errors():
    for bad in ((1, 0, 2), (1, -1, 2), (1, 2), "1,x,2", (1, np.nan, 1), (1, np.inf, 1)):
        with pytest.raises(BoxRatioError):
            parse_box_ratio(bad)
    with pytest.raises(BoxRatioError):
        solve_box(paper_problem(), ratio=(0, 1, 1))
    np.testing.assert_allclose(parse_box_ratio("2, 4, 8"), [0.25, 0.5, 1.0])
    four = ContactProblem.from_arrays(
        [[1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]],
        [[0, 0, 1]] * 4,
        [0.5] * 4,
        [0, 0, -10],
        [0, 0, 0],
    )
    for call in (solve_sphere, solve_box, lambda p: solve_box(p, (1, 1, 1))):
        with pytest.raises(ShapeError):
            call(four)
    with pytest.raises(ValueError):
        inscribed_sphere(paper_problem(), force_bound=-1.0)


def test_slip_margins_unclipped_outside_the_cone():
    problem = paper_problem()
    n = problem.normals
    forces = np.array([n[0], 2 * n[1], n[2]])
    np.testing.assert_allclose(slip_margins(problem, forces), 1.0)
    tilted = forces.copy()
    t = np.cross(n[0], [1.0, 0.0, 0.0])
    tilted[0] = n[0] + 2 * problem.mu[0] * t / np.linalg.norm(t)
    assert slip_margins(problem, tilted)[0] < 0.0


# -- command line ---------------------------------------------------------------------------------


@pytest.fixture()
def problem_file(tmp_path):
    path = tmp_path / "problem.json"
    path.write_text(json.dumps(paper_problem().to_dict()))
    return path


@pytest.mark.parametrize(
    ("argv", "criterion"),
    [
        (["--method", "sphere"], "inscribed_sphere"),
        (["--method", "box"], "bounding_box"),
        (["--method", "box", "--box-ratio", "1,2,3"], "inscribed_box"),
        (["--method", "sphere", "--force-bound", "100"], "inscribed_sphere"),
    ],
)
def test_cli_prints_the_contract(problem_file, capsys, argv, criterion):
    assert main(["solve", str(problem_file), *argv]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= CONTRACT_KEYS
    assert out["method"] == argv[1] and out["criterion"] == criterion and out["feasible"]
    assert np.abs(paper_problem().residual(np.array(out["forces"]))).max() < 1e-9


@pytest.mark.parametrize(
    "argv",
    [
        ["--method", "box", "--box-ratio", "1,0,3"],
        ["--method", "box", "--box-ratio", "1,2"],
        ["--method", "sphere", "--box-ratio", "1,1,1"],
        ["--method", "sphere", "--force-bound", "-5"],
    ],
)
def test_cli_bad_parameters_exit_2(problem_file, capsys, argv):
    assert main(["solve", str(problem_file), *argv]) == 2
    assert "error" in capsys.readouterr().err


def test_cli_four_contacts_exit_2(tmp_path, capsys):
    four = ContactProblem.from_arrays(
        [[1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]],
        [[0, 0, 1]] * 4,
        [0.5] * 4,
        [0, 0, -10],
        [0, 0, 0],
    )
    path = tmp_path / "four.json"
    path.write_text(json.dumps(four.to_dict()))
    for method in ("sphere", "box"):
        assert main(["solve", str(path), "--method", method]) == 2
        assert "3 contacts" in capsys.readouterr().err
