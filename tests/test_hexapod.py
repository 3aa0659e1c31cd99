"""The hexapod (robots/data/hexapod): its URDF against Pinocchio and hand numbers.

Hand numbers come from the URDF header: leg lengths 52 / 83 / 140 mm, coxa axes at (+-120, +-60)
and (0, +-100) mm with yaw +-45, +-90, +-135 deg, XM430-W350 limits 4.1 N m and 46 rev/min, and
the mass table.  Static feasibility is checked against an independent convex program (cvxpy +
Clarabel: equilibrium, friction cones, |g - J^T F| <= t tau_max, minimal t).
"""

from __future__ import annotations

import math
import re

import cvxpy as cp
import numpy as np
import pinocchio as pin
import pytest

from forcedist.problem import cross_matrix
from robots import (
    BasePose,
    CollisionChecker,
    body_wrench,
    contact_jacobian_in_world,
    contact_points_in_world,
    foot_positions_in_world,
    joint_torques,
    load_robot,
    solve_leg_ik,
)
from robots.catalog import CATALOG, package_data_dir
from robots.ik import leg_chain

LEGS = ("LF", "RF", "LM", "RM", "LH", "RH")
MOUNTS = {  # coxa axis (x, y) m and mounting yaw (deg), base frame
    "LF": (0.120, 0.060, 45.0),
    "RF": (0.120, -0.060, -45.0),
    "LM": (0.0, 0.100, 90.0),
    "RM": (0.0, -0.100, -90.0),
    "LH": (-0.120, 0.060, 135.0),
    "RH": (-0.120, -0.060, -135.0),
}
COXA, FEMUR, TIBIA = 0.052, 0.083, 0.140
EFFORT = 4.1  # N m, XM430-W350 stall torque at 12 V
VELOCITY = 46.0 * 2.0 * math.pi / 60.0  # rad/s, 46 rev/min
TRIPODS = (("LF", "RM", "LH"), ("RF", "LM", "RH"))
MU = 0.8


@pytest.fixture(scope="module")
def robot():
    return load_robot("hexapod")


def _foot_by_hand(leg: str, q_leg) -> np.ndarray:
    """Foot centre in the base frame: mount + Rz(yaw + q1) (r, 0, h) (URDF header formula)."""
    x, y, yaw = MOUNTS[leg]
    q1, q2, q3 = q_leg
    r = COXA + FEMUR * math.cos(q2) + TIBIA * math.cos(q2 + q3)
    h = FEMUR * math.sin(q2) + TIBIA * math.sin(q2 + q3)
    a = math.radians(yaw) + q1
    return np.array([x + r * math.cos(a), y + r * math.sin(a), h])


def test_files_ship_as_package_data(robot):
    assert robot.urdf_path == package_data_dir() / "hexapod" / "hexapod.urdf"
    assert robot.srdf_path == package_data_dir() / "hexapod" / "hexapod.srdf"
    assert CATALOG["hexapod"].source == "stanceplan"
    assert robot.leg_names == LEGS
    assert robot.foot_frames == tuple(f"{leg}_foot" for leg in LEGS)


def _header_mass_table(text: str) -> tuple[list[float], float]:
    """Part masses (kg, times their count) and the stated total from the URDF header table."""
    header = text[: text.index("<robot")]
    rows, total = [], None
    for line in header.splitlines():
        m = re.match(r"\s+(base_link|XX_\w+)\s+(6 x )?\S+\s+([0-9.]+)\s", line)
        if m:
            rows.append(float(m.group(3)) * (6 if m.group(2) else 1))
        t = re.match(r"\s+total\s+([0-9.]+)\s*$", line)
        if t:
            total = float(t.group(1))
    return rows, total


def test_total_mass_is_the_header_table_sum(robot):
    parts, total = _header_mass_table(robot.urdf_path.read_text())
    assert len(parts) == 12  # 5 body rows (6 coxa servos in one), 7 leg parts
    assert total == pytest.approx(sum(parts), abs=1e-9)
    assert robot.mass == pytest.approx(total, abs=1e-9)
    assert robot.mass == pytest.approx(2.3754, abs=1e-9)
    servos = 18 * 0.082
    assert servos / robot.mass == pytest.approx(0.6214, abs=1e-4)  # servos dominate the mass


def _box_inertia(mass, size, centre):
    a, b, c = size
    return (
        mass,
        np.array(centre, float),
        np.diag([b * b + c * c, a * a + c * c, a * a + b * b]) * (mass / 12.0),
    )


