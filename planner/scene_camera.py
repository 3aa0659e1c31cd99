"""The default camera of a plan's scene: a view that frames the robot and its contacts.

Inputs are world points (m) of the robot in each drawn state (its joint origins, foot frames and
contact points) and the terrain triangles. The camera looks at the *target* t from the direction
d (unit, from t toward the camera) at distance D, with a vertical field of view ``fov`` and
image aspect a = width / height.

Direction. Candidates: azimuth every 15 degrees, elevations 15-75 degrees. For each, the segments
from a sample of the points to the camera are cast against the terrain (trimesh ray casting),
for camera positions around c = t + D d (0.7, 1 and 1.4 D, each shifted by 15 % of the distance
sideways and up and down, as the page refits and pans the view); the direction's *visibility*
is the fraction of segments that reach the camera. The chosen direction has the largest
visibility (within 0.02), and among those the smallest angle to the preferred view (from the
robot's right, 30 degrees toward its front, 30 degrees up; the heading is the plan's
start-to-goal direction in the ground plane) plus |d . m| radians, m the unit start-to-goal
displacement: motion along the line of sight cannot be seen. Between two walls (a chimney) this
looks in along the open direction; on open ground it is the usual three-quarter view.

Distance. In the camera basis (right r = normalize(z x d), up u = d x r), a point p with
offset q = p - t projects inside the image when

    |q . r| <= tan(hfov / 2) (D - q . d) / m    and    |q . u| <= tan(fov / 2) (D - q . d) / m,

tan(hfov / 2) = a tan(fov / 2), m >= 1 the margin. The fitted D is the smallest that satisfies
every point: D = max_p [q . d + m max(|q . r| / tan(hfov / 2), |q . u| / tan(fov / 2))].

Fixed or following. When the whole plan fits at a distance at most ``follow_ratio`` times the
distance that frames the robot alone in its largest state, the camera is fixed (t: the centre of
all points). Otherwise (a long walk) the target follows the robot: t_k is the centre of state
k's points, smoothed over the neighbouring states, and D frames each state around its own
target. The page refits D to the browser window's aspect from ``offsets`` (the points relative
to their target).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

__all__ = ["CameraView", "fit_distance", "frame_points", "view_basis"]

_AZIMUTH_STEP_DEG = 15.0
_ELEVATIONS_DEG = (15.0, 30.0, 45.0, 60.0, 75.0)
_PREFERRED_AZIMUTH_DEG = -60.0  # relative to the heading: the right side, 30 deg to the front
_PREFERRED_ELEVATION_DEG = 30.0
_RAY_SAMPLES = 32


class CameraView(NamedTuple):
    """A default view (module docstring), world frame, metres.

    ``targets`` (K, 3): the target per drawn state (all rows equal when ``following`` is False);
    ``direction``: unit d from target to camera; ``distance``: D for ``aspect``;
    ``offsets`` (N, 3): framed points relative to their state's target (the page refits D);
    ``visibility``: fraction of the sampled segments point -> camera that no terrain blocks;
    ``origin``: the scene point put at the three.js origin (the scene's draw sets it).
    """

    targets: np.ndarray
    direction: np.ndarray
    distance: float
    fov_deg: float
    aspect: float
    margin: float
    following: bool
    offsets: np.ndarray
    visibility: float
    origin: np.ndarray | None = None

    @property
    def position(self) -> np.ndarray:
        """Camera position of the first state, t_0 + D d."""
        return self.targets[0] + self.distance * self.direction


def view_basis(direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(right r, up u) of a camera looking along -d with world z up (d not vertical)."""
    d = np.asarray(direction, dtype=float)
    right = np.cross([0.0, 0.0, 1.0], d)
    n = float(np.linalg.norm(right))
    right = np.array([1.0, 0.0, 0.0]) if n < 1e-9 else right / n
    up = np.cross(d, right)
    return right, up / np.linalg.norm(up)


def fit_distance(
    offsets: np.ndarray, direction: np.ndarray, fov_deg: float, aspect: float, margin: float
) -> float:
    """The smallest D at which every offset q projects inside the image (module docstring)."""
    q = np.asarray(offsets, dtype=float).reshape(-1, 3)
    d = np.asarray(direction, dtype=float)
    right, up = view_basis(d)
    tan_v = math.tan(math.radians(fov_deg) / 2.0)
    tan_h = aspect * tan_v
    need = q @ d + margin * np.maximum(np.abs(q @ right) / tan_h, np.abs(q @ up) / tan_v)
    return float(max(np.max(need, initial=0.0), 0.05))


def _direction(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])


def _visibility(mesh, samples: np.ndarray, cameras: np.ndarray) -> float:
    """Fraction of the segments sample -> camera (every sample to every camera position) that
    reach the camera without a terrain hit."""
    if mesh is None or len(samples) == 0:
        return 1.0
    ends = np.repeat(cameras, len(samples), axis=0)
    starts = np.tile(samples, (len(cameras), 1))
    vectors = ends - starts
    lengths = np.linalg.norm(vectors, axis=1)
    directions = vectors / lengths[:, None]
    origins = starts + 2e-3 * directions  # leave the surface a point may lie on
    locations, index_ray, _ = mesh.ray.intersects_location(origins, directions, multiple_hits=False)
    blocked = np.zeros(len(starts), dtype=bool)
    if len(index_ray):
        hit = np.linalg.norm(locations - origins[index_ray], axis=1)
        blocked[index_ray[hit < lengths[index_ray] - 2e-3]] = True
    return 1.0 - float(blocked.mean())


