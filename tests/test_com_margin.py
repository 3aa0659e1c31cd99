"""The CoM margin (planner.com_margin) against hand computations and an independent bisection.

Oracles: on level ground with ample friction the feasible CoM region is the support polygon, so
the CoM margin is the distance to the nearest edge (hand computation); on a wall stance it is
the minimum over directions of the ray distance t(d) found by bisection with forcedist's exact
solver along the worst direction, and the minimum over 180 directions of the ray distance as
one cvxpy + Clarabel conic program each (``max t`` such that the CoM displaced by t d has a force
solution), a formulation independent of planner.com_margin's support programs.
Tolerances: the bracket [L, U] is at most 1e-4 m wide and contains the true value.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from forcedist.exact import solve_exact
from forcedist.problem import ContactProblem
from planner.com_margin import (
    ComMarginError,
    com_margin,
    com_margin_at_least,
    com_margins,
    com_margins_at_least,
    horizontal_basis,
    linear_com_margin_bound,
)

WEIGHT = np.array([0.0, 0.0, -24.5])
UP = np.array([0.0, 0.0, 1.0])
BASE = np.array([0.0, 0.0, 0.25])


def _flat(points_xy, com_xy, mu=0.8):
    """Contacts on z = 0 (problem origin at BASE), the CoM at com_xy, gravity only."""
    points = np.column_stack([np.asarray(points_xy, float), np.zeros(len(points_xy))])
    com = np.array([*com_xy, 0.2])
    return {
        "positions": points - BASE,
        "normals": np.tile(UP, (len(points), 1)),
        "mu": np.full(len(points), mu),
        "force": WEIGHT,
        "moment": np.cross(com - BASE, WEIGHT),
        "weight": WEIGHT,
    }


def _edge_distance(points_xy, com_xy) -> float:
    """Signed distance from com_xy to the boundary of the convex polygon points_xy (ccw)."""
    p = np.asarray(points_xy, float)
    c = np.asarray(com_xy, float)
    out = math.inf
    for i in range(len(p)):
        a, b = p[i], p[(i + 1) % len(p)]
        e = b - a
        out = min(out, float(e[0] * (c[1] - a[1]) - e[1] * (c[0] - a[0])) / np.linalg.norm(e))
    return out


TRIANGLE = [(0.2, 0.15), (-0.2, 0.15), (0.2, -0.15)]  # counter-clockwise
RECTANGLE = [(0.195, 0.169), (-0.195, 0.169), (-0.195, -0.169), (0.195, -0.169)]


@pytest.mark.parametrize("polygon", [TRIANGLE, RECTANGLE])
def test_flat_support_polygon_is_distance_to_nearest_edge(polygon):
    rng = np.random.default_rng(3)
    for _ in range(6):
        com = rng.uniform(-0.15, 0.15, 2) * [1.0, 0.8]
        expected = _edge_distance(polygon, com)
        result = com_margin(**_flat(polygon, com))
        if expected < 0:
            assert result.distance == -math.inf
            continue
        assert result.distance <= expected + 1e-9 <= result.upper + 2e-9
        assert result.gap <= 1e-4
        assert result.distance == pytest.approx(expected, abs=1e-4)


def test_triangle_by_hand():
    # right triangle, legs 0.4 (x) and 0.3 (y), CoM at its centroid: distances to the legs are
    # 0.3 / 3 = 0.1 and 0.4 / 3 = 0.1333, to the hypotenuse (0.4 * 0.3 / 0.5) / 3 = 0.08
    centroid = np.mean(np.array(TRIANGLE), axis=0)
    result = com_margin(**_flat(TRIANGLE, centroid))
    assert result.distance == pytest.approx(0.08, abs=1e-6)
    # the worst direction is the hypotenuse's outward normal, -(3, 4) / 5
    assert result.direction_in_world == pytest.approx([-0.6, -0.8, 0.0], abs=1e-3)
    assert result.bounded


def test_com_outside_support_is_minus_infinity():
    result = com_margin(**_flat(TRIANGLE, (0.3, 0.3)))
    assert result.distance == -math.inf


def test_low_friction_shrinks_nothing_on_flat_but_caps_and_payload_matter():
    # vertical gravity on level ground needs no friction: mu 0.05 gives the same polygon
    com = (0.05, 0.02)
    slippery = com_margin(**_flat(RECTANGLE, com, mu=0.05))
    assert slippery.distance == pytest.approx(_edge_distance(RECTANGLE, com), abs=1e-4)
    # a normal-force cap of 8 N per foot (weight 24.5 N): the CoM cannot reach an edge, where
    # two feet would carry 12.25 N each
    capped = com_margin(**_flat(RECTANGLE, com), max_force=np.full(4, 8.0))
    assert capped.distance < slippery.distance - 0.02
    # the same caps as linear force limits (a row n . F <= 8 N per foot, and a row
    # F_x <= 50 N that never binds): the same region, hence the same margin (within the two
    # 1e-4 m brackets)
    rows = np.zeros((4, 2, 3))
    rows[:, 0] = UP
    rows[:, 1] = [1.0, 0.0, 0.0]  # |F_x| <= 50 N: never binds here
    rows_bound = np.tile([8.0, 50.0], (4, 1))
    limited = com_margin(**_flat(RECTANGLE, com), limit_matrices=rows, limit_bounds=rows_bound)
    assert limited.distance == pytest.approx(capped.distance, abs=2e-4)


def _wall_stance():
    """Two feet on the ground (mu 0.5) and one pressing on a wall x = 0.3 (mu 0.6), 0.15 m up."""
    points = np.array([[-0.2, 0.15, 0.0], [-0.2, -0.15, 0.0], [0.3, 0.0, 0.15]])
    normals = np.array([UP, UP, [-1.0, 0.0, 0.0]])
    com = np.array([-0.05, 0.0, 0.25])
    return {
        "positions": points - BASE,
        "normals": normals,
        "mu": np.array([0.5, 0.5, 0.6]),
        "force": WEIGHT,
        "moment": np.cross(com - BASE, WEIGHT),
        "weight": WEIGHT,
    }


def _exact_feasible(stance, delta) -> bool:
    """Whether the stance with its CoM displaced by ``delta`` has a force solution in the real
    cones: forcedist's exact solver."""
    problem = ContactProblem.from_arrays(
        stance["positions"],
        stance["normals"],
        stance["mu"],
        stance["force"],
        stance["moment"] + np.cross(delta, stance["weight"]),
    )
    return bool(solve_exact(problem).feasible)


