"""Quasistatic joint torques for a contact force distribution, and per-leg statics.

With ``f_i`` the force of the ground on foot i (world), applied at the foot's contact point, the
quasistatic equilibrium of the whole robot (Pinocchio generalised coordinates, free-flyer base) is

    g(q) = sum_i J_i(q)^T f_i + tau_joints        (tau on the actuated joints, 0 on the base rows)

so the joint torques are ``tau = g(q) - sum_i J_i^T f_i`` restricted to the leg joints, and the six
base rows of ``g(q) - sum_i J_i^T f_i`` vanish exactly when the forces balance the body wrench
(they are reported as ``base_residual``).  ``g(q)`` is ``pin.computeGeneralizedGravity``; ``J_i``
is the LOCAL_WORLD_ALIGNED linear Jacobian of the contact point ``c_i = p_i - r n_i`` fixed on the
foot sphere, ``J_c = J_lin + r [n]x J_ang`` (``J_lin`` alone when no normals are given, i.e. forces
applied at the foot centre).  The margin of joint j is ``1 - |tau_j| / tau_max_j`` (URDF effort
limit): negative means over the limit; a joint whose URDF declares no limit (``effort="0"``, or no
``<limit>``: ``inf``) has margin ``+inf``.

Per-leg statics (:func:`leg_statics`) depend only on the base orientation and that leg's joints:
the foot Jacobian columns of the leg joints, the leg-joint rows of g(q) (only the leg subtree
below a joint contributes to its gravity torque), and the leg subtree mass and CoM.  From them and
the trunk statics a planner assembles the CoM, the body wrench and the joint torques of any
combination of per-leg configurations without calling Pinocchio
(:func:`robots.wrench.body_wrench_from_statics`, :func:`joint_torques_from_statics`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from robots.errors import ConfigurationSizeError
from robots.kinematics import contact_point_jacobian, normals_array
from robots.robot import BasePose, Leg, Robot

__all__ = [
    "JointTorques",
    "LegStatics",
    "TrunkStatics",
    "joint_torques",
    "joint_torques_from_statics",
    "leg_statics",
    "trunk_statics",
]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True, eq=False)
class JointTorques:
    """Quasistatic leg joint torques for a force distribution.

    Attributes:
        names: leg joint names (leg order, chain order within a leg).
        tau: joint torques (N m), ``g(q) - sum J_i^T f_i`` on those joints.
        effort_limits: URDF effort limits (N m); 0 or ``inf``: no limit declared.
        margin: ``1 - |tau| / effort_limit`` per joint (< 0: over the limit; ``inf`` on a
            joint without a declared limit).
        within_limits: every |tau_j| <= limit_j.
        worst_joint: the joint with the smallest margin (the first joint when none has a
            declared limit).
        base_residual: the 6 base rows of ``g(q) - sum J_i^T f_i`` (base frame: force, moment);
            zero at equilibrium.
    """

    names: tuple[str, ...]
    tau: np.ndarray
    effort_limits: np.ndarray
    margin: np.ndarray
    within_limits: bool
    worst_joint: str
    base_residual: np.ndarray

    @classmethod
    def from_tau(
        cls,
        names: tuple[str, ...],
        tau: np.ndarray,
        effort_limits: np.ndarray,
        base_residual: np.ndarray,
    ) -> JointTorques:
        """The result for torques ``tau`` (N m) on joints ``names`` with their effort limits.

        ``margin_j = 1 - |tau_j| / L_j`` on the joints with a declared limit (finite
        ``L_j > 0``); ``+inf`` on the others. A URDF ``effort="0"`` (or a joint without
        ``<limit>``: Pinocchio's ``inf``) declares no limit, the convention of ROS
        ``joint_limits_interface`` and of the planner's torque rows and plan verification, which
        leave such joints unconstrained.
        """
        effort_limits = np.asarray(effort_limits, dtype=float)
        declared = np.isfinite(effort_limits) & (effort_limits > 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            margin = np.where(declared, 1.0 - np.abs(tau) / effort_limits, np.inf)
        return cls(
            names=names,
            tau=tau,
            effort_limits=effort_limits,
            margin=margin,
            within_limits=bool(np.all(margin >= 0.0)),
            worst_joint=names[int(np.argmin(margin))],
            base_residual=np.asarray(base_residual, dtype=float),
        )

    def by_joint(self) -> dict[str, float]:
        """Joint name -> torque (N m)."""
        return dict(zip(self.names, self.tau.tolist(), strict=True))


@dataclass(frozen=True, eq=False)
class LegStatics:
    """Statics of one leg for a base pose and leg joints.

    Attributes:
        jacobian_in_world: (3, n_joints) linear Jacobian of the foot centre (LOCAL_WORLD_ALIGNED),
            leg joint columns.
        angular_jacobian_in_world: (3, n_joints) angular rows (for contact-point Jacobians).
        gravity_torque: (n_joints,) leg-joint rows of g(q) (N m).
        mass: leg subtree mass (kg).
        com_in_world: (3,) leg subtree CoM.
        foot_position_in_world: (3,) foot centre.
        foot_radius: r (m).
    """

    leg: str
    q_leg: np.ndarray
    jacobian_in_world: np.ndarray
    angular_jacobian_in_world: np.ndarray
    gravity_torque: np.ndarray
    mass: float
    com_in_world: np.ndarray
    foot_position_in_world: np.ndarray
    foot_radius: float

    def contact_jacobian(self, normal_in_world: Any = None) -> np.ndarray:
        """(3, n_joints) Jacobian of the contact point ``p - r n``: ``J + r [n]x J_ang``."""
        if normal_in_world is None:
            return self.jacobian_in_world
        n = np.asarray(normal_in_world, dtype=float)
        return contact_point_jacobian(
            self.jacobian_in_world,
            self.angular_jacobian_in_world,
            self.foot_radius,
            n / np.linalg.norm(n),
        )

    def joint_torque(self, force_in_world: Any = None, normal_in_world: Any = None) -> np.ndarray:
        """``g_leg - J_c^T f`` for the ground force f on this foot (zero force: swing leg)."""
        if force_in_world is None:
            return self.gravity_torque.copy()
        f = np.asarray(force_in_world, dtype=float)
        return self.gravity_torque - self.contact_jacobian(normal_in_world).T @ f


@dataclass(frozen=True, eq=False)
class TrunkStatics:
    """Mass and CoM of everything not below a leg joint (the trunk), world frame."""

    mass: float
    com_in_world: np.ndarray


def _forces(robot: Robot, forces_in_world: Mapping[str, Any]) -> dict[str, np.ndarray]:
    out = {}
    for name, force in forces_in_world.items():
        leg = robot.leg(name)
        try:
            f = np.asarray(force, dtype=float).reshape(-1)
        except (TypeError, ValueError) as e:
            raise ConfigurationSizeError(f"force of leg {name} must be 3 numbers") from e
        if f.shape != (3,) or not np.all(np.isfinite(f)):
            raise ConfigurationSizeError(
                f"force of leg {name} must be 3 finite numbers, got {force!r}"
            )
        out[leg.name] = f
    return out


def _normals(robot: Robot, normals_in_world: Mapping[str, Any] | None, names) -> dict:
    if normals_in_world is None:
        return dict.fromkeys(names)
    out = {}
    for name in names:
        n = normals_in_world.get(name) if isinstance(normals_in_world, Mapping) else None
        out[name] = None if n is None else normals_array(robot, n, 1)[0]
    return out


def _torques_result(robot: Robot, tau_by_leg: dict[str, np.ndarray], base_residual) -> JointTorques:
    names, taus, limits = [], [], []
    for leg in robot.legs:
        names.extend(leg.joint_names)
        taus.append(tau_by_leg[leg.name])
        limits.append(leg.effort_limits)
    return JointTorques.from_tau(
        tuple(names), np.concatenate(taus), np.concatenate(limits), base_residual
    )


def joint_torques(
    robot: Robot,
    q: Any,
    forces_in_world: Mapping[str, Any],
    normals_in_world: Mapping[str, Any] | None = None,
) -> JointTorques:
    """Quasistatic torques ``tau = g(q) - sum_i J_i^T f_i`` on the leg joints.

    Args:
        q: configuration (nq,).
        forces_in_world: leg -> ground force f_i on that foot (N, world).  Legs not listed carry
            no force (swing legs).
        normals_in_world: optional leg -> unit surface normal; the force then acts at the contact
            point ``p - r n`` (what forcedist's contact positions are), else at the foot centre.
    """
    q = robot.check_q(q)
    forces = _forces(robot, forces_in_world)
    normals = _normals(robot, normals_in_world, forces)
    model, data = robot.model, robot.data
    g = np.array(pin.computeGeneralizedGravity(model, data, q))
    # the joint placements data.oMi and Jacobians data.J; getFrameJacobian places each foot frame
    # from its parent joint's oMi itself (no updateFramePlacements of every frame needed)
    pin.computeJointJacobians(model, data, q)
    residual = g.copy()
    for name, f in forces.items():
        leg = robot.leg(name)
        J = pin.getFrameJacobian(model, data, leg.foot_frame_id, _LWA)
        n = normals[name]
        Jc = J[:3] if n is None else contact_point_jacobian(J[:3], J[3:], leg.foot_radius, n)
        residual -= Jc.T @ f
    tau_by_leg = {leg.name: residual[leg.v_indices] for leg in robot.legs}
    return _torques_result(robot, tau_by_leg, residual[:6])


def _mass_and_com(model: pin.Model, data: pin.Data, joints, fallback: np.ndarray):
    """Total mass and CoM (world) of the bodies of ``joints``: ``sum m_k oMi_k c_k / sum m_k``
    (``fallback`` as the CoM of a massless set), from ``data.oMi`` (forward kinematics done)."""
    mass = 0.0
    moment = np.zeros(3)
    for j in joints:
        inertia = model.inertias[j]
        mass += inertia.mass
        moment += inertia.mass * data.oMi[j].act(inertia.lever)
    return mass, (moment / mass if mass > 0 else np.asarray(fallback, dtype=float))


def leg_statics(robot: Robot, leg: str | Leg, base_pose: BasePose, q_leg: Any) -> LegStatics:
    """Per-leg Jacobian, gravity torque, subtree mass and CoM for a base pose and leg joints.

    ``gravity_torque`` are the leg-joint rows of g(q); ``mass``/``com_in_world`` sum
    ``m_k`` and ``m_k oMi_k . c_k`` over the bodies below the leg's first joint.
    """
    leg = robot.leg(leg)
    q = robot.q_with(base_pose, None, **{leg.name: q_leg})
    model, data = robot.model, robot.data
    g = pin.computeGeneralizedGravity(model, data, q)  # also runs forward kinematics
    pin.computeJointJacobians(model, data, q)
    foot = pin.updateFramePlacement(model, data, leg.foot_frame_id)  # this frame only: oMi M_f
    J = pin.getFrameJacobian(model, data, leg.foot_frame_id, _LWA)
    cols = leg.v_indices
    first = leg.joint_ids[0]
    mass, com = _mass_and_com(
        model, data, model.subtrees[first], np.array(data.oMi[first].translation)
    )
    return LegStatics(
        leg=leg.name,
        q_leg=np.array(q[leg.q_indices]),
        jacobian_in_world=np.array(J[:3, cols]),
        angular_jacobian_in_world=np.array(J[3:, cols]),
        gravity_torque=np.array(g[cols]),
        mass=float(mass),
        com_in_world=com,
        foot_position_in_world=np.array(foot.translation),
        foot_radius=leg.foot_radius,
    )


def trunk_statics(robot: Robot, base_pose: BasePose) -> TrunkStatics:
    """Mass and CoM (world) of the bodies not below any leg joint, for a base pose.

    Non-leg joints (none on the catalog robots) are taken at their standing values.
    """
    key = "trunk"
    cached = robot._chains.get(key)
    if cached is None:
        model = robot.model
        data = model.createData()
        q = robot.q_standing.copy()
        q[:7] = (0, 0, 0, 0, 0, 0, 1)
        pin.forwardKinematics(model, data, q)
        in_legs = {j for leg in robot.legs for j in model.subtrees[leg.joint_ids[0]]}
        trunk = [j for j in range(1, model.njoints) if j not in in_legs]
        mass, com_in_base = _mass_and_com(model, data, trunk, np.zeros(3))
        cached = robot._chains[key] = (mass, com_in_base)
    mass, com_in_base = cached
    return TrunkStatics(float(mass), base_pose.to_world(com_in_base))


def joint_torques_from_statics(
    robot: Robot,
    leg_statics_by_leg: Mapping[str, LegStatics],
    forces_in_world: Mapping[str, Any],
    normals_in_world: Mapping[str, Any] | None = None,
) -> JointTorques:
    """Leg joint torques assembled from per-leg statics: ``tau_leg = g_leg - J_c^T f_leg``.

    The force on foot i only loads the joints of leg i (its Jacobian has no other leg columns),
    so this equals :func:`joint_torques` for the same configuration.  ``base_residual`` is not
    available from leg statics and is NaN.
    """
    forces = _forces(robot, forces_in_world)
    normals = _normals(robot, normals_in_world, forces)
    tau = {}
    for leg in robot.legs:
        if leg.name not in leg_statics_by_leg:
            raise ConfigurationSizeError(f"leg_statics is missing leg {leg.name} of {robot.name}")
        st = leg_statics_by_leg[leg.name]
        tau[leg.name] = st.joint_torque(forces.get(leg.name), normals.get(leg.name))
    return _torques_result(robot, tau, np.full(6, np.nan))
