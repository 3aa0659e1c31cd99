"""Re-verify a plan from its ``plan.json`` alone (plus the robot model from Pinocchio).

Nothing computed by the planner is trusted: every check recomputes its quantity from ``q`` with
Pinocchio and compares it with the numbers written in the plan.

Per state (contacts i = 1..k, base origin o, world frame, gravity g = (0, 0, -9.81)):

1. **Configuration**: ``q`` has the model's nq, ``q[:7]`` is the state's base pose, the leg joints
   are within the model's position limits.
2. **Kinematics**: forward kinematics of ``q`` puts each contact foot on its contact point:
   ``|p_foot(q) - r n_i - p_i| <= tol`` (the contact point is one foot radius r below the foot
   frame centre along the normal).
3. **Wrench**: the written wrench is gravity on Pinocchio's whole-body CoM c(q) plus the payload:
   ``F_O = m g + F_payload``, ``M_O = (c - o) x m g + M_payload``.
4. **Equilibrium** (paper Eqs. 1-4): ``sum F_i + F_O = 0`` and ``sum (p_i - o) x F_i + M_O = 0``.
5. **Cones with the claimed margins** (Eqs. 12, 24): the angle between F_i and n_i is at most
   ``phi*_i = (1 - N_i) atan(mu_i)``, ``n_i . F_i > 0`` (an unloaded foot, |F_i| below the
   equilibrium tolerance, is inside every cone), and ``N_i >= threshold``; with an
   opening scale s*, the margins are those of the opening (Eq. 15):
   ``N_i = 1 - atan(mu*_i(s*)) / atan(mu_i)``.
6. **Torques**: ``tau = g(q) - sum_i J_i(q)^T F_i`` within the actuator limits on every
   actuated joint (the plan's ``effort_limits``, the robot model's effort limits where the plan
   names none); F_i acts at the contact point, fixed on the foot sphere, so J_i is its Jacobian
   ``J_lin + r [n_i]x J_ang`` (LOCAL_WORLD_ALIGNED rows of the foot frame Jacobian), the torques
   the planner computes (:mod:`planner.stance`, :func:`robots.joint_torques`); a leg without a
   foot radius (a failure of check 2) has its force at the foot frame centre (r = 0) here and
   in the CoM margin's torque rows. Written
   ``torques`` and ``torque_ratio`` must equal the recomputed ones, and the plan's
   ``effort_limits`` may not exceed the model's (a plan cannot raise its own limits: verify a
   robot with other actuators with its own ``model``).
   **CoM margin** (:mod:`planner.com_margin`): recomputed from the state's contacts, wrench,
   the model's weight m g, the plan's normal-force cap and (for a plan made under actuator
   limits, ``effort_limits``) the torque-limit rows of every contact leg at q, ``[J^T; -J^T] F
   <= [tau_max + g; tau_max - g]`` with g(q) and the contact-point Jacobians from Pinocchio;
   the written ``com_margin`` must be within ``Tolerances.com_margin`` of it, and both at least
   the plan's ``min_com_margin``.
7. Optionally **collisions** (with a ``collision_check`` callable) and **optimality** (with a
   ``resolve`` callable re-solving the force distribution: its optimal min margin must equal the
   written one).
8. Optionally **footholds on the terrain** (with a ``terrain``, the scenario's
   :class:`scenarios.Terrain`): every contact point p_i lies on a surface, ``|c - p_i| <=
   Tolerances.foothold`` with c the terrain point closest to the probe ``p_i + delta n_i``
   (delta = ``Tolerances.foothold_probe``, so a point on an edge is matched to the face the
   written normal belongs to), the written normal n_i is that face's outward normal (angle at
   most ``Tolerances.foothold_normal``), and the written mu_i is that surface's mu.

**Tethers** (contacts of ``kind == "tether"``, issue 14): the attachment point is the frame's
placement applied to the written ``offset`` (check 2, ``fk``), the written direction is the unit
vector from it to the ``anchor`` (``cone_angle``), the force pulls along it (angle to d at most
``cone_angle``, ``d . F >= 0``; a slack cable carries nothing), its tension ``d . F`` is at most
``max_tension`` (relative ``torque`` slack; a written ``tension`` must equal d . F, which
:meth:`planner.plan.PlanState.from_dict` checks on reading). It enters equilibrium (check 4),
the torques through the Jacobian of its attachment point, and the CoM margin as a cable (mu 0,
capped at ``max_tension``); it has no cone to slip out of, so the margin checks skip it.

Along the sequence: consecutive states change at most one contact (a foot in contact in both
states stays on the same point), the base moves at most ``max_base_step`` (2 cm) between
consecutive states, a state with a missing leg names it as ``swing_leg``, and (when required) the
last base is within the goal tolerance.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from forcedist.opening import intermediate_mu, margins_from_mu_star
from planner.com_margin import com_margins
from planner.errors import PlanVerificationError
from planner.plan import Plan, PlanContact, PlanState, read_plan
from robots.kinematics import contact_point_jacobian

__all__ = [
    "PlanVerification",
    "PlanVerificationError",
    "StateReport",
    "Tolerances",
    "verify_plan",
]


@dataclass(frozen=True)
class Tolerances:
    """Tolerances of :func:`verify_plan` (SI units; the force ones relative to the weight m g).

    Attributes:
        fk: foot position error (m).
        base_pose: |q[:7] - base pose| (m / quaternion units).
        joint_limit: joint limit slack (rad).
        wrench: wrench error / (m g) (moment error in m, i.e. divided by m g).
        equilibrium: equilibrium residual / (m g).
        cone_angle: slack on the cone half-angle (rad).
        margin: slack on margins (threshold, opening consistency).
        torque: relative slack on effort limits.
        torque_value: largest |written - recomputed| joint torque or torque ratio.
        com_margin: largest |written - recomputed| CoM margin, and the slack on its threshold
            (m); twice the bracket width of :func:`planner.com_margin.com_margins`.
        max_base_step: largest base motion between consecutive states (m).
        contact_fixed: largest motion of a contact kept between consecutive states (m).
        optimality: largest |resolved min margin - written min margin|.
        foothold: largest distance of a contact point from the terrain (m, check 8).
        foothold_probe: offset delta of the probe point along the written normal (m, check 8).
        foothold_normal: largest angle between a written normal and the surface's (rad).
        foothold_mu: largest |written mu - the surface's mu|.
    """

    fk: float = 1e-3
    base_pose: float = 1e-9
    joint_limit: float = 1e-6
    wrench: float = 1e-6
    equilibrium: float = 1e-5
    cone_angle: float = 1e-5
    margin: float = 1e-6
    torque: float = 1e-6
    torque_value: float = 1e-6
    com_margin: float = 2e-4
    max_base_step: float = 0.02
    contact_fixed: float = 1e-9
    optimality: float = 2e-3
    foothold: float = 1e-4
    foothold_probe: float = 1e-3
    foothold_normal: float = 1e-4
    foothold_mu: float = 1e-9


@dataclass(frozen=True)
class StateReport:
    """The checks of one state.

    Attributes:
        index: state index.
        failures: what failed, one line each (empty: the state passed).
        fk_error: largest foot position error (m).
        wrench_error: largest wrench error / (m g).
        equilibrium_residual: |residual| / (m g).
        cone_violation: largest angle(F_i, n_i) - phi*_i (rad; <= 0 inside).
        min_margin: smallest written margin.
        torque_ratio: largest |tau_j| / limit_j.
        com_margin: the recomputed CoM margin (m; NaN when not checked).
    """

    index: int
    failures: tuple[str, ...]
    fk_error: float
    wrench_error: float
    equilibrium_residual: float
    cone_violation: float
    min_margin: float
    torque_ratio: float
    com_margin: float = float("nan")

    @property
    def ok(self) -> bool:
        return not self.failures


@dataclass(frozen=True)
class PlanVerification:
    """The result of :func:`verify_plan`.

    Attributes:
        states: one report per state.
        sequence_failures: failures of the sequence checks.
        max_base_step: largest base motion between consecutive states (m).
        distance_to_goal: last base to goal with the plan's goal metric (m).
        reached_goal: ``distance_to_goal <= tolerance``.
        goal_required: whether reaching the goal was required.
    """

    states: tuple[StateReport, ...]
    sequence_failures: tuple[str, ...]
    max_base_step: float
    distance_to_goal: float
    reached_goal: bool
    goal_required: bool
    worst: dict = field(default_factory=dict)

    @property
    def failures(self) -> tuple[str, ...]:
        """Every failure: ``"state 12: ..."`` lines, then the sequence failures."""
        out = [f"state {r.index}: {f}" for r in self.states for f in r.failures]
        return (*out, *self.sequence_failures)

    @property
    def ok(self) -> bool:
        return not self.failures

    def raise_if_failed(self) -> None:
        """Raise :class:`PlanVerificationError` listing the first failures."""
        failures = self.failures
        if failures:
            shown = "; ".join(failures[:5])
            more = f" (+{len(failures) - 5} more)" if len(failures) > 5 else ""
            raise PlanVerificationError(f"plan failed verification: {shown}{more}")


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if na <= 0.0 or nb <= 0.0:
        return math.pi
    return math.atan2(float(np.linalg.norm(np.cross(a, b))), float(np.dot(a, b)))


def _quaternion_distance(a: np.ndarray, b: np.ndarray) -> float:
    return float(min(np.linalg.norm(a - b), np.linalg.norm(a + b)))


class _Model:
    """Pinocchio model of the plan's robot and the derived constants."""

    def __init__(self, model: pin.Model) -> None:
        self.model = model
        self.data = model.createData()
        self.mass = float(pin.computeTotalMass(model))
        self.gravity = np.array(model.gravity.linear, dtype=float)
        self.weight = self.mass * float(np.linalg.norm(self.gravity))
        self.leg_joints: dict[str, np.ndarray] | None = None
        self.q_names: dict[int, str] = {}
        self.v_names: dict[int, str] = {}
        for j in range(1, model.njoints):
            joint = model.joints[j]
            for a in range(joint.nq):
                self.q_names[joint.idx_q + a] = model.names[j]
            for a in range(joint.nv):
                self.v_names[joint.idx_v + a] = model.names[j]

    def limits(self, plan: Plan) -> np.ndarray:
        """Actuator limits (nv - 6,) in v order: the plan's ``effort_limits`` by joint name,
        the model's effort limits for joints the plan does not name."""
        limits = np.array(self.model.effortLimit[6:], dtype=float)
        if plan.effort_limits:
            for index, name in self.v_names.items():
                if index >= 6 and name in plan.effort_limits:
                    limits[index - 6] = plan.effort_limits[name]
        return limits

    def leg_v_indices(self, plan: Plan) -> dict[str, np.ndarray]:
        """Leg -> v indices of its joints (chain order), from the written torques' legs: the
        joints of the subtree below each contact frame's chain (only for legs of the plan)."""
        out: dict[str, np.ndarray] = {}
        for state in plan.states:
            for c in state.contacts:
                if c.leg in out:
                    continue
                joint = int(self.model.frames[self.frame_id(c.frame)].parentJoint)
                chain = []
                while joint > 1:
                    chain.append(int(self.model.joints[joint].idx_v))
                    joint = int(self.model.parents[joint])
                out[c.leg] = np.array(chain[::-1], dtype=int)
        return out

    def frame_id(self, name: str) -> int:
        if not self.model.existFrame(name):
            raise PlanVerificationError(f"robot model has no frame {name!r}")
        return int(self.model.getFrameId(name))


