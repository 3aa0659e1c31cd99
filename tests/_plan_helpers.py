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
