"""Self-collision and leg/base-terrain collision checks (Pinocchio GeometryModel + coal).

The robot's collision geometry (URDF ``<collision>``) is copied into a new
``pin.GeometryModel``.  Self pairs: every pair of geometry objects on different joints
(``addAllCollisionPairs``), minus the SRDF's ``disable_collisions`` pairs
(``pin.removeCollisionPairs``); without an SRDF, pairs on adjacent joints (parent/child in the
kinematic tree) are removed instead, since adjacent links touch at their joints by construction.
Terrain obstacles are triangle meshes (``coal.BVHModelOBBRSS`` built from vertices (V, 3) and
faces (F, 3), world frame) attached to the universe joint; each robot geometry object is paired
with each obstacle.  The foot geometry of a leg in contact (objects attached to its foot frame)
is excluded from its terrain pairs: a supporting foot touches the terrain by definition.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from robots.errors import ConfigurationSizeError, RobotError
from robots.robot import Robot

__all__ = ["CollisionChecker", "CollisionReport", "terrain_mesh"]


@dataclass(frozen=True)
class CollisionReport:
    """``in_collision`` and the colliding pairs (geometry object names) of one check."""

    in_collision: bool
    pairs: tuple[tuple[str, str], ...]


def terrain_mesh(vertices: Any, faces: Any) -> coal.BVHModelOBBRSS:
    """A coal BVH triangle mesh from vertices (V, 3) and faces (F, 3) (vertex indices)."""
    try:
        V = np.asarray(vertices, dtype=float)
        F = np.asarray(faces, dtype=np.int64)
    except (TypeError, ValueError) as e:
        raise ConfigurationSizeError(f"terrain vertices/faces must be numeric arrays: {e}") from e
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
        raise ConfigurationSizeError(
            f"terrain mesh needs vertices (V, 3) and faces (F, 3), got {V.shape} and {F.shape}"
        )
    if F.min() < 0 or F.max() >= len(V):
        raise ConfigurationSizeError(f"terrain face indices must be in [0, {len(V) - 1}]")
    mesh = coal.BVHModelOBBRSS()
    mesh.beginModel(len(F), len(V))
    mesh.addVertices(np.ascontiguousarray(V))  # shared vertices: V vertices, F triangles
    mesh.addTriangles(np.ascontiguousarray(F))
    mesh.endModel()
    return mesh


class CollisionChecker:
    """Collision checks of a robot against itself and terrain meshes.

    Args:
        robot: the robot (its collision geometry is loaded on first use).
        obstacles: terrain meshes ``(name, vertices (V, 3), faces (F, 3))`` in the world frame.
        self_collisions: check self collision pairs.
    """

    def __init__(
        self,
        robot: Robot,
        obstacles: Sequence[tuple[str, Any, Any]] = (),
        self_collisions: bool = True,
    ) -> None:
        self.robot = robot
        model = robot.model
        source = robot.collision_model
        gm = pin.GeometryModel()
        for obj in source.geometryObjects:
            gm.addGeometryObject(pin.GeometryObject(obj))
        self._n_robot = gm.ngeoms
        self.self_pairs: list[tuple[int, int]] = []
        if self_collisions and gm.ngeoms > 1:
            gm.addAllCollisionPairs()
            if robot.srdf_path is not None:
                try:
                    pin.removeCollisionPairs(model, gm, str(robot.srdf_path))
                except (RuntimeError, ValueError) as e:
                    raise RobotError(
                        f"cannot read collision pairs from {robot.srdf_path}: {e}"
                    ) from e
            else:
                self._remove_adjacent(gm)
            self.self_pairs = [(p.first, p.second) for p in gm.collisionPairs]
        self.obstacle_names: list[str] = []
        for item in obstacles:
            self._add_obstacle(gm, *item)
        foot_ids = {}
        for leg in robot.legs:
            names = set(robot.foot_geometry_names(leg))
            foot_ids[leg.name] = {
                i for i in range(self._n_robot) if gm.geometryObjects[i].name in names
            }
        self._foot_ids = foot_ids
        self.geometry_model = gm
        self.geometry_data = gm.createData()

    def _remove_adjacent(self, gm: pin.GeometryModel) -> None:
        parents = self.robot.model.parents
        keep = []
        for pair in gm.collisionPairs:
            ja = gm.geometryObjects[pair.first].parentJoint
            jb = gm.geometryObjects[pair.second].parentJoint
            if parents[ja] == jb or parents[jb] == ja:
                continue
            keep.append(pin.CollisionPair(pair.first, pair.second))
        gm.removeAllCollisionPairs()
        for pair in keep:
            gm.addCollisionPair(pair)

    def _add_obstacle(self, gm: pin.GeometryModel, name: str, vertices: Any, faces: Any) -> None:
        mesh = terrain_mesh(vertices, faces)
        obj = pin.GeometryObject(f"terrain:{name}", 0, 0, pin.SE3.Identity(), mesh)
        gid = gm.addGeometryObject(obj)
        self.obstacle_names.append(name)
        for i in range(self._n_robot):
            gm.addCollisionPair(pin.CollisionPair(i, gid))

    def check(self, q: Any, contact_legs: Iterable[str] = ()) -> CollisionReport:
        """Self and terrain collisions at q; feet of ``contact_legs`` are not checked vs terrain."""
        robot = self.robot
        q = robot.check_q(q)
        excluded: set[int] = set()
        for name in contact_legs:
            excluded |= self._foot_ids[robot.leg(name).name]
        gm, gd = self.geometry_model, self.geometry_data
        pin.updateGeometryPlacements(robot.model, robot.data, gm, gd, q)
        colliding = []
        for k, pair in enumerate(gm.collisionPairs):
            a, b = pair.first, pair.second
            terrain = b >= self._n_robot or a >= self._n_robot
            if terrain and (a in excluded or b in excluded):
                gd.activeCollisionPairs[k] = False
            else:
                gd.activeCollisionPairs[k] = True
        pin.computeCollisions(gm, gd, False)
        for k, pair in enumerate(gm.collisionPairs):
            if gd.activeCollisionPairs[k] and gd.collisionResults[k].isCollision():
                colliding.append(
                    (gm.geometryObjects[pair.first].name, gm.geometryObjects[pair.second].name)
                )
        return CollisionReport(bool(colliding), tuple(colliding))