def _combined(parts):
    """Mass, CoM and inertia about the CoM of point-placed solid parts (parallel axes)."""
    mass = sum(p[0] for p in parts)
    com = sum(p[0] * p[1] for p in parts) / mass
    inertia = np.zeros((3, 3))
    for m, c, i in parts:
        d = c - com
        inertia += i + m * (d @ d * np.eye(3) - np.outer(d, d))
    return mass, com, inertia


LINK_PARTS = {  # hand copy of the header table, link frames (x along the link)
    "coxa": [
        _box_inertia(0.082, (0.0465, 0.034, 0.0285), (0.040, 0, 0)),
        _box_inertia(0.016, (0.030, 0.034, 0.040), (0.015, 0, 0)),
    ],
    "femur": [
        _box_inertia(0.025, (0.083, 0.040, 0.028), (0.0415, 0, 0)),
        _box_inertia(0.082, (0.0465, 0.034, 0.0285), (0.071, 0, 0)),
    ],
    # the fixed foot link (5 g sphere, r = 10 mm, at x = 0.14) is merged into the tibia body
    "tibia": [
        _box_inertia(0.016, (0.140, 0.010, 0.030), (0.070, 0, 0)),
        _box_inertia(0.010, (0.020, 0.040, 0.030), (0.010, 0, 0)),
        (0.005, np.array([0.140, 0.0, 0.0]), np.eye(3) * 0.4 * 0.005 * 0.010**2),
    ],
}


@pytest.mark.parametrize("link", ["coxa", "femur", "tibia"])
def test_leg_link_inertias_from_the_stated_shapes(robot, link):
    mass, com, inertia = _combined(LINK_PARTS[link])
    for leg in robot.legs:
        j = leg.joint_ids[("coxa", "femur", "tibia").index(link)]
        body = robot.model.inertias[j]
        assert body.mass == pytest.approx(mass, abs=1e-12)
        np.testing.assert_allclose(body.lever, com, atol=1e-9)
        np.testing.assert_allclose(body.inertia, inertia, rtol=1e-5, atol=1e-12)


def test_body_inertia_is_physical(robot):
    body = robot.model.inertias[1]
    assert body.mass == pytest.approx(0.9594, abs=1e-9)
    eig = np.linalg.eigvalsh(body.inertia)
    assert np.all(eig > 0)
    assert eig[2] <= eig[0] + eig[1] + 1e-15  # triangle inequality of a rigid body
    # symmetric layout: CoM on the z axis, products of inertia zero
    np.testing.assert_allclose(body.lever[:2], 0.0, atol=1e-12)
    np.testing.assert_allclose(body.inertia - np.diag(np.diag(body.inertia)), 0.0, atol=1e-12)


def test_joint_limits_and_actuator_limits_as_declared(robot):
    model = robot.model
    for leg in robot.legs:
        assert leg.joint_names == tuple(f"{leg.name}_{j}_joint" for j in ("coxa", "femur", "tibia"))
        np.testing.assert_allclose(leg.lower_limits, np.radians([-70.0, -90.0, -160.0]), atol=1e-6)
        np.testing.assert_allclose(leg.upper_limits, np.radians([70.0, 90.0, 0.0]), atol=1e-6)
        np.testing.assert_array_equal(leg.effort_limits, [EFFORT] * 3)
        np.testing.assert_allclose(model.velocityLimit[leg.v_indices], VELOCITY, atol=1e-4)
        assert leg.foot_radius == 0.010


def test_geometry_is_primitives_the_viewer_draws(robot):
    from planner.scene import robot_visual_parts

    visual, collision = robot.visual_model, robot.collision_model
    # body: plate stack, 6 coxa servos, electronics; per leg: coxa, femur, tibia, foot
    assert visual.ngeoms == collision.ngeoms == 8 + 6 * 4
    parts = robot_visual_parts(visual, robot.model)
    shapes = [p.shape for p in parts]
    assert shapes.count("sphere") == 6 and shapes.count("box") == 26
    assert all(p.source in ("box", "sphere") and p.source_faces == 0 for p in parts)  # no mesh
    feet = [p for p in parts if p.shape == "sphere"]
    assert all(p.dims == (0.010,) for p in feet)
    assert len({p.color for p in parts}) == 4  # frame, servo, foot, board materials


