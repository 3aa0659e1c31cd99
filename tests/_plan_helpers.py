"""A synthetic, exactly verifiable plan for the plan / verify / scene tests.

The robot stands on flat ground (contacts one foot radius below the foot frames, normal +z) and
the base slides along x in steps of ``step`` metres, the legs re-solved by IK. The forces are the
minimum-norm *vertical* forces balancing gravity on the CoM:

    sum f_i = m g,   sum (p_i - o) x (0, 0, f_i) = -(c - o) x (0, 0, -m g)

so each force is on its cone axis: opening scale s* = 0 and margins N_i = 1 (Eq. 24).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from planner.plan import Plan, PlanContact, PlanState
from robots import BasePose, load_robot, solve_stance_ik


def vertical_forces(points: np.ndarray, origin: np.ndarray, com: np.ndarray, weight: float):
    """Min-norm vertical forces f_i >= 0 (k,) holding ``weight`` at ``com`` (world)."""
    r = points - origin
    c = com - origin
    # unknowns f (k,), force (0, 0, f_i); equations: sum f = W, moments x, y balance
    A = np.vstack([np.ones(len(points)), r[:, 1], -r[:, 0]])
    b = np.array([weight, c[1] * weight, -c[0] * weight])
    f = np.linalg.lstsq(A, b, rcond=None)[0]
    forces = np.zeros((len(points), 3))
    forces[:, 2] = f
    return forces


def standing_plan(robot_name: str = "solo12", n_states: int = 6, step: float = 0.01) -> Plan:
    robot = load_robot(robot_name)
    model, data = robot.model, robot.model.createData()
    q = robot.q_standing.copy()
    pin.framesForwardKinematics(model, data, q)
    normal = np.array([0.0, 0.0, 1.0])
    contacts = []
    for leg in robot.legs:
        foot = np.array(data.oMf[leg.foot_frame_id].translation)
        contacts.append(
            PlanContact(leg.name, leg.foot_frame, foot - leg.foot_radius * normal, normal, 0.8, 1.0)
        )
    mass = pin.computeTotalMass(model)
    g = np.array([0.0, 0.0, -9.81])
    states = []
    for i in range(n_states):
        base = np.array(robot.q_standing[:3]) + np.array([step * i, 0.0, 0.0])
        pose = BasePose(base, np.array([0.0, 0.0, 0.0, 1.0]))
        ik = solve_stance_ik(
            robot, pose, {c.leg: (c.position, c.normal) for c in contacts}, q_init=q
        )
        assert ik.success
        q = ik.q
        com = np.array(pin.centerOfMass(model, data, q))
        force = mass * g
        moment = np.cross(com - base, force)
        points = np.array([c.position for c in contacts])
        forces = vertical_forces(points, base, com, -force[2])
        states.append(
            PlanState(
                base_position=base,
                base_quaternion=pose.quaternion,
                q=q,
                contacts=tuple(contacts),
                wrench_force=force,
                wrench_moment=moment,
                forces=forces,
                margins=np.ones(len(contacts)),
                opening_scale=0.0,
                swing_leg=None,
                phase="start" if i == 0 else "support",
                stance=0,
            )
        )
    goal = states[-1].base_position + np.array([0.01, 0.0, 0.0])
    return Plan(
        scenario="flat",
        robot=robot_name,
        seed=0,
        margin_threshold=0.2,
        foot_radius={leg.name: leg.foot_radius for leg in robot.legs},
        goal_position=goal,
        goal_tolerance=0.05,
        payload=None,
        states=tuple(states),
        summary={"success": True, "stances": 1, "states": n_states},
    )


def with_physics(plan: Plan, threshold: float = 0.05) -> Plan:
    """``plan`` with the physics keys of every state filled by hand: the CoM margin is the
    distance from the CoM (Pinocchio) to the nearest edge of the rectangle of the contact points
    (level ground, vertical forces, no torque limits), the torques ``robots.joint_torques`` of
    the written forces (at the contact points), the torque ratio against the model's limits;
    top level ``min_com_margin = threshold`` and the model's effort limits."""
    from dataclasses import replace

    from robots import joint_torques

    robot = load_robot(plan.robot)
    model, data = robot.model, robot.model.createData()
    states = []
    for state in plan.states:
        com = np.array(pin.centerOfMass(model, data, state.q))
        points = np.array([c.position for c in state.contacts])
        lo, hi = points[:, :2].min(axis=0), points[:, :2].max(axis=0)
        margin = float(min(com[0] - lo[0], hi[0] - com[0], com[1] - lo[1], hi[1] - com[1]))
        tau = joint_torques(
            robot,
            state.q,
            {c.leg: f for c, f in zip(state.contacts, state.forces, strict=True)},
            {c.leg: c.normal for c in state.contacts},
        )
        by_leg, start = {}, 0
        for leg in robot.legs:
            by_leg[leg.name] = tau.tau[start : start + leg.n_joints]
            start += leg.n_joints
        ratio = float(np.max(np.abs(tau.tau) / tau.effort_limits))
        states.append(replace(state, com_margin=margin, torques=by_leg, torque_ratio=ratio))
    limits = {
        name: float(limit)
        for leg in robot.legs
        for name, limit in zip(leg.joint_names, leg.effort_limits, strict=True)
    }
    return replace(plan, states=tuple(states), com_margin_threshold=threshold, effort_limits=limits)


def tethered_plan(lifted: tuple[str, ...] = ("LF",)) -> Plan:
    """A two-state plan of the shipped ``tethered-slope`` (the hexapod held by its 16 N rope on
    the 65 deg slab): the start stance, then the same base with each of ``lifted`` off the slab,
    the states made by the evaluator exactly as the search makes them (its ``plan_contacts``:
    the feet, then the rope as a ``kind = "tether"`` contact; ``plan_fields``: CoM margin,
    torques), with the scenario's CoM margin threshold and actuator limits."""
    from planner.stance import Stance, StanceEvaluator
    from scenarios import load_scenario

    scenario = load_scenario("tethered-slope")
    robot = scenario.robot
    evaluator = StanceEvaluator.from_scenario(scenario)
    start = scenario.start
    stances = [Stance(start.base_pose, start.footholds)]
    for leg in lifted:
        contacts = {name: f for name, f in start.footholds.items() if name != leg}
        q_leg = np.asarray(start.q)[robot.leg(leg).q_indices]  # unloaded, resting (a "lift")
        stances.append(Stance(start.base_pose, contacts, {leg: q_leg}))
    states = []
    for i, stance in enumerate(stances):
        ev = evaluator.evaluate(stance)
        assert ev.ok, ev.reason
        swing = None if i == 0 else lifted[i - 1]
        states.append(evaluator.plan_state(ev, "start" if i == 0 else "lift", 0, swing))
    limits = {
        name: float(limit)
        for leg in robot.legs
        for name, limit in zip(leg.joint_names, leg.effort_limits, strict=True)
    }
    return Plan(
        scenario="tethered-slope",
        robot=robot.name,
        seed=0,
        margin_threshold=scenario.settings.margin_threshold,
        foot_radius={leg.name: leg.foot_radius for leg in robot.legs},
        goal_position=scenario.goal.position,
        goal_tolerance=scenario.goal.tolerance,
        payload=None,
        states=tuple(states),
        summary={"success": False, "stances": 1, "states": len(states)},
        com_margin_threshold=scenario.settings.min_com_margin,
        effort_limits=limits,
    )
