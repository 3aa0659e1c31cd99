"""Candidate footholds: an even grid of contact points on the terrain, and the ones a leg reaches.

Sampling (:func:`sample_footholds`) is deterministic and area-proportional: every *facet* (a
maximal set of adjacent coplanar triangles, ``trimesh.Trimesh.facets``; a lone triangle is its own
facet) gets a square grid of pitch ``spacing`` laid in its plane, and the grid points (the cell
centres ``(i + 1/2, j + 1/2) spacing``) inside its triangles are kept, so there is one candidate
per ``spacing**2`` of area on floors, ramps, walls and ceilings alike. The grid of a plane with
unit normal n has axes

- ``u = unit(e_x - (e_x . n) n)`` and ``v = n x u`` when the plane is not vertical-ish
  (``|n . e_z| >= 0.5``; u is the world x direction seen in the plane),
- ``u = unit(e_z x n)`` (horizontal) and ``v = n x u`` (up the wall) otherwise,

and its origin is the projection of the world origin onto the plane, so parallel planes get
aligned grids and a sample set does not depend on how a plane was triangulated.

A sample is dropped when the spot is not free: a ray from it (offset 1e-6 m) along its normal
that first hits the *back* of a triangle means the point is inside a solid (the ground under a
stone, a box's buried side), and a front hit closer than ``clearance`` means no room for a foot.
Surfaces with ``foothold = False`` (:class:`scenarios.Surface`: obstacles such as a climbing
wall's face between its holds) are not sampled unless named in ``surfaces``.

Reachability (:func:`reachable_footholds`) is a cheap sphere bound around the leg's first joint
(the sum of the joint-to-joint and joint-to-foot offsets plus the foot radius, a true upper bound
on the reach by the triangle inequality) followed by ``robots.solve_leg_ik_batch`` (IK within
joint limits) for the survivors.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from scenarios.errors import ScenarioError, TerrainError
from scenarios.terrain import Terrain

__all__ = [
    "FootholdSet",
    "LegReach",
    "ReachableFootholds",
    "leg_reach",
    "reachable_footholds",
    "sample_footholds",
]

logger = logging.getLogger(__name__)

_INSIDE_EPS = 1e-9
_RAY_OFFSET = 1e-6


@dataclass(frozen=True, eq=False)
class FootholdSet:
    """Candidate footholds (contact points) on a terrain, world frame.

    Attributes:
        position: contact points (M, 3), m.
        normal: outward unit normals there (M, 3).
        mu: friction coefficients (M,).
        surface_index: surface of each candidate in ``surface_names`` / ``terrain.surfaces`` (M,).
        surface_names: the terrain's surface names (S,).
        spacing: the grid pitch used, m.
    """

    position: np.ndarray
    normal: np.ndarray
    mu: np.ndarray
    surface_index: np.ndarray
    surface_names: tuple[str, ...]
    spacing: float

    def __post_init__(self) -> None:
        for name in ("position", "normal", "mu", "surface_index"):
            value = np.array(getattr(self, name))
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    def __len__(self) -> int:
        return len(self.position)

    def surface(self, i: int) -> str:
        """Surface name of candidate i."""
        return self.surface_names[int(self.surface_index[i])]

    def subset(self, indices: Any) -> FootholdSet:
        """The candidates at ``indices`` (or a boolean mask), in that order."""
        idx = np.asarray(indices)
        return FootholdSet(
            self.position[idx],
            self.normal[idx],
            self.mu[idx],
            self.surface_index[idx],
            self.surface_names,
            self.spacing,
        )

    def foothold(self, i: int) -> Any:
        """Candidate i as a :class:`scenarios.scenario.Foothold`."""
        from scenarios.scenario import Foothold

        return Foothold(self.position[i], self.normal[i], float(self.mu[i]), self.surface(i))


@dataclass(frozen=True, eq=False)
class ReachableFootholds:
    """Candidates one leg reaches from one base pose.

    Attributes:
        indices: indices into the :class:`FootholdSet` given (R,), increasing.
        q_leg: leg joints (R, n_joints), chain order, within the joint limits.
        leg: the leg's name.
    """

    indices: np.ndarray
    q_leg: np.ndarray
    leg: str

    def __len__(self) -> int:
        return len(self.indices)


def _plane_axes(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    flat = abs(n[2]) >= 0.5  # not vertical-ish: u is world x seen in the plane
    u = np.array([1.0, 0.0, 0.0]) - n[0] * n if flat else np.cross([0.0, 0.0, 1.0], n)
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    return u, v


def _facet_samples(
    triangles: np.ndarray, normal: np.ndarray, spacing: float, region: np.ndarray | None
) -> np.ndarray:
    """Grid points of pitch ``spacing`` in the plane of ``triangles`` (T, 3, 3) inside them."""
    u, v = _plane_axes(normal)
    d = float(normal @ triangles[0, 0])  # plane n . x = d; grid origin d n
    origin = d * normal
    rel = triangles - origin
    a = rel @ u  # (T, 3)
    b = rel @ v
    lo = np.array([a.min(), b.min()])
    hi = np.array([a.max(), b.max()])
    if region is not None:
        corners = np.array(np.meshgrid(*region.T)).reshape(3, -1).T - origin  # 8 corners
        lo = np.maximum(lo, [(corners @ u).min(), (corners @ v).min()])
        hi = np.minimum(hi, [(corners @ u).max(), (corners @ v).max()])
        if np.any(lo > hi):
            return np.zeros((0, 3))
    i0, i1 = math.ceil(lo[0] / spacing - 0.5 - 1e-9), math.floor(hi[0] / spacing - 0.5 + 1e-9)
    j0, j1 = math.ceil(lo[1] / spacing - 0.5 - 1e-9), math.floor(hi[1] / spacing - 0.5 + 1e-9)
    if i1 < i0 or j1 < j0:
        return np.zeros((0, 3))
    count = (i1 - i0 + 1) * (j1 - j0 + 1)
    if count > 5_000_000:
        raise TerrainError(
            f"foothold spacing {spacing} m gives {count} grid points on one facet; use a larger "
            "spacing or a region"
        )
    I, J = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1), indexing="ij")
    P = np.column_stack([I.ravel() + 0.5, J.ravel() + 0.5]) * spacing  # cell centres (N, 2)
    inside = np.zeros(len(P), dtype=bool)
    for t in range(len(triangles)):  # barycentric test, each point counted once
        p0 = np.array([a[t, 0], b[t, 0]])
        e1 = np.array([a[t, 1], b[t, 1]]) - p0
        e2 = np.array([a[t, 2], b[t, 2]]) - p0
        det = e1[0] * e2[1] - e1[1] * e2[0]
        if abs(det) < 1e-18:
            continue
        w = P - p0
        l1 = (w[:, 0] * e2[1] - w[:, 1] * e2[0]) / det
        l2 = (e1[0] * w[:, 1] - e1[1] * w[:, 0]) / det
        scale = _INSIDE_EPS / max(spacing, 1e-12)
        inside |= (l1 >= -scale) & (l2 >= -scale) & (l1 + l2 <= 1.0 + scale)
    P = P[inside]
    return origin + P[:, :1] * u + P[:, 1:] * v


def _lone_samples(
    triangles: np.ndarray, normals: np.ndarray, spacing: float
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_facet_samples` for many single-triangle facets at once, (T, 3, 3) and (T, 3)."""
    n = normals
    flat = np.abs(n[:, 2]) >= 0.5
    u = np.where(
        flat[:, None], np.array([1.0, 0.0, 0.0]) - n[:, :1] * n, np.cross([0.0, 0.0, 1.0], n)
    )
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(n, u)
    origin = np.einsum("ij,ij->i", n, triangles[:, 0, :])[:, None] * n
    rel = triangles - origin[:, None, :]
    a = np.einsum("tkj,tj->tk", rel, u)  # (T, 3) vertex coordinates in the plane grid
    b = np.einsum("tkj,tj->tk", rel, v)
    i0 = np.ceil(a.min(axis=1) / spacing - 0.5 - 1e-9).astype(np.int64)
    i1 = np.floor(a.max(axis=1) / spacing - 0.5 + 1e-9).astype(np.int64)
    j0 = np.ceil(b.min(axis=1) / spacing - 0.5 - 1e-9).astype(np.int64)
    j1 = np.floor(b.max(axis=1) / spacing - 0.5 + 1e-9).astype(np.int64)
    ni = np.maximum(i1 - i0 + 1, 0)
    nj = np.maximum(j1 - j0 + 1, 0)
    if len(ni) == 0 or ni.max() == 0 or nj.max() == 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    if int(ni.max()) * int(nj.max()) > 10_000:  # large triangles: one at a time
        out = [_facet_samples(triangles[t : t + 1], n[t], spacing, None) for t in range(len(n))]
        pts = np.vstack(out)
        nrm = np.vstack([np.repeat(n[t][None, :], len(o), axis=0) for t, o in enumerate(out)])
        return pts, nrm
    ki = np.arange(int(ni.max()))[None, :, None]
    kj = np.arange(int(nj.max()))[None, None, :]
    valid = (ki < ni[:, None, None]) & (kj < nj[:, None, None])
    pa = (i0[:, None, None] + ki + 0.5) * spacing
    pb = (j0[:, None, None] + kj + 0.5) * spacing
    e1a, e1b = (a[:, 1] - a[:, 0])[:, None, None], (b[:, 1] - b[:, 0])[:, None, None]
    e2a, e2b = (a[:, 2] - a[:, 0])[:, None, None], (b[:, 2] - b[:, 0])[:, None, None]
    det = e1a * e2b - e1b * e2a
    ok = np.abs(det) > 1e-18
    det = np.where(ok, det, 1.0)
    wa = pa - a[:, 0][:, None, None]
    wb = pb - b[:, 0][:, None, None]
    l1 = (wa * e2b - wb * e2a) / det
    l2 = (e1a * wb - e1b * wa) / det
    eps = _INSIDE_EPS / max(spacing, 1e-12)
    inside = valid & ok & (l1 >= -eps) & (l2 >= -eps) & (l1 + l2 <= 1.0 + eps)
    points = (
        origin[:, None, None, :]
        + pa[..., None] * u[:, None, None, :]
        + pb[..., None] * v[:, None, None, :]
    )
    point_normals = np.broadcast_to(n[:, None, None, :], points.shape)
    return points[inside], point_normals[inside]