def test_leg_ik_is_closed_form(robot):
    for leg in robot.legs:
        chain = leg_chain(robot, leg)
        assert chain.analytic  # femur and tibia axes parallel
        np.testing.assert_allclose(chain.axes, [[0, 0, 1], [0, -1, 0], [0, -1, 0]], atol=1e-12)


SECOND = {  # a second configuration: coxa swung, femur up/down, tibia bent or straight
    "LF": (0.4, 0.6, -2.2),
    "RF": (-0.3, -0.2, -1.0),
    "LM": (0.0, 1.2, -0.3),
    "RM": (1.1, -1.4, 0.0),
    "LH": (-1.2, 0.1, -2.7),
    "RH": (0.25, 0.35, -1.75),
}


@pytest.mark.parametrize("which", ["standing", "second"])
def test_foot_positions_against_hand_numbers(robot, which):
    pose = BasePose.from_xyz_rpy([0.3, -0.2, 0.15], [0.2, -0.3, 0.9])
    if which == "standing":
        legs = {leg: (0.0, 0.35, -1.75) for leg in LEGS}
        q = robot.q_with(pose)
    else:
        legs = SECOND
        q = robot.q_with(pose, **legs)
    assert robot.within_limits(q)
    feet = foot_positions_in_world(robot, q)
    for i, leg in enumerate(LEGS):
        np.testing.assert_allclose(
            feet[i], pose.to_world(_foot_by_hand(leg, legs[leg])), atol=1e-12
        )


def test_standing_numbers(robot):
    # r = 0.052 + 0.083 cos 0.35 + 0.14 cos(-1.4) = 0.052 + 0.077968 + 0.023795
    # h = 0.083 sin 0.35 + 0.14 sin(-1.4) = 0.028468 - 0.137961
    r = 0.052 + 0.083 * math.cos(0.35) + 0.14 * math.cos(-1.4)
    h = 0.083 * math.sin(0.35) + 0.14 * math.sin(-1.4)
    assert (r, h) == pytest.approx((0.153763, -0.109502), abs=1e-6)
    assert robot.standing_height == pytest.approx(-h + 0.010, abs=1e-12)
    contacts = contact_points_in_world(robot, robot.q_standing)
    np.testing.assert_allclose(contacts[:, 2], 0.0, atol=1e-12)
    lm = contacts[LEGS.index("LM")]
    np.testing.assert_allclose(lm, [0.0, 0.100 + r, 0.0], atol=1e-12)


def test_ik_round_trips_on_random_reachable_targets(robot):
    rng = np.random.default_rng(2024)
    for leg in robot.legs:
        for _ in range(40):
            pose = BasePose.from_xyz_rpy(rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.6, 0.6, 3))
            q_leg = rng.uniform(leg.lower_limits, leg.upper_limits)
            foot = pose.to_world(_foot_by_hand(leg.name, q_leg))
            n = rng.normal(size=3)
            n /= np.linalg.norm(n)
            result = solve_leg_ik(robot, leg, pose, foot - leg.foot_radius * n, n)
            assert result.success, (leg.name, q_leg, result.reason)
            assert np.all(result.q_leg >= leg.lower_limits - 1e-12)
            assert np.all(result.q_leg <= leg.upper_limits + 1e-12)
            reached = pose.to_world(_foot_by_hand(leg.name, result.q_leg))
            assert np.linalg.norm(reached - foot) < 1e-9


def test_srdf_standing_pose_collision_free_and_pairs(robot):
    checker = CollisionChecker(robot)
    assert not checker.check(robot.q_standing).in_collision
    gm = checker.geometry_model
    names = {
        (gm.geometryObjects[a].name, gm.geometryObjects[b].name) for a, b in checker.self_pairs
    }
    frames = {
        (robot.model.frames[gm.geometryObjects[a].parentFrame].name,
         robot.model.frames[gm.geometryObjects[b].parentFrame].name)
        for a, b in checker.self_pairs
    }  # fmt: skip
    for leg in LEGS:  # adjacent links are never paired (SRDF disable_collisions)
        for a, b in (
            ("base_link", f"{leg}_coxa"),
            (f"{leg}_coxa", f"{leg}_femur"),
            (f"{leg}_femur", f"{leg}_tibia"),
        ):
            assert (a, b) not in frames and (b, a) not in frames
    assert names  # everything else is checked, e.g. a tibia against its own coxa, the body
    pairs = {frozenset(p) for p in frames}
    assert frozenset(("LF_coxa", "LF_tibia")) in pairs
    assert frozenset(("base_link", "LF_femur")) in pairs
    assert frozenset(("LF_femur", "LM_femur")) in pairs
    # without the SRDF the joint-adjacent boxes overlap in the standing pose
    gm_all = pin.GeometryModel()
    for obj in robot.collision_model.geometryObjects:
        gm_all.addGeometryObject(pin.GeometryObject(obj))
    gm_all.addAllCollisionPairs()
    assert pin.computeCollisions(
        robot.model, robot.model.createData(), gm_all, gm_all.createData(), robot.q_standing, True
    )


