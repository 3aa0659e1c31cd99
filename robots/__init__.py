"""robots: Pinocchio legged robots for stanceplan.

Catalog (example-robot-data), foot kinematics, leg IK, body wrench (F_O, M_O) for forcedist,
quasistatic joint torques, per-leg statics, and collision checks.
"""

from robots.catalog import list_robots, load_robot
from robots.collisions import CollisionChecker, CollisionReport
from robots.errors import (
    ConfigurationSizeError,
    FrameNotFoundError,
    MeshNotFoundError,
    ModelFileNotFoundError,
    RobotError,
    UnknownLegError,
    UnknownRobotError,
)
from robots.ik import LegIK, LegIKBatch, StanceIK, solve_leg_ik, solve_leg_ik_batch, solve_stance_ik
from robots.kinematics import (
    contact_jacobian_in_world,
    contact_points_in_world,
    foot_positions_in_base,
    foot_positions_in_world,
    leg_jacobian_in_world,
)
from robots.robot import GRAVITY, BasePose, Leg, Robot, load_urdf
from robots.torques import (
    JointTorques,
    LegStatics,
    TrunkStatics,
    joint_torques,
    joint_torques_from_statics,
    leg_statics,
    trunk_statics,
)
from robots.wrench import BodyWrench, Payload, body_wrench, body_wrench_from_statics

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
