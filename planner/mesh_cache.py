"""A cache of the simplified robot meshes of ``plan.html``, per robot and URDF checksum.

Simplifying a robot's visual meshes is slow for CAD-heavy robots (go1: Pinocchio parses its
COLLADA meshes in ~11 s and the quadric decimation of ~680,000 faces takes ~14 s more), and the
result depends only on the robot's files and the face budget. :func:`cached_visual_parts` keeps
the :class:`~planner.robot_meshes.VisualPart` s of a catalog robot in one ``.npz`` file::

    <cache_dir()>/meshes/<robot>-<key>.npz     key = sha256(URDF bytes, face budget, mesh face
                                               limit, cache format)[:20]

holding a JSON header (``"meta"``: each part's name, parent joint id *and name*, placement,
shape, dims, colour, opacity, source file and face count; the mesh files read with their size
and modification time) and the simplified vertices (float64, m) and faces (int64) of each
distinct mesh (``v<m>``, ``f<m>``). A hit needs neither Pinocchio's visual model nor trimesh: it
is taken when the URDF checksum matches, every mesh file recorded still has its size and
modification time, and every part's joint still has its name in the robot's model. Anything else
(a changed file, another robot with the same name, an unreadable or foreign cache file) rebuilds
the parts and rewrites the entry atomically (:mod:`planner.output_files`); a cache that cannot be
written is logged and skipped, never an error.

Where: ``$STANCEPLAN_CACHE_DIR`` when set (the tests point it to a temporary folder), else
``$XDG_CACHE_HOME/stanceplan`` when ``XDG_CACHE_HOME`` is an absolute path, else
``~/.cache/stanceplan`` (the XDG base directory rule that platformdirs follows on Linux).
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import os
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from planner.errors import PlannerError
from planner.output_files import atomic_write_bytes
from planner.robot_meshes import (
    MESH_FACE_LIMIT,
    ROBOT_FACE_BUDGET,
    VisualPart,
    robot_visual_parts,
)

__all__ = ["CACHE_DIR_ENV", "CachedParts", "cache_dir", "cached_visual_parts"]

logger = logging.getLogger(__name__)

CACHE_DIR_ENV = "STANCEPLAN_CACHE_DIR"
_FORMAT = "stanceplan-visual-parts/1"


class CachedParts(NamedTuple):
    """The robot's visual parts, whether they came from the cache, and the cache file."""

    parts: tuple[VisualPart, ...]
    hit: bool
    path: Path


def cache_dir() -> Path:
    """stanceplan's cache folder (module docstring); not created here."""
    override = os.environ.get(CACHE_DIR_ENV)
    if override:
        return Path(override).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    if xdg and Path(xdg).is_absolute():
        return Path(xdg) / "stanceplan"
    return Path.home() / ".cache" / "stanceplan"


def _entry_path(robot, face_budget: int, mesh_face_limit: int) -> Path:
    try:
        urdf = Path(robot.urdf_path).read_bytes()
    except OSError as e:
        raise PlannerError(f"{robot.name}: cannot read its URDF {robot.urdf_path}: {e}") from e
    digest = hashlib.sha256(urdf)
    digest.update(f"|{face_budget}|{mesh_face_limit}|{_FORMAT}".encode())
    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in str(robot.name))
    return cache_dir() / "meshes" / f"{safe}-{digest.hexdigest()[:20]}.npz"


def _file_stamp(path: str) -> list[Any] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return [path, int(st.st_size), int(st.st_mtime_ns)]