def test_neighbouring_legs_swung_together_collide(robot):
    checker = CollisionChecker(robot)
    q = robot.q_with(None, LF=(1.2, 0.35, -1.75), LM=(-1.2, 0.35, -1.75))
    report = checker.check(q)
    assert report.in_collision
    assert any({a.split("_")[0], b.split("_")[0]} == {"LF", "LM"} for a, b in report.pairs)


def _min_torque_ratio(robot, q, legs):
    """min t s.t. a force distribution balances gravity in the cones with |tau_j| <= t tau_max.

    Independent of forcedist: equilibrium sum F_i = -F_O, sum r_i x F_i = -M_O (base origin,
    world axes), ||F_i - (n . F_i) n|| <= mu n . F_i, tau = g_leg - J_c^T F_i.
    """
    w = body_wrench(robot, q)
    n = np.array([0.0, 0.0, 1.0])
    contacts = contact_points_in_world(robot, q)
    g = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q)
    F = cp.Variable((len(legs), 3))
    t = cp.Variable()
    cons = [cp.sum(F, axis=0) + w.force_in_world == 0]
    moment = w.moment_about_base_in_world
    for i, name in enumerate(legs):
        leg = robot.leg(name)
        moment = moment + cross_matrix(contacts[LEGS.index(name)] - q[:3]) @ F[i]
        fn = F[i] @ n
        cons.append(cp.norm(F[i] - fn * n) <= MU * fn)
        J = contact_jacobian_in_world(robot, q, name, n)[:, leg.v_indices]
        tau = g[leg.v_indices] - J.T @ F[i]
        cons += [tau <= t * leg.effort_limits, -tau <= t * leg.effort_limits]
    cons.append(moment == 0)
    problem = cp.Problem(cp.Minimize(t), cons)
    problem.solve(solver=cp.CLARABEL)
    assert problem.status == cp.OPTIMAL
    return float(t.value), np.array(F.value)


