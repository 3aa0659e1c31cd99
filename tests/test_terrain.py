"""Terrain queries against analytic answers: closest points, normals, ray hits, surface and mu.

Oracles: plane equations (n . x = d) of the primitives, distances computed by hand, and
independent re-derivation of the normals from the geometry (never the code under test).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from scenarios import primitives
from scenarios.errors import EmptyTerrainError, TerrainError
from scenarios.terrain import Surface, Terrain

ANGLE = math.radians(22.0)
TOL = 1e-9


@pytest.fixture(scope="module")
def ramp_terrain() -> Terrain:
    ramp = primitives.incline("ramp", 0.65, angle=ANGLE, length=1.5, width=1.0)
    ground = primitives.plane("ground", 0.8, size=(1.0, 1.0), center=(-0.5, 0.0, 0.0))
    return Terrain((ground, ramp))


@pytest.fixture(scope="module")
def chimney() -> Terrain:
    left = primitives.box("left", 1.1, size=(1.0, 0.1, 1.0), center=(0.0, 0.35, 0.5))
    right = primitives.box("right", 0.9, size=(1.0, 0.1, 1.0), center=(0.0, -0.35, 0.5))
    return Terrain((left, right))


def test_incline_normal_and_mu(ramp_terrain):
    expected = np.array([-math.sin(ANGLE), 0.0, math.cos(ANGLE)])
    rng = np.random.default_rng(0)
    x = rng.uniform(0.05, 1.45, 50)
    y = rng.uniform(-0.45, 0.45, 50)
    on_ramp = np.column_stack([x, y, x * math.tan(ANGLE)])
    result = ramp_terrain.closest_points(on_ramp)
    np.testing.assert_allclose(result.distance, 0.0, atol=1e-12)
    np.testing.assert_allclose(result.normal, np.tile(expected, (50, 1)), atol=TOL)
    assert np.all(result.surface_index == ramp_terrain.index("ramp"))
    for p in on_ramp[:5]:
        assert ramp_terrain.mu_at(p) == pytest.approx(0.65)
    # a point 5 cm above the ramp along its normal is 5 cm away, and projects back
    above = on_ramp + 0.05 * expected
    result = ramp_terrain.closest_points(above)
    np.testing.assert_allclose(result.distance, 0.05, atol=1e-12)
    np.testing.assert_allclose(result.position, on_ramp, atol=1e-12)
    assert ramp_terrain.mu_at([-0.5, 0.0, 0.0]) == pytest.approx(0.8)


def test_vertical_ray_on_incline_hits_x_tan_angle(ramp_terrain):
    x = np.linspace(0.01, 1.49, 25)
    origins = np.column_stack([x, np.zeros_like(x), np.full_like(x, 3.0)])
    directions = np.tile([0.0, 0.0, -1.0], (len(x), 1))
    hits = ramp_terrain.ray_cast(origins, directions)
    assert hits.hit.all()
    np.testing.assert_allclose(hits.position[:, 2], x * math.tan(ANGLE), atol=1e-12)
    np.testing.assert_allclose(hits.distance, 3.0 - x * math.tan(ANGLE), atol=1e-12)
    np.testing.assert_allclose(hits.normal[:, 0], -math.sin(ANGLE), atol=TOL)


def test_wall_normals_face_into_the_chimney(chimney):
    probe = np.array([[0.1, 0.05, 0.4], [0.2, 0.2, 0.7], [-0.3, -0.25, 0.2]])
    result = chimney.closest_points(probe)
    # nearest wall face: y = +0.3 (normal -y) for y >= 0, y = -0.3 (normal +y) for y < 0
    expected_normal = np.array([[0.0, -1.0, 0.0], [0.0, -1.0, 0.0], [0.0, 1.0, 0.0]])
    np.testing.assert_allclose(result.normal, expected_normal, atol=TOL)
    np.testing.assert_allclose(result.distance, 0.3 - np.abs(probe[:, 1]), atol=1e-12)
    np.testing.assert_allclose(result.position[:, 1], np.sign(probe[:, 1] + 1e-9) * 0.3, atol=1e-12)
    assert [chimney.names[i] for i in result.surface_index] == ["left", "left", "right"]
    assert chimney.mu_at([0.0, 0.3, 0.5]) == pytest.approx(1.1)
    assert chimney.mu_at([0.0, -0.3, 0.5]) == pytest.approx(0.9)


def test_horizontal_rays_hit_the_walls(chimney):
    origins = np.array([[0.0, 0.0, 0.5], [0.2, 0.1, 0.3], [0.0, 0.0, 1.5]])
    directions = np.array([[0.0, 1.0, 0.0], [0.0, -2.0, 0.0], [0.0, 1.0, 0.0]])
    hits = chimney.ray_cast(origins, directions)
    assert hits.hit.tolist() == [True, True, False]
    np.testing.assert_allclose(hits.distance[:2], [0.3, 0.4], atol=1e-12)
    np.testing.assert_allclose(hits.normal[0], [0.0, -1.0, 0.0], atol=TOL)
    np.testing.assert_allclose(hits.normal[1], [0.0, 1.0, 0.0], atol=TOL)
    assert np.isnan(hits.distance[2]) and hits.surface_index[2] == -1


def test_ray_hits_on_tilted_planes_match_plane_equation():
    rng = np.random.default_rng(1)
    for k in range(5):
        rpy = rng.uniform(-1.2, 1.2, 3)
        center = rng.uniform(-1, 1, 3)
        surface = primitives.plane(f"p{k}", 0.5, size=(4.0, 4.0), center=center, rpy=rpy)
        terrain = Terrain((surface,))
        R = primitives.rpy_matrix(rpy)
        n = R[:, 2]
        origins = center + 1.0 * n + rng.uniform(-0.3, 0.3, (20, 3))
        directions = -n + rng.uniform(-0.3, 0.3, (20, 3))
        hits = terrain.ray_cast(origins, directions)
        unit = directions / np.linalg.norm(directions, axis=1, keepdims=True)
        t = ((center - origins) @ n) / (unit @ n)  # ray-plane intersection, by hand
        assert hits.hit.all()
        np.testing.assert_allclose(hits.distance, t, atol=1e-10)
        np.testing.assert_allclose((hits.position - center) @ n, 0.0, atol=1e-10)
        np.testing.assert_allclose(hits.normal, np.tile(n, (20, 1)), atol=1e-9)


def test_overhang_is_an_ordinary_surface():
    # a floating slab with its underside: nothing assumes a height map
    slab = primitives.box("slab", 0.7, size=(1.0, 1.0, 0.1), center=(0.0, 0.0, 1.0), bottom=True)
    terrain = Terrain((slab,))
    below = terrain.closest_points([[0.1, 0.2, 0.5]])
    np.testing.assert_allclose(below.normal[0], [0.0, 0.0, -1.0], atol=TOL)
    np.testing.assert_allclose(below.distance[0], 0.45, atol=1e-12)
    up = terrain.ray_cast([[0.1, 0.2, 0.5]], [[0.0, 0.0, 1.0]])
    np.testing.assert_allclose(up.position[0], [0.1, 0.2, 0.95], atol=1e-12)
    assert up.normal[0] @ [0.0, 0.0, 1.0] < 0  # hit from outside: against the normal
    # from inside the slab, the ray hits the top from behind
    inside = terrain.ray_cast([[0.0, 0.0, 1.0]], [[0.0, 0.0, 1.0]])
    assert inside.normal[0] @ [0.0, 0.0, 1.0] > 0


def test_box_faces_point_outward():
    center = np.array([0.3, -0.2, 0.5])
    surface = primitives.box(
        "b", 1.0, size=(0.4, 0.6, 1.0), center=center, rpy=(0.2, -0.1, 0.7), bottom=True
    )
    mesh = surface.mesh
    centroids = mesh.triangles_center
    assert np.all(np.einsum("ij,ij->i", mesh.face_normals, centroids - center) > 0)
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(0.4 * 0.6 * 1.0)


def test_edge_point_normal_follows_the_query_direction(chimney):
    # the left wall's top edge is at y = 0.3 (inner face) and z = 1.0 (top)
    result = chimney.closest_points([[0.0, 0.29, 1.2], [0.0, 0.1, 1.01]])
    np.testing.assert_allclose(result.position[0], [0.0, 0.3, 1.0], atol=1e-12)
    np.testing.assert_allclose(result.normal[0], [0.0, 0.0, 1.0], atol=TOL)  # mostly above
    np.testing.assert_allclose(result.normal[1], [0.0, -1.0, 0.0], atol=TOL)  # mostly beside


def test_surface_at_and_tolerance(ramp_terrain):
    assert ramp_terrain.surface_at([0.5, 0.0, 0.5 * math.tan(ANGLE)]) == ramp_terrain.index("ramp")
    assert ramp_terrain.surface_at([-0.5, 0.2, 0.0005]) == ramp_terrain.index("ground")
    assert ramp_terrain.surface_at([-0.5, 0.2, 0.002]) is None
    assert ramp_terrain.surface_at([-0.5, 0.2, 0.002], tolerance=0.003) == 0
    with pytest.raises(TerrainError, match="not on any surface"):
        ramp_terrain.mu_at([-0.5, 0.2, 0.3])
    np.testing.assert_array_equal(
        ramp_terrain.surfaces_at([[-0.5, 0, 0], [0.0, 5.0, 0.0]]), [0, -1]
    )


def test_meshes_and_bounds(ramp_terrain):
    meshes = ramp_terrain.meshes()
    assert [m[0] for m in meshes] == ["ground", "ramp"]
    for (_, vertices, faces), surface in zip(meshes, ramp_terrain.surfaces, strict=True):
        assert vertices.shape[1] == 3 and faces.shape[1] == 3
        np.testing.assert_allclose(vertices, surface.mesh.vertices)
    np.testing.assert_allclose(
        ramp_terrain.bounds, [[-1.0, -0.5, 0.0], [1.5, 0.5, 1.5 * math.tan(ANGLE)]], atol=1e-12
    )


def test_bad_terrains():
    with pytest.raises(EmptyTerrainError):
        Terrain(())
    flat = primitives.plane("a", 0.5, size=(1, 1))
    with pytest.raises(TerrainError, match="unique"):
        Terrain((flat, primitives.plane("a", 0.5, size=(1, 1))))
    with pytest.raises(TerrainError, match=">= 0"):
        Surface("neg", flat.mesh, -0.2)
    degenerate = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]], process=False)
    with pytest.raises(EmptyTerrainError):
        Surface("line", degenerate, 0.5)
    with pytest.raises(TerrainError, match="shape"):
        Terrain((flat,)).closest_points([[0.0, 0.0]])
