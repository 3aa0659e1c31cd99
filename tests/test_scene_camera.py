"""The default camera: the fitted distance is tight, and the view avoids terrain occlusion."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from planner.scene_camera import fit_distance, frame_points, view_basis


def _ndc(points, target, direction, distance, fov_deg, aspect):
    """Perspective projection of world points with the camera at t + D d looking at t."""
    right, up = view_basis(direction)
    q = np.asarray(points, float) - target
    depth = distance - q @ direction
    tan_v = math.tan(math.radians(fov_deg) / 2)
    return np.column_stack([(q @ right) / (depth * aspect * tan_v), (q @ up) / (depth * tan_v)])


def _box(name, centre, size):
    box = trimesh.creation.box(extents=size)
    box.apply_translation(centre)
    return (name, np.asarray(box.vertices), np.asarray(box.faces))


def test_fitted_distance_is_the_smallest_that_frames_every_point():
    rng = np.random.default_rng(3)
    points = rng.normal(size=(200, 3)) * [0.3, 0.2, 0.1]
    d = np.array([0.4, -0.7, 0.5])
    d /= np.linalg.norm(d)
    for aspect in (0.6, 1.0, 1.8):
        D = fit_distance(points, d, 40.0, aspect, 1.2)
        ndc = _ndc(points, np.zeros(3), d, D, 40.0, aspect)
        assert np.abs(ndc).max() == pytest.approx(1 / 1.2, rel=1e-9)  # tight: one point on the edge
        ndc = _ndc(points, np.zeros(3), d, 0.98 * D, 40.0, aspect)
        assert np.abs(ndc).max() > 1 / 1.2  # any closer and a point leaves the margin


def _chimney():
    walls = [
        _box("left", [0, 0.38, 0.6], [1.2, 0.1, 1.2]),
        _box("right", [0, -0.38, 0.6], [1.2, 0.1, 1.2]),
    ]
    robot = np.array([[x, y, z] for x in (-0.2, 0.2) for y in (-0.33, -0.1, 0.1, 0.33)
                      for z in (0.3, 0.4)])  # fmt: skip
    return walls, robot


def _segments_clear(walls, points, camera) -> bool:
    mesh = trimesh.util.concatenate([trimesh.Trimesh(v, f) for _, v, f in walls])
    vectors = camera - points
    lengths = np.linalg.norm(vectors, axis=1)
    dirs = vectors / lengths[:, None]
    hits, rays, _ = mesh.ray.intersects_location(points + 1e-3 * dirs, dirs, multiple_hits=False)
    if not len(rays):
        return True
    return bool(np.all(np.linalg.norm(hits - points[rays], axis=1) >= lengths[rays] - 1e-3))


def test_between_two_walls_the_camera_looks_in_along_the_open_direction():
    walls, robot = _chimney()
    up = robot + np.array([0, 0, 0.1])
    view = frame_points([robot, up], walls, heading=(0, 0), motion=(0, 0, 0.12))
    assert view.visibility == pytest.approx(1.0)
    assert not view.following
    d = view.direction
    assert abs(d[1]) < 0.5 and abs(d[0]) > 0.8  # along x, the chimney's open ends
    assert _segments_clear(walls, np.vstack([robot, up]), view.position)
    # the default side view would look through a wall
    side = np.array([0.433, -0.75, 0.5])
    assert not _segments_clear(walls, robot, view.targets[0] + view.distance * side)


def test_open_ground_gets_the_three_quarter_view_from_the_right():
    ground = ("ground", np.array([[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]], float),
              np.array([[0, 1, 2], [0, 2, 3]]))  # fmt: skip
    robot = np.array([[x, y, z] for x in (-0.2, 0.2) for y in (-0.15, 0.15) for z in (0.0, 0.25)])
    view = frame_points([robot], [ground], heading=(0.0, 1.0), motion=(0.0, 0.3, 0.0))
    # heading +y: the robot's right is +x; 30 deg toward the front (+y), 30 deg up
    expected = np.array([math.cos(math.radians(30)) * math.cos(math.radians(30)),
                         math.cos(math.radians(30)) * math.sin(math.radians(30)), 0.5])  # fmt: skip
    assert np.allclose(view.direction, expected, atol=1e-9)


def test_a_long_walk_is_followed():
    robot = np.array([[x, y, z] for x in (-0.2, 0.2) for y in (-0.15, 0.15) for z in (0.0, 0.25)])
    states = [robot + np.array([0.05 * k, 0, 0]) for k in range(60)]  # 3 m
    view = frame_points(states, (), heading=(1, 0), motion=(3, 0, 0))
    assert view.following
    assert view.targets[-1][0] - view.targets[0][0] > 2.0
    # every state's points are framed around its own target at the one distance
    for pts, t in zip(states, view.targets, strict=True):
        ndc = _ndc(pts, t, view.direction, view.distance, view.fov_deg, view.aspect)
        assert np.abs(ndc).max() <= 1 / view.margin + 1e-9
    short = frame_points(states[:3], (), heading=(1, 0))
    assert not short.following and np.ptp(short.targets, axis=0).max() == 0
