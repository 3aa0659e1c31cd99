"""Quasistatic joint torques: g(q) = sum J_i^T f_i on the base rows at equilibrium."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from forcedist import Contact, ContactProblem
from robots import (
    BasePose,
    ConfigurationSizeError,
    UnknownLegError,
    body_wrench,
    contact_points_in_world,
    joint_torques,
    joint_torques_from_statics,
    leg_statics,
    list_robots,
    load_robot,
)


def _equilibrium_forces(robot, q, normals):
    """Minimum-norm forces with A f + w = 0 for (F_O, M_O) about the base origin."""
    w = body_wrench(robot, q)
    contacts = contact_points_in_world(robot, q, normals)
    problem = ContactProblem(
        tuple(
            Contact(c - q[:3], n, 0.8, name=leg.name)
            for c, n, leg in zip(contacts, normals, robot.legs, strict=True)
        ),
        w.force_in_world,
        w.moment_about_base_in_world,
    )
    A = problem.equilibrium_matrix()
    f = -np.linalg.lstsq(A, w.wrench, rcond=None)[0]
    np.testing.assert_allclose(problem.residual(f), 0.0, atol=1e-9)
    return f.reshape(-1, 3), problem


@pytest.mark.parametrize("name", list_robots())
def test_base_rows_of_gravity_balance_the_contact_forces(name):
    robot = load_robot(name)
    rng = np.random.default_rng(31)
    pose = BasePose.from_xyz_rpy([0.2, -0.1, robot.standing_height], rng.uniform(-0.2, 0.2, 3))
    q = robot.q_with(pose)
    normals = rng.normal(size=(len(robot.legs), 3)) * 0.2 + [0, 0, 1]
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    f, _ = _equilibrium_forces(robot, q, normals)
    forces = {leg.name: f[i] for i, leg in enumerate(robot.legs)}
    normal_map = {leg.name: normals[i] for i, leg in enumerate(robot.legs)}
    result = joint_torques(robot, q, forces, normal_map)
    scale = robot.mass * 9.81
    np.testing.assert_allclose(result.base_residual, 0.0, atol=1e-9 * scale)
    # the identity itself, g(q)[:6] = sum J_c^T f, with the contact-point Jacobians
    g = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q)
    assert np.linalg.norm(g[:6]) > 1.0
    # forces at the foot centres do not balance (the moment of r n x f is missing) unless f || n
    off = joint_torques(robot, q, forces)
    assert np.linalg.norm(off.base_residual) > 1e-6


@pytest.mark.parametrize("name", ["solo12", "go1", "hyq"])
def test_torques_by_virtual_work(name):
    """tau_j = dU/dq_j - f . d c / d q_j with U = -m g . c_com (finite differences)."""
    robot = load_robot(name)
    rng = np.random.default_rng(32)
    q = robot.q_standing.copy()
    forces = {leg.name: rng.normal(size=3) * 10 for leg in robot.legs}
    model = robot.model
    data = model.createData()

    def energy(qq):
        return -robot.mass * float(np.array([0, 0, -9.81]) @ pin.centerOfMass(model, data, qq))

    def feet(qq):
        pin.framesForwardKinematics(model, data, qq)
        return [data.oMf[leg.foot_frame_id].translation.copy() for leg in robot.legs]

    result = joint_torques(robot, q, forces)
    eps = 1e-6
    for leg in robot.legs:
        for k, idx in enumerate(leg.v_indices):
            dv = np.zeros(robot.nv)
            dv[idx] = eps
            qp, qm = pin.integrate(model, q, dv), pin.integrate(model, q, -dv)
            dU = (energy(qp) - energy(qm)) / (2 * eps)
            work = sum(
                forces[other.name] @ (a - b) / (2 * eps)
                for other, a, b in zip(robot.legs, feet(qp), feet(qm), strict=True)
            )
            j = result.names.index(leg.joint_names[k])
            assert result.tau[j] == pytest.approx(dU - work, abs=1e-6)


def test_margins_and_limits():
    robot = load_robot("go1")
    q = robot.q_standing
    f, _ = _equilibrium_forces(robot, q, np.tile([0, 0, 1.0], (4, 1)))
    light = joint_torques(robot, q, {leg.name: f[i] for i, leg in enumerate(robot.legs)})
    limits = np.concatenate([leg.effort_limits for leg in robot.legs])
    np.testing.assert_allclose(light.effort_limits, limits)
    np.testing.assert_allclose(light.margin, 1 - np.abs(light.tau) / limits)
    assert light.within_limits
    assert light.worst_joint == light.names[int(np.argmin(light.margin))]
    heavy = joint_torques(robot, q, {"LF": [0.0, 0.0, 2000.0]})
    assert not heavy.within_limits
    assert heavy.worst_joint.startswith("FL_")
    assert heavy.by_joint()[heavy.worst_joint] == pytest.approx(
        heavy.tau[heavy.names.index(heavy.worst_joint)]
    )
    with pytest.raises(UnknownLegError):
        joint_torques(robot, q, {"XX": [0, 0, 1]})
    with pytest.raises(ConfigurationSizeError):
        joint_torques(robot, q, {"LF": [0, 1]})
    with pytest.raises(ConfigurationSizeError):
        joint_torques(robot, q[:5], {"LF": [0, 0, 1]})


@pytest.mark.parametrize("name", list_robots())
def test_assembled_from_leg_statics_equals_joint_torques(name):
    robot = load_robot(name)
    rng = np.random.default_rng(33)
    pose = BasePose.from_xyz_rpy(rng.uniform(-1, 1, 3), rng.uniform(-0.4, 0.4, 3))
    legs = {
        leg.name: robot.q_standing[leg.q_indices] + rng.normal(scale=0.2, size=leg.n_joints)
        for leg in robot.legs
    }
    q = robot.q_with(pose, **legs)
    statics = {n: leg_statics(robot, n, pose, v) for n, v in legs.items()}
    forces = {"LF": rng.normal(size=3) * 20, "RH": rng.normal(size=3) * 20, "LH": [0, 0, 50.0]}
    normals = {"LF": [0.1, 0.2, 1.0], "RH": [0, 0, 1.0]}
    direct = joint_torques(robot, q, forces, normals)
    assembled = joint_torques_from_statics(robot, statics, forces, normals)
    assert assembled.names == direct.names
    np.testing.assert_allclose(assembled.tau, direct.tau, atol=1e-10)
    for leg in robot.legs:  # leg statics vs the full-model quantities
        st = statics[leg.name]
        g = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q)
        np.testing.assert_allclose(st.gravity_torque, g[leg.v_indices], atol=1e-12)
        data = robot.model.createData()
        J = pin.computeFrameJacobian(
            robot.model, data, q, leg.foot_frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        np.testing.assert_allclose(st.jacobian_in_world, J[:3, leg.v_indices], atol=1e-12)


@pytest.mark.parametrize("name", ["solo12", "anymal_b"])
def test_leg_and_trunk_statics_are_pinocchio_subtree_masses_and_coms(name):
    """Each leg's mass and CoM equal Pinocchio's subtree mass and CoM at the leg's first joint
    (``centerOfMass(..., compute_subtree_coms=True)``: ``data.com[j]`` in joint j's frame), the
    trunk is the rest: ``m_trunk = M - sum m_leg`` and ``m_trunk c_trunk = M c - sum m_leg
    c_leg`` (world); the foot position is the frame placement; at a tilted, moved base."""
    _assert_statics_are_pinocchio_subtrees(load_robot(name))


def _assert_statics_are_pinocchio_subtrees(robot):
    from robots.torques import trunk_statics

    rng = np.random.default_rng(34)
    pose = BasePose.from_xyz_rpy([0.3, -0.2, robot.standing_height], [0.1, -0.2, 0.3])
    legs = {
        leg.name: robot.q_standing[leg.q_indices] + rng.normal(scale=0.2, size=leg.n_joints)
        for leg in robot.legs
    }
    q = robot.q_with(pose, **legs)
    model, data = robot.model, robot.model.createData()
    total_com = np.array(pin.centerOfMass(model, data, q, True))
    pin.framesForwardKinematics(model, data, q)
    total_mass = data.mass[0]
    mass_sum, moment_sum = 0.0, np.zeros(3)
    for leg in robot.legs:
        # another leg's joints last: the shared pin.Data holds that configuration
        st = leg_statics(robot, leg.name, pose, legs[leg.name])
        first = leg.joint_ids[0]
        assert st.mass == pytest.approx(data.mass[first], rel=1e-12)
        assert st.mass < 0.5 * total_mass
        com = data.oMi[first].act(data.com[first])
        np.testing.assert_allclose(st.com_in_world, com, atol=1e-12)
        np.testing.assert_allclose(
            st.foot_position_in_world, data.oMf[leg.foot_frame_id].translation, atol=1e-12
        )
        np.testing.assert_allclose(st.q_leg, legs[leg.name], atol=0)
        mass_sum += st.mass
        moment_sum += st.mass * st.com_in_world
    trunk = trunk_statics(robot, pose)
    assert trunk.mass == pytest.approx(total_mass - mass_sum, rel=1e-12)
    assert trunk.mass > 0.1 * total_mass
    np.testing.assert_allclose(
        trunk.com_in_world, (total_mass * total_com - moment_sum) / trunk.mass, atol=1e-12
    )
    return pose, trunk


_SOLO12_FEET = {"LF": "FL_FOOT", "RF": "FR_FOOT", "LH": "HL_FOOT", "RH": "HR_FOOT"}


def _solo12_variant(tmp_path, name, edit):
    """solo12's URDF with ``edit(text)`` applied, loaded as a user robot."""
    from robots import catalog, load_urdf

    share = catalog.example_robot_data_dir() / "robots" / "solo_description" / "robots"
    text = (share / "solo12.urdf").read_text()
    path = tmp_path / f"{name}.urdf"
    path.write_text(edit(text))
    return load_urdf(path, _SOLO12_FEET, foot_radius=0.016, name=name)


def test_a_trunk_joint_outside_the_legs_is_placed_by_forward_kinematics(tmp_path):
    """solo12 with a 0.5 kg head on a revolute joint of the base (not in any leg) at
    p = (0.2, 0, 0.05) in the base frame, its CoM at l = (0.05, 0, 0.02) in the head frame, its
    joint limits [0.3, 1.0] rad (so it stands at the clipped neutral 0.3 rad about z). The trunk
    is the base and the head: ``m = m_b + m_h``, ``c = (m_b c_b + m_h (p + Rz(0.3) l)) / m``
    in the base frame (by hand; c_b = 0 for solo12's base), and Pinocchio's subtrees agree."""
    head = """
  <link name="head">
    <inertial>
      <origin rpy="0 0 0" xyz="0.05 0 0.02"/>
      <mass value="0.5"/>
      <inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/>
    </inertial>
  </link>
  <joint name="head_pan" type="revolute">
    <parent link="base_link"/>
    <child link="head"/>
    <origin rpy="0 0 0" xyz="0.2 0 0.05"/>
    <axis xyz="0 0 1"/>
    <limit effort="1" lower="0.3" upper="1.0" velocity="1"/>
  </joint>
</robot>"""
    robot = _solo12_variant(tmp_path, "solo12_head", lambda t: t.replace("</robot>", head))
    from robots.torques import trunk_statics

    model = robot.model
    base = model.inertias[1]
    np.testing.assert_allclose(base.lever, 0.0, atol=1e-12)
    c, s = np.cos(0.3), np.sin(0.3)
    head_com = np.array([0.2, 0.0, 0.05]) + np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ [
        0.05,
        0.0,
        0.02,
    ]
    mass = base.mass + 0.5
    pose, trunk = _assert_statics_are_pinocchio_subtrees(robot)
    assert trunk.mass == pytest.approx(mass, rel=1e-12)
    np.testing.assert_allclose(pose.to_base(trunk.com_in_world), 0.5 * head_com / mass, atol=1e-12)
    standing = trunk_statics(robot, robot.standing_base_pose)
    np.testing.assert_allclose(
        standing.com_in_world, robot.standing_base_pose.to_world(0.5 * head_com / mass), atol=1e-12
    )


def test_a_massless_trunk_has_no_mass_and_its_com_at_the_base_origin(tmp_path):
    """solo12 without its base link's inertial: every kilogram is in the legs, the trunk has
    mass exactly 0 and (the fallback of a massless set) its CoM at the base origin, in world."""
    from robots.torques import trunk_statics

    def no_base_inertial(text):
        start = text.index("<inertial>", text.index('<link name="base_link">'))
        end = text.index("</inertial>", start) + len("</inertial>")
        return text[:start] + text[end:]

    robot = _solo12_variant(tmp_path, "solo12_massless_base", no_base_inertial)
    assert robot.model.inertias[1].mass == 0.0
    pose = BasePose.from_xyz_rpy([0.3, -0.2, 0.25], [0.1, -0.2, 0.3])
    trunk = trunk_statics(robot, pose)
    assert trunk.mass == 0.0
    np.testing.assert_array_equal(trunk.com_in_world.shape, (3,))
    np.testing.assert_allclose(trunk.com_in_world, pose.position, atol=1e-15)
    legs = sum(
        leg_statics(robot, leg.name, pose, robot.q_standing[leg.q_indices]).mass
        for leg in robot.legs
    )
    model, data = robot.model, robot.model.createData()
    pin.centerOfMass(model, data, robot.q_standing)
    assert legs == pytest.approx(data.mass[0], rel=1e-12)


def test_an_empty_body_set_has_no_mass_and_the_fallback_com():
    from robots.torques import _mass_and_com

    robot = load_robot("solo12")
    fallback = np.array([0.1, 0.2, 0.3])
    mass, com = _mass_and_com(robot.model, robot.model.createData(), [], fallback)
    assert mass == 0.0
    np.testing.assert_array_equal(com, fallback)


def test_margins_at_undeclared_small_and_exactly_reached_limits():
    """``margin_j = 1 - |tau_j| / L_j``: a joint with limit 0 or inf declares no limit (margin
    +inf, whatever its torque), a limit below 1 N m is a limit like any other, |tau| = L is
    within it."""
    from robots import JointTorques

    names = ("a", "b", "c", "d", "e")
    result = JointTorques.from_tau(
        names,
        np.array([50.0, 0.4, -2.0, 1.0, -80.0]),
        np.array([0.0, 0.5, 2.0, 4.0, np.inf]),
        np.zeros(6),
    )
    assert result.margin[0] == np.inf and result.margin[4] == np.inf
    np.testing.assert_allclose(result.margin[1:4], [0.2, 0.0, 0.75], atol=1e-15)
    assert result.within_limits and result.worst_joint == "c"
    over = JointTorques.from_tau(
        names[:2], np.array([50.0, 0.6]), np.array([0.0, 0.5]), np.zeros(6)
    )
    assert not over.within_limits and over.worst_joint == "b"
    np.testing.assert_allclose(over.margin[1], -0.2, atol=1e-15)
    none = JointTorques.from_tau(names[:1], np.array([3.0]), np.array([0.0]), np.zeros(6))
    assert none.within_limits and none.worst_joint == "a"
    reached = JointTorques.from_tau(
        names[1:4], np.array([0.4, -2.0, 1.0]), np.array([0.5, 2.0, 4.0]), np.zeros(6)
    )
    assert reached.within_limits  # |tau| = L on joint c: at the limit, not beyond
    assert reached.worst_joint == "c"
    assert reached.by_joint() == {"b": 0.4, "c": -2.0, "d": 1.0}


def test_bad_forces_normals_and_statics_are_named_errors():
    robot = load_robot("solo12")
    q = robot.q_standing
    for bad in ("abc", [0.0, np.nan, 1.0], [np.inf, 0.0, 1.0], [[0.0, 0.0, 1.0]] * 2):
        with pytest.raises(ConfigurationSizeError, match="force of leg LF must be 3"):
            joint_torques(robot, q, {"LF": bad})
    # one normal per leg: two stacked normals for a leg are refused, not read as its first row
    two_normals = {"LF": [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]}
    with pytest.raises(ConfigurationSizeError, match=r"normals must have shape \(1, 3\)"):
        joint_torques(robot, q, {"LF": [0.0, 0.0, 5.0]}, two_normals)
    pose = BasePose(q[:3], q[3:7])
    statics = {leg.name: leg_statics(robot, leg.name, pose, q[leg.q_indices]) for leg in robot.legs}
    with pytest.raises(ConfigurationSizeError, match=r"normals must have shape \(1, 3\)"):
        joint_torques_from_statics(robot, statics, {"LF": [0.0, 0.0, 5.0]}, two_normals)
    del statics["RH"]
    with pytest.raises(ConfigurationSizeError, match="leg_statics is missing leg RH of solo12"):
        joint_torques_from_statics(robot, statics, {"LF": [0.0, 0.0, 5.0]})


def test_statics_torques_have_no_base_rows_and_accept_any_normal_length():
    """``joint_torques_from_statics``: 6 NaN base rows (not available from leg statics); a
    contact Jacobian does not depend on the length of the normal it is given."""
    robot = load_robot("go1")
    q = robot.q_standing
    pose = BasePose(q[:3], q[3:7])
    statics = {leg.name: leg_statics(robot, leg.name, pose, q[leg.q_indices]) for leg in robot.legs}
    result = joint_torques_from_statics(robot, statics, {"LF": [1.0, 2.0, 60.0]}, {"LF": [0, 0, 1]})
    assert result.base_residual.shape == (6,) and np.all(np.isnan(result.base_residual))
    st = statics["LF"]
    normal = np.array([0.2, -0.1, 1.0])
    unit = normal / np.linalg.norm(normal)
    np.testing.assert_allclose(
        st.contact_jacobian(3.0 * normal), st.contact_jacobian(unit), atol=1e-14
    )
    assert not np.allclose(st.contact_jacobian(unit), st.contact_jacobian(None))
    f = np.array([3.0, -2.0, 40.0])
    np.testing.assert_allclose(
        st.joint_torque(f, 3.0 * normal), st.gravity_torque - st.contact_jacobian(unit).T @ f
    )


def test_joint_torques_recompute_the_kinematics_of_each_configuration():
    """Two configurations in turn on the robot's shared pin.Data: each call equals the same call
    on a fresh robot model's data (nothing stale from the previous configuration)."""
    robot = load_robot("solo12")
    rng = np.random.default_rng(35)
    forces = {leg.name: rng.normal(size=3) * 5 + [0, 0, 10] for leg in robot.legs}
    normals = {leg.name: [0.0, 0.1, 1.0] for leg in robot.legs}
    configurations = []
    for shift in (0.0, 0.3):
        legs = {
            leg.name: robot.q_standing[leg.q_indices] + shift + rng.normal(scale=0.1, size=3)
            for leg in robot.legs
        }
        pose = BasePose.from_xyz_rpy([shift, 0.0, 0.25], [0.0, shift, 0.0])
        configurations.append(robot.q_with(pose, **legs))
    expected = []
    for q in configurations:  # the oracle: J_c^T f with a fresh Data for every configuration
        model, data = robot.model, robot.model.createData()
        g = pin.computeGeneralizedGravity(model, data, q)
        tau = np.array(g)
        for leg in robot.legs:
            J = pin.computeFrameJacobian(
                model, data, q, leg.foot_frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
            )
            n = np.array(normals[leg.name]) / np.linalg.norm(normals[leg.name])
            # contact point p - r n: its velocity is v - r (w x n) = v + r [n]x w
            skew = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
            Jc = J[:3] + leg.foot_radius * skew @ J[3:]
            tau -= Jc.T @ forces[leg.name]
        expected.append(tau)
    for _ in range(2):
        for q, tau in zip(configurations, expected, strict=True):
            result = joint_torques(robot, q, forces, normals)
            np.testing.assert_allclose(result.base_residual, tau[:6], atol=1e-10)
            for leg in robot.legs:
                got = [result.by_joint()[j] for j in leg.joint_names]
                np.testing.assert_allclose(got, tau[leg.v_indices], atol=1e-10)


def test_joint_margins_agree_with_the_planner_torque_ratio():
    """One convention for undeclared limits (0 or inf) across the layers: a stance's
    ``JointTorques`` is within its limits exactly when the planner's ``torque_ratio`` is <= 1,
    and ``1 - min(margin)`` is that ratio (seeded random torques; limits drawn from 0, inf and
    0.1-40 N m)."""
    from planner.stance import torque_ratio
    from robots import JointTorques

    rng = np.random.default_rng(17)
    for _ in range(300):
        n = int(rng.integers(1, 7))
        limits = rng.uniform(0.1, 40.0, n)
        kind = rng.integers(0, 3, n)
        limits[kind == 1] = 0.0
        limits[kind == 2] = np.inf
        tau = rng.normal(0.0, 20.0, n)
        names = tuple(f"j{i}" for i in range(n))
        result = JointTorques.from_tau(names, tau, limits, np.zeros(6))
        ratio = torque_ratio(tau, limits)
        assert result.within_limits == (ratio <= 1.0)
        declared = np.isfinite(limits) & (limits > 0.0)
        if declared.any():
            np.testing.assert_allclose(1.0 - np.min(result.margin), ratio, rtol=1e-12)
        else:
            assert ratio == 0.0 and np.all(result.margin == np.inf)
