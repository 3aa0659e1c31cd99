"""Terrain primitives against analytic geometry: stair heights, heightfield interpolation, holes,
stones, mesh files round-tripped through OBJ/STL/PLY, and the rotation convention."""

from __future__ import annotations

import math
import re

import numpy as np
import pinocchio as pin
import pytest
from PIL import Image

from scenarios import primitives
from scenarios.errors import MeshLoadError, PrimitiveError
from scenarios.terrain import Terrain

DOWN = np.array([0.0, 0.0, -1.0])


def _drop(terrain: Terrain, xy) -> np.ndarray:
    xy = np.atleast_2d(np.asarray(xy, dtype=float))
    origins = np.column_stack([xy, np.full(len(xy), 10.0)])
    hits = terrain.ray_cast(origins, np.tile(DOWN, (len(xy), 1)))
    assert hits.hit.all()
    return hits.position[:, 2]


def test_rpy_matches_pinocchio():
    rng = np.random.default_rng(3)
    for rpy in rng.uniform(-3, 3, (10, 3)):
        np.testing.assert_allclose(
            primitives.rpy_matrix(rpy), pin.rpy.rpyToMatrix(*rpy), atol=1e-12
        )


@pytest.mark.parametrize("yaw", [0.0, math.radians(30.0)])
def test_stair_heights(yaw):
    steps, rise, run, top = 4, 0.06, 0.25, 0.5
    start = np.array([0.5, -0.2, 0.1])
    stairs = primitives.stairs(
        "s", 0.8, steps=steps, rise=rise, run=run, width=1.0, start=start, yaw=yaw, top_length=top
    )
    terrain = Terrain((stairs,))
    axis = np.array([math.cos(yaw), math.sin(yaw)])
    side = np.array([-math.sin(yaw), math.cos(yaw)])
    # tread k (1..steps) covers (k-1) run <= s <= k run (last: up to (steps-1) run + top)
    for k in range(1, steps + 1):
        length = top if k == steps else run
        for s, lateral in [((k - 1) * run + 0.5 * length, 0.0), ((k - 1) * run + 0.01, 0.4)]:
            xy = start[:2] + s * axis + lateral * side
            assert _drop(terrain, xy)[0] == pytest.approx(start[2] + k * rise, abs=1e-12)
    # the first riser faces the approaching robot: normal -axis
    probe = np.append(start[:2] - 0.1 * axis, start[2] + 0.5 * rise)
    result = terrain.closest_points([probe])
    np.testing.assert_allclose(result.normal[0], [-axis[0], -axis[1], 0.0], atol=1e-9)
    assert result.distance[0] == pytest.approx(0.1, abs=1e-12)
    # outward normals: a ray leaving any face along its normal escapes (a flipped riser's ray
    # would run into the step behind it)
    normals = stairs.mesh.face_normals
    outside = stairs.mesh.triangles_center + 1e-6 * normals
    assert not terrain.ray_cast(outside, normals).hit.any()


def test_heightfield_interpolation_matches_triangle_formula():
    rng = np.random.default_rng(4)
    heights = rng.uniform(0.0, 0.1, (6, 8))  # rows along y, columns along x
    origin = np.array([-1.0, 0.5, 0.2])
    size = (1.4, 1.0)
    surface = primitives.heightfield("h", 0.7, heights=heights, size=size, origin=origin)
    terrain = Terrain((surface,))
    dx, dy = size[0] / 7, size[1] / 5
    pts = rng.uniform([0, 0], [size[0] - 1e-6, size[1] - 1e-6], (200, 2))
    j = np.floor(pts[:, 0] / dx).astype(int)
    i = np.floor(pts[:, 1] / dy).astype(int)
    u = pts[:, 0] / dx - j
    v = pts[:, 1] / dy - i
    h00, h10 = heights[i, j], heights[i, j + 1]
    h01, h11 = heights[i + 1, j], heights[i + 1, j + 1]
    expected = np.where(
        u >= v, h00 + u * (h10 - h00) + v * (h11 - h10), h00 + v * (h01 - h00) + u * (h11 - h01)
    )
    z = _drop(terrain, pts + origin[:2])
    np.testing.assert_allclose(z, origin[2] + expected, atol=1e-12)
    # at the grid vertices the surface takes the given heights
    jj, ii = np.meshgrid(np.arange(8), np.arange(6))
    vx = origin[0] + jj.ravel() * dx
    vy = origin[1] + ii.ravel() * dy
    inner = (jj.ravel() > 0) & (jj.ravel() < 7) & (ii.ravel() > 0) & (ii.ravel() < 5)
    z = _drop(terrain, np.column_stack([vx, vy])[inner])
    np.testing.assert_allclose(z, origin[2] + heights.ravel()[inner], atol=1e-12)