def sample_footholds(
    terrain: Terrain,
    spacing: float,
    region: Any = None,
    surfaces: Any = None,
    clearance: float = 0.0,
) -> FootholdSet:
    """Candidate footholds on an even grid of pitch ``spacing`` (m) on every facet (see module).

    Args:
        terrain: the terrain.
        spacing: grid pitch, m (> 0): one candidate per ``spacing**2`` of surface area.
        region: optional axis-aligned box ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]``; only
            candidates inside it are returned.
        surfaces: optional surface names or indices to sample (default: every surface feet
            may stand on, i.e. all but those with ``foothold = False``).
        clearance: a candidate needs this much free space along its normal (m); 0 only drops
            points inside solids.

    Returns:
        A :class:`FootholdSet`, grouped by surface, in a fixed order (deterministic).
    """
    spacing = float(spacing)
    if not math.isfinite(spacing) or spacing <= 0.0:
        raise TerrainError(f"foothold spacing must be > 0, got {spacing}")
    if region is not None:
        region = np.asarray(region, dtype=float)
        if region.shape != (2, 3) or np.any(region[0] > region[1]):
            raise TerrainError(
                f"region must be [[xmin, ymin, zmin], [xmax, ymax, zmax]], got {region}"
            )
    if surfaces is None:
        chosen = [i for i, surface in enumerate(terrain.surfaces) if surface.foothold]
    else:
        chosen = sorted(
            {s if isinstance(s, (int, np.integer)) else terrain.index(s) for s in surfaces}
        )
        for s in chosen:
            if not 0 <= s < len(terrain.surfaces):
                raise TerrainError(f"surface index {s} out of range 0..{len(terrain.surfaces) - 1}")
    positions, normals, indices = [], [], []
    for s in chosen:
        mesh = terrain.surfaces[s].mesh
        face_normals = np.asarray(mesh.face_normals)
        triangles = np.asarray(mesh.triangles)
        groups = [np.asarray(f) for f in mesh.facets]
        in_facet = np.zeros(len(mesh.faces), dtype=bool)
        for f in groups:
            in_facet[f] = True
        lone = np.nonzero(~in_facet)[0]
        if region is not None and len(lone):
            lo = triangles[lone].min(axis=1)
            hi = triangles[lone].max(axis=1)
            hit = np.all((hi >= region[0] - 1e-9) & (lo <= region[1] + 1e-9), axis=1)
            lone = lone[hit]
        for start in range(0, len(lone), 4096):
            chunk = lone[start : start + 4096]
            points, point_normals = _lone_samples(triangles[chunk], face_normals[chunk], spacing)
            if len(points):
                positions.append(points)
                normals.append(point_normals)
                indices.append(np.full(len(points), s, dtype=np.int64))
        for faces in groups:
            if region is not None:
                fb_lo = triangles[faces].reshape(-1, 3).min(axis=0)
                fb_hi = triangles[faces].reshape(-1, 3).max(axis=0)
                if np.any(fb_hi < region[0] - 1e-9) or np.any(fb_lo > region[1] + 1e-9):
                    continue
            n = face_normals[faces[0]]
            points = _facet_samples(triangles[faces], n, spacing, region)
            if len(points):
                positions.append(points)
                normals.append(np.repeat(n[None, :], len(points), axis=0))
                indices.append(np.full(len(points), s, dtype=np.int64))
    if positions:
        position = np.vstack(positions)
        normal = np.vstack(normals)
        surface_index = np.concatenate(indices)
    else:
        position = np.zeros((0, 3))
        normal = np.zeros((0, 3))
        surface_index = np.zeros(0, dtype=np.int64)
    if region is not None and len(position):
        keep = np.all((position >= region[0] - 1e-9) & (position <= region[1] + 1e-9), axis=1)
        position, normal, surface_index = position[keep], normal[keep], surface_index[keep]
    if len(position):
        keep = _free(terrain, position, normal, float(clearance))
        position, normal, surface_index = position[keep], normal[keep], surface_index[keep]
    mu = terrain.mu[surface_index] if len(surface_index) else np.zeros(0)
    logger.debug("sampled %d footholds at spacing %.3g m", len(position), spacing)
    return FootholdSet(position, normal, mu, surface_index, terrain.names, spacing)


