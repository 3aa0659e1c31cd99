"""End to end: a real robot's tripod stance as a forcedist problem, feasible and infeasible."""

from __future__ import annotations

import numpy as np
import pytest

from forcedist import Contact, ContactProblem
from forcedist.exact import solve_exact
from robots import (
    BasePose,
    Payload,
    body_wrench,
    contact_points_in_world,
    joint_torques,
    load_robot,
    solve_stance_ik,
)

MU = 0.6
UP = np.array([0.0, 0.0, 1.0])
TRIPOD = ("LF", "RF", "LH")  # RH lifted


def _inside_triangle(p, a, b, c):
    """Barycentric test in the xy plane (independent of forcedist)."""
    T = np.array([[a[0] - c[0], b[0] - c[0]], [a[1] - c[1], b[1] - c[1]]])
    l1, l2 = np.linalg.solve(T, p[:2] - c[:2])
    return min(l1, l2, 1 - l1 - l2)


def _tripod(robot, shift_xy, payload=None):
    """Stand with the standing footholds, base shifted by shift_xy (IK keeps the feet)."""
    standing_contacts = contact_points_in_world(robot, robot.q_standing)
    pose = robot.standing_base_pose
    base = pose.position + np.array([shift_xy[0], shift_xy[1], 0.0])
    pose = BasePose(base, pose.quaternion)
    footholds = {leg.name: (standing_contacts[i], UP) for i, leg in enumerate(robot.legs)}
    stance = solve_stance_ik(robot, pose, footholds)
    assert stance.success, stance.failed_leg
    q = stance.q
    wrench = body_wrench(robot, q, payload)
    contacts = contact_points_in_world(robot, q)
    np.testing.assert_allclose(contacts, standing_contacts, atol=1e-9)
    idx = [robot.leg_names.index(n) for n in TRIPOD]
    problem = ContactProblem(
        tuple(Contact(contacts[i] - q[:3], UP, MU, name=robot.leg_names[i]) for i in idx),
        wrench.force_in_world,
        wrench.moment_about_base_in_world,
    )
    return q, problem, wrench, contacts[idx]


@pytest.mark.parametrize("name", ["go1", "anymal_c", "solo12"])
def test_tripod_with_com_inside_is_feasible(name):
    robot = load_robot(name)
    standing = contact_points_in_world(robot, robot.q_standing)
    centroid = standing[[0, 1, 2]].mean(axis=0)
    shift = 0.6 * (centroid - body_wrench(robot, robot.q_standing).com_in_world)[:2]
    q, problem, wrench, tri = _tripod(robot, shift)
    assert _inside_triangle(wrench.com_in_world, *tri) > 0.05
    result = solve_exact(problem)
    assert result.feasible
    forces = np.asarray(result.forces)
    np.testing.assert_allclose(problem.residual(forces), 0.0, atol=1e-6 * robot.mass * 9.81)
    for f in forces:  # inside the real friction cones
        assert f[2] > 0 and np.hypot(f[0], f[1]) <= MU * f[2] + 1e-9
    # the same forces balance the robot's generalised gravity (base rows) and load the joints
    torques = joint_torques(
        robot, q, dict(zip(TRIPOD, forces, strict=True)), dict.fromkeys(TRIPOD, UP)
    )
    np.testing.assert_allclose(torques.base_residual, 0.0, atol=1e-6 * robot.mass * 9.81)
    assert np.all(np.isfinite(torques.tau))


@pytest.mark.parametrize("name", ["go1", "anymal_c"])
def test_com_outside_support_triangle_has_no_solution(name):
    robot = load_robot(name)
    standing = contact_points_in_world(robot, robot.q_standing)
    com = body_wrench(robot, robot.q_standing).com_in_world
    # shift the base towards the lifted RH foot: the CoM leaves the LF-RF-LH triangle
    shift = 0.5 * (standing[3] - com)[:2]
    _, problem, wrench, tri = _tripod(robot, shift)
    assert _inside_triangle(wrench.com_in_world, *tri) < 0
    assert not solve_exact(problem).feasible


def test_payload_moment_tips_the_tripod():
    robot = load_robot("go1")
    standing = contact_points_in_world(robot, robot.q_standing)
    centroid = standing[[0, 1, 2]].mean(axis=0)
    shift = 0.6 * (centroid - body_wrench(robot, robot.q_standing).com_in_world)[:2]
    _, problem, _, _ = _tripod(robot, shift)
    assert solve_exact(problem).feasible
    base = robot.q_standing[:3] + np.array([shift[0], shift[1], 0.0])
    heavy = Payload.point_mass(15.0, standing[3] + [0, 0, 0.3], base)  # load over RH
    _, loaded, wrench, tri = _tripod(robot, shift, heavy)
    assert _inside_triangle(wrench.com_in_world, *tri) > 0  # the robot's own CoM stays inside
    result = solve_exact(loaded)
    assert not result.feasible
