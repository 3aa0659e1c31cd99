"""The robot's visual parts: loading, simplification within the face budget, primitives."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest
import trimesh

import planner.robot_meshes as robot_meshes
from planner.robot_meshes import (
    MESH_FACE_LIMIT,
    RobotMeshError,
    _cluster_vertices,
    _face_targets,
    _load_mesh,
    robot_visual_parts,
    simplify_mesh,
)
from robots import load_robot


@pytest.fixture(scope="module")
def solo():
    return load_robot("solo12")


def test_unsupported_shape_is_an_error_for_the_parts():
    gm = pin.GeometryModel()
    gm.addGeometryObject(
        pin.GeometryObject("plane", 1, 0, pin.SE3.Identity(), coal.Halfspace(0, 0, 1, 0))
    )
    with pytest.raises(RobotMeshError, match="unsupported visual shape"):
        robot_visual_parts(gm)


def test_file_loading_matches_pinocchios_mesh(solo):
    """trimesh reading the STL (empty BVH) gives the mesh Pinocchio parsed, scale applied."""
    obj = solo.visual_model.geometryObjects[0]
    from_bvh = _load_mesh(obj)
    scale = np.array([2.0, 1.0, 0.5])
    copy = pin.GeometryObject(
        obj.name, int(obj.parentJoint), obj.placement, coal.BVHModelOBBRSS(), obj.meshPath, scale
    )
    from_file = _load_mesh(copy)
    assert np.allclose(from_file.bounds, from_bvh.bounds * scale, atol=1e-6)
    assert len(from_file.faces) == len(from_bvh.faces)


def test_identical_files_are_loaded_and_simplified_once(solo, monkeypatch):
    loads = []
    real = robot_meshes._load_mesh
    monkeypatch.setattr(
        robot_meshes, "_load_mesh", lambda obj: loads.append(obj.meshPath) or real(obj)
    )
    parts = robot_visual_parts(solo.visual_model, solo.model)
    paths = [o.meshPath for o in solo.visual_model.geometryObjects]
    assert sorted(loads) == sorted(set(paths)) and len(set(paths)) < len(paths)
    by_name = {p.name: p for p in parts}
    assert by_name["FL_FOOT_0"].vertices is by_name["HR_FOOT_0"].vertices  # one simplified copy
    total = sum(len(p.faces) for p in parts)
    assert total <= robot_meshes.ROBOT_FACE_BUDGET
    assert all(len(p.faces) <= MESH_FACE_LIMIT for p in parts)


def test_simplification_keeps_the_shape():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.05)  # 5120 faces
    small = simplify_mesh(sphere, 400)
    assert 200 < len(small.faces) <= 400
    radii = np.linalg.norm(small.vertices, axis=1)
    assert np.abs(radii - 0.05).max() < 0.05 * 0.05  # within 5 % of the radius
    assert simplify_mesh(sphere, 10_000) is sphere
    with pytest.raises(RobotMeshError):
        simplify_mesh(sphere, 2)


def test_vertex_clustering_meets_the_budget_on_open_meshes():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    open_mesh = trimesh.Trimesh(sphere.vertices, sphere.faces[::2])  # every other face: holes
    out = _cluster_vertices(open_mesh, 300)
    assert 0 < len(out.faces) <= 300
    assert np.abs(np.linalg.norm(out.vertices, axis=1) - 1.0).max() < 0.25


def test_face_targets_fit_the_budget():
    sources = {"big": (10_000, 4.0, 1), "leg": (3_000, 2.0, 4), "bolt": (50, 0.1, 8)}
    t = _face_targets(sources, budget=6_000, limit=2_000)
    assert sum(t[k] * sources[k][2] for k in sources) <= 6_000
    assert t["big"] <= 2_000 and t["bolt"] == 50  # below the floor: kept whole
    assert t["big"] > t["leg"] > 0
    roomy = _face_targets(sources, budget=10**6, limit=2_000)
    assert roomy == {"big": 2_000, "leg": 2_000, "bolt": 50}