def test_heightfield_of_a_plane_is_that_plane():
    a, b, c = 0.1, -0.2, 0.05
    xs = np.linspace(0.0, 2.0, 11)
    ys = np.linspace(0.0, 1.0, 6)
    X, Y = np.meshgrid(xs, ys)
    surface = primitives.heightfield("p", 0.5, heights=a * X + b * Y + c, size=(2.0, 1.0))
    terrain = Terrain((surface,))
    rng = np.random.default_rng(5)
    pts = rng.uniform([0.01, 0.01], [1.99, 0.99], (100, 2))
    np.testing.assert_allclose(_drop(terrain, pts), a * pts[:, 0] + b * pts[:, 1] + c, atol=1e-12)
    n = np.array([-a, -b, 1.0]) / math.sqrt(a * a + b * b + 1)
    result = terrain.closest_points(np.column_stack([pts, a * pts[:, 0] + b * pts[:, 1] + c]))
    np.testing.assert_allclose(result.normal, np.tile(n, (100, 1)), atol=1e-9)


def test_heightfield_from_grey_image(tmp_path):
    grey = np.array([[0, 51, 102], [153, 204, 255]], dtype=np.uint8)  # image row 0 is the top
    path = tmp_path / "map.png"
    Image.fromarray(grey, mode="L").save(path)
    values = primitives.load_heightmap_image(path)
    np.testing.assert_allclose(values, grey[::-1] / 255.0)  # row 0 = bottom of the image (y min)
    surface = primitives.heightfield("img", 0.8, heights=path, size=(2.0, 1.0), height_scale=0.5)
    terrain = Terrain((surface,))
    # vertex (i, j) at x = j, y = i (2 x 1 m, 3 x 2 vertices); z = 0.5 * grey / 255
    z = _drop(terrain, [[1.0, 0.0 + 1e-9], [1.0, 1.0 - 1e-9]])
    np.testing.assert_allclose(z, [0.5 * 204 / 255, 0.5 * 51 / 255], atol=1e-6)
    sixteen = tmp_path / "map16.png"
    Image.fromarray(np.array([[0, 65535], [32768, 65535]], dtype=np.uint16)).save(sixteen)
    np.testing.assert_allclose(
        primitives.load_heightmap_image(sixteen), [[32768 / 65535, 1.0], [0.0, 1.0]], atol=1e-12
    )
    with pytest.raises(MeshLoadError, match="not found"):
        primitives.load_heightmap_image(tmp_path / "missing.png")
    bad = tmp_path / "bad.png"
    bad.write_text("not an image")
    with pytest.raises(MeshLoadError, match="cannot read"):
        primitives.load_heightmap_image(bad)


def test_plane_with_holes_tiled_by_patches():
    holes = [(0.1, 0.1, 0.4, 0.3), (-0.45, -0.4, -0.2, 0.0)]
    center = np.array([1.0, 2.0, 0.0])
    ground = primitives.plane("ground", 0.8, size=(1.0, 1.0), center=center, holes=holes)
    patches = [
        primitives.plane(
            f"ice{k}",
            0.1,
            size=(h[2] - h[0], h[3] - h[1]),
            center=center + np.array([(h[0] + h[2]) / 2, (h[1] + h[3]) / 2, 0.0]),
        )
        for k, h in enumerate(holes)
    ]
    hole_area = sum((h[2] - h[0]) * (h[3] - h[1]) for h in holes)
    assert ground.area == pytest.approx(1.0 - hole_area)
    assert ground.area + sum(p.area for p in patches) == pytest.approx(1.0)
    terrain = Terrain((ground, *patches))
    points = center + np.array([[0.25, 0.2, 0.0], [-0.3, -0.2, 0.0], [0.0, 0.0, 0.0]])
    assert [terrain.names[terrain.surface_at(p)] for p in points] == ["ice0", "ice1", "ground"]
    assert [terrain.mu_at(p) for p in points] == [0.1, 0.1, 0.8]
    with pytest.raises(PrimitiveError, match="inside the plane"):
        primitives.plane("x", 0.5, size=(1, 1), holes=[(0.2, 0.2, 0.7, 0.3)])
    with pytest.raises(PrimitiveError, match="cover the whole plane"):
        primitives.plane("x", 0.5, size=(1, 1), holes=[(-0.5, -0.5, 0.5, 0.5)])


def test_stepping_stones_tops_and_gaps():
    centers = [(0.0, 0.0), (0.3, 0.1), (0.6, -0.1)]
    stones = primitives.stepping_stones(
        "stones", 0.9, centers=centers, size=(0.1, 0.2), height=[0.05, 0.1, 0.15], bottom_z=-0.5
    )
    terrain = Terrain((stones,))
    np.testing.assert_allclose(_drop(terrain, centers), [0.05, 0.1, 0.15], atol=1e-12)
    np.testing.assert_allclose(_drop(terrain, [(0.04, 0.09)]), [0.05], atol=1e-12)
    gap = terrain.ray_cast([[0.15, 0.0, 10.0]], [DOWN])
    assert not gap.hit[0]
    # area: 3 tops 0.1 x 0.2 plus their sides
    heights = np.array([0.55, 0.6, 0.65])
    assert stones.area == pytest.approx(np.sum(0.02 + 2 * (0.1 + 0.2) * heights))
    with pytest.raises(PrimitiveError, match="above bottom"):
        primitives.stepping_stones("s", 0.5, centers=[(0, 0)], size=(0.1, 0.1), height=-1.0)


