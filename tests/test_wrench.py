"""Body wrench (F_O, M_O) against an independent CoM computation."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from robots import (
    GRAVITY,
    BasePose,
    ConfigurationSizeError,
    Payload,
    body_wrench,
    body_wrench_from_statics,
    leg_statics,
    list_robots,
    load_robot,
    trunk_statics,
)


def _random_q(robot, rng):
    pose = BasePose.from_xyz_rpy(rng.uniform(-1, 1, 3), rng.uniform(-0.5, 0.5, 3))
    legs = {
        leg.name: rng.uniform(np.maximum(leg.lower_limits, -3), np.minimum(leg.upper_limits, 3))
        for leg in robot.legs
    }
    return pose, legs, robot.q_with(pose, **legs)


def _independent_com(robot, q):
    """Sum pin.Inertia of every body placed by oMi: m = sum m_k, c = sum m_k oMi_k c_k / m."""
    model = robot.model
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    total = pin.Inertia.Zero()
    for j in range(1, model.njoints):
        total += data.oMi[j].act(model.inertias[j])
    return total.mass, np.array(total.lever)


@pytest.mark.parametrize("name", list_robots())
def test_body_wrench_is_gravity_on_the_com(name):
    robot = load_robot(name)
    rng = np.random.default_rng(21)
    for _ in range(3):
        _, _, q = _random_q(robot, rng)
        mass, com = _independent_com(robot, q)
        w = body_wrench(robot, q)
        F = mass * np.array([0.0, 0.0, -9.81])
        assert w.mass == pytest.approx(mass, rel=1e-12)
        np.testing.assert_allclose(w.com_in_world, com, atol=1e-12)
        np.testing.assert_allclose(w.force_in_world, F, atol=1e-10)
        np.testing.assert_allclose(
            w.moment_about_base_in_world, np.cross(com - q[:3], F), atol=1e-10
        )
        np.testing.assert_allclose(w.base_position_in_world, q[:3])


def test_payload_adds_its_wrench():
    robot = load_robot("anymal_c")
    q = robot.q_standing
    plain = body_wrench(robot, q)
    point = q[:3] + np.array([0.3, -0.1, 0.1])
    payload = Payload.point_mass(5.0, point, q[:3])
    loaded = body_wrench(robot, q, payload)
    np.testing.assert_allclose(loaded.force_in_world, plain.force_in_world + 5.0 * GRAVITY)
    np.testing.assert_allclose(
        loaded.moment_about_base_in_world,
        plain.moment_about_base_in_world + np.cross(point - q[:3], 5.0 * GRAVITY),
    )
    # equivalent to a robot 5 kg heavier with the combined CoM
    combined = (plain.mass * plain.com_in_world + 5.0 * point) / (plain.mass + 5.0)
    np.testing.assert_allclose(
        loaded.moment_about_base_in_world,
        np.cross(combined - q[:3], (plain.mass + 5.0) * GRAVITY),
        atol=1e-10,
    )
    with pytest.raises(ConfigurationSizeError):
        Payload([1.0, 2.0])
    with pytest.raises(ConfigurationSizeError):
        body_wrench(robot, q, payload=(1, 2, 3))


@pytest.mark.parametrize("name", list_robots())
def test_assembled_from_leg_statics_equals_body_wrench(name):
    robot = load_robot(name)
    rng = np.random.default_rng(22)
    pose, legs, q = _random_q(robot, rng)
    statics = {n: leg_statics(robot, n, pose, v) for n, v in legs.items()}
    trunk = trunk_statics(robot, pose)
    assert trunk.mass + sum(s.mass for s in statics.values()) == pytest.approx(
        robot.mass, rel=1e-12
    )
    payload = Payload([1.0, 2.0, -3.0], [0.1, 0.2, 0.3])
    direct = body_wrench(robot, q, payload)
    assembled = body_wrench_from_statics(robot, pose, statics, payload)
    np.testing.assert_allclose(assembled.com_in_world, direct.com_in_world, atol=1e-12)
    np.testing.assert_allclose(assembled.wrench, direct.wrench, atol=1e-10)
    with pytest.raises(ConfigurationSizeError):
        body_wrench_from_statics(robot, pose, {"LF": statics["LF"]})