@pytest.mark.parametrize("legs", [LEGS, *TRIPODS], ids=["six", "tripod_a", "tripod_b"])
def test_standing_is_statically_feasible_at_real_torque_limits(robot, legs):
    q = robot.q_standing
    ratio, forces = _min_torque_ratio(robot, q, legs)
    torques = joint_torques(
        robot, q, dict(zip(legs, forces, strict=True)), dict.fromkeys(legs, (0, 0, 1))
    )
    assert np.max(np.abs(torques.base_residual)) < 1e-6 * robot.mass * 9.81
    assert np.max(np.abs(torques.tau) / torques.effort_limits) == pytest.approx(ratio, abs=1e-6)
    assert ratio < 1.0
    if len(legs) == 3:
        # by hand, vertical forces only (statically determinate): the CoM is on the z axis, the
        # two side feet at |y| = 0.1 sin 45 deg... = 0.16873 m carry a, the middle foot at
        # |y| = 0.1 + 0.153763 = 0.253763 m carries b: 2 a 0.16873 = b 0.253763, 2 a + b = W,
        # so b = 0.39932 W on the femur lever 0.083 cos 0.35 + 0.14 cos(-1.4) = 0.101763 m.
        weight = robot.mass * 9.81
        b = weight / (1.0 + 2.0 * 0.253763 / (2.0 * 0.168727))
        assert b / weight == pytest.approx(0.39932, abs=1e-4)
        contacts = contact_points_in_world(robot, q)
        A = np.array([[1.0, 1.0, 1.0], contacts[[LEGS.index(x) for x in legs], 1], [0, 0, 0]])
        A[2] = contacts[[LEGS.index(x) for x in legs], 0]
        fz = np.linalg.solve(A, [weight, 0.0, 0.0])
        assert max(fz) == pytest.approx(b, rel=1e-3)
        vertical = joint_torques(
            robot,
            q,
            {leg: (0.0, 0.0, f) for leg, f in zip(legs, fz, strict=True)},
            dict.fromkeys(legs, (0, 0, 1)),
        )
        worst = np.max(np.abs(vertical.tau) / vertical.effort_limits)
        # the femur torque b * lever minus the moment of the leg's own weight about the femur
        # axis: femur link 0.107 kg with its CoM (0.025 * 0.0415 + 0.082 * 0.071) / 0.107 m out,
        # tibia link + foot 0.031 kg, CoM (0.016 * 0.07 + 0.01 * 0.01 + 0.005 * 0.14) / 0.031 m
        femur_x = (0.025 * 0.0415 + 0.082 * 0.071) / 0.107 * math.cos(0.35)
        tibia_x = 0.083 * math.cos(0.35) + (0.00112 + 0.0001 + 0.0007) / 0.031 * math.cos(1.4)
        own = 9.81 * (0.107 * femur_x + 0.031 * tibia_x)
        assert own == pytest.approx(0.0902, abs=1e-4)
        assert worst == pytest.approx((b * 0.101763 - own) / EFFORT, rel=1e-5)  # 6-digit levers
        assert worst == pytest.approx(0.209, abs=1e-3)
        # friction lets the feet push inward and halves the largest torque ratio
        assert ratio < 0.6 * worst
    # the margin-optimal forcedist forces of the same stance also stay within the limits
    from forcedist import Contact, ContactProblem
    from forcedist.exact import solve_exact

    contacts = contact_points_in_world(robot, q)
    w = body_wrench(robot, q)
    problem = ContactProblem(
        tuple(Contact(contacts[LEGS.index(leg)] - q[:3], (0, 0, 1), MU, name=leg) for leg in legs),
        w.force_in_world,
        w.moment_about_base_in_world,
    )
    solution = solve_exact(problem)
    assert solution.feasible
    optimal = joint_torques(
        robot, q, dict(zip(legs, solution.forces, strict=True)), dict.fromkeys(legs, (0, 0, 1))
    )
    assert optimal.within_limits
    # forcedist with the joint-torque rows of each foot (API.md A): feasible at the real limits
    # and exactly down to the limit scale t* that the independent program found
    for scale, stands in ((1.0, True), (1.02 * ratio, True), (0.98 * ratio, False)):
        limited = _with_torque_rows(robot, q, problem, legs, scale)
        result = solve_exact(limited)
        assert result.feasible is stands, scale
        if stands:
            tau = joint_torques(
                robot,
                q,
                dict(zip(legs, result.forces, strict=True)),
                dict.fromkeys(legs, (0, 0, 1)),
            )
            assert np.all(np.abs(tau.tau) <= scale * tau.effort_limits + 1e-6)


def _torque_rows(robot, q, leg, normal, scale=1.0):
    """Rows (G, b) with G F <= b  <=>  |g_j - J_j . F| <= scale tau_max_j on the leg's joints
    (J: contact-point Jacobian, world axes; API.md A)."""
    spec = robot.leg(leg)
    J = contact_jacobian_in_world(robot, q, leg, normal)[:, spec.v_indices]
    g = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q)[spec.v_indices]
    limit = scale * spec.effort_limits
    return np.vstack([J.T, -J.T]), np.concatenate([limit + g, limit - g])


def _with_torque_rows(robot, q, problem, legs, scale=1.0):
    """The problem with each foot contact's torque rows (cables and other contacts unchanged)."""
    from forcedist import Contact, ContactProblem

    contacts = []
    for contact in problem.contacts:
        if contact.name in legs:
            G, b = _torque_rows(robot, q, contact.name, contact.normal, scale)
            contact = Contact(
                contact.position, contact.normal, contact.mu, contact.priority,
                contact.max_force, contact.name, limit_matrix=G, limit_bounds=b,
            )  # fmt: skip
        contacts.append(contact)
    return ContactProblem(tuple(contacts), problem.force, problem.moment)


# -- climbing groundwork: a tethered 65 degree slope, a vertical wall with holds -----------------

SLOPE = math.radians(65.0)
SLOPE_MU = 0.7


