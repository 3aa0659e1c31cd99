"""Foot kinematics: foot-centre and contact-point positions, leg Jacobians.

All functions take a :class:`~robots.robot.Robot` and a full configuration ``q`` (nq,) whose
first 7 entries are the base pose (free flyer).  Positions are in metres, in the world frame (z
up) unless the name says ``in_base`` (the base frame).  The contact point of a foot on a surface
with unit normal ``n`` (world, pointing into the robot) is ``c = p_foot - r n``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from robots.errors import ConfigurationSizeError
from robots.robot import Leg, Robot

__all__ = [
    "contact_jacobian_in_world",
    "contact_point_jacobian",
    "contact_points_in_world",
    "foot_positions_in_base",
    "foot_positions_in_world",
    "leg_jacobian_in_world",
    "normals_array",
]

_UP = np.array([0.0, 0.0, 1.0])


def normals_array(robot: Robot, normals_in_world: Any, n: int | None = None) -> np.ndarray:
    """Unit normals (n, 3): ``None`` -> +z for every leg; one (3,) vector -> repeated; (n, 3)."""
    n = len(robot.legs) if n is None else n
    if normals_in_world is None:
        return np.tile(_UP, (n, 1))
    try:
        normals = np.asarray(normals_in_world, dtype=float)
    except (TypeError, ValueError) as e:
        raise ConfigurationSizeError(f"normals must be numeric, got {normals_in_world!r}") from e
    if normals.shape == (3,):
        normals = np.tile(normals, (n, 1))
    if normals.shape != (n, 3) or not np.all(np.isfinite(normals)):
        raise ConfigurationSizeError(
            f"normals must have shape ({n}, 3) and be finite, got {normals.shape}"
        )
    lengths = np.linalg.norm(normals, axis=1)
    if np.any(lengths < 1e-12):
        raise ConfigurationSizeError("a surface normal has zero length")
    return normals / lengths[:, None]


def _update_frames(robot: Robot, q: Any) -> np.ndarray:
    q = robot.check_q(q)
    pin.framesForwardKinematics(robot.model, robot.data, q)
    return q


def foot_positions_in_world(robot: Robot, q: Any) -> np.ndarray:
    """Foot frame centres p_i in the world frame, (n_legs, 3), leg order."""
    _update_frames(robot, q)
    return np.array([robot.data.oMf[leg.foot_frame_id].translation for leg in robot.legs])


def foot_positions_in_base(robot: Robot, q: Any) -> np.ndarray:
    """Foot frame centres in the base frame, ``R_b^T (p_i - o_b)``, (n_legs, 3)."""
    _update_frames(robot, q)
    base = robot.data.oMi[1]
    return np.array(
        [base.actInv(robot.data.oMf[leg.foot_frame_id].translation) for leg in robot.legs]
    )


def contact_points_in_world(robot: Robot, q: Any, normals_in_world: Any = None) -> np.ndarray:
    """Contact points ``c_i = p_i - r_i n_i`` (world), (n_legs, 3); default normals +z."""
    normals = normals_array(robot, normals_in_world)
    feet = foot_positions_in_world(robot, q)
    radii = np.array([leg.foot_radius for leg in robot.legs])
    return feet - radii[:, None] * normals


def leg_jacobian_in_world(robot: Robot, q: Any, leg: str | Leg) -> np.ndarray:
    """Linear Jacobian (3, nv) of the foot frame centre, LOCAL_WORLD_ALIGNED.

    ``d p_foot / dt = J v`` with ``p_foot`` in world coordinates and ``v`` Pinocchio's
    generalised velocity (base twist in the base frame, then joint rates).
    """
    leg = robot.leg(leg)
    q = robot.check_q(q)
    J = pin.computeFrameJacobian(
        robot.model, robot.data, q, leg.foot_frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    )
    return np.array(J[:3])


def contact_point_jacobian(
    linear: np.ndarray, angular: np.ndarray, radius: float, normal_in_world: np.ndarray
) -> np.ndarray:
    """Jacobian of the contact point ``c = p - r n`` fixed on the foot sphere, world axes.

    ``J_c = J_lin + r [n]x J_ang`` from the LOCAL_WORLD_ALIGNED linear (3, m) and angular (3, m)
    rows of the foot frame Jacobian (``c_dot = p_dot + omega x (-r n)``); ``n`` is a unit (3,).
    """
    return linear + radius * np.cross(normal_in_world, angular.T).T


def contact_jacobian_in_world(
    robot: Robot, q: Any, leg: str | Leg, normal_in_world: Any = None
) -> np.ndarray:
    """Linear Jacobian (3, nv) of the contact point ``c = p - r n`` fixed on the foot sphere.

    The point is rigidly attached to the shank, so ``c_dot = p_dot + omega x (-r n)``:
    ``J_c = J_lin + r [n]x J_ang`` (LOCAL_WORLD_ALIGNED rows of the foot frame Jacobian).
    """
    leg = robot.leg(leg)
    q = robot.check_q(q)
    n = normals_array(robot, normal_in_world, 1)[0]
    J = pin.computeFrameJacobian(
        robot.model, robot.data, q, leg.foot_frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    )
    return contact_point_jacobian(J[:3], J[3:], leg.foot_radius, n)
