"""Terrain: named triangle-mesh surfaces, each with its Coulomb friction coefficient.

A :class:`Terrain` is a tuple of :class:`Surface` objects. Nothing here assumes a height map:
vertical walls, ceilings and overhangs are ordinary surfaces, and every query works in 3-D.

Frames and conventions (world frame, z up, metres):

- A surface's *outward* normal at a point is the unit normal of the triangle the point lies on,
  ``n = (v1 - v0) x (v2 - v0) / |...|`` (counter-clockwise winding seen from outside). It points
  from the surface into free space, i.e. into the robot standing on it: it is the ``n_i`` of a
  contact in :class:`forcedist.Contact` (a supporting foot force has ``n . F > 0``).
- A contact point ``p`` is *on* a surface when its Euclidean distance to the surface's triangles
  is at most a tolerance (default 1e-3 m).

Queries: :meth:`Terrain.closest_points` (exact point-to-triangle distance, ``trimesh.proximity``
with its r-tree), :meth:`Terrain.ray_cast` (Embree through ``embreex`` when
``trimesh.ray.has_embree``, else trimesh's r-tree ray tracer; hit distances refined in float64 on
the hit triangle's plane), :meth:`Terrain.surface_at` and :meth:`Terrain.mu_at`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
import trimesh

from scenarios.errors import EmptyTerrainError, TerrainError

__all__ = ["ClosestPoints", "RayHits", "Surface", "Terrain"]

logger = logging.getLogger(__name__)

#: A closest point whose direction (query - closest) is farther than this from the face normal
#: (1 - cos) lies on an edge or vertex of its triangle; the face is then re-chosen among the
#: triangles sharing that point (the one whose normal best matches the direction).
_EDGE_COS_TOLERANCE = 1e-9
_TIE_DISTANCE = 1e-9


def _points(value: Any, name: str) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as e:
        raise TerrainError(f"{name} must be numbers of shape (M, 3): {e}") from e
    if array.ndim == 1:
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != 3:
        raise TerrainError(f"{name} must have shape (M, 3) or (3,), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise TerrainError(f"{name} must be finite")
    return array


@dataclass(frozen=True, eq=False)
class Surface:
    """A named triangle mesh with a friction coefficient.

    Attributes:
        name: unique name within its terrain.
        mesh: the triangles (world frame, metres). Outward normals are the face normals
            (counter-clockwise winding seen from the side the robot touches). Degenerate
            (zero-area) triangles are removed on construction.
        mu: Coulomb friction coefficient mu >= 0 of the whole surface (cone half-angle
            atan(mu), Eq. 12 of the paper).
        foothold: whether feet may stand on it. ``False`` makes it an obstacle only (it collides
            and is drawn, but is never a foothold candidate nor a start foothold): e.g. the
            face of a climbing wall whose holds are the footholds.
    """

    name: str
    mesh: trimesh.Trimesh
    mu: float
    foothold: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise TerrainError(f"a surface name must be a non-empty string, got {self.name!r}")
        if not isinstance(self.mesh, trimesh.Trimesh):
            raise TerrainError(
                f"surface {self.name!r}: mesh must be a trimesh.Trimesh, "
                f"got {type(self.mesh).__name__}"
            )
        if isinstance(self.mu, bool):
            raise TerrainError(f"surface {self.name!r}: mu must be a number, got {self.mu!r}")
        try:
            mu = float(self.mu)
        except (TypeError, ValueError) as e:
            raise TerrainError(
                f"surface {self.name!r}: mu must be a number, got {self.mu!r}"
            ) from e
        if not math.isfinite(mu) or mu < 0.0:
            raise TerrainError(f"surface {self.name!r}: mu must be finite and >= 0, got {mu}")
        if not isinstance(self.foothold, (bool, np.bool_)):
            raise TerrainError(
                f"surface {self.name!r}: foothold must be True or False, got {self.foothold!r}"
            )
        object.__setattr__(self, "foothold", bool(self.foothold))
        mesh = self.mesh
        if len(mesh.faces) and not np.all(mesh.nondegenerate_faces(height=1e-12)):
            mesh = mesh.copy()
            mesh.update_faces(mesh.nondegenerate_faces(height=1e-12))
            mesh.remove_unreferenced_vertices()
        if len(mesh.faces) == 0:
            raise EmptyTerrainError(f"surface {self.name!r} has no (non-degenerate) triangle")
        if not np.all(np.isfinite(mesh.vertices)):
            raise TerrainError(f"surface {self.name!r}: vertices must be finite")
        object.__setattr__(self, "mesh", mesh)
        object.__setattr__(self, "mu", mu)

    @property
    def area(self) -> float:
        """Total triangle area, m^2."""
        return float(self.mesh.area)

    def __repr__(self) -> str:
        extra = "" if self.foothold else ", foothold=False"
        return f"Surface(name={self.name!r}, faces={len(self.mesh.faces)}, mu={self.mu}{extra})"


class ClosestPoints(NamedTuple):
    """Closest terrain points to query points (world frame).

    Attributes:
        position: closest point on the terrain, (M, 3).
        normal: outward unit normal of the triangle holding the closest point, (M, 3).
        distance: Euclidean distance query -> closest point, (M,), m.
        surface_index: index into ``terrain.surfaces`` of that triangle's surface, (M,).
        face_index: index of the triangle in the combined mesh ``terrain.mesh``, (M,).
    """

    position: np.ndarray
    normal: np.ndarray
    distance: np.ndarray
    surface_index: np.ndarray
    face_index: np.ndarray


class RayHits(NamedTuple):
    """First hits of rays on the terrain (world frame); entries where ``hit`` is False are NaN/-1.

    Attributes:
        hit: whether the ray hit any triangle, (M,).
        position: hit point ``origin + distance * unit(direction)``, (M, 3).
        normal: outward unit normal of the hit triangle, (M, 3) (a ray hitting a surface from
            outside has ``normal . direction < 0``).
        distance: distance along the unit direction, (M,), m.
        surface_index: surface of the hit triangle, (M,), -1 for a miss.
        face_index: triangle in ``terrain.mesh``, (M,), -1 for a miss.
    """

    hit: np.ndarray
    position: np.ndarray
    normal: np.ndarray
    distance: np.ndarray
    surface_index: np.ndarray
    face_index: np.ndarray


@dataclass(frozen=True, eq=False)
class Terrain:
    """A set of named surfaces, queried as one combined triangle mesh.

    Attributes:
        surfaces: the surfaces (at least one, names unique).
    """

    surfaces: tuple[Surface, ...]
    _cache: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        surfaces = tuple(self.surfaces)
        if not surfaces:
            raise EmptyTerrainError("a terrain needs at least one surface, got none")
        for i, surface in enumerate(surfaces):
            if not isinstance(surface, Surface):
                raise TerrainError(f"surface {i} must be a Surface, got {type(surface).__name__}")
        names = [s.name for s in surfaces]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise TerrainError(f"surface names must be unique, repeated: {duplicates}")
        object.__setattr__(self, "surfaces", surfaces)
        vertices = []
        faces = []
        face_surface = []
        offset = 0
        for i, surface in enumerate(surfaces):
            vertices.append(np.asarray(surface.mesh.vertices, dtype=float))
            faces.append(np.asarray(surface.mesh.faces, dtype=np.int64) + offset)
            face_surface.append(np.full(len(surface.mesh.faces), i, dtype=np.int64))
            offset += len(surface.mesh.vertices)
        mesh = trimesh.Trimesh(np.vstack(vertices), np.vstack(faces), process=False)
        self._cache["mesh"] = mesh
        fs = np.concatenate(face_surface)
        fs.setflags(write=False)
        self._cache["face_surface"] = fs
        normals = np.asarray(mesh.face_normals, dtype=float).copy()
        normals.setflags(write=False)
        self._cache["face_normals"] = normals

    # -- properties ------------------------------------------------------------------------------

    @property
    def mesh(self) -> trimesh.Trimesh:
        """All surfaces as one mesh (faces in surface order); do not modify it."""
        return self._cache["mesh"]

    @property
    def face_surface(self) -> np.ndarray:
        """Surface index of each face of :attr:`mesh`, (F,)."""
        return self._cache["face_surface"]

    @property
    def face_normals(self) -> np.ndarray:
        """Outward unit normal of each face of :attr:`mesh`, (F, 3)."""
        return self._cache["face_normals"]

    @property
    def names(self) -> tuple[str, ...]:
        """Surface names in order."""
        return tuple(s.name for s in self.surfaces)

    @property
    def mu(self) -> np.ndarray:
        """Friction coefficient of each surface, (S,)."""
        return np.array([s.mu for s in self.surfaces])

    @property
    def foothold(self) -> np.ndarray:
        """Whether feet may stand on each surface (:attr:`Surface.foothold`), (S,) bool."""
        return np.array([s.foothold for s in self.surfaces], dtype=bool)

    @property
    def bounds(self) -> np.ndarray:
        """Axis-aligned bounds ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]``, (2, 3)."""
        return np.array(self.mesh.bounds, dtype=float)

    def __len__(self) -> int:
        return len(self.surfaces)

    def index(self, name: str) -> int:
        """Index of the surface called ``name``."""
        for i, surface in enumerate(self.surfaces):
            if surface.name == name:
                return i
        raise TerrainError(f"no surface named {name!r}; surfaces: {list(self.names)}")

    def surface(self, name: str) -> Surface:
        """The surface called ``name``."""
        return self.surfaces[self.index(name)]

    def meshes(self) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """``(name, vertices (V, 3), faces (F, 3))`` per surface, for collision checking/viewers."""
        return [
            (
                s.name,
                np.array(s.mesh.vertices, dtype=float),
                np.array(s.mesh.faces, dtype=np.int64),
            )
            for s in self.surfaces
        ]

    # -- queries ---------------------------------------------------------------------------------

    def closest_points(self, points: Any) -> ClosestPoints:
        """Closest point on the terrain to each query point, and its outward normal.

        The distance is the exact Euclidean distance to the nearest triangle (trimesh.proximity).
        The normal is that triangle's face normal. When the closest point lies on an edge or vertex
        shared by several triangles (e.g. the rim of a box) and the query is off the surface, the
        triangle is chosen among those touching the closest point as the one whose normal is most
        aligned with ``query - closest`` (so a point above a box's top edge gets the top's normal,
        a point beside it the side's).
        """
        points = _points(points, "points")
        mesh = self.mesh
        if len(points) == 0:
            empty = np.zeros((0, 3))
            return ClosestPoints(
                empty, empty.copy(), np.zeros(0), np.zeros(0, int), np.zeros(0, int)
            )
        closest, distance, face = trimesh.proximity.closest_point(mesh, points)
        closest = np.asarray(closest, dtype=float)
        distance = np.asarray(distance, dtype=float)
        face = np.asarray(face, dtype=np.int64)
        normals = self.face_normals
        delta = points - closest
        with np.errstate(divide="ignore", invalid="ignore"):
            direction = delta / distance[:, None]
        off = distance > 1e-9
        cos = np.einsum("ij,ij->i", normals[face], np.where(off[:, None], direction, 0.0))
        ambiguous = np.nonzero(off & (cos < 1.0 - _EDGE_COS_TOLERANCE))[0]
        if len(ambiguous):
            face = face.copy()
            tree = mesh.triangles_tree
            triangles = mesh.triangles
            for i in ambiguous:
                c = closest[i]
                box = np.concatenate([c - 1e-7, c + 1e-7])
                candidates = np.fromiter(tree.intersection(box), dtype=np.int64)
                if len(candidates) <= 1:
                    continue
                near = trimesh.triangles.closest_point(
                    triangles[candidates], np.repeat(c[None, :], len(candidates), axis=0)
                )
                touching = candidates[np.linalg.norm(near - c, axis=1) <= _TIE_DISTANCE]
                if len(touching) > 1:
                    face[i] = touching[np.argmax(normals[touching] @ direction[i])]
        return ClosestPoints(
            position=closest,
            normal=normals[face].copy(),
            distance=distance,
            surface_index=self.face_surface[face].copy(),
            face_index=face,
        )

    def ray_cast(self, origins: Any, directions: Any) -> RayHits:
        """First hit of each ray ``origin + t * unit(direction)``, t > 0, on the terrain.

        Triangles are hit from either side (a ray from inside a box hits its top from below: then
        ``normal . direction > 0``). The hit distance is recomputed in float64 on the hit
        triangle's plane, ``t = n . (v0 - o) / n . d``, so hits are exact to round-off even though
        Embree works in single precision.
        """
        origins = _points(origins, "origins")
        directions = _points(directions, "directions")
        if origins.shape != directions.shape:
            raise TerrainError(
                f"origins and directions must have the same shape, got {origins.shape} and "
                f"{directions.shape}"
            )
        lengths = np.linalg.norm(directions, axis=1)
        if np.any(lengths <= 1e-12):
            raise TerrainError("ray directions must be non-zero")
        unit = directions / lengths[:, None]
        m = len(origins)
        hit = np.zeros(m, dtype=bool)
        position = np.full((m, 3), np.nan)
        normal = np.full((m, 3), np.nan)
        distance = np.full(m, np.nan)
        surface_index = np.full(m, -1, dtype=np.int64)
        face_index = np.full(m, -1, dtype=np.int64)
        if m == 0:
            return RayHits(hit, position, normal, distance, surface_index, face_index)
        tri, ray = self._ray_intersector().intersects_id(
            origins, unit, multiple_hits=False, return_locations=False
        )
        tri = np.asarray(tri, dtype=np.int64)
        ray = np.asarray(ray, dtype=np.int64)
        if len(ray):
            n = self.face_normals[tri]
            v0 = self.mesh.triangles[tri, 0, :]
            denom = np.einsum("ij,ij->i", n, unit[ray])
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.einsum("ij,ij->i", n, v0 - origins[ray]) / denom
            fallback = ~np.isfinite(t) | (t < 0.0)
            if np.any(fallback):  # grazing hit: keep Embree's own distance estimate
                loc = trimesh.triangles.closest_point(
                    self.mesh.triangles[tri[fallback]], origins[ray[fallback]]
                )
                t[fallback] = np.linalg.norm(loc - origins[ray[fallback]], axis=1)
            hit[ray] = True
            distance[ray] = t
            position[ray] = origins[ray] + t[:, None] * unit[ray]
            normal[ray] = n
            face_index[ray] = tri
            surface_index[ray] = self.face_surface[tri]
        return RayHits(hit, position, normal, distance, surface_index, face_index)

    def surfaces_at(self, points: Any, tolerance: float = 1e-3) -> np.ndarray:
        """Surface index of each point, -1 where it is farther than ``tolerance`` from all."""
        result = self.closest_points(points)
        return np.where(result.distance <= tolerance, result.surface_index, -1)

    def surface_at(self, point: Any, tolerance: float = 1e-3) -> int | None:
        """Index of the surface ``point`` is on (distance <= ``tolerance``, m), else ``None``."""
        index = int(self.surfaces_at(point, tolerance)[0])
        return None if index < 0 else index

    def mu_at(self, point: Any, tolerance: float = 1e-3) -> float:
        """Friction coefficient of the surface ``point`` is on.

        Raises :class:`TerrainError` when the point is farther than ``tolerance`` from every
        surface (use :meth:`closest_points` for the nearest surface of an arbitrary point).
        """
        index = self.surface_at(point, tolerance)
        if index is None:
            p = _points(point, "point")[0]
            raise TerrainError(
                f"point {p.tolist()} is not on any surface (tolerance {tolerance} m)"
            )
        return self.surfaces[index].mu

    # -- internals -------------------------------------------------------------------------------

    def _ray_intersector(self):
        intersector = self._cache.get("ray")
        if intersector is None:
            if trimesh.ray.has_embree:
                from trimesh.ray.ray_pyembree import RayMeshIntersector
            else:  # pragma: no cover - embreex is a declared dependency
                logger.info("embreex not available: using trimesh's r-tree ray tracer")
                from trimesh.ray.ray_triangle import RayMeshIntersector
            intersector = RayMeshIntersector(self.mesh)
            self._cache["ray"] = intersector
        return intersector

    def __repr__(self) -> str:
        inner = ", ".join(f"{s.name}(mu={s.mu})" for s in self.surfaces)
        return f"Terrain({inner})"