def _cvxpy_rays(stance, directions) -> np.ndarray:
    """t(d) = max {t : the CoM displaced by t d has a force solution}, one conic program per
    direction (cvxpy + Clarabel, the direction a parameter)."""
    import cvxpy as cp  # a test dependency: missing fails, never skips

    k = len(stance["mu"])
    F = cp.Variable((k, 3))
    t = cp.Variable()
    d = cp.Parameter(3)
    W = stance["weight"]
    constraints = [cp.sum(F, axis=0) + stance["force"] == 0, t <= 1.0]
    shift = cp.hstack(
        [d[1] * W[2] - d[2] * W[1], d[2] * W[0] - d[0] * W[2], d[0] * W[1] - d[1] * W[0]]
    )  # d x W
    moment = stance["moment"] + t * shift
    for i in range(k):
        r, n = stance["positions"][i], stance["normals"][i]
        moment = moment + np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]]) @ F[i]
        normal = n @ F[i]
        constraints.append(cp.norm(F[i] - normal * n) <= stance["mu"][i] * normal)
    constraints.append(moment == 0)
    problem = cp.Problem(cp.Maximize(t), constraints)
    out = []
    for direction in directions:
        d.value = np.asarray(direction, float)
        problem.solve(solver=cp.CLARABEL)
        out.append(float(t.value))
    return np.array(out)