def test_incline_height_and_sides():
    angle = math.radians(15.0)
    ramp = primitives.incline(
        "r", 0.6, angle=angle, length=1.0, width=0.5, start=(0.2, 0.0, 0.1), yaw=math.pi / 2
    )
    terrain = Terrain((ramp,))
    # yaw = 90 deg: it rises along +y from y = 0
    z = _drop(terrain, [(0.2, 0.5), (0.1, 0.9)])
    np.testing.assert_allclose(z, [0.1 + 0.5 * math.tan(angle), 0.1 + 0.9 * math.tan(angle)])
    assert ramp.mesh.is_winding_consistent
    with pytest.raises(PrimitiveError, match="angle"):
        primitives.incline("r", 0.6, angle=-0.1, length=1.0, width=1.0)


@pytest.mark.parametrize("ext", ["obj", "stl", "ply"])
def test_mesh_files_round_trip(tmp_path, ext):
    import trimesh

    rock = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    path = tmp_path / f"rock.{ext}"
    rock.export(path)
    surface = primitives.mesh_file(
        "rock", 0.9, path=path, scale=2.0, position=(1.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.3)
    )
    assert len(surface.mesh.faces) == len(rock.faces)
    terrain = Terrain((surface,))
    hit = terrain.ray_cast([[1.0, 0.0, 5.0]], [DOWN])
    top = np.max(rock.vertices[:, 2]) * 2.0  # an icosphere vertex is at the pole
    assert hit.position[0, 2] == pytest.approx(top, abs=1e-6)
    np.testing.assert_allclose(hit.normal[0] @ [0.0, 0.0, 1.0], 1.0, atol=0.05)
    assert np.all(
        np.einsum("ij,ij->i", surface.mesh.face_normals, surface.mesh.triangles_center - [1, 0, 0])
        > 0
    )


def test_mesh_file_errors(tmp_path):
    with pytest.raises(MeshLoadError, match="not found"):
        primitives.mesh_file("m", 0.5, path=tmp_path / "nothing.stl")
    bad = tmp_path / "bad.stl"
    bad.write_bytes(b"\x00\x01garbage")
    with pytest.raises(MeshLoadError, match="is not an STL file"):
        primitives.mesh_file("m", 0.5, path=bad)


def test_garbage_meshes_get_a_message_about_the_mesh(tmp_path):
    """Each file is checked against what its suffix says before trimesh reads it: the message
    says what the file should look like, never an import error from deep inside trimesh."""
    import trimesh

    rng = np.random.default_rng(0)
    garbage = rng.integers(0, 256, 3000, dtype=np.uint8).tobytes()
    cases = {
        "noise.stl": (
            garbage,
            "is not an STL file: a binary STL has 84 + 50 n bytes, this one has 3000 bytes",
        ),
        "short.stl": (b"solid", "a binary STL has at least 84 bytes, this one has 5"),
        "latin.stl": (b"solid \xff\xfe no triangles here\n" * 10, "an ASCII STL is text starting"),
        "empty.stl": (b"", "is empty"),
        "noise.obj": (garbage, "is not an OBJ file (no vertex 'v' and face 'f' lines)"),
        "noise.ply": (garbage, "is not a PLY file"),
    }
    for name, (data, message) in cases.items():
        path = tmp_path / name
        path.write_bytes(data)
        with pytest.raises(MeshLoadError, match=re.escape(message)) as info:
            primitives.mesh_file("m", 0.5, path=path)
        assert name in str(info.value)
        assert "module" not in str(info.value)
    # real meshes of each format still load
    box = trimesh.creation.box(extents=(1.0, 1.0, 0.1))
    for suffix in ("stl", "obj", "ply"):
        path = tmp_path / f"box.{suffix}"
        box.export(path)
        assert len(primitives.mesh_file("m", 0.5, path=path).mesh.faces) == 12
    ascii_stl = tmp_path / "ascii.stl"
    ascii_stl.write_text(trimesh.exchange.stl.export_stl_ascii(box))
    assert len(primitives.mesh_file("m", 0.5, path=ascii_stl).mesh.faces) == 12


def test_primitive_parameter_errors():
    with pytest.raises(PrimitiveError, match="size"):
        primitives.plane("p", 0.5, size=(1.0, -1.0))
    with pytest.raises(PrimitiveError, match="size"):
        primitives.box("b", 0.5, size=(1.0, 1.0))
    with pytest.raises(PrimitiveError, match="steps"):
        primitives.stairs("s", 0.5, steps=0, rise=0.1, run=0.2, width=1.0)
    with pytest.raises(PrimitiveError, match="2-D"):
        primitives.heightfield("h", 0.5, heights=[1.0, 2.0], size=(1.0, 1.0))


def test_non_numbers_are_primitive_errors():
    with pytest.raises(PrimitiveError, match="angle must be a number"):
        primitives.incline("ramp", 0.8, angle="steep", length=1.0, width=1.0)
    with pytest.raises(PrimitiveError, match="bottom_z must be finite"):
        primitives.stepping_stones(
            "stones", 0.8, centers=[[0.0, 0.0]], size=[0.2, 0.2], height=0.1, bottom_z=math.nan
        )
