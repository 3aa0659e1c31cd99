"""Leg IK: FK(IK(target)) == target on every catalog leg; unreachable targets reported."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from robots import (
    BasePose,
    ConfigurationSizeError,
    UnknownLegError,
    foot_positions_in_world,
    list_robots,
    load_robot,
    solve_leg_ik,
    solve_leg_ik_batch,
    solve_stance_ik,
)
from robots.ik import _solve_in_base, leg_chain

TOL = 1e-6  # m, the "Must show" bound (the solver itself reaches ~1e-15)


def _pin_foot(robot, pose, leg, q_leg):
    """Foot centre by Pinocchio FK (independent of the IK's own chain)."""
    q = robot.q_with(pose, **{leg.name: q_leg})
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return data.oMf[leg.foot_frame_id].translation.copy()


def _random_leg_q(leg, rng, size=None):
    lo = np.maximum(leg.lower_limits, -np.pi)
    hi = np.minimum(leg.upper_limits, np.pi)
    return rng.uniform(lo, hi, size=None if size is None else (size, leg.n_joints))


@pytest.mark.parametrize("name", list_robots())
def test_fk_of_ik_reaches_random_reachable_targets(name):
    robot = load_robot(name)
    rng = np.random.default_rng(11)
    for leg in robot.legs:
        assert leg_chain(robot, leg).analytic
        for _ in range(25):
            pose = BasePose.from_xyz_rpy(rng.uniform(-1, 1, 3), rng.uniform(-0.5, 0.5, 3))
            foot = _pin_foot(robot, pose, leg, _random_leg_q(leg, rng))
            n = rng.normal(size=3)
            n /= np.linalg.norm(n)
            result = solve_leg_ik(robot, leg, pose, foot - leg.foot_radius * n, n)
            assert result.success, result.reason
            assert result.reason is None
            assert np.all(result.q_leg >= leg.lower_limits) and np.all(
                result.q_leg <= leg.upper_limits
            )
            reached = _pin_foot(robot, pose, leg, result.q_leg)
            assert np.linalg.norm(reached - foot) < TOL
            np.testing.assert_allclose(result.foot_position_in_world, reached, atol=1e-9)
            assert result.residual < TOL


@pytest.mark.parametrize("name", list_robots())
def test_batch_matches_pinocchio(name):
    robot = load_robot(name)
    rng = np.random.default_rng(12)
    pose = BasePose.from_xyz_rpy([0.3, -0.1, 0.4], [0.2, -0.1, 0.7])
    leg = robot.legs[2]
    qs = _random_leg_q(leg, rng, 40)
    feet = np.array([_pin_foot(robot, pose, leg, q) for q in qs])
    normals = np.tile([0.0, 0.0, 1.0], (40, 1))
    far = pose.to_world([[5.0, 0.0, 0.0]])  # one unreachable target
    points = np.vstack([feet - leg.foot_radius * normals, far])
    normals = np.vstack([normals, [[0.0, 0.0, 1.0]]])
    batch = solve_leg_ik_batch(robot, leg.name, pose, points, normals)
    assert batch.success[:-1].all() and not batch.success[-1]
    for q, foot in zip(batch.q_leg[:-1], feet, strict=True):
        assert np.linalg.norm(_pin_foot(robot, pose, leg, q) - foot) < TOL
    assert batch.residual[-1] > 4.0


@pytest.mark.parametrize("name", list_robots())
def test_unreachable_targets_reported(name):
    robot = load_robot(name)
    pose = robot.standing_base_pose
    for leg in robot.legs:
        hip = _pin_foot(robot, pose, leg, robot.q_standing[leg.q_indices])
        target = hip + np.array([0.0, 0.0, -2.0])  # 2 m below the foot: beyond any leg length
        result = solve_leg_ik(robot, leg, pose, target, [0, 0, 1])
        assert not result.success
        assert "out of reach" in result.reason
        reached = _pin_foot(robot, pose, leg, result.q_leg)
        centre = target + leg.foot_radius * np.array([0, 0, 1])
        assert result.residual == pytest.approx(np.linalg.norm(reached - centre), abs=1e-9)
        assert result.residual > 1.0
        quick = solve_leg_ik(robot, leg, pose, target, [0, 0, 1], refine=False)
        assert not quick.success and quick.residual >= result.residual - 1e-9
        assert np.all(result.q_leg >= leg.lower_limits) and np.all(result.q_leg <= leg.upper_limits)


def test_target_reachable_only_outside_limits_is_unreachable():
    robot = load_robot("hyq")  # finite limits on every joint
    leg = robot.leg("LF")
    pose = robot.standing_base_pose
    q_bad = leg.upper_limits + np.array([0.0, 0.0, 0.25])  # knee beyond its upper limit
    foot = _pin_foot(robot, pose, leg, q_bad)
    result = solve_leg_ik(robot, leg, pose, foot - leg.foot_radius * np.array([0, 0, 1]), [0, 0, 1])
    # the oracle: bounded least squares on Pinocchio's FK from a grid of starts inside the
    # limits (scipy, independent of the IK): the nearest the foot gets within the limits
    from scipy.optimize import least_squares

    limits = zip(leg.lower_limits, leg.upper_limits, strict=True)
    grid = [np.linspace(lo, hi, 3) for lo, hi in limits]
    nearest = min(
        float(
            np.linalg.norm(
                least_squares(
                    lambda q: _pin_foot(robot, pose, leg, q) - foot,
                    start,
                    bounds=(leg.lower_limits, leg.upper_limits),
                ).fun
            )
        )
        for start in np.stack(np.meshgrid(*grid, indexing="ij"), axis=-1).reshape(-1, 3)
    )
    assert nearest > 0.05  # no branch reaches it within the limits
    assert not result.success
    assert result.residual == pytest.approx(nearest, abs=1e-6)
    assert np.all(result.q_leg >= leg.lower_limits) and np.all(result.q_leg <= leg.upper_limits)


def test_numeric_solver_agrees():
    """The Levenberg-Marquardt path (used for non-analytic legs) also reaches the targets."""
    robot = load_robot("anymal_c")
    rng = np.random.default_rng(7)
    leg = robot.leg("RH")
    chain = dataclasses.replace(leg_chain(robot, leg), analytic=False)
    qs = _random_leg_q(leg, rng, 30)
    targets = chain.forward(qs)
    q, success, residual, _ = _solve_in_base(
        chain, targets, qs[0] * 0 + robot.q_standing[leg.q_indices], 1e-9
    )
    assert success.mean() > 0.9
    assert np.all(residual[success] < 1e-9)
    np.testing.assert_allclose(chain.forward(q[success]), targets[success], atol=1e-9)


@pytest.mark.parametrize("name", ["go2", "anymal_b", "laikago"])
def test_chain_forward_matches_pinocchio(name):
    robot = load_robot(name)
    rng = np.random.default_rng(2)
    for leg in robot.legs:
        chain = leg_chain(robot, leg)
        qs = _random_leg_q(leg, rng, 10)
        origin = BasePose([0, 0, 0])
        expected = np.array([_pin_foot(robot, origin, leg, q) for q in qs])
        np.testing.assert_allclose(chain.forward(qs), expected, atol=1e-12)


def test_stance_ik_reproduces_footholds():
    robot = load_robot("go1")
    rng = np.random.default_rng(4)
    pose = BasePose.from_xyz_rpy([0.05, 0.02, 0.3], [0.05, -0.1, 0.2])
    q_ref = robot.q_with(pose, **{leg.name: _random_leg_q(leg, rng) for leg in robot.legs})
    feet = foot_positions_in_world(robot, q_ref)
    footholds = {
        leg.name: (feet[i] - leg.foot_radius * np.array([0, 0, 1.0]), [0, 0, 1.0])
        for i, leg in enumerate(robot.legs)
        if leg.name != "RH"
    }
    stance = solve_stance_ik(robot, pose, footholds)
    assert stance.success and stance.failed_leg is None
    np.testing.assert_allclose(foot_positions_in_world(robot, stance.q)[:3], feet[:3], atol=1e-9)
    rh = robot.leg("RH")
    np.testing.assert_array_equal(stance.q[rh.q_indices], robot.q_standing[rh.q_indices])
    np.testing.assert_array_equal(stance.q[:7], pose.q7)
    bad = dict(footholds, LF=(feet[0] + [3.0, 0, 0], [0, 0, 1.0]))
    failed = solve_stance_ik(robot, pose, bad)
    assert not failed.success and failed.failed_leg == "LF"


def test_bad_input():
    robot = load_robot("a1")
    pose = robot.standing_base_pose
    with pytest.raises(UnknownLegError):
        solve_leg_ik(robot, "XX", pose, [0, 0, 0], [0, 0, 1])
    with pytest.raises(ConfigurationSizeError):
        solve_leg_ik(robot, "LF", pose, [0, 0], [0, 0, 1])
    with pytest.raises(ConfigurationSizeError):
        solve_leg_ik(robot, "LF", pose, [0, 0, 0], [0, 0, 0])
    with pytest.raises(ConfigurationSizeError):
        solve_leg_ik(robot, "LF", pose, [0, 0, 0], [0, 0, 1], q_leg_init=[0.0, 1.0])