def _free(
    terrain: Terrain, position: np.ndarray, normal: np.ndarray, clearance: float
) -> np.ndarray:
    hits = terrain.ray_cast(position + _RAY_OFFSET * normal, normal)
    free = ~hits.hit
    hit = hits.hit
    facing = np.einsum("ij,ij->i", np.where(hit[:, None], hits.normal, 0.0), normal)
    front = hit & (facing < 0.0)
    free |= front & (hits.distance >= clearance)
    return free


class LegReach(NamedTuple):
    """A ball that holds every contact point a leg reaches (base frame).

    Attributes:
        hip_in_base: (3,) the leg's first joint position in the base frame, m.
        reach: upper bound on the distance from it to any contact point, m.
    """

    hip_in_base: np.ndarray
    reach: float


def leg_reach(robot: Any, leg: Any) -> LegReach:
    """The ball around the leg's first joint that holds every contact point it reaches.

    The bound is ``sum_k |t_k| + r``: the translations of the joint placements below the first
    joint and of the foot frame placement in its parent joint, plus the foot radius.
    """
    leg = robot.leg(leg)
    model = robot.model
    ids = list(leg.joint_ids)
    first = model.jointPlacements[ids[0]]
    if int(model.parents[ids[0]]) != 1:
        raise ScenarioError(f"leg {leg.name}: its first joint is not attached to the base")
    reach = sum(float(np.linalg.norm(model.jointPlacements[j].translation)) for j in ids[1:])
    reach += float(np.linalg.norm(model.frames[leg.foot_frame_id].placement.translation))
    return LegReach(np.array(first.translation, dtype=float), reach + float(leg.foot_radius))


