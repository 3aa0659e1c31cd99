"""The free body (planner.body_pose): geometry with hand-computed planes and rotations as oracle."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from planner.body_pose import (
    BodyModel,
    SupportFrame,
    aligned_axes,
    rotation_to_quaternion,
    standing_offset,
    support_normal,
)
from planner.errors import SearchSettingsError
from scenarios import load_scenario

SLOPE = math.radians(22.0)
RAMP_NORMAL = np.array([-math.sin(SLOPE), 0.0, math.cos(SLOPE)])


def _on_ramp(xy) -> np.ndarray:
    """Points of the plane z = x tan(22 deg) above (x, y)."""
    xy = np.asarray(xy, dtype=float)
    return np.column_stack([xy[:, 0], xy[:, 1], xy[:, 0] * math.tan(SLOPE)])


FEET_XY = np.array([[0.2, 0.17], [0.2, -0.17], [-0.2, 0.17], [-0.2, -0.17]])


def test_support_normal_of_a_ramp_and_degenerate_sets():
    n = support_normal(_on_ramp(FEET_XY))
    np.testing.assert_allclose(n, RAMP_NORMAL, atol=1e-12)
    # orientation follows "up"; a line or two points have no plane: up itself
    np.testing.assert_allclose(support_normal(_on_ramp(FEET_XY), up=[0, 0, -1]), -RAMP_NORMAL)
    line = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]])
    np.testing.assert_allclose(support_normal(line, up=[0, 1, 1]), [0, 2**-0.5, 2**-0.5])
    np.testing.assert_allclose(support_normal(line[:2]), [0, 0, 1])


def test_aligned_axes_is_a_rotation_with_the_projected_heading():
    R = aligned_axes(RAMP_NORMAL, [1.0, 0.2, 0.0])
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 2], RAMP_NORMAL, atol=1e-12)
    h = np.array([1.0, 0.2, 0.0])
    projected = h - (h @ RAMP_NORMAL) * RAMP_NORMAL
    np.testing.assert_allclose(R[:, 0], projected / np.linalg.norm(projected), atol=1e-12)
    # a heading along the normal falls back to the given axis
    R = aligned_axes([0, 0, 1], [0, 0, 1], fallback=[0, 1, 0])
    np.testing.assert_allclose(R[:, 0], [0, 1, 0], atol=1e-12)


def test_rotation_to_quaternion_matches_pinocchio():
    rng = np.random.default_rng(3)
    for _ in range(50):
        rpy = rng.uniform(-math.pi, math.pi, 3)
        R = pin.rpy.rpyToMatrix(*rpy)
        q = rotation_to_quaternion(R)
        ref = pin.Quaternion(R)
        ref = np.array([ref.x, ref.y, ref.z, ref.w])
        ref = -ref if ref[3] < 0 else ref
        np.testing.assert_allclose(q, ref, atol=1e-12)
        np.testing.assert_allclose(pin.Quaternion(q[3], *q[:3]).toRotationMatrix(), R, atol=1e-12)


def _model(base, rotation, feet, alignment=1.0, normals=None) -> BodyModel:
    legs = ("LF", "RF", "LH", "RH")
    return BodyModel.from_start(
        base, rotation, dict(zip(legs, feet, strict=True)), alignment,
        None if normals is None else dict(zip(legs, normals, strict=True)),
    )  # fmt: skip


def test_flat_start_on_a_ramp_pitches_with_it_and_stays_over_its_feet():
    """A robot standing level 0.23 m above its feet, carried onto the 22 deg ramp: pitched 22 deg
    nose up, 0.23 m above the ramp along its normal, directly above the point it stood over."""
    flat_feet = np.column_stack([FEET_XY, np.zeros(4)])
    base = np.array([0.03, 0.0, 0.23])  # 3 cm ahead of the centroid (like go1's is behind)
    model = _model(base, np.eye(3), flat_feet)
    assert model.height == pytest.approx(0.23)
    np.testing.assert_allclose(model.offset_in_plane, [0.03, 0.0, 0.0], atol=1e-12)
    # round trip on its own feet
    frame0 = model.frame(flat_feet, [1, 0, 0], [0, 0, 1])
    np.testing.assert_allclose(model.position(frame0), base, atol=1e-12)
    np.testing.assert_allclose(model.orientation(frame0, [1, 0, 0]), np.eye(3), atol=1e-12)
    # on the ramp
    ramp_feet = _on_ramp(FEET_XY)
    frame = model.frame(ramp_feet, [1, 0, 0], [0, 0, 1])
    R = model.orientation(frame, [1, 0, 0])
    assert pin.rpy.matrixToRpy(R)[1] == pytest.approx(-SLOPE, abs=1e-12)
    p = model.position(frame)
    in_plane = frame.centroid + frame.rotation @ model.offset_in_plane
    np.testing.assert_allclose((p - in_plane)[:2], 0.0, atol=1e-12)  # straight above
    assert (p - in_plane) @ RAMP_NORMAL == pytest.approx(0.23, abs=1e-12)  # 0.23 above the plane
    # the nominal feet are the start pattern on the ramp plane
    nominal = np.array(list(model.nominal_feet(frame).values()))
    np.testing.assert_allclose((nominal - frame.centroid) @ RAMP_NORMAL, 0.0, atol=1e-12)
    # half alignment: half the pitch
    half = _model(base, np.eye(3), flat_feet, alignment=0.5)
    R_half = half.orientation(half.frame(ramp_feet, [1, 0, 0], [0, 0, 1]), [1, 0, 0])
    assert pin.rpy.matrixToRpy(R_half)[1] == pytest.approx(-SLOPE / 2, abs=1e-12)


def test_opposed_contacts_keep_the_start_attitude():
    """Feet pressing outward on two walls (normals +-y) at different heights: the plane of the
    feet is tilted, the frame's normal stays the start's (level)."""
    feet = np.array([[0.2, 0.33, 0.40], [0.2, -0.33, 0.30], [-0.2, 0.33, 0.30], [-0.2, -0.33, 0.3]])
    normals = np.array([[0, -1, 0], [0, 1, 0], [0, -1, 0], [0, 1, 0]], dtype=float)
    start = feet.copy()
    start[0, 2] = 0.30
    model = _model([0, 0, 0.35], np.eye(3), start, normals=normals)
    tilted = SupportFrame.of(feet, [1, 0, 0], [0, 0, 1])
    assert abs(tilted.normal[0]) > 0.1  # the plane of the feet is pitched
    frame = model.frame(feet, [1, 0, 0], [0, 0, 1], normals)
    np.testing.assert_allclose(frame.normal, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(model.orientation(frame, [1, 0, 0]), np.eye(3), atol=1e-12)


@pytest.mark.parametrize("name", ["flat", "incline", "chimney", "stairs"])
def test_the_start_is_a_fixed_point_of_the_model(name):
    """The body model of a scenario's start puts the base back at the start position."""
    scenario = load_scenario(name)
    start = scenario.start
    legs = scenario.leg_names
    model = BodyModel.from_start(
        start.base_pose.position,
        start.base_pose.rotation,
        {leg: start.footholds[leg].position for leg in legs},
        normals_in_world={leg: start.footholds[leg].normal for leg in legs},
    )
    R0 = np.asarray(start.base_pose.rotation)
    points = np.array([start.footholds[leg].position for leg in legs])
    normals = np.array([start.footholds[leg].normal for leg in legs])
    frame = model.frame(points, R0[:, 0], R0[:, 2], normals)
    np.testing.assert_allclose(model.position(frame), start.base_pose.position, atol=1e-9)