def _on_slope(robot):
    """The standing hexapod on a plane through the origin inclined 65 deg (rising along +x),
    base aligned with it; contacts, normal, slope direction, configuration."""
    n = np.array([-math.sin(SLOPE), 0.0, math.cos(SLOPE)])
    up = np.array([math.cos(SLOPE), 0.0, math.sin(SLOPE)])
    pose = BasePose.from_xyz_rpy(robot.standing_height * n, (0.0, -SLOPE, 0.0))
    q = robot.q_with(pose)
    contacts = foot_positions_in_world(robot, q) - 0.010 * n
    np.testing.assert_allclose(contacts @ n, 0.0, atol=1e-12)  # feet on the slope
    return contacts, n, up, q


def _slope_problem(robot, q, contacts, n, cable=None):
    from forcedist import Contact, ContactProblem

    w = body_wrench(robot, q)
    items = [
        Contact(c - q[:3], n, SLOPE_MU, name=leg) for c, leg in zip(contacts, LEGS, strict=True)
    ]
    if cable is not None:
        point, direction, tension = cable
        items.append(Contact(point - q[:3], direction, 0.0, max_force=tension, name="rope"))
    return ContactProblem(tuple(items), w.force_in_world, w.moment_about_base_in_world)


def _cvxpy_feasible(robot, q, contacts, n, cable=None):
    """Independent program: cones, the cable as a ray F = T d (0 <= T <= T_max), torque limits."""
    w = body_wrench(robot, q)
    g = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q)
    F = cp.Variable((6, 3))
    t = cp.Variable()
    total, moment = w.force_in_world + cp.sum(F, axis=0), w.moment_about_base_in_world
    cons = []
    for i, leg in enumerate(robot.legs):
        r = contacts[i] - q[:3]
        moment = moment + cross_matrix(r) @ F[i]  # r x F_i
        fn = F[i] @ n
        cons.append(cp.norm(F[i] - fn * n) <= SLOPE_MU * fn)
        J = contact_jacobian_in_world(robot, q, leg.name, n)[:, leg.v_indices]
        tau = g[leg.v_indices] - J.T @ F[i]
        cons += [tau <= t * leg.effort_limits, -tau <= t * leg.effort_limits]
    if cable is not None:
        point, direction, tension = cable
        pull = cp.Variable(nonneg=True)
        total = total + pull * direction
        moment = moment + np.cross(point - q[:3], direction) * pull
        cons.append(pull <= tension)
    problem = cp.Problem(cp.Minimize(t), [*cons, total == 0, moment == 0])
    problem.solve(solver=cp.CLARABEL)
    if problem.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
        return math.inf
    assert problem.status == cp.OPTIMAL, problem.status
    return float(t.value)


def test_steep_slope_stands_only_with_its_tether(robot):
    from forcedist.exact import solve_exact

    contacts, n, up, q = _on_slope(robot)
    # feet alone: every normal is n, so the total contact force (= the weight, vertical) would
    # have to lie in one cone of half-angle atan(0.7) = 35 deg about n, 65 deg from vertical
    assert math.tan(SLOPE) > SLOPE_MU
    assert not solve_exact(_slope_problem(robot, q, contacts, n)).feasible
    assert _cvxpy_feasible(robot, q, contacts, n) == math.inf
    # a rope parallel to the slope from a point 3 cm above the base origin: then the feet carry
    # N = W cos 65 and the rope must take what friction cannot, T >= W (sin 65 - 0.7 cos 65)
    weight = robot.mass * 9.81
    least = weight * (math.sin(SLOPE) - SLOPE_MU * math.cos(SLOPE))
    assert least == pytest.approx(14.23, abs=0.01)
    point = q[:3] + 0.03 * n
    for tension, stands in ((1.02 * least, True), (0.98 * least, False)):
        cable = (point, up, tension)
        assert solve_exact(_slope_problem(robot, q, contacts, n, cable)).feasible is stands
        assert (_cvxpy_feasible(robot, q, contacts, n, cable) <= 1.0) is stands
    # with 40 N allowed the rope takes the whole downhill pull: no friction needed (s* = 0)
    result = solve_exact(_slope_problem(robot, q, contacts, n, (point, up, 40.0)))
    assert result.feasible and result.opening_scale == pytest.approx(0.0, abs=1e-9)
    rope = result.forces[-1]
    assert np.linalg.norm(np.cross(rope, up)) < 1e-9 and rope @ up > 0  # along the cable
    assert rope @ up == pytest.approx(weight * math.sin(SLOPE), rel=1e-6)
    feet = {leg: result.forces[i] for i, leg in enumerate(LEGS)}
    torques = joint_torques(robot, q, feet, dict.fromkeys(LEGS, n))
    assert torques.within_limits
    assert np.max(np.abs(torques.tau) / torques.effort_limits) < 0.1
    assert _cvxpy_feasible(robot, q, contacts, n, (point, up, 40.0)) < 0.05
    limited = _with_torque_rows(
        robot, q, _slope_problem(robot, q, contacts, n, (point, up, 40.0)), LEGS
    )
    assert solve_exact(limited).feasible