def test_wall_stance_against_bisection_with_the_exact_solver():
    stance = _wall_stance()
    result = com_margin(**stance)
    assert np.isfinite(result.distance) and result.gap <= 1e-4
    # two ground feet alone hold the CoM only on the segment between them (margin 0): the
    # wall foot gives the region its width
    assert result.distance > 0.01
    worst = result.direction_in_world
    # bisection with forcedist's exact solver along the worst direction: the ray leaves the
    # region at the CoM margin (the nearest boundary point lies on it)
    lo, hi = 0.0, 1.0
    while hi - lo > 1e-6:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _exact_feasible(stance, mid * worst) else (lo, mid)
    assert result.distance - 1e-6 <= lo <= result.upper + 1e-6
    assert _exact_feasible(stance, (result.distance - 1e-6) * worst)
    assert not _exact_feasible(stance, (result.upper + 1e-4) * worst)
    # no direction comes closer: the minimum of the ray distance over 180 directions (and 41
    # around the best) by an independent conic program; a sampled minimum overestimates the
    # distance by at most the factor 1 / cos(half the step)
    basis = horizontal_basis(stance["weight"])

    def directions(angles):
        return np.cos(angles)[:, None] * basis[0] + np.sin(angles)[:, None] * basis[1]

    angles = np.linspace(0.0, 2.0 * np.pi, 180, endpoint=False)
    rays = _cvxpy_rays(stance, directions(angles))
    best = angles[int(np.argmin(rays))]
    fine = np.linspace(best - np.pi / 90, best + np.pi / 90, 41)
    oracle = min(rays.min(), _cvxpy_rays(stance, directions(fine)).min())
    factor = math.cos(0.5 * (fine[1] - fine[0]))
    assert result.distance <= oracle + 1e-6
    assert result.distance >= oracle * factor - 1e-4


def test_batch_equals_one_by_one_and_threshold_test_agrees():
    rng = np.random.default_rng(7)
    stances = [_flat(RECTANGLE, rng.uniform(-0.12, 0.12, 2)) for _ in range(5)]
    stances += [_flat(TRIANGLE, rng.uniform(-0.05, 0.1, 2)) for _ in range(5)]
    one = [com_margin(**s) for s in stances]
    for offset in (0, 5):
        group = stances[offset : offset + 5]
        stacked = {key: np.array([s[key] for s in group]) for key in group[0]}
        batch = com_margins(**stacked)
        for j in range(len(group)):
            assert batch.distance[j] == pytest.approx(one[offset + j].distance, abs=1e-9)
        for T in (0.01, 0.04, 0.08):
            expected = batch.distance >= T
            got = com_margins_at_least(**stacked, threshold=T)
            assert np.array_equal(got, expected), (T, batch.distance)


def test_threshold_test_near_the_threshold_is_exact():
    centroid = np.mean(np.array(TRIANGLE), axis=0)
    stance = _flat(TRIANGLE, centroid)  # CoM margin 0.08 exactly
    assert com_margin_at_least(**stance, threshold=0.0799)
    assert not com_margin_at_least(**stance, threshold=0.0801)
    # close to the value the first round alone does not decide: more rounds
    assert com_margin_at_least(**stance, threshold=0.0795)
    assert com_margin_at_least(**stance, threshold=0.0)
    assert not com_margin_at_least(**_flat(TRIANGLE, (0.3, 0.3)), threshold=0.0)


def test_linear_certificate_is_a_lower_bound():
    rng = np.random.default_rng(11)
    for polygon in (RECTANGLE, TRIANGLE):
        for _ in range(4):
            stance = _flat(polygon, rng.uniform(-0.05, 0.05, 2))
            exact = com_margin(**stance)
            problem = ContactProblem.from_arrays(
                stance["positions"], stance["normals"], stance["mu"], stance["force"],
                stance["moment"],
            )  # fmt: skip
            solved = solve_exact(problem)
            if not solved.feasible:
                continue
            forces = solved.forces
            rho = linear_com_margin_bound(
                stance["positions"][None], stance["normals"][None], stance["mu"][None],
                forces[None], stance["weight"],
            )[0]  # fmt: skip
            assert 0.0 <= rho <= exact.distance + 1e-9
            # a force distribution decided only through the certificate agrees
            if rho > 1e-3:
                assert com_margin_at_least(**stance, threshold=rho, forces=forces)