def test_standing_offset_is_the_base_over_the_feet_centroid_in_the_base_frame():
    """Hand computation: a base 3 cm behind and 1 cm left of its feet's centroid, yawed 90 deg:
    in its own frame the offset is (-0.03, 0.01, 0) (the height drops out)."""
    yaw = pin.rpy.rpyToMatrix(0.0, 0.0, math.pi / 2)
    feet_in_base = np.column_stack([FEET_XY, np.full(4, -0.25)])
    centroid_in_base = feet_in_base.mean(axis=0)
    base = np.array([0.5, -0.2, 0.25])
    feet = base + (feet_in_base - centroid_in_base + [0.03, -0.01, 0.0]) @ yaw.T
    np.testing.assert_allclose(standing_offset(base, yaw, feet), [-0.03, 0.01, 0.0], atol=1e-12)


def test_given_offset_replaces_the_starts_own():
    """``offset_in_plane``: the base sits at c + R o + h u with the given o (x, y in the support
    frame), the height above the plane of the feet is still the start's."""
    feet = _on_ramp(FEET_XY + np.array([0.5, 0.0]))
    frame = SupportFrame.of(feet, [1, 0, 0])
    base = frame.centroid + np.array([-0.14, 0.0, 0.6])
    own = _model(base, np.eye(3), feet)
    legs = ("LF", "RF", "LH", "RH")
    given = BodyModel.from_start(
        base, np.eye(3), dict(zip(legs, feet, strict=True)), offset_in_plane=[0.0, 0.02],
    )  # fmt: skip
    assert own.offset_in_plane[0] < -0.1
    np.testing.assert_allclose(given.offset_in_plane, [0.0, 0.02, 0.0], atol=1e-12)
    assert given.height == pytest.approx(own.height, abs=1e-12)
    R = frame.rotation
    expected = frame.centroid + 0.02 * R[:, 1] + given.height * np.array([0, 0, 1]) / RAMP_NORMAL[2]
    np.testing.assert_allclose(given.position(frame), expected, atol=1e-12)
    with pytest.raises(SearchSettingsError, match="offset_in_plane"):
        BodyModel.from_start(
            [0, 0, 0.2], np.eye(3), dict(zip(legs, feet, strict=True)), offset_in_plane=[np.nan, 0]
        )


def test_bad_alignment_is_an_error():
    with pytest.raises(SearchSettingsError, match="alignment"):
        _model([0, 0, 0.2], np.eye(3), np.column_stack([FEET_XY, np.zeros(4)]), alignment=2.0)