WALL_QUAT = (math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0)  # base x up the wall, base z off it


def _wall_holds():
    """Six 3 x 6 x 3 cm holds on the wall x = 0 under the feet of a base 9.5 cm off the wall at
    height 0.5 m (rows every 0.2287 / 3 m); front and middle feet on hold tops (8 mm from the
    front edge), hind feet on hold fronts. Returns {leg: (point, normal)} and terrain meshes."""
    from scenarios import primitives

    pitch = 0.2287 / 3.0
    column = {"LF": -0.1687, "RF": 0.1687, "LM": -0.2538, "RM": 0.2538, "LH": -0.1687, "RH": 0.1687}
    row = {"LF": 7, "RF": 7, "LM": 4, "RM": 4, "LH": 1, "RH": 1}
    meshes = [primitives.box("wall", 0.3, size=(0.1, 1.4, 2.0), center=(-0.05, 0.0, 1.0))]
    holds = {}
    for leg in LEGS:
        centre = np.array([0.015, column[leg], 0.2 + row[leg] * pitch - 0.015])
        meshes.append(primitives.box(f"hold_{leg}", 0.8, size=(0.03, 0.06, 0.03), center=centre))
        if leg in ("LH", "RH"):
            holds[leg] = (centre + np.array([0.015, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]))
        else:
            holds[leg] = (centre + np.array([0.007, 0.0, 0.015]), np.array([0.0, 0.0, 1.0]))
    terrain = [(s.name, np.array(s.mesh.vertices), np.array(s.mesh.faces)) for s in meshes]
    return holds, terrain


@pytest.mark.parametrize("lifted", [None, "LF", "LM", "LH"])
def test_wall_with_holds_at_real_torque_limits(robot, lifted):
    from forcedist import Contact, ContactProblem
    from forcedist.exact import solve_exact
    from robots import solve_stance_ik

    holds, terrain = _wall_holds()
    legs = tuple(leg for leg in LEGS if leg != lifted)
    pose = BasePose(np.array([0.095, 0.0, 0.5]), WALL_QUAT)
    np.testing.assert_allclose(pose.rotation, [[0, 0, 1], [0, -1, 0], [1, 0, 0]], atol=1e-12)
    q_init = robot.q_standing.copy()
    if lifted:
        q_init[robot.leg(lifted).q_indices] = (0.0, 0.9, -1.9)  # swing foot off the wall
    ik = solve_stance_ik(robot, pose, {leg: holds[leg] for leg in legs}, q_init=q_init)
    assert ik.success, ik.failed_leg
    q = ik.q
    report = CollisionChecker(robot, terrain).check(q, contact_legs=legs)
    assert not report.in_collision, report.pairs
    w = body_wrench(robot, q)
    problem = ContactProblem(
        tuple(Contact(holds[leg][0] - q[:3], holds[leg][1], 0.8, name=leg) for leg in legs),
        w.force_in_world,
        w.moment_about_base_in_world,
    )
    result = solve_exact(problem)
    assert result.feasible
    assert 0.2 < result.opening_scale < 0.45  # margins >= 0.55 on 3 cm holds
    forces = {leg: result.forces[i] for i, leg in enumerate(legs)}
    torques = joint_torques(robot, q, forces, {leg: holds[leg][1] for leg in legs})
    assert np.max(np.abs(torques.base_residual)) < 1e-6 * robot.mass * 9.81
    assert torques.within_limits
    ratio = np.max(np.abs(torques.tau) / torques.effort_limits)
    assert 0.2 < ratio < 0.4  # an AX-12A (1.5 N m) leg would be at 0.55 - 1.1 of its limit
    # under the torque rows of an AX-12A (1.5 N m), the margin-optimal forces change but exist
    ax12 = _with_torque_rows(robot, q, problem, legs, 1.5 / EFFORT)
    weak = solve_exact(ax12)
    assert weak.feasible and weak.opening_scale >= result.opening_scale - 1e-6