def reachable_footholds(
    robot: Any,
    leg: Any,
    base_pose: Any,
    footholds: FootholdSet,
    q_leg_init: Any = None,
) -> ReachableFootholds:
    """The candidates ``leg`` reaches from ``base_pose`` with its joints within limits.

    A sphere bound (:func:`leg_reach`) drops far candidates, then
    ``robots.solve_leg_ik_batch(robot, leg, base_pose, positions, normals)`` decides the rest
    (the foot centre at ``contact + r n``).
    """
    import robots

    leg = robot.leg(leg)
    hip_in_base, reach = leg_reach(robot, leg)
    hip = base_pose.to_world(hip_in_base)
    near = np.nonzero(np.linalg.norm(footholds.position - hip, axis=1) <= reach + 1e-9)[0]
    if len(near) == 0:
        return ReachableFootholds(
            np.zeros(0, dtype=np.int64), np.zeros((0, leg.n_joints)), leg.name
        )
    kwargs = {} if q_leg_init is None else {"q_leg_init": q_leg_init}
    batch = robots.solve_leg_ik_batch(
        robot, leg, base_pose, footholds.position[near], footholds.normal[near], **kwargs
    )
    ok = np.asarray(batch.success, dtype=bool)
    return ReachableFootholds(near[ok], np.asarray(batch.q_leg)[ok], leg.name)
