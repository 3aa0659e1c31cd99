"""robots: Pinocchio legged robots for stanceplan.

Catalog (example-robot-data), foot kinematics, leg IK, body wrench (F_O, M_O) for forcedist,
quasistatic joint torques, per-leg statics, and collision checks.

Names are imported lazily (on first access, as in :mod:`planner`), so that importing a submodule
(``robots.cli``, ``scenarios.cli``, ``*.errors``) does not load Pinocchio or trimesh: the
``stanceplan`` command line starts in well under a second.
"""

from __future__ import annotations

from forcedist.lazy import lazy_attributes

__all__ = [
    "GRAVITY",
    "BasePose",
    "BodyWrench",
    "CollisionChecker",
    "CollisionReport",
    "ConfigurationSizeError",
    "FrameNotFoundError",
    "JointTorques",
    "Leg",
    "LegIK",
    "LegIKBatch",
    "LegStatics",
    "MeshNotFoundError",
    "ModelFileNotFoundError",
    "Payload",
    "Robot",
    "RobotError",
    "StanceIK",
    "TrunkStatics",
    "UnknownLegError",
    "UnknownRobotError",
    "body_wrench",
    "body_wrench_from_statics",
    "contact_jacobian_in_world",
    "contact_points_in_world",
    "foot_positions_in_base",
    "foot_positions_in_world",
    "joint_torques",
    "joint_torques_from_statics",
    "leg_jacobian_in_world",
    "leg_statics",
    "list_robots",
    "load_robot",
    "load_urdf",
    "solve_leg_ik",
    "solve_leg_ik_batch",
    "solve_stance_ik",
    "trunk_statics",
]

_LAZY = {
    "GRAVITY": "robots.robot",
    "BasePose": "robots.robot",
    "BodyWrench": "robots.wrench",
    "CollisionChecker": "robots.collisions",
    "CollisionReport": "robots.collisions",
    "ConfigurationSizeError": "robots.errors",
    "FrameNotFoundError": "robots.errors",
    "JointTorques": "robots.torques",
    "Leg": "robots.robot",
    "LegIK": "robots.ik",
    "LegIKBatch": "robots.ik",
    "LegStatics": "robots.torques",
    "MeshNotFoundError": "robots.errors",
    "ModelFileNotFoundError": "robots.errors",
    "Payload": "robots.wrench",
    "Robot": "robots.robot",
    "RobotError": "robots.errors",
    "StanceIK": "robots.ik",
    "TrunkStatics": "robots.torques",
    "UnknownLegError": "robots.errors",
    "UnknownRobotError": "robots.errors",
    "body_wrench": "robots.wrench",
    "body_wrench_from_statics": "robots.wrench",
    "contact_jacobian_in_world": "robots.kinematics",
    "contact_points_in_world": "robots.kinematics",
    "foot_positions_in_base": "robots.kinematics",
    "foot_positions_in_world": "robots.kinematics",
    "joint_torques": "robots.torques",
    "joint_torques_from_statics": "robots.torques",
    "leg_jacobian_in_world": "robots.kinematics",
    "leg_statics": "robots.torques",
    "list_robots": "robots.catalog",
    "load_robot": "robots.catalog",
    "load_urdf": "robots.robot",
    "solve_leg_ik": "robots.ik",
    "solve_leg_ik_batch": "robots.ik",
    "solve_stance_ik": "robots.ik",
    "trunk_statics": "robots.torques",
}


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())