def _check_state(
    m: _Model,
    plan: Plan,
    index: int,
    state: PlanState,
    tol: Tolerances,
    collision_check: Callable[[np.ndarray, tuple[str, ...]], Sequence] | None,
    resolve: Callable[[PlanState], float] | None,
) -> StateReport:
    model, data = m.model, m.data
    failures: list[str] = []
    q = np.asarray(state.q, dtype=float)
    nan = float("nan")
    if q.shape != (model.nq,):
        return StateReport(
            index, (f"q has {q.size} values, the model has nq = {model.nq}",), nan, nan, nan, nan,
            state.min_margin, nan,
        )  # fmt: skip
    # 1. configuration
    if np.linalg.norm(q[:3] - state.base_position) > tol.base_pose:
        failures.append("q[:3] differs from the base position")
    if _quaternion_distance(q[3:7], state.base_quaternion) > tol.base_pose:
        failures.append("q[3:7] differs from the base quaternion")
    lower, upper = model.lowerPositionLimit[7:], model.upperPositionLimit[7:]
    joints = q[7:]
    bad = np.flatnonzero((joints < lower - tol.joint_limit) | (joints > upper + tol.joint_limit))
    for j in bad:
        name = m.q_names.get(7 + int(j), f"q[{7 + int(j)}]")
        failures.append(f"joint {name} = {joints[j]:.4f} outside [{lower[j]:.4f}, {upper[j]:.4f}]")

    pin.framesForwardKinematics(model, data, q)
    origin = state.base_position
    # 2. kinematics
    fk_error = 0.0
    for c in state.contacts:
        if c.is_tether:
            err = _tether_geometry(m, c, failures, tol)
            fk_error = max(fk_error, err)
            continue
        radius = plan.foot_radius.get(c.leg)
        if radius is None:
            failures.append(f"no foot radius for leg {c.leg}")
            continue
        foot = np.array(data.oMf[m.frame_id(c.frame)].translation)
        err = float(np.linalg.norm(foot - radius * c.normal - c.position))
        fk_error = max(fk_error, err)
        if err > tol.fk:
            failures.append(f"foot {c.leg} is {err * 1000:.2f} mm from its contact point")
    # 3. wrench: gravity on the CoM (+ payload)
    com = np.array(pin.centerOfMass(model, data, q))
    force = m.mass * m.gravity
    moment = np.cross(com - origin, force)
    if plan.payload is not None:
        force = force + plan.payload.force_in_world
        moment = moment + plan.payload.moment_about_base_in_world
    wrench_error = max(
        float(np.linalg.norm(force - state.wrench_force)) / m.weight,
        float(np.linalg.norm(moment - state.wrench_moment)) / m.weight,
    )
    if wrench_error > tol.wrench:
        failures.append(f"wrench differs from gravity on the CoM by {wrench_error:.2e} m g")
    # 4. equilibrium (written wrench and forces)
    k = len(state.contacts)
    equilibrium = nan
    cone_violation = -math.inf
    if k == 0:
        failures.append("no contacts")
    else:
        positions = np.array([c.position for c in state.contacts])
        forces = state.forces
        res_f = forces.sum(axis=0) + state.wrench_force
        res_m = np.cross(positions - origin, forces).sum(axis=0) + state.wrench_moment
        equilibrium = float(np.linalg.norm(np.concatenate([res_f, res_m]))) / m.weight
        if equilibrium > tol.equilibrium:
            failures.append(f"forces do not balance the wrench (residual {equilibrium:.2e} m g)")
        # 5. cones with the claimed margins
        mu = np.array([c.mu for c in state.contacts])
        priorities = np.array([c.priority for c in state.contacts])
        for i, c in enumerate(state.contacts):
            if c.is_tether:
                failures.extend(_tether_force(c, forces[i], m.weight, tol))
                continue
            n_dot_f = float(np.dot(c.normal, forces[i]))
            if float(np.linalg.norm(forces[i])) <= tol.equilibrium * m.weight:
                continue  # an unloaded foot: F = 0 lies inside every cone (it just touches)
            if n_dot_f <= 0.0:
                failures.append(f"contact {c.leg} force does not push (n . F = {n_dot_f:.3g} N)")
                continue
            phi_star = (1.0 - state.margins[i]) * math.atan(c.mu)
            violation = _angle(forces[i], c.normal) - phi_star
            cone_violation = max(cone_violation, violation)
            if violation > tol.cone_angle:
                failures.append(
                    f"contact {c.leg} force is {math.degrees(violation):.4f} deg outside its "
                    f"cone of margin {state.margins[i]:.4f}"
                )
        if state.min_margin < plan.margin_threshold - tol.margin:
            failures.append(
                f"margin {state.min_margin:.4f} below threshold {plan.margin_threshold:.4f}"
            )
        feet = np.array([not c.is_tether for c in state.contacts])
        if state.opening_scale is not None and feet.any():
            mu_star = intermediate_mu(mu[feet], priorities[feet], state.opening_scale, plan.opening)
            expected = margins_from_mu_star(mu[feet], mu_star)
            gap = float(np.max(np.abs(expected - state.margins[feet])))
            if gap > tol.margin:
                failures.append(
                    f"margins differ from those of opening scale {state.opening_scale:.6g} "
                    f"by {gap:.2e}"
                )
    # 6. torques
    torque_ratio = nan
    if k:
        tau = np.array(pin.computeGeneralizedGravity(model, data, q))
        pin.computeJointJacobians(model, data, q)
        for i, c in enumerate(state.contacts):
            J = pin.getFrameJacobian(
                model, data, m.frame_id(c.frame), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
            )
            if c.is_tether:  # the attachment point a = frame origin + w: J_lin - [w]x J_ang
                w = c.position - np.asarray(data.oMf[m.frame_id(c.frame)].translation)
                Jc = J[:3] - np.cross(w, J[3:].T).T
            else:
                radius = plan.foot_radius.get(c.leg, 0.0)  # a missing radius fails above
                Jc = contact_point_jacobian(J[:3], J[3:], radius, c.normal)
            tau = tau - Jc.T @ state.forces[i]
        tau_joints = tau[6:]
        limits = m.limits(plan)
        finite = np.isfinite(limits) & (limits > 0)
        ratios = np.where(finite, np.abs(tau_joints) / np.where(finite, limits, 1.0), 0.0)
        torque_ratio = float(np.max(ratios, initial=0.0))  # ratios >= 0; 0 without joints
        if torque_ratio > 1.0 + tol.torque:
            j = int(np.argmax(ratios))
            failures.append(
                f"torque {tau_joints[j]:.2f} N m beyond the limit {limits[j]:.2f} at joint "
                f"{m.v_names.get(6 + j, f'v[{6 + j}]')}"
            )
        failures.extend(_written_torques(m, state, tau_joints, torque_ratio, tol))
    # 7. optional collisions and optimality
    if collision_check is not None:
        touching = state.legs
        if state.phase == "lift" and state.swing_leg and state.swing_leg not in touching:
            touching = (*touching, state.swing_leg)  # the lifted foot still rests on the ground
        pairs = tuple(collision_check(q, touching))
        if pairs:
            failures.append(f"collision between {pairs[0][0]} and {pairs[0][1]}")
    if resolve is not None and k:
        best = float(resolve(state))
        if abs(best - state.min_margin) > tol.optimality:
            failures.append(
                f"written min margin {state.min_margin:.4f} is not the optimum {best:.4f}"
            )
    return StateReport(
        index=index,
        failures=tuple(failures),
        fk_error=fk_error,
        wrench_error=wrench_error,
        equilibrium_residual=equilibrium,
        cone_violation=cone_violation,
        min_margin=state.min_margin,
        torque_ratio=torque_ratio,
    )