def _encode(robot, parts: tuple[VisualPart, ...]) -> bytes:
    arrays: dict[str, np.ndarray] = {}
    mesh_index: dict[int, int] = {}  # id(vertices) -> m: parts sharing a mesh share its arrays
    records = []
    for part in parts:
        m = -1
        if part.shape == "mesh":
            m = mesh_index.setdefault(id(part.vertices), len(mesh_index))
            arrays[f"v{m}"] = np.asarray(part.vertices, dtype=np.float64)
            arrays[f"f{m}"] = np.asarray(part.faces, dtype=np.int64)
        records.append(
            {
                "name": part.name,
                "parent_joint": part.parent_joint,
                "joint_name": str(robot.model.names[part.parent_joint]),
                "placement": np.asarray(part.placement_in_joint, float).reshape(-1).tolist(),
                "shape": part.shape,
                "dims": list(part.dims),
                "mesh": m,
                "color": part.color,
                "opacity": part.opacity,
                "source": part.source,
                "source_faces": part.source_faces,
            }
        )
    sources = sorted(
        {str(o.meshPath) for o in robot.visual_model.geometryObjects if str(o.meshPath)}
    )
    meta = {
        "format": _FORMAT,
        "robot": str(robot.name),
        "files": [stamp for s in sources if (stamp := _file_stamp(s)) is not None],
        "parts": records,
    }
    buffer = io.BytesIO()
    np.savez(buffer, meta=np.array(json.dumps(meta)), **arrays)
    return buffer.getvalue()


def _decode(robot, path: Path) -> tuple[VisualPart, ...] | None:
    """The parts stored at ``path``, or ``None`` when the entry is stale (module docstring)."""
    with np.load(path, allow_pickle=False) as data:
        meta = json.loads(str(data["meta"]))
        if meta.get("format") != _FORMAT or meta.get("robot") != str(robot.name):
            return None
        for recorded in meta["files"]:
            if _file_stamp(recorded[0]) != recorded:
                logger.info("mesh cache %s: %s changed, rebuilding", path.name, recorded[0])
                return None
        names = list(robot.model.names)
        meshes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        parts = []
        for r in meta["parts"]:
            j = int(r["parent_joint"])
            if not 0 <= j < len(names) or names[j] != r["joint_name"]:
                return None
            m = int(r["mesh"])
            if m >= 0:
                if m not in meshes:
                    vertices = np.array(data[f"v{m}"], dtype=float)
                    faces = np.array(data[f"f{m}"], dtype=np.int64)
                    vertices.flags.writeable = faces.flags.writeable = False
                    meshes[m] = (vertices, faces)
                vertices, faces = meshes[m]
            else:
                vertices, faces = np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
            parts.append(
                VisualPart(
                    name=str(r["name"]),
                    parent_joint=j,
                    placement_in_joint=np.array(r["placement"], dtype=float).reshape(4, 4),
                    shape=str(r["shape"]),
                    dims=tuple(float(d) for d in r["dims"]),
                    vertices=vertices,
                    faces=faces,
                    color=int(r["color"]),
                    opacity=float(r["opacity"]),
                    source=str(r["source"]),
                    source_faces=int(r["source_faces"]),
                )
            )
    return tuple(parts)


def cached_visual_parts(
    robot,
    face_budget: int = ROBOT_FACE_BUDGET,
    mesh_face_limit: int = MESH_FACE_LIMIT,
) -> CachedParts:
    """The visual parts of the catalog ``robot`` (a :class:`robots.Robot`), from the cache.

    Same parts as ``robot_visual_parts(robot.visual_model, robot.model, face_budget,
    mesh_face_limit)``; on a hit the visual model is not built at all. Raises what
    :func:`~planner.robot_meshes.robot_visual_parts` raises (``RobotMeshError``) on a miss.
    """
    path = _entry_path(robot, face_budget, mesh_face_limit)
    if path.is_file():
        try:
            parts = _decode(robot, path)
        except (OSError, ValueError, KeyError, TypeError, IndexError) as e:
            logger.warning("mesh cache %s is unreadable (%s), rebuilding it", path, e)
            parts = None
        if parts is not None:
            logger.debug("mesh cache hit: %s", path)
            return CachedParts(parts, True, path)
    parts = robot_visual_parts(robot.visual_model, robot.model, face_budget, mesh_face_limit)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(path, _encode(robot, parts))
    except (OSError, PlannerError) as e:
        logger.warning("cannot cache the simplified meshes of %s: %s", robot.name, e)
    else:
        logger.debug("mesh cache stored: %s", path)
    return CachedParts(parts, False, path)
