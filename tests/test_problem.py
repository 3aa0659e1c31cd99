"""Validation errors and invariance helpers of forcedist.problem (issue 2, item 6)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from forcedist.errors import (
    DegenerateContactsError,
    FrictionError,
    NonFiniteError,
    PriorityError,
    ProblemFormatError,
    ShapeError,
    StanceplanError,
    ZeroNormalError,
)
from forcedist.paper_example import paper_problem
from forcedist.problem import Contact, ContactProblem

GOOD = dict(position=[0.0, 0.0, 0.0], normal=[0.0, 0.0, 1.0], mu=0.5)


def _dict(**changes):
    contacts = [
        {"position": [1.0, 0.0, 0.0], "normal": [0, 0, 1], "mu": 0.5},
        {"position": [0.0, 1.0, 0.0], "normal": [0, 0, 1], "mu": 0.5},
        {"position": [-1.0, -1.0, 0.0], "normal": [0, 0, 1], "mu": 0.5},
    ]
    data = {"contacts": contacts, "wrench": {"force": [0, 0, -1], "moment": [0, 0, 0]}}
    for key, value in changes.items():
        if key.startswith("c0_"):
            contacts[0][key[3:]] = value
        else:
            data[key] = value
    return data


@pytest.mark.parametrize(
    ("changes", "error", "needle"),
    [
        ({"position": [1.0, 2.0]}, ShapeError, "position"),
        ({"position": "abc"}, ShapeError, "position"),
        ({"normal": [0.0, float("nan"), 1.0]}, NonFiniteError, "normal"),
        ({"position": [0.0, math.inf, 1.0]}, NonFiniteError, "position"),
        ({"normal": [0.0, 0.0, 0.0]}, ZeroNormalError, "zero length"),
        ({"mu": -0.1}, FrictionError, "-0.1"),
        ({"mu": float("nan")}, NonFiniteError, "mu"),
        ({"priority": 0.0}, PriorityError, "priority"),
        ({"priority": -2.0}, PriorityError, "-2.0"),
    ],
)
def test_contact_bad_values_raise_named_errors(changes, error, needle):
    with pytest.raises(error) as info:
        Contact(**{**GOOD, **changes})
    assert needle in str(info.value)
    assert isinstance(info.value, StanceplanError)


def test_normal_is_normalised():
    c = Contact([0, 0, 0], [0, 0, 5.0], 0.3)
    np.testing.assert_allclose(c.normal, [0, 0, 1])
    assert c.cone_angle == pytest.approx(math.atan(0.3))


def test_wrong_counts_raise_shape_error():
    with pytest.raises(ShapeError, match="at least 2"):
        ContactProblem((Contact(**GOOD),), [0, 0, -1], [0, 0, 0])
    with pytest.raises(ShapeError, match="mu must have 3"):
        ContactProblem.from_arrays(np.eye(3), np.eye(3), [0.5, 0.5], [0, 0, -1], [0, 0, 0])
    with pytest.raises(ShapeError, match="normals"):
        ContactProblem.from_arrays(np.eye(3), np.eye(2), [0.5] * 3, [0, 0, -1], [0, 0, 0])
    with pytest.raises(ShapeError, match="wrench force"):
        ContactProblem.from_arrays(np.eye(3), np.eye(3), [0.5] * 3, [0, -1], [0, 0, 0])


def test_coincident_and_collinear_points_have_no_contact_plane():
    n = [[0, 0, 1]] * 3
    coincident = ContactProblem.from_arrays(
        [[0, 0, 0], [0, 0, 0], [1, 0, 0]], n, [0.5] * 3, [0, 0, -1], [0, 0, 0]
    )
    with pytest.raises(DegenerateContactsError, match="coincide"):
        coincident.require_contact_plane()
    collinear = ContactProblem.from_arrays(
        [[0, 0, 0], [1, 1, 1], [2, 2, 2]], n, [0.5] * 3, [0, 0, -1], [0, 0, 0]
    )
    with pytest.raises(DegenerateContactsError, match="collinear"):
        collinear.require_contact_plane()
    four = ContactProblem.from_arrays(np.eye(4, 3), [[0, 0, 1]] * 4, [0.5] * 4, [0, 0, -1], [0] * 3)
    with pytest.raises(ShapeError, match="exactly 3"):
        four.require_contact_plane()


@pytest.mark.parametrize(
    ("data", "error", "needle"),
    [
        ([], ProblemFormatError, "JSON object"),
        ({"contacts": []}, ProblemFormatError, "wrench"),
        (_dict(contacts="x"), ProblemFormatError, "list"),
        (_dict(c0_mu=-1.0), FrictionError, "contacts[0]"),
        (_dict(c0_normal=[0, 0, 0]), ZeroNormalError, "contacts[0]"),
        (_dict(c0_priority=0), PriorityError, "contacts[0]"),
        (_dict(c0_color="red"), ProblemFormatError, "unknown key"),
        (_dict(wrench={"force": [0, 0, 1]}), ProblemFormatError, "moment"),
    ],
)
def test_from_dict_errors(data, error, needle):
    with pytest.raises(error) as info:
        ContactProblem.from_dict(data)
    assert needle in str(info.value)


def test_from_dict_missing_contact_key():
    data = _dict()
    del data["contacts"][1]["mu"]
    with pytest.raises(ProblemFormatError, match=r"contacts\[1\] is missing key 'mu'"):
        ContactProblem.from_dict(data)


def test_round_trip_dict():
    problem = paper_problem()
    again = ContactProblem.from_dict(problem.to_dict())
    np.testing.assert_allclose(again.positions, problem.positions)
    np.testing.assert_allclose(again.normals, problem.normals)
    np.testing.assert_allclose(again.wrench, problem.wrench)


def _rotation(seed: int) -> np.ndarray:
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else -q


def test_transformed_maps_solutions_to_rotated_solutions():
    problem = paper_problem()
    forces = np.array([[-2.393, -2.336, 1.827], [1.997, -1.594, 1.872], [0.396, 3.830, 4.300]])
    R, t = _rotation(3), np.array([0.5, -2.0, 7.0])
    moved = problem.transformed(R, t)
    np.testing.assert_allclose(moved.positions, problem.positions @ R.T + t)
    np.testing.assert_allclose(
        moved.residual(forces @ R.T)[:3], R @ problem.residual(forces)[:3], atol=1e-12
    )
    # the moment residual about the new origin is the rotated one about the old origin
    np.testing.assert_allclose(
        moved.residual(forces @ R.T)[3:],
        R @ problem.residual(forces)[3:] + np.cross(t, R @ problem.residual(forces)[:3]),
        atol=1e-12,
    )


def test_permuted_and_scaled_load():
    problem = paper_problem()
    forces = np.random.default_rng(1).normal(size=(3, 3))
    order = [2, 0, 1]
    permuted = problem.permuted(order)
    np.testing.assert_allclose(permuted.residual(forces[order]), problem.residual(forces))
    scaled = problem.scaled_load(2.5)
    np.testing.assert_allclose(scaled.wrench, 2.5 * problem.wrench)
    np.testing.assert_allclose(scaled.residual(2.5 * forces), 2.5 * problem.residual(forces))