def test_bad_input_is_a_named_error():
    stance = _flat(TRIANGLE, (0.0, 0.0))
    with pytest.raises(ComMarginError, match="positions"):
        com_margins(stance["positions"], stance["normals"], stance["mu"], WEIGHT, WEIGHT, WEIGHT)
    with pytest.raises(ComMarginError, match="weight"):
        com_margin(**{**stance, "weight": np.zeros(3)})
    with pytest.raises(ComMarginError, match="tolerance"):
        com_margin(**stance, tolerance=0.0)
    with pytest.raises(ComMarginError, match="threshold"):
        com_margin_at_least(**stance, threshold=float("nan"))
    with pytest.raises(ComMarginError, match="together"):
        com_margin(**stance, limit_matrices=np.zeros((3, 1, 3)))
    with pytest.raises(ComMarginError, match="k >= 2 contacts"):
        com_margin(**{**stance, "positions": stance["positions"][:1],
                      "normals": stance["normals"][:1], "mu": stance["mu"][:1]})  # fmt: skip
    one_zero = stance["normals"].copy()
    one_zero[1] = 0.0  # one bad normal among good ones
    with pytest.raises(ComMarginError, match="every contact normal must be non-zero"):
        com_margin(**{**stance, "normals": one_zero})
    with pytest.raises(ComMarginError, match=r"mu must be >= 0, got -0.1"):
        com_margin(**{**stance, "mu": np.array([0.8, -0.1, 0.8])})


def test_two_contacts_are_a_stance_too():
    """k = 2 is allowed: two feet on level ground hold the weight only with the CoM above the
    segment between them (a region of zero width: margin 0), and not beside it (-inf)."""
    feet = [(-0.15, 0.0), (0.15, 0.0)]
    on_line = com_margin(**_flat(feet, (0.02, 0.0)))
    assert on_line.distance == pytest.approx(0.0, abs=1e-4)
    beside = com_margin(**_flat(feet, (0.0, 0.05)))
    assert beside.distance == -math.inf
    # the linear certificate from the two vertical forces certifies nothing (no force change
    # makes a moment about the feet's line): 0, so the threshold test does not pass 1 cm
    stance = _flat(feet, (0.02, 0.0))
    half = -0.5 * np.asarray(stance["force"])
    forces = np.array([half, half])  # equilibrium: the CoM is the feet's midpoint + 2 cm on x
    forces[0] *= 1.0 - 0.02 / 0.15
    forces[1] *= 1.0 + 0.02 / 0.15
    np.testing.assert_allclose(forces.sum(axis=0), -np.asarray(stance["force"]), atol=1e-12)
    rho = linear_com_margin_bound(
        stance["positions"][None], stance["normals"][None], stance["mu"][None], forces[None],
        stance["weight"],
    )  # fmt: skip
    assert rho.tolist() == [0.0]
    assert not com_margin_at_least(**stance, threshold=0.01, forces=forces)


def test_linear_certificate_with_friction_forces_is_a_lower_bound():
    """The linear certificate on a stance whose forces have tangential parts (the wall stance:
    the wall foot's friction holds the weight): rho finite, >= 0 and at most the exact margin."""
    stance = _wall_stance()
    exact = com_margin(**stance)
    problem = ContactProblem.from_arrays(
        stance["positions"], stance["normals"], stance["mu"], stance["force"], stance["moment"]
    )
    forces = solve_exact(problem).forces
    tangential = forces - np.sum(forces * stance["normals"], axis=1)[:, None] * stance["normals"]
    assert np.max(np.linalg.norm(tangential, axis=1)) > 0.5  # newtons of friction
    rho = linear_com_margin_bound(
        stance["positions"][None], stance["normals"][None], stance["mu"][None], forces[None],
        stance["weight"],
    )[0]  # fmt: skip
    assert math.isfinite(rho) and 0.0 <= rho <= exact.distance + 1e-9


def test_support_point_hull_is_counter_clockwise():
    """The inner polygon's hull (planner.com_margin._hull, monotone chain) lists its vertices
    counter-clockwise (positive signed area) without repeats, for 3 points given clockwise and
    for a square with an interior point and a duplicate."""
    from planner.com_margin import _hull

    def area(poly):
        x, y = poly[:, 0], poly[:, 1]
        return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))

    triangle = _hull(np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 0.0]]))  # clockwise as given
    assert len(triangle) == 3 and area(triangle) == pytest.approx(0.5)
    square = _hull(np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5], [1, 1]], dtype=float))
    assert len(square) == 4 and area(square) == pytest.approx(1.0)
