"""The robot's URDF visual geometry, ready for a web page: parts, placements, simplified meshes.

Each visual geometry object of a Pinocchio ``GeometryModel`` becomes a :class:`VisualPart`:
its parent joint, its placement in that joint's frame, and either a primitive (box, sphere,
cylinder, ellipsoid) or a triangle mesh. Each distinct mesh file is loaded once (the triangles
Pinocchio parsed, else trimesh) and simplified by quadric decimation (fast-simplification
through trimesh) to at most ``MESH_FACE_LIMIT`` faces, the targets chosen so that all the
robot's objects together stay within ``ROBOT_FACE_BUDGET`` faces (~24 bytes a face in the page:
~0.3 MB). Colour: the URDF material, else neutral grey.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin
import trimesh

from planner.errors import RobotMeshError

__all__ = [
    "MESH_FACE_LIMIT",
    "ROBOT_FACE_BUDGET",
    "RobotMeshError",
    "VisualPart",
    "robot_visual_parts",
    "simplify_mesh",
]

MESH_FACE_LIMIT = 2_000
ROBOT_FACE_BUDGET = 12_000
_MESH_FACE_FLOOR = 80
_NEUTRAL_GREY = 0x5A5F6A


@dataclass(frozen=True, eq=False)
class VisualPart:
    """One visual geometry object of the robot, ready for meshcat.

    ``placement_in_joint`` (4x4) is Pinocchio's ``GeometryObject.placement``: the pose of the
    geometry frame in the frame of ``parent_joint``, so its pose in the world is
    ``oMg = oMi[parent_joint] * placement`` (what ``pin.updateGeometryPlacements`` computes).
    ``shape`` is ``"mesh"`` (``vertices`` (V, 3) in the geometry frame, metres, mesh scale
    applied; ``faces`` (F, 3)), or a primitive ``"box"`` / ``"sphere"`` / ``"cylinder"`` /
    ``"ellipsoid"`` with ``dims`` (box: full sides; sphere: radius; cylinder: length along the
    geometry z axis, radius; ellipsoid: radii) and empty arrays. ``source_faces`` is the face
    count before simplification.
    """

    name: str
    parent_joint: int
    placement_in_joint: np.ndarray
    shape: str
    dims: tuple[float, ...]
    vertices: np.ndarray
    faces: np.ndarray
    color: int
    opacity: float
    source: str
    source_faces: int


def _rgb_int(rgba: Sequence[float]) -> int:
    r, g, b = (min(max(round(255 * float(c)), 0), 255) for c in list(rgba)[:3])
    return (r << 16) | (g << 8) | b


def _load_mesh(obj: pin.GeometryObject) -> trimesh.Trimesh:
    """The triangle mesh of a mesh geometry object, in its geometry frame, scale applied.

    Pinocchio already parsed the file into a BVH (``obj.geometry``: vertices with
    ``meshScale`` applied, triangles), so that is used when present (any format Pinocchio's
    loader reads, e.g. COLLADA without pycollada); otherwise trimesh loads ``obj.meshPath`` and
    the mesh is scaled by ``obj.meshScale``.
    """
    geom = obj.geometry
    if hasattr(geom, "num_tris") and int(geom.num_tris) > 0 and int(geom.num_vertices) > 0:
        vertices = np.array(geom.vertices(), dtype=float).reshape(-1, 3)
        tris = [geom.tri_indices(i) for i in range(int(geom.num_tris))]
        faces = np.array([[t[0], t[1], t[2]] for t in tris], dtype=np.int64)
        mesh = trimesh.Trimesh(vertices, faces, process=True)
    else:
        path = str(obj.meshPath)
        try:
            mesh = trimesh.load(path, force="mesh")
        except Exception as e:  # trimesh raises many types (OSError, ValueError, ImportError...)
            raise RobotMeshError(f"{obj.name}: cannot load mesh {path!r}: {e}") from e
        if not isinstance(mesh, trimesh.Trimesh):
            raise RobotMeshError(f"{obj.name}: {path!r} is not a triangle mesh")
        mesh = mesh.copy()
        mesh.apply_scale(np.asarray(obj.meshScale, dtype=float))
    if len(mesh.faces) == 0:
        raise RobotMeshError(f"{obj.name}: mesh {str(obj.meshPath)!r} has no triangles")
    return mesh


def simplify_mesh(mesh: trimesh.Trimesh, face_count: int) -> trimesh.Trimesh:
    """``mesh`` reduced to at most ``face_count`` faces.

    First quadric edge-collapse decimation (trimesh's ``simplify_quadric_decimation``, the
    fast-simplification package); a mesh already within the budget is returned unchanged. The
    decimator does not collapse open borders, so a CAD shell with many holes can stall above the
    target: the rest is then done by vertex clustering (:func:`_cluster_vertices`).
    """
    if face_count < 4:
        raise RobotMeshError(f"face budget {face_count} is too small (at least 4)")
    if len(mesh.faces) <= face_count:
        return mesh
    out = _decimate(mesh, face_count)
    if len(out.faces) > face_count:
        out = _cluster_vertices(out, face_count)
    if not 0 < len(out.faces) <= face_count:
        raise RobotMeshError(f"cannot simplify a {len(mesh.faces)}-face mesh to {face_count} faces")
    return out


def _cluster_vertices(mesh: trimesh.Trimesh, face_count: int) -> trimesh.Trimesh:
    """Vertex-clustering simplification to at most ``face_count`` faces.

    Vertices in the same cube of side ``h`` (grid ``floor(v / h)``) merge into their mean;
    faces that lose a corner and duplicate faces are dropped. ``h`` is the smallest (bisection
    over 30 steps, between 1e-6 and 1 of the bounding-box diagonal) that fits the budget.
    """
    vertices = np.asarray(mesh.vertices, dtype=float)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    diagonal = float(np.linalg.norm(np.ptp(vertices, axis=0))) or 1.0

    def clustered(h: float) -> tuple[np.ndarray, np.ndarray]:
        cells = np.floor((vertices - vertices.min(axis=0)) / h).astype(np.int64)
        _, inverse = np.unique(cells, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        n = int(inverse.max()) + 1
        merged = np.zeros((n, 3))
        np.add.at(merged, inverse, vertices)
        merged /= np.bincount(inverse, minlength=n)[:, None]
        f = inverse[faces]
        f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
        _, first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
        return merged, f[np.sort(first)]

    lo, hi = 1e-6 * diagonal, diagonal
    best = clustered(hi)
    for _ in range(30):
        mid = math.sqrt(lo * hi)
        candidate = clustered(mid)
        if len(candidate[1]) <= face_count:
            hi, best = mid, candidate
        else:
            lo = mid
    out = trimesh.Trimesh(best[0], best[1], process=True)
    out.remove_unreferenced_vertices()
    return out


def _decimate(mesh: trimesh.Trimesh, face_count: int) -> trimesh.Trimesh:
    """One quadric decimation to ``face_count`` faces (or the input when already within).

    The decimator's error thresholds are absolute (``1e-9 (k + 3)^aggression`` at iteration
    k), so the mesh is first moved to its bounding-box centre and scaled to a unit diagonal,
    ``v' = (v - c) / d``, and scaled back after: the result does not depend on the units (a
    metre-sized link otherwise collapses its thin parts away).
    """
    if len(mesh.faces) <= face_count:
        return mesh
    vertices = np.asarray(mesh.vertices, dtype=float)
    centre = (vertices.min(axis=0) + vertices.max(axis=0)) / 2
    diagonal = float(np.linalg.norm(np.ptp(vertices, axis=0))) or 1.0
    unit = trimesh.Trimesh((vertices - centre) / diagonal, mesh.faces, process=False)
    try:
        out = unit.simplify_quadric_decimation(face_count=face_count, aggression=3)
    except ImportError as e:
        raise RobotMeshError(f"mesh simplification needs fast-simplification: {e}") from e
    return trimesh.Trimesh(np.asarray(out.vertices) * diagonal + centre, out.faces, process=True)


def _face_targets(
    sources: dict, budget: int, limit: int, floor: int = _MESH_FACE_FLOOR
) -> dict[object, int]:
    """Faces per distinct mesh so that the page's robot geometry stays within ``budget``.

    ``sources[key] = (faces, weight, count)``: a mesh used by ``count`` objects (each a copy in
    the page). Target ``t_k = clip(lam * weight_k, floor, min(limit, faces_k))`` with the
    largest ``lam`` (bisection) such that ``sum_k count_k * t_k <= budget``; the weight is the
    square root of the mesh's surface area, so big parts keep more detail than small ones.
    """

    def targets(lam: float) -> dict:
        return {
            k: int(min(f, limit, max(min(floor, f), lam * w))) for k, (f, w, _) in sources.items()
        }

    def total(t: dict) -> int:
        return sum(t[k] * sources[k][2] for k in sources)

    full = {k: min(f, limit) for k, (f, _, _) in sources.items()}
    if total(full) <= budget:
        return full
    lo, hi = 0.0, max(full[k] / max(w, 1e-12) for k, (_, w, _) in sources.items())
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if total(targets(mid)) <= budget else (lo, mid)
    return targets(lo)


def robot_visual_parts(
    visual_model: pin.GeometryModel,
    model: pin.Model | None = None,
    face_budget: int = ROBOT_FACE_BUDGET,
    mesh_face_limit: int = MESH_FACE_LIMIT,
) -> tuple[VisualPart, ...]:
    """The robot's visual geometry objects as :class:`VisualPart` s, meshes simplified.

    Each distinct mesh (same file and scale) is loaded and simplified once, to at most
    ``mesh_face_limit`` faces, the targets chosen by :func:`_face_targets` so the faces of all
    objects together (each object is a copy in the page) stay within ``face_budget``.
    Colour: the URDF material (``meshColor``) when the object has one (``overrideMaterial``),
    else a neutral dark grey. Raises :class:`RobotMeshError` when a mesh cannot be loaded or a
    shape has no meshcat counterpart.
    """
    if visual_model.ngeoms == 0:
        raise RobotMeshError("the visual model has no geometry")
    if model is not None:
        for obj in visual_model.geometryObjects:
            if not 0 <= int(obj.parentJoint) < model.njoints:
                raise RobotMeshError(f"{obj.name}: parent joint {obj.parentJoint} not in model")
    kinds = []
    meshes: dict[tuple, trimesh.Trimesh] = {}
    counts: dict[tuple, int] = {}
    for obj in visual_model.geometryObjects:
        geom = obj.geometry
        if hasattr(geom, "num_tris") or isinstance(geom, coal.Convex):
            key = (str(obj.meshPath), *np.round(np.asarray(obj.meshScale, float), 9).tolist())
            if key not in meshes:
                meshes[key] = _load_mesh(obj)
            counts[key] = counts.get(key, 0) + 1
            kinds.append(("mesh", key))
        elif isinstance(geom, coal.Box):
            kinds.append(("box", tuple(2.0 * np.asarray(geom.halfSide, float))))
        elif isinstance(geom, coal.Sphere):
            kinds.append(("sphere", (float(geom.radius),)))
        elif isinstance(geom, coal.Cylinder):
            kinds.append(("cylinder", (2.0 * float(geom.halfLength), float(geom.radius))))
        elif isinstance(geom, coal.Ellipsoid):
            kinds.append(("ellipsoid", tuple(np.asarray(geom.radii, float))))
        elif isinstance(geom, coal.Capsule):
            key = ("capsule", float(geom.halfLength), float(geom.radius))
            if key not in meshes:
                meshes[key] = trimesh.creation.capsule(
                    height=2.0 * float(geom.halfLength), radius=float(geom.radius), count=[12, 12]
                )
            counts[key] = counts.get(key, 0) + 1
            kinds.append(("mesh", key))
        else:
            raise RobotMeshError(
                f"{obj.name}: unsupported visual shape {type(geom).__name__} "
                "(supported: meshes, box, sphere, cylinder, ellipsoid, capsule)"
            )
    sources = {k: (len(m.faces), math.sqrt(max(float(m.area), 1e-12)), counts[k])
               for k, m in meshes.items()}  # fmt: skip
    targets = _face_targets(sources, face_budget, mesh_face_limit)
    simplified = {}
    for key, mesh in meshes.items():  # each distinct mesh once; its parts share the arrays
        small = simplify_mesh(mesh, targets[key])
        vertices = np.array(small.vertices, dtype=float)
        faces = np.array(small.faces, dtype=np.int64)
        vertices.flags.writeable = faces.flags.writeable = False
        simplified[key] = (vertices, faces)
    parts = []
    for obj, (shape, spec) in zip(visual_model.geometryObjects, kinds, strict=True):
        rgba = np.asarray(obj.meshColor, dtype=float)
        color = _rgb_int(rgba) if obj.overrideMaterial else _NEUTRAL_GREY
        opacity = float(rgba[3]) if obj.overrideMaterial and rgba.size == 4 else 1.0
        if shape == "mesh":
            vertices, faces = simplified[spec]
            dims, source, source_faces = (), str(spec[0]), len(meshes[spec].faces)
        else:
            vertices, faces = np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
            dims, source, source_faces = spec, shape, 0
        parts.append(
            VisualPart(
                name=str(obj.name),
                parent_joint=int(obj.parentJoint),
                placement_in_joint=np.array(obj.placement.homogeneous),
                shape=shape,
                dims=tuple(float(d) for d in dims),
                vertices=vertices,
                faces=faces,
                color=color,
                opacity=min(max(opacity, 0.0), 1.0),
                source=source,
                source_faces=source_faces,
            )
        )
    return tuple(parts)