def _limit_claims(m: _Model, plan: Plan, tol: Tolerances) -> list[str]:
    """The plan's ``effort_limits`` may not exceed the robot model's (a plan cannot raise its
    own limits; a robot with other actuators is verified with its own ``model``)."""
    failures = []
    if not plan.effort_limits:
        return failures
    model_limits = {
        name: float(m.model.effortLimit[index]) for index, name in m.v_names.items() if index >= 6
    }
    for joint, claimed in plan.effort_limits.items():
        if joint not in model_limits:
            failures.append(f"the plan names actuator limits of joint {joint}, not in the model")
        elif claimed > model_limits[joint] * (1.0 + tol.torque):
            failures.append(
                f"the plan's actuator limit of joint {joint} ({claimed:g} N m) exceeds the "
                f"robot model's ({model_limits[joint]:g} N m)"
            )
    return failures


def _written_torques(
    m: _Model, state: PlanState, tau_joints: np.ndarray, ratio: float, tol: Tolerances
) -> list[str]:
    """The written ``torques`` (leg -> joint torques) and ``torque_ratio`` against the
    recomputed ones (``tau_joints`` in v order from index 6)."""
    failures = []
    if state.torque_ratio is not None and abs(state.torque_ratio - ratio) > tol.torque_value:
        failures.append(
            f"written torque ratio {state.torque_ratio:.6f} differs from the recomputed {ratio:.6f}"
        )
    if state.torques is None or m.leg_joints is None:
        return failures
    for leg, written in state.torques.items():
        columns = m.leg_joints.get(leg)
        if columns is None:
            continue  # a leg never in contact: its frame (and so its joints) is not in the plan
        if written.shape != columns.shape:
            failures.append(
                f"written torques of leg {leg} have {written.size} joints, not {columns.size}"
            )
            continue
        gap = float(np.max(np.abs(written - tau_joints[columns - 6]))) if columns.size else 0.0
        if gap > tol.torque_value:
            failures.append(
                f"written torques of leg {leg} differ from the recomputed by {gap:.2e} N m"
            )
    return failures