def _camera_spread(target: np.ndarray, direction: np.ndarray, distance: float) -> np.ndarray:
    """Camera positions around ``target + distance d``: 0.7, 1 and 1.4 times the distance, each
    also shifted by 15 % of it right, left, up and down. A view counts as clear only when it
    stays clear as the page refits the distance and pans for the window (and as a user zooms)."""
    right, up = view_basis(direction)
    out = []
    for scale in (0.7, 1.0, 1.4):
        centre = target + scale * distance * direction
        out.append(centre)
        for lateral in (right, -right, up, -up):
            out.append(centre + 0.15 * scale * distance * lateral)
    return np.array(out)


def _terrain_mesh(terrain_meshes: Sequence[tuple[str, np.ndarray, np.ndarray]]):
    import trimesh

    vertices, faces, offset = [], [], 0
    for _, v, f in terrain_meshes:
        v = np.asarray(v, dtype=float).reshape(-1, 3)
        f = np.asarray(f, dtype=np.int64).reshape(-1, 3)
        vertices.append(v)
        faces.append(f + offset)
        offset += len(v)
    if not vertices or offset == 0:
        return None
    return trimesh.Trimesh(np.vstack(vertices), np.vstack(faces), process=False)


def frame_points(
    points_per_state: Sequence[np.ndarray],
    terrain_meshes: Sequence[tuple[str, np.ndarray, np.ndarray]] = (),
    heading: Sequence[float] = (1.0, 0.0),
    motion: Sequence[float] = (0.0, 0.0, 0.0),
    fov_deg: float = 40.0,
    aspect: float = 1.6,
    margin: float = 1.12,
    follow_ratio: float = 1.8,
) -> CameraView:
    """The default view of a plan (module docstring).

    Args:
        points_per_state: per drawn state, the robot's points (n_k, 3) in the world (m).
        terrain_meshes: ``(name, vertices (V, 3), faces (F, 3))`` per surface, world frame.
        heading: the direction of travel in the ground plane (x, y); zero means +x.
        motion: the start-to-goal displacement (m, world); its direction m is penalised as a
            line of sight.
        fov_deg: vertical field of view, degrees. aspect: width / height of the image.
        margin: m >= 1, room around the framed points (1.12: 12 %).
        follow_ratio: follow the robot when framing the whole plan needs a distance more than
            this times the distance that frames its largest state.
    """
    states = [np.asarray(p, dtype=float).reshape(-1, 3) for p in points_per_state]
    states = [p for p in states if len(p)]
    if not states:
        raise ValueError("no points to frame")
    everything = np.vstack(states)
    centre = (everything.min(axis=0) + everything.max(axis=0)) / 2.0
    hx, hy = float(heading[0]), float(heading[1])
    heading_deg = math.degrees(math.atan2(hy, hx)) if math.hypot(hx, hy) > 1e-9 else 0.0
    mesh = _terrain_mesh(terrain_meshes)
    rng = np.random.default_rng(0)
    take = min(_RAY_SAMPLES, len(everything))
    samples = everything[rng.choice(len(everything), size=take, replace=False)]
    along = np.asarray(motion, dtype=float)
    along = along / np.linalg.norm(along) if np.linalg.norm(along) > 1e-9 else np.zeros(3)
    preferred = _direction(heading_deg + _PREFERRED_AZIMUTH_DEG, _PREFERRED_ELEVATION_DEG)
    candidates = []
    for elevation in _ELEVATIONS_DEG:
        for k in range(round(360.0 / _AZIMUTH_STEP_DEG)):
            d = _direction(heading_deg + _PREFERRED_AZIMUTH_DEG + k * _AZIMUTH_STEP_DEG, elevation)
            distance = fit_distance(everything - centre, d, fov_deg, aspect, margin)
            seen = _visibility(mesh, samples, _camera_spread(centre, d, distance))
            angle = math.acos(min(1.0, max(-1.0, float(d @ preferred)))) + abs(float(d @ along))
            candidates.append((seen, angle, d))
    best_seen = max(c[0] for c in candidates)
    _, _, direction = min((c for c in candidates if c[0] >= best_seen - 0.02), key=lambda c: c[1])
    fixed = fit_distance(everything - centre, direction, fov_deg, aspect, margin)
    centres = np.array([(p.min(axis=0) + p.max(axis=0)) / 2.0 for p in states])
    robot_alone = max(
        fit_distance(p - c, direction, fov_deg, aspect, margin)
        for p, c in zip(states, centres, strict=True)
    )
    if fixed <= follow_ratio * robot_alone:
        targets = np.repeat(centre[None, :], len(states), axis=0)
        return CameraView(
            targets, direction, fixed, fov_deg, aspect, margin, False, everything - centre,
            best_seen,
        )  # fmt: skip
    # follow: the per-state centres smoothed over a window of about a tenth of the plan
    half = max(1, len(states) // 20)
    kernel = np.ones(2 * half + 1) / (2 * half + 1)
    padded = np.pad(centres, ((half, half), (0, 0)), mode="edge")
    targets = np.column_stack([np.convolve(padded[:, i], kernel, mode="valid") for i in range(3)])
    offsets = np.vstack([p - t for p, t in zip(states, targets, strict=True)])
    distance = fit_distance(offsets, direction, fov_deg, aspect, margin)
    return CameraView(
        targets, direction, distance, fov_deg, aspect, margin, True, offsets, best_seen
    )