def _com_margins(m: _Model, plan: Plan) -> np.ndarray:
    """The recomputed CoM margin of every state (NaN without contacts), one
    :func:`planner.com_margin.com_margins` batch per contact count."""
    out = np.full(len(plan.states), np.nan)
    groups: dict[int, list[int]] = {}
    for i, state in enumerate(plan.states):
        if len(state.contacts) >= 2:
            groups.setdefault(len(state.contacts), []).append(i)
    weight = m.mass * m.gravity
    for k, rows in groups.items():
        states = [plan.states[i] for i in rows]
        foot_cap = math.inf if plan.max_normal_force is None else float(plan.max_normal_force)
        caps = np.array(
            [[c.max_tension if c.is_tether else foot_cap for c in s.contacts] for s in states]
        )
        if not np.any(np.isfinite(caps)):
            caps = None
        limits: dict = {}
        if plan.effort_limits:
            per_state = [_torque_rows(m, plan, s) for s in states]
            size = max(a.shape[1] for a, _ in per_state)
            A = np.zeros((len(states), k, size, 3))
            b = np.zeros((len(states), k, size))
            for j, (a, bound) in enumerate(per_state):
                A[j, :, : a.shape[1]] = a
                b[j, :, : a.shape[1]] = bound
            limits = {"limit_matrices": A, "limit_bounds": b}
        result = com_margins(
            np.array([[c.position - s.base_position for c in s.contacts] for s in states]),
            np.array([[c.normal for c in s.contacts] for s in states]),
            np.array([[c.mu for c in s.contacts] for s in states]),
            np.array([s.wrench_force for s in states]),
            np.array([s.wrench_moment for s in states]),
            weight,
            max_force=caps,
            **limits,
        )
        out[rows] = result.distance
    return out


def _torque_rows(m: _Model, plan: Plan, state: PlanState) -> tuple[np.ndarray, np.ndarray]:
    """(k, m, 3) and (k, m) torque-limit rows of the state's contacts from q (Pinocchio) and
    the plan's actuator limits (see the module docstring, check 6)."""
    from planner.stance import torque_limit_rows

    model, data = m.model, m.data
    q = np.asarray(state.q, dtype=float)
    gravity = np.array(pin.computeGeneralizedGravity(model, data, q))
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    jacobians = []
    for c in state.contacts:
        J = pin.getFrameJacobian(
            model, data, m.frame_id(c.frame), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        jacobians.append(
            contact_point_jacobian(J[:3], J[3:], plan.foot_radius.get(c.leg, 0.0), c.normal)
        )
    limits = m.limits(plan)
    columns = [m.leg_joints.get(c.leg, np.zeros(0, dtype=int)) for c in state.contacts]
    return torque_limit_rows(
        gravity, np.array(jacobians), columns, [limits[cols - 6] for cols in columns]
    )


def _tether_geometry(m: _Model, c, failures: list[str], tol: Tolerances) -> float:
    """Check 2 of a tether: its attachment point from the frame and offset, its direction from
    the attachment to the anchor. Returns the attachment error (m)."""
    frame = m.data.oMf[m.frame_id(c.frame)]
    attachment = np.asarray(frame.act(np.asarray(c.offset, dtype=float)))
    err = float(np.linalg.norm(attachment - c.position))
    if err > tol.fk:
        failures.append(f"tether {c.leg} is {err * 1000:.2f} mm from its attachment point")
    span = np.asarray(c.anchor, dtype=float) - c.position
    if float(np.linalg.norm(span)) <= 1e-9:
        failures.append(f"tether {c.leg}: the attachment is at the anchor")
    elif _angle(span, c.normal) > tol.cone_angle:
        failures.append(
            f"tether {c.leg} direction is {math.degrees(_angle(span, c.normal)):.4f} deg off "
            "the line to its anchor"
        )
    return err


def _tether_force(c, force: np.ndarray, weight: float, tol: Tolerances) -> list[str]:
    """Check 5 of a tether: its force pulls along the cable, within its largest tension."""
    failures = []
    magnitude = float(np.linalg.norm(force))
    tension = float(np.dot(c.normal, force))
    if magnitude <= tol.equilibrium * weight:
        return failures  # slack: no force
    if tension <= 0.0:
        failures.append(f"tether {c.leg} pushes (d . F = {tension:.3g} N): a cable only pulls")
    elif _angle(force, c.normal) > tol.cone_angle:
        failures.append(
            f"tether {c.leg} force is {math.degrees(_angle(force, c.normal)):.4f} deg off its cable"
        )
    if tension > c.max_tension * (1.0 + tol.torque):
        failures.append(
            f"tether {c.leg} tension {tension:.3f} N beyond its largest {c.max_tension:.3f} N"
        )
    return failures


def _com_failures(
    state: PlanState, recomputed: float, threshold: float, tol: Tolerances
) -> list[str]:
    """The CoM margin checks of one state (module docstring, check 6)."""
    failures = []
    if not len(state.contacts):
        return failures
    if state.com_margin is None:
        if threshold > 0.0:
            failures.append("no com_margin written (the plan requires one)")
        return failures
    if not math.isfinite(recomputed):
        failures.append("the recomputed CoM region is empty: no force solution at the CoM")
        return failures
    if abs(state.com_margin - recomputed) > tol.com_margin:
        failures.append(
            f"written CoM margin {state.com_margin * 1000:.2f} mm differs from the recomputed "
            f"{recomputed * 1000:.2f} mm"
        )
    worst = min(state.com_margin, recomputed)
    if worst < threshold - tol.com_margin:
        failures.append(
            f"CoM margin {worst * 1000:.2f} mm below the threshold {threshold * 1000:.2f} mm"
        )
    return failures


def _foothold_failures(plan: Plan, terrain: Any, tol: Tolerances) -> dict[int, list[str]]:
    """Check 8 (module docstring): state index -> failures of its contacts against the
    terrain; one closest-point query for every distinct contact of the plan."""
    rows: dict[tuple, list[int]] = {}
    contacts: list[PlanContact] = []
    for i, state in enumerate(plan.states):
        for c in state.contacts:
            if c.is_tether:
                continue  # a cable's point is on the robot (its anchor is checked in check 2)
            key = (c.leg, *c.position.tolist(), *c.normal.tolist(), c.mu)
            if key not in rows:
                rows[key] = []
                contacts.append(c)
            rows[key].append(i)
    out: dict[int, list[str]] = {}
    if not contacts:
        return out
    points = np.array([c.position for c in contacts])
    normals = np.array([c.normal for c in contacts])
    hits = terrain.closest_points(points + tol.foothold_probe * normals)
    names = tuple(terrain.names)
    mu = np.asarray(terrain.mu, dtype=float)
    for j, (c, states) in enumerate(zip(contacts, rows.values(), strict=True)):
        surface = int(hits.surface_index[j])
        failures = []
        off = float(np.linalg.norm(hits.position[j] - points[j]))
        if off > tol.foothold:
            failures.append(
                f"contact {c.leg} is {off * 1000:.2f} mm off the terrain (nearest surface "
                f"{names[surface]})"
            )
        else:
            angle = _angle(normals[j], hits.normal[j])
            if angle > tol.foothold_normal:
                failures.append(
                    f"contact {c.leg} normal is {math.degrees(angle):.3f} deg from the normal "
                    f"of surface {names[surface]}"
                )
            if abs(c.mu - mu[surface]) > tol.foothold_mu:
                failures.append(
                    f"contact {c.leg} mu {c.mu:g} differs from surface {names[surface]}'s mu "
                    f"{mu[surface]:g}"
                )
        for i in states:
            out.setdefault(i, []).extend(failures)
    return out


def _check_sequence(plan: Plan, tol: Tolerances, legs: Sequence[str]) -> tuple[list[str], float]:
    failures: list[str] = []
    max_step = 0.0
    for i, state in enumerate(plan.states):
        missing = [leg for leg in legs if state.contact(leg) is None]
        if len(missing) == 1 and state.swing_leg != missing[0]:
            failures.append(
                f"state {i}: leg {missing[0]} is off the ground but swing_leg is {state.swing_leg}"
            )
        if i == 0:
            continue
        prev = plan.states[i - 1]
        step = float(np.linalg.norm(state.base_position - prev.base_position))
        max_step = max(max_step, step)
        if step > tol.max_base_step + 1e-12:
            failures.append(
                f"states {i - 1}->{i}: base moves {step * 100:.2f} cm "
                f"(at most {tol.max_base_step * 100:.1f} cm allowed)"
            )
        before, after = set(prev.legs), set(state.legs)
        changed = before ^ after
        if len(changed) > 1:
            failures.append(
                f"states {i - 1}->{i}: {len(changed)} contacts change ({sorted(changed)}); "
                "at most one may"
            )
        for leg in before & after:
            moved = float(np.linalg.norm(state.contact(leg).position - prev.contact(leg).position))
            if moved > tol.contact_fixed:
                failures.append(f"states {i - 1}->{i}: contact {leg} slides by {moved:.3g} m")
    return failures, max_step


def verify_plan(
    plan: Plan | str | Path,
    *,
    model: pin.Model | None = None,
    tolerances: Tolerances | None = None,
    require_goal: bool = True,
    collision_check: Callable[[np.ndarray, tuple[str, ...]], Sequence] | None = None,
    resolve: Callable[[PlanState], float] | None = None,
    terrain: Any = None,
) -> PlanVerification:
    """Re-verify every state of ``plan`` (a :class:`Plan` or a ``plan.json`` path).

    Args:
        plan: the plan, or the path of its ``plan.json``.
        model: the robot's Pinocchio model; default ``robots.load_robot(plan.robot).model``.
        tolerances: check tolerances (:class:`Tolerances`).
        require_goal: fail unless the last base is within the goal tolerance.
        collision_check: ``f(q, touching_legs) -> colliding pairs`` (e.g.
            ``robots.CollisionChecker(...).check(q, legs).pairs``), the touching legs being the
            contact legs plus, in a ``"lift"`` state, the lifted leg whose foot still rests on
            the terrain unloaded; ``None`` skips the check.
        resolve: ``f(state) -> optimal min margin`` of the state's force problem solved anew;
            ``None`` skips the optimality check.
        terrain: the scenario's :class:`scenarios.Terrain`: every contact must lie on it with
            its surface's normal and mu (check 8); ``None`` skips the check.

    Returns:
        :class:`PlanVerification` (``ok``, ``failures``; ``raise_if_failed()``).
    """
    if not isinstance(plan, Plan):
        plan = read_plan(plan)
    tol = tolerances or Tolerances()
    if model is None:
        from robots import load_robot

        robot = load_robot(plan.robot)
        model = robot.model
        legs = tuple(robot.leg_names)
    else:
        legs = tuple(plan.foot_radius)
    m = _Model(model)
    m.leg_joints = m.leg_v_indices(plan)
    margins = _com_margins(m, plan)
    footholds = {} if terrain is None else _foothold_failures(plan, terrain, tol)
    reports = []
    for i, s in enumerate(plan.states):
        report = _check_state(m, plan, i, s, tol, collision_check, resolve)
        com = _com_failures(s, float(margins[i]), plan.com_margin_threshold, tol)
        failures = (*report.failures, *com, *footholds.get(i, ()))
        reports.append(dataclasses.replace(report, failures=failures, com_margin=margins[i]))
    reports = tuple(reports)
    sequence, max_step = _check_sequence(plan, tol, legs)
    sequence.extend(_limit_claims(m, plan, tol))
    if not plan.states:
        sequence.append("the plan has no states")
    distance = plan.distance_to_goal()
    reached = distance <= plan.goal_tolerance
    if require_goal and not reached:
        sequence.append(
            f"last base is {distance:.3f} m from the goal (tolerance {plan.goal_tolerance:.3f} m)"
        )
    worst = {
        "fk_error": max((r.fk_error for r in reports), default=0.0),
        "wrench_error": max((r.wrench_error for r in reports), default=0.0),
        "equilibrium_residual": max(
            (r.equilibrium_residual for r in reports if np.isfinite(r.equilibrium_residual)),
            default=0.0,
        ),
        "cone_violation": max((r.cone_violation for r in reports), default=-math.inf),
        "torque_ratio": max(
            (r.torque_ratio for r in reports if np.isfinite(r.torque_ratio)), default=0.0
        ),
        "com_margin": min(
            (r.com_margin for r in reports if np.isfinite(r.com_margin)), default=math.nan
        ),
    }
    return PlanVerification(
        states=reports,
        sequence_failures=tuple(sequence),
        max_base_step=max_step,
        distance_to_goal=distance,
        reached_goal=reached,
        goal_required=require_goal,
        worst=worst,
    )
