"""Stance evaluation: IK, collision, Pinocchio wrench, exact forces, torques (planner.stance).

Oracles: equilibrium residuals, cone membership at the claimed margins, Pinocchio's centre of mass
and generalized gravity computed here independently, and the flat-ground fact that a three-leg
stance stands iff the centre of mass projects inside its support triangle.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pinocchio as pin
import pytest

import robots
from forcedist import ContactProblem
from forcedist.exact import solve_exact
from planner.errors import UnknownLegError
from planner.stance import Stance, StanceEvaluator
from scenarios import load_scenario


@pytest.fixture(scope="module")
def flat():
    return load_scenario("flat")


@pytest.fixture(scope="module")
def incline():
    return load_scenario("incline")


@pytest.fixture(scope="module")
def hexapod_flat():
    """The hexapod standing on a flat plane (no shipped scenario has one)."""
    from scenarios.scenario import parse_scenario

    return parse_scenario(
        {
            "robot": {"name": "hexapod"},
            "surfaces": [{"name": "ground", "type": "plane", "mu": 0.8, "size": [3.0, 3.0]}],
            "start": {"position": [0.0, 0.0], "footholds": "auto"},
            "goal": {"position": [0.3, 0.0, 0.2], "tolerance": 0.05},
        }
    )


def _start_stance(scenario, drop=()):
    contacts = {leg: f for leg, f in scenario.start.footholds.items() if leg not in drop}
    return Stance(scenario.start.base_pose, contacts)


def _independent_checks(robot, ev, tol_force=1e-6):
    """Check an evaluation against Pinocchio and the equilibrium/cone conditions."""
    model = robot.model
    data = model.createData()
    q = ev.q
    # wrench = gravity at Pinocchio's CoM, moment about the base origin
    com = pin.centerOfMass(model, data, q)
    mass = pin.computeTotalMass(model)
    g = np.array([0.0, 0.0, -9.81])
    np.testing.assert_allclose(ev.wrench_force_in_world, mass * g, atol=1e-9)
    np.testing.assert_allclose(
        ev.wrench_moment_about_base_in_world, np.cross(com - q[:3], mass * g), atol=1e-9
    )
    # the feet are on their contact points: foot frame = contact + r n
    pin.framesForwardKinematics(model, data, q)
    for i, leg_name in enumerate(ev.legs):
        leg = robot.leg(leg_name)
        foot = data.oMf[leg.foot_frame_id].translation
        expected = ev.contact_points_in_world[i] + leg.foot_radius * ev.normals[i]
        np.testing.assert_allclose(foot, expected, atol=1e-6)
    if ev.forces_in_world is None:
        return
    F = ev.forces_in_world
    r = ev.contact_points_in_world - q[:3]
    scale = float(np.linalg.norm(ev.wrench_force_in_world))
    np.testing.assert_allclose(
        F.sum(axis=0) + ev.wrench_force_in_world, 0.0, atol=tol_force * scale
    )
    np.testing.assert_allclose(
        np.cross(r, F).sum(axis=0) + ev.wrench_moment_about_base_in_world,
        0.0,
        atol=tol_force * scale,
    )
    # forces inside their cones opened to the claimed margins (Eq. 24: phi* = (1 - N) phi)
    for i in range(len(ev.legs)):
        n = ev.normals[i]
        normal = float(F[i] @ n)
        assert normal > 0.0
        angle = math.atan2(float(np.linalg.norm(F[i] - normal * n)), normal)
        assert angle <= (1.0 - ev.margins[i]) * math.atan(ev.mu[i]) + 1e-6
    # torques tau = g(q) - sum J_i^T F_i, computed here with Pinocchio
    tau = pin.computeGeneralizedGravity(model, data, q).copy()
    pin.computeJointJacobians(model, data, q)
    for i, leg_name in enumerate(ev.legs):
        leg = robot.leg(leg_name)
        J = pin.getFrameJacobian(model, data, leg.foot_frame_id, pin.LOCAL_WORLD_ALIGNED)
        # the force acts at the contact point c = p - r n fixed on the foot: J_c = J + r [n]x J_w
        Jc = J[:3] + leg.foot_radius * np.cross(ev.normals[i], J[3:].T).T
        tau -= Jc.T @ F[i]
    for name, value in zip(ev.torques.names, ev.torques.tau, strict=True):
        idx_v = model.joints[model.getJointId(name)].idx_v
        assert value == pytest.approx(tau[idx_v], abs=1e-6 * max(1.0, abs(tau[idx_v])))


def test_start_stance_of_flat_stands(flat):
    evaluator = StanceEvaluator.from_scenario(flat)
    ev = evaluator.evaluate(_start_stance(flat))
    assert ev.ok, ev.reason
    assert ev.reason is None
    assert ev.legs == flat.robot.leg_names
    assert ev.feasible and ev.reachable and ev.torques.within_limits
    # flat ground, vertical gravity, CoM inside the support polygon: vertical forces, cones closed
    assert ev.min_margin == pytest.approx(1.0, abs=1e-6)
    _independent_checks(flat.robot, ev)


def test_three_leg_stances_on_incline(incline):
    evaluator = StanceEvaluator.from_scenario(incline)
    compared = 0
    for swing in incline.robot.leg_names:
        ev = evaluator.evaluate(_start_stance(incline, drop=(swing,)))
        assert len(ev.legs) == 3 and swing not in ev.legs
        _independent_checks(incline.robot, ev)
        if ev.feasible:
            compared += 1
            # same answer as forcedist on the evaluation's own problem (base origin, world axes)
            direct = solve_exact(ev.problem(), opening="angle")
            assert direct.feasible
            np.testing.assert_allclose(direct.margins, ev.margins, atol=1e-6)
            assert ev.opening_scale == pytest.approx(direct.opening_scale, abs=1e-6)
    assert compared >= 2  # lifting a hind leg on the ramp leaves a stance that stands


def test_flat_three_leg_feasible_iff_com_inside_triangle(flat):
    """On flat ground a three-leg stance stands iff the CoM projects inside the triangle."""
    robot = flat.robot
    evaluator = StanceEvaluator.from_scenario(flat, check_collisions=False)
    start = flat.start.base_pose
    feet = {leg: f for leg, f in flat.start.footholds.items()}
    swing = robot.leg_names[0]
    support = [leg for leg in robot.leg_names if leg != swing]
    tri = np.array([feet[leg].position[:2] for leg in support])
    seen, edges = set(), set()
    stances, evaluations = [], []
    for dx in np.linspace(-0.08, 0.08, 5):
        for dy in np.linspace(-0.08, 0.08, 5):
            pose = robots.BasePose(start.position + np.array([dx, dy, 0.0]), start.quaternion)
            stances.append(Stance(pose, {leg: feet[leg] for leg in support}))
            ev = evaluator.evaluate(stances[-1])
            evaluations.append(ev)
            if not ev.reachable:
                continue
            c = ev.com_in_world[:2]
            inside = _inside(tri, c)
            distance = _edge_distance(tri, c)
            if distance < 2e-3:
                continue  # too close to an edge to call
            assert ev.feasible == inside, (dx, dy, ev.reason)
            if inside:
                assert ev.min_margin == pytest.approx(1.0, abs=1e-6)
                # the CoM margin is the distance to the triangle's nearest edge (1e-4 m bracket)
                assert ev.com_margin == pytest.approx(distance, abs=1e-4)
                assert ev.com_margin_result.distance <= distance + 1e-9
                assert distance <= ev.com_margin_result.upper + 1e-9
            else:
                # vertical normals: the stance tips over the first edge (contacts (0, 1), (1, 2),
                # (2, 0)) whose line has the CoM on the far side from the third contact
                p = [feet[leg].position[:2] for leg in ev.legs]
                edge = next(
                    e
                    for e, (i, j, m) in enumerate(((0, 1, 2), (1, 2, 0), (2, 0, 1)))
                    if _side(p[i], p[j], c) * _side(p[i], p[j], p[m]) < 0
                )
                pair = f"{ev.legs[edge]}-{ev.legs[(edge + 1) % 3]}"
                assert ev.reason == f"no force solution (tips over the edge {pair})"
                assert ev.com_margin is None
                # its proof: the edge-moment certificate naming the same two contacts
                assert ev.distribution.method == "edge-moment" and not ev.distribution.feasible
                certificate = ev.distribution.extras["certificate"]
                assert certificate == {"kind": "edge_moment", "edge": pair.split("-")}
                edges.add(edge)
            seen.add(inside)
    assert seen == {True, False}
    assert 0 in edges  # the edge between the first two contacts (towards the lifted leg)
    # evaluate_many's batch finds the same edges and gives the same reasons and certificates
    for one, batch in zip(evaluations, evaluator.evaluate_many(stances), strict=True):
        assert (batch.ok, batch.reason) == (one.ok, one.reason)
        if one.reason is not None and "tips over" in one.reason:
            assert batch.distribution.method == one.distribution.method == "edge-moment"
            assert batch.distribution.extras == one.distribution.extras
            a, b = one.reason.split("edge ")[1].rstrip(")").split("-")
            assert one.distribution.extras["certificate"] == {"kind": "edge_moment", "edge": [a, b]}


def _inside(tri, c):
    signs = []
    for i in range(3):
        a, b = tri[i], tri[(i + 1) % 3]
        signs.append((b - a)[0] * (c - a)[1] - (b - a)[1] * (c - a)[0])
    return all(s > 0 for s in signs) or all(s < 0 for s in signs)


def _side(a, b, x):
    """The z component of (b - a) x (x - a): > 0 when x is left of the line a -> b."""
    return (b[0] - a[0]) * (x[1] - a[1]) - (b[1] - a[1]) * (x[0] - a[0])


def _edge_distance(tri, c):
    best = np.inf
    for i in range(3):
        a, b = tri[i], tri[(i + 1) % 3]
        t = np.clip((c - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        best = min(best, float(np.linalg.norm(a + t * (b - a) - c)))
    return best


def test_unreachable_leg_is_the_first_reason(flat):
    evaluator = StanceEvaluator.from_scenario(flat)
    stance = _start_stance(flat)
    leg = flat.robot.leg_names[1]
    ev = evaluator.evaluate(_moved_foothold(stance, leg, [1.0, 0.0, 0.0]))
    assert not ev.ok and not ev.reachable
    assert ev.reason.startswith(f"leg {leg} unreachable (residual ")
    assert ev.forces_in_world is None and ev.min_margin == -math.inf


def test_torque_limit_reason_when_checked_after_the_forces(flat):
    robot = flat.robot
    # solo12's real limit is 2.7 N m: 150 N of payload overloads a knee (~5 N m)
    payload = robots.Payload(np.array([0.0, 0.0, -150.0]), np.zeros(3))
    after = StanceEvaluator.from_scenario(flat, payload=payload, torque_limits=False)
    ev = after.evaluate(_start_stance(flat))
    assert ev.feasible and not ev.ok
    assert ev.reason.startswith("torque limit at joint ")
    assert not ev.torques.within_limits
    assert ev.torques.worst_joint in ev.reason
    # with the limits inside the force distribution no force solution exists at all
    inside = StanceEvaluator.from_scenario(flat, payload=payload)
    ev = inside.evaluate(_start_stance(flat))
    assert not ev.feasible and ev.reason == "no force solution"
    assert max(float(np.max(leg.effort_limits)) for leg in robot.legs) == pytest.approx(2.7)


def _cvxpy_opening_scale(robot, ev, tau_max, tol=1e-7):
    """s* of the stance by bisection over cvxpy + Clarabel feasibility problems: equilibrium,
    the cones opened to phi_i min(1, s) (Eq. 15, equal priorities) and |g_l - J_l^T F_i| <=
    tau_max on every joint of each contact leg, with g_l and J_l from robots.leg_statics."""
    import cvxpy as cp  # a test dependency: missing fails, never skips

    k = len(ev.legs)
    o = ev.base_position_in_world
    pose = robots.BasePose.from_q(ev.q)
    F = cp.Variable((k, 3))
    slack = cp.Variable()
    tan = cp.Parameter(k, nonneg=True)
    constraints = [cp.sum(F, axis=0) + ev.wrench_force_in_world == 0, slack <= 1.0]
    moment = ev.wrench_moment_about_base_in_world
    for i, leg in enumerate(ev.legs):
        r = ev.contact_points_in_world[i] - o
        n = ev.normals[i]
        moment = moment + np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]]) @ F[i]
        normal = n @ F[i]
        constraints.append(cp.norm(F[i] - normal * n) + slack <= tan[i] * normal)
        spec = robot.leg(leg)
        statics = robots.leg_statics(robot, spec, pose, ev.q[spec.q_indices])
        J = statics.contact_jacobian(n)
        constraints.append(cp.abs(statics.gravity_torque - J.T @ F[i]) <= tau_max)
    constraints.append(moment == 0)
    # the largest uniform slack of the opened cones: a solution exists at s iff it is >= 0
    problem = cp.Problem(cp.Maximize(slack), constraints)
    phi = np.arctan(ev.mu)

    def feasible(s: float) -> bool:
        tan.value = np.tan(phi * min(1.0, s))
        problem.solve(solver=cp.CLARABEL)
        return problem.status in ("optimal", "optimal_inaccurate") and slack.value >= -1e-9

    lo, hi = 0.0, 1.0
    assert feasible(hi)
    if feasible(lo):
        return 0.0
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if feasible(mid) else (mid, hi)
    return hi


def test_torque_limits_bind_and_change_the_optimum(flat):
    """80 N of payload on solo12's start stance: the margin-optimal vertical forces (s* = 0)
    need 3.0 N m at a knee; inside the 2.7 N m limits the optimum opens the cones (s* > 0), the
    knee at its limit, and s* equals an independent cvxpy + Clarabel bisection with the torque
    constraints written as |g - J^T F| <= tau_max."""
    robot = flat.robot
    payload = robots.Payload(np.array([0.0, 0.0, -80.0]), np.zeros(3))
    stance = _start_stance(flat)
    free = StanceEvaluator.from_scenario(flat, payload=payload, torque_limits=False)
    unlimited = free.evaluate(stance)
    assert unlimited.opening_scale == pytest.approx(0.0, abs=1e-9)
    assert unlimited.reason.startswith("torque limit at joint")
    limited = StanceEvaluator.from_scenario(flat, payload=payload).evaluate(stance)
    assert limited.ok, limited.reason
    tau = np.abs(limited.torques.tau)
    assert np.all(tau <= 2.7 * (1 + 1e-6))
    assert np.max(tau) == pytest.approx(2.7, rel=1e-6)  # the limit binds
    assert limited.opening_scale > 0.05
    residual = limited.problem().residual(limited.forces_in_world)
    assert np.max(np.abs(residual)) < 1e-6 * 104.5  # equilibrium with the payload (N, N m)
    oracle = _cvxpy_opening_scale(robot, limited, 2.7)
    assert limited.opening_scale == pytest.approx(oracle, abs=1e-5)
    # the batched path (evaluate_many: foothold maps, the search) keeps the same binding rows,
    # also beside a stance whose legs have other rows (three legs: the fourth lifted)
    evaluator = StanceEvaluator.from_scenario(flat, payload=payload)
    three = _start_stance(flat, drop=(robot.leg_names[0],))
    batch = evaluator.evaluate_many([stance, three, stance])
    for one in (batch[0], batch[2]):
        assert one.ok and one.opening_scale == pytest.approx(limited.opening_scale, abs=1e-7)
        assert np.max(np.abs(one.torques.tau)) == pytest.approx(2.7, rel=1e-6)
    alone = evaluator.evaluate(three)
    assert batch[1].feasible == alone.feasible and batch[1].reason == alone.reason


def test_margin_threshold_reason(incline):
    evaluator = StanceEvaluator.from_scenario(incline, margin_threshold=0.999999)
    ev = evaluator.evaluate(_start_stance(incline))
    assert ev.feasible and ev.min_margin < 0.999999
    assert ev.reason.startswith("margin ") and "below threshold" in ev.reason


def test_collision_is_reported(flat):
    """A base lowered onto the ground collides (the feet stay on their footholds)."""
    evaluator = StanceEvaluator.from_scenario(flat)
    stance = _start_stance(flat)
    for height in np.linspace(0.02, 0.12, 6):
        pose = robots.BasePose(
            np.array([*stance.base_pose.position[:2], height]), stance.base_pose.quaternion
        )
        ev = evaluator.evaluate(Stance(pose, stance.contacts))
        if ev.reachable:
            break
    else:
        pytest.fail("no low base pose is reachable: the collision check is not exercised")
    assert ev.collision_pairs, "a base this low must touch the ground"
    first = ev.collision_pairs[0]
    assert ev.reason == f"collision between {first[0]} and {first[1]}"
    unchecked = StanceEvaluator.from_scenario(flat, check_collisions=False).evaluate(
        Stance(pose, stance.contacts)
    )
    assert not unchecked.collision_pairs


def test_unknown_leg_and_json(flat):
    evaluator = StanceEvaluator.from_scenario(flat)
    stance = _start_stance(flat)
    bad = dict(stance.contacts)
    bad["XX"] = next(iter(bad.values()))
    with pytest.raises(UnknownLegError, match="XX"):
        evaluator.evaluate(Stance(stance.base_pose, bad))
    data = evaluator.evaluate(stance).to_dict()
    assert set(data["contacts"][0]) == {"leg", "position", "normal", "mu", "priority"}
    o = np.asarray(stance.base_pose.position)
    # the moment is about the world origin: M_W = M_O + o x F
    ev = evaluator.evaluate(stance)
    np.testing.assert_allclose(
        data["wrench"]["moment"],
        ev.wrench_moment_about_base_in_world + np.cross(o, ev.wrench_force_in_world),
    )


def test_priorities_come_from_the_scenario(incline):
    evaluator = StanceEvaluator.from_scenario(incline)
    ev = evaluator.evaluate(_start_stance(incline))
    expected = [incline.settings.priorities.get(leg, 1.0) for leg in ev.legs]
    np.testing.assert_allclose(ev.priorities, expected)


def _leaning_three_leg_stance(scenario):
    """The start without its first leg, the base shifted towards the support triangle (0.6 of
    the way from the four feet's centre to the three's) so the three-leg stance stands."""
    feet = dict(scenario.start.footholds)
    support = {leg: feet[leg] for leg in scenario.robot.leg_names[1:]}
    start = scenario.start.base_pose
    centre = np.mean([f.position for f in support.values()], axis=0)
    shift = 0.6 * (centre - np.mean([f.position for f in feet.values()], axis=0))
    pose = robots.BasePose(start.position + shift * np.array([1.0, 1.0, 0.0]), start.quaternion)
    return Stance(pose, support)


def test_com_margin_threshold_verdict(flat):
    """The CoM margin threshold: exact and threshold modes give the same verdict on either
    side of a stance's CoM margin, with the reason naming it."""
    robot = flat.robot
    stance = _leaning_three_leg_stance(flat)
    exact = StanceEvaluator.from_scenario(flat, check_collisions=False, min_com_margin=0.0)
    ev = exact.evaluate(stance)
    assert ev.ok and ev.com_margin > 0.01
    for factor, expected in ((0.9, True), (1.1, False)):
        threshold = factor * ev.com_margin
        for mode in ("exact", "capped", "threshold"):
            judge = StanceEvaluator.from_scenario(
                flat, check_collisions=False, min_com_margin=threshold, com_margin=mode
            )
            verdict = judge.evaluate(stance)
            assert verdict.ok == expected, (mode, factor, verdict.reason)
            if not expected:
                assert verdict.reason.startswith("CoM margin")
                assert f"{threshold * 1000:.1f} mm" in verdict.reason
            assert (verdict.com_margin is None) == (mode == "threshold")
            if mode == "capped":  # exact below the cap (twice the threshold)
                if ev.com_margin < judge.com_margin_cap:
                    assert verdict.com_margin == pytest.approx(ev.com_margin, abs=1e-4)
                else:
                    assert judge.com_margin_cap <= verdict.com_margin <= ev.com_margin + 1e-9
    # evaluate_many batches the same test and gives the same verdicts
    judge = StanceEvaluator.from_scenario(
        flat, check_collisions=False, min_com_margin=1.1 * ev.com_margin, com_margin="threshold"
    )
    many = judge.evaluate_many([stance, _start_stance(flat)])
    assert not many[0].ok and many[1].ok
    # the exact value on request, and the plan-state fields
    filled = judge.with_com_margins(many)
    assert filled[0].com_margin == pytest.approx(ev.com_margin, abs=1e-9)
    fields = judge.plan_fields(filled[1])
    assert set(fields["torques"]) == set(robot.leg_names)
    tau = robots.joint_torques(
        robot,
        filled[1].q,
        dict(zip(filled[1].legs, filled[1].forces_in_world, strict=True)),
        dict(zip(filled[1].legs, filled[1].normals, strict=True)),
    )
    np.testing.assert_allclose(np.concatenate(list(fields["torques"].values())), tau.tau, atol=1e-9)
    assert fields["torque_ratio"] == pytest.approx(
        float(np.max(np.abs(tau.tau) / tau.effort_limits))
    )


def test_capped_com_margins_fill_every_contact_count_group(flat):
    """com_margins batches stances by contact count; a group whose stances all clear the cap by
    the closed-form bound (no solver) must not end the loop: the next group gets its margins
    too, each a certified lower bound: cap <= capped <= exact."""
    three = _leaning_three_leg_stance(flat)
    four = _start_stance(flat)
    evaluator = StanceEvaluator.from_scenario(flat, check_collisions=False, min_com_margin=0.0)
    evals = evaluator.evaluate_many([three, four])
    assert all(e.feasible for e in evals)
    exact = evaluator.com_margins(evals)
    assert all(m is not None and m.distance > 0.01 for m in exact)
    # a cap below the three-leg stance's bound: its group is done without a solve
    cap = 1e-6
    capped = evaluator.com_margins(evals, cap=cap)
    assert [m is not None for m in capped] == [True, True]
    for c, e in zip(capped, exact, strict=True):
        assert c.distance >= cap and c.distance <= e.distance + 1e-9
        assert c.direction_in_world.shape == e.direction_in_world.shape == (3,)
    # the three-leg stance's closed-form answer: rho itself, no upper bound, no supporting line,
    # no program, no solver call; a cap equal to rho is still reached by it (rho >= cap)
    closed = capped[0]
    assert closed.upper == math.inf and closed.bounded is False
    assert closed.programs == 0 and closed.calls == 0
    np.testing.assert_array_equal(closed.direction_in_world, np.zeros(3))
    (again,) = evaluator.com_margins(evals[:1], cap=closed.distance)
    assert again.distance == closed.distance and again.upper == math.inf and again.calls == 0


def test_com_margin_settings_are_checked(flat):
    from planner.errors import StanceFormatError

    with pytest.raises(StanceFormatError, match="min_com_margin"):
        StanceEvaluator.from_scenario(flat, min_com_margin=-0.01)
    with pytest.raises(StanceFormatError, match="com_margin must be one of"):
        StanceEvaluator.from_scenario(flat, com_margin="fast")
    with pytest.raises(StanceFormatError, match="cannot check"):
        StanceEvaluator.from_scenario(flat, com_margin="off", min_com_margin=0.01)
    for bad in (0.0, -5.0, float("nan"), float("inf")):
        with pytest.raises(StanceFormatError, match="max_normal_force must be > 0 N, got"):
            StanceEvaluator.from_scenario(flat, max_normal_force=bad)
        with pytest.raises(StanceFormatError, match=r"com_margin_cap must be > 0 m, got"):
            StanceEvaluator.from_scenario(flat, com_margin="capped", com_margin_cap=bad)
    with pytest.raises(StanceFormatError, match=r"com_margin_cap must be a distance in m"):
        StanceEvaluator.from_scenario(flat, com_margin="capped", com_margin_cap="2 cm")
    assert StanceEvaluator.from_scenario(flat, com_margin_cap=0.003).com_margin_cap == 0.003
    # any positive finite cap is one, also below 1 N
    assert StanceEvaluator.from_scenario(flat, max_normal_force=0.5).max_normal_force == 0.5
    assert StanceEvaluator.from_scenario(flat).min_com_margin == pytest.approx(
        flat.settings.min_com_margin
    )
    # a scenario whose settings leave it unset (None) or 0: no CoM-margin threshold
    from dataclasses import replace

    for unset in (None, 0.0):
        scenario = replace(flat, settings=replace(flat.settings, min_com_margin=unset))
        assert StanceEvaluator.from_scenario(scenario).min_com_margin == 0.0


@pytest.fixture(scope="module")
def rough():
    return load_scenario("rough")


@pytest.mark.parametrize("drop", [(), ("LF",)], ids=["four legs", "LF lifted"])
def test_rough_priorities_set_the_optimum(rough, drop):
    """rough weights the hind legs 1.2 and the front legs 1.0 (its TOML): the evaluator solves
    with exactly those priorities -- its optimum is forcedist's exact one on the same contacts,
    the margins are Eq. (15)'s at s*, N_i = 1 - min(1, s*/P_i) -- and the priorities matter
    here: equal priorities give another optimum."""
    # (the start base over three feet stands, 0.1 mm inside its CoM region: no CoM threshold)
    evaluator = StanceEvaluator.from_scenario(rough, check_collisions=False, min_com_margin=0.0)
    ev = evaluator.evaluate(_start_stance(rough, drop))
    assert ev.ok, ev.reason
    P = np.array([rough.settings.priorities[leg] for leg in ev.legs])
    assert sorted(set(P)) == [1.0, 1.2]
    np.testing.assert_array_equal(ev.priorities, P)
    # the 5 N payload of the scenario is part of the wrench
    mass = pin.computeTotalMass(rough.robot.model)
    np.testing.assert_allclose(ev.wrench_force_in_world, [0.0, 0.0, -9.81 * mass - 5.0], atol=1e-9)
    s = ev.opening_scale
    assert 0.01 < s < 1.0
    np.testing.assert_allclose(ev.margins, 1.0 - np.minimum(1.0, s / P), atol=1e-9)
    assert ev.min_margin == min(ev.margins) < max(ev.margins)  # unequal margins: the smallest

    def solve(priorities):
        problem = ContactProblem.from_arrays(
            positions=ev.contact_points_in_world - ev.q[:3],
            normals=ev.normals,
            mu=ev.mu,
            priorities=priorities,
            force=ev.wrench_force_in_world,
            moment=ev.wrench_moment_about_base_in_world,
        )
        return solve_exact(problem, opening=rough.settings.opening)

    exact = solve(P)
    assert exact.feasible
    assert s == pytest.approx(exact.opening_scale, abs=1e-7)
    np.testing.assert_allclose(ev.margins, exact.margins, atol=1e-7)
    # the evaluator's forces balance the wrench inside the cones of their margins
    F = ev.forces_in_world
    r = ev.contact_points_in_world - ev.q[:3]
    weight = 9.81 * mass
    np.testing.assert_allclose(F.sum(axis=0) + ev.wrench_force_in_world, 0.0, atol=1e-7 * weight)
    np.testing.assert_allclose(
        np.cross(r, F).sum(axis=0) + ev.wrench_moment_about_base_in_world, 0.0, atol=1e-7 * weight
    )
    for i in range(len(P)):
        angle = math.atan2(np.linalg.norm(np.cross(F[i], ev.normals[i])), F[i] @ ev.normals[i])
        assert angle <= (1.0 - ev.margins[i]) * math.atan(ev.mu[i]) + 1e-7
    equal = solve(np.ones(len(P)))
    assert abs(equal.opening_scale - s) > 5e-3


# -- tethers (issue 14): a cable contact in every stance ------------------------------------------


@pytest.fixture(scope="module")
def slope():
    return load_scenario("tethered-slope")


def _slope_stances(scenario):
    """The start stance and two lift stances (a front and a hind leg up) of the slope."""
    start = scenario.start
    out = {"six feet": _start_stance(scenario)}
    for lifted in ("LF", "RH"):
        q_free = {lifted: np.array([0.0, 0.9, -1.9])}  # the lifted foot well off the slab
        contacts = {leg: f for leg, f in start.footholds.items() if leg != lifted}
        out[f"{lifted} lifted"] = Stance(start.base_pose, contacts, q_free)
    return out


def _cvxpy_opening(robot, ev, cable: bool = True) -> float:
    """s* of a stance by bisection over an independent cvxpy + Clarabel program (inf when even
    the real cones admit no solution): feet inside cones opened by angle (Eq. 15, P_i = 1:
    half-angle s atan(mu_i)), the cable as a ray F = T d with 0 <= T <= T_max, every foot's
    leg torques ``|g(q) - J^T F| <= tau_max`` (g and J from Pinocchio, robots' contact Jacobian),
    equilibrium about the base origin."""
    import cvxpy as cp

    from robots.kinematics import contact_jacobian_in_world

    q = ev.q
    o = q[:3]
    g = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q)
    legs, k = ev.legs, len(ev.legs)

    def feasible(s: float) -> bool:
        F = cp.Variable((k, 3))
        total = ev.wrench_force_in_world + cp.sum(F, axis=0)
        moment = ev.wrench_moment_about_base_in_world
        cons = []
        for i, leg in enumerate(legs):
            n, mu = ev.normals[i], ev.mu[i]
            fn = F[i] @ n
            cons.append(cp.norm(F[i] - fn * n) <= math.tan(s * math.atan(mu)) * fn)
            moment = moment + np.cross(np.eye(3), ev.contact_points_in_world[i] - o).T @ F[i]
            spec = robot.leg(leg)
            J = contact_jacobian_in_world(robot, q, leg, n)[:, spec.v_indices]
            tau = g[spec.v_indices] - J.T @ F[i]
            cons += [tau <= spec.effort_limits, -tau <= spec.effort_limits]
        if cable:
            for j in range(len(ev.tether_names)):
                pull = cp.Variable(nonneg=True)
                d = ev.tether_directions[j]
                total = total + pull * d
                moment = moment + np.cross(ev.tether_points_in_world[j] - o, d) * pull
                cons.append(pull <= ev.tether_max_tensions[j])
        problem = cp.Problem(cp.Minimize(0), [*cons, total == 0, moment == 0])
        problem.solve(solver=cp.CLARABEL)
        return problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)

    if not feasible(1.0):
        return math.inf
    lo, hi = 0.0, 1.0
    if feasible(0.0):
        return 0.0
    for _ in range(22):  # bracket width 2.4e-7
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if feasible(mid) else (mid, hi)
    return hi


@pytest.mark.parametrize("which", ["six feet", "LF lifted", "RH lifted"])
def test_tether_stance_against_cvxpy_with_the_cable_as_a_ray(slope, which):
    """The slope's stances with its rope (16 N at most): the evaluator's optimal opening (min
    margin 1 - s*, Eq. 24 with P = 1) equals an independent cvxpy + Clarabel bisection with the
    cable as a ray and the XM430-W350 torque limits; the returned cable force pulls along the
    cable within its limit, the whole force set balances the wrench with it, and the torques'
    base rows vanish (the cable's generalized force is on the base rows)."""
    robot = slope.robot
    evaluator = StanceEvaluator.from_scenario(slope)
    assert evaluator.tether_names == ("rope",)
    ev = evaluator.evaluate(_slope_stances(slope)[which])
    assert ev.feasible, ev.reason
    s_star = _cvxpy_opening(robot, ev)
    assert 0.0 < s_star < 1.0  # the rope's 16 N cannot take the whole 21.2 N downhill pull
    assert 1.0 - ev.min_margin == pytest.approx(s_star, abs=2e-5)
    (tension,) = ev.tether_tensions
    (force,) = ev.tether_forces_in_world
    (d,) = ev.tether_directions
    assert 0.0 < tension <= 16.0 * (1 + 1e-9)
    np.testing.assert_allclose(force, tension * d, atol=1e-7 * tension)  # along the cable
    (point,) = ev.tether_points_in_world
    o = ev.q[:3]
    forces = ev.all_forces_in_world
    points = np.vstack([ev.contact_points_in_world, point])
    residual = np.concatenate(
        [
            forces.sum(axis=0) + ev.wrench_force_in_world,
            np.cross(points - o, forces).sum(axis=0) + ev.wrench_moment_about_base_in_world,
        ]
    )
    assert np.linalg.norm(residual) < 1e-6 * robot.mass * 9.81
    assert np.max(np.abs(ev.torques.base_residual)) < 1e-6 * robot.mass * 9.81
    assert ev.torques.within_limits
    # the same stance's CoM margin counts the rope too (none without it: no force solution)
    assert ev.com_margin is not None and ev.com_margin > slope.settings.min_com_margin


def test_slope_stance_stands_only_with_its_rope(slope):
    """The shipped slope's start stance (tests/test_hexapod.py has the theory: feet alone need
    mu >= tan 65 deg): the evaluator without the rope finds no force solution, and neither does
    the cvxpy program; with it, both find one. Between 13.6 N and 21.2 N the rope's limit decides
    how much friction the feet need (the margin grows with the allowance)."""
    from dataclasses import replace

    robot = slope.robot
    stance = _start_stance(slope)
    untethered = StanceEvaluator.from_scenario(slope, tethers=()).evaluate(stance)
    assert not untethered.feasible and untethered.reason.startswith("no force solution")
    assert _cvxpy_opening(robot, untethered, cable=False) == math.inf
    held = StanceEvaluator.from_scenario(slope).evaluate(stance)
    assert held.ok, held.reason
    rope = slope.tethers[0]
    margins = []
    for tension in (14.0, 16.0, 18.0, 25.0):
        evaluator = StanceEvaluator.from_scenario(
            slope, tethers=(replace(rope, max_tension=tension),)
        )
        margins.append(evaluator.evaluate(stance).min_margin)
    assert margins == sorted(margins) and margins[0] > 0.0
    assert margins[-1] == pytest.approx(1.0, abs=1e-6)  # 25 N > W sin 65 deg: no friction needed
    assert 0.1 < margins[1] < 0.5  # the shipped 16 N: friction matters


def test_tether_too_long_and_evaluator_checks(slope):
    from dataclasses import replace

    rope = slope.tethers[0]
    stance = _start_stance(slope)
    short = replace(rope, max_length=1.0)  # the anchor is 1.4 m away
    ev = StanceEvaluator.from_scenario(slope, tethers=(short,)).evaluate(stance)
    assert not ev.ok and ev.reason.startswith("tether rope cannot reach: 1.40")
    with pytest.raises(Exception, match="tethers need unique names"):
        StanceEvaluator.from_scenario(slope, tethers=(rope, rope))
    with pytest.raises(Exception, match="tethers need unique names"):
        StanceEvaluator.from_scenario(slope, tethers=(replace(rope, name="LF"),))


def test_a_rope_at_its_anchor_fails_the_stance_with_a_unit_placeholder_direction(slope):
    """A base pose that puts the rope's attachment exactly at its anchor: the cable has no
    direction, so the stance fails with the TetherError's reason (evaluate and evaluate_many);
    the evaluation still reports the attachment point and, as its fields promise, a *unit*
    direction (cables() and to_dict() too), never a vector of another length."""
    from dataclasses import replace

    rope = slope.tethers[0]
    pose = slope.start.base_pose
    attachment = rope.attachment_in_world(pose)
    evaluator = StanceEvaluator.from_scenario(
        slope, tethers=(replace(rope, anchor_in_world=attachment),)
    )
    points, directions, why = evaluator.cables(pose)
    assert why is not None and "at its anchor" in why
    np.testing.assert_allclose(points, [attachment], atol=1e-15)
    assert np.linalg.norm(directions, axis=1) == pytest.approx([1.0], abs=1e-15)
    stance = _start_stance(slope)
    (batch,) = evaluator.evaluate_many([stance])
    for ev in (evaluator.evaluate(stance), batch):
        assert not ev.ok and ev.reason == why
        np.testing.assert_allclose(ev.tether_points_in_world, [attachment], atol=1e-15)
        assert np.linalg.norm(ev.tether_directions, axis=1) == pytest.approx([1.0], abs=1e-15)
        (row,) = ev.to_dict()["tethers"]
        assert np.linalg.norm(row["direction"]) == pytest.approx(1.0, abs=1e-15)


def test_evaluate_many_agrees_with_evaluate_with_a_tether(slope):
    evaluator = StanceEvaluator.from_scenario(slope, com_margin="off", min_com_margin=0.0)
    stances = list(_slope_stances(slope).values())
    many = evaluator.evaluate_many(stances)
    for stance, batch in zip(stances, many, strict=True):
        one = evaluator.evaluate(stance)
        assert batch.ok == one.ok and batch.feasible
        assert batch.min_margin == pytest.approx(one.min_margin, abs=1e-5)
        np.testing.assert_allclose(batch.tether_tensions, one.tether_tensions, atol=1e-3)


def test_torque_limit_rows_are_the_joint_limits_of_each_leg():
    """planner.stance.torque_limit_rows against the definition, joint by joint: contact i's leg
    joints j (limits tau_max_j > 0 and finite; others give no rows) hold F_i with
    tau_j = g_j - J_j . F_i, and the rows accept F_i iff |tau_j| <= tau_max_j for every
    limited joint, each joint with its OWN limit (unequal limits: one joint's 0.4 N m binds
    where its neighbour's 3 N m would not). Padding rows are zero with bound 0."""
    from planner.stance import torque_limit_rows

    rng = np.random.default_rng(17)
    nv = 12
    gravity = rng.normal(0.0, 0.5, nv)
    jacobians = rng.normal(0.0, 0.2, (2, 3, nv))
    v_indices = [np.array([6, 7, 8]), np.array([9, 10, 11])]
    limits = [np.array([0.4, 3.0, 1.5]), np.array([2.0, np.inf, 0.0])]  # leg 2: one limited joint
    A, b = torque_limit_rows(gravity, jacobians, v_indices, limits)
    assert A.shape == (2, 6, 3) and b.shape == (2, 6)
    assert np.all(A[1, 2:] == 0.0) and np.all(b[1, 2:] == 0.0)  # padding
    for i in range(2):
        cols, tau_max = v_indices[i], limits[i]
        limited = np.isfinite(tau_max) & (tau_max > 0)
        seen = set()
        for _ in range(400):
            F = rng.normal(0.0, 8.0, 3)
            tau = gravity[cols] - jacobians[i][:, cols].T @ F
            inside = bool(np.all(np.abs(tau[limited]) <= tau_max[limited]))
            assert bool(np.all(A[i] @ F <= b[i] + 1e-12)) == inside, (i, F)
            seen.add(inside)
        assert seen == {True, False}  # forces inside and outside the limits were tried
        # the hand-written rows of the first limited joint
        j = int(np.flatnonzero(limited)[0])
        Jj = jacobians[i][:, cols[j]]
        np.testing.assert_allclose(A[i, 0], Jj, rtol=0, atol=1e-15)
        assert b[i, 0] == pytest.approx(tau_max[j] + gravity[cols[j]], abs=1e-15)
        m = int(limited.sum())
        np.testing.assert_allclose(A[i, m], -Jj, rtol=0, atol=1e-15)
        assert b[i, m] == pytest.approx(tau_max[j] - gravity[cols[j]], abs=1e-15)


def test_an_uncertified_solver_answer_is_never_a_stance(slope, monkeypatch):
    """The evaluator does not plan with a force distribution that fails its own certificate:
    it solves once more by the general path and takes that answer when it is certified, and
    rejects the stance with the solver's reason when it is not."""
    import dataclasses

    import planner.stance as stance_module

    real = stance_module.solve_exact
    calls = []

    def uncertified(result):
        extras = {**result.extras, "certified": False, "uncertified_reason": "bracket too wide"}
        return dataclasses.replace(result, extras=extras)

    def first_uncertified(problem, opening="angle", fast=True):
        calls.append(fast)
        result = real(problem, opening=opening, fast=fast)
        return uncertified(result) if fast else result

    evaluator = StanceEvaluator.from_scenario(slope)
    stance = _slope_stances(slope)["six feet"]
    monkeypatch.setattr(stance_module, "solve_exact", first_uncertified)
    ev = evaluator.evaluate(stance)
    assert calls == [True, False] and ev.feasible, ev.reason  # the general path's answer
    calls.clear()
    monkeypatch.setattr(
        stance_module, "solve_exact", lambda p, opening="angle", fast=True: uncertified(real(p))
    )
    ev = evaluator.evaluate(stance)
    assert not ev.feasible and not ev.ok
    assert ev.reason == "no certified force solution (bracket too wide)"


# ---------------------------------------------------------------------------------------------
# found by mutation testing (session 4, tools/mutate.py planner/stance.py --seed 4)


def test_q_free_joint_arrays_of_a_stance_are_read_only(flat):
    """A Stance is frozen, its q_free arrays too (a copy, never the caller's array)."""
    joints = np.array([0.1, 0.8, -1.6])
    stance = Stance(flat.start.base_pose, {}, {"LF": joints})
    with pytest.raises(ValueError, match="read-only"):
        stance.q_free["LF"][0] = 0.0
    joints[0] = 5.0
    assert stance.q_free["LF"][0] == 0.1
    # the contacts are a copy too: the caller's dict may change afterwards
    footholds = dict(flat.start.footholds)
    held = Stance(flat.start.base_pose, footholds)
    footholds.pop("LF")
    assert "LF" in held.contacts and held.contact_legs == tuple(flat.start.footholds)


def test_json_base_is_the_stance_base_pose(flat):
    """``to_dict()["base"]`` is the evaluated base pose: q[:3] and the unit quaternion
    q[3:7] (x, y, z, w) of the stance."""
    evaluator = StanceEvaluator.from_scenario(flat)
    stance = _start_stance(flat)
    data = evaluator.evaluate(stance).to_dict()
    np.testing.assert_array_equal(data["base"]["position"], stance.base_pose.position)
    np.testing.assert_array_equal(data["base"]["quaternion"], stance.base_pose.quaternion)
    assert len(data["base"]["quaternion"]) == 4


def test_an_evaluation_made_without_tether_fields_has_no_tether_rows(flat):
    """The tether fields' defaults are t = 0 rows: (0, 3) points and directions, (0,) limits,
    so the force problem has exactly the feet."""
    import dataclasses

    from planner.stance import StanceEvaluation

    ev = StanceEvaluator.from_scenario(flat).evaluate(_start_stance(flat))
    required = {
        f.name: getattr(ev, f.name)
        for f in dataclasses.fields(StanceEvaluation)
        if f.init and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    }
    bare = StanceEvaluation(**required)
    assert bare.tether_names == ()
    assert bare.tether_points_in_world.shape == (0, 3)
    assert bare.tether_directions.shape == (0, 3)
    assert bare.tether_max_tensions.shape == (0,)
    assert bare.all_contacts().positions.shape == (len(ev.legs), 3)
    assert "tethers" not in bare.to_dict()
    # the other defaults: reached, nothing colliding, no force solution, no CoM margin, 0 m
    assert bare.reachable is True and bare.collision_pairs == () and bare.feasible is False
    assert bare.com_margin is None and bare.min_com_margin == 0.0 and bare.distribution is None


def _flat_tipping_cases(rng, n):
    """n random flat three-contact stances (vertical normals, random mu, a random CoM 0.3 m up)
    whose CoM projection is at least 1 mm from every edge line, with the expected tipping edge:
    the first edge (0, 1), (1, 2), (2, 0) whose line separates the CoM from the third contact
    (moment balance about that edge needs a pull at the third contact), else -1."""
    positions, coms, expected = [], [], []
    while len(positions) < n:
        p = np.zeros((3, 3))
        p[:, :2] = rng.uniform(-0.3, 0.3, size=(3, 2))
        c = np.array([*rng.uniform(-0.45, 0.45, size=2), 0.3])
        edges = ((0, 1, 2), (1, 2, 0), (2, 0, 1))

        def side(a, b, x):
            return (b[0] - a[0]) * (x[1] - a[1]) - (b[1] - a[1]) * (x[0] - a[0])

        heights = [abs(side(p[i], p[j], p[m])) / np.linalg.norm(p[j] - p[i]) for i, j, m in edges]
        gaps = [abs(side(p[i], p[j], c)) / np.linalg.norm(p[j] - p[i]) for i, j, m in edges]
        if min(heights) < 0.05 or min(gaps) < 1e-3:
            continue
        beyond = [side(p[i], p[j], c) * side(p[i], p[j], p[m]) < 0 for i, j, m in edges]
        positions.append(p)
        coms.append(c)
        expected.append(beyond.index(True) if any(beyond) else -1)
    return np.array(positions), np.array(coms), np.array(expected)


def test_tipping_edge_of_flat_stances_is_the_edge_the_com_falls_over():
    from planner.stance import tipping_edges, tipping_infeasible

    rng = np.random.default_rng(20261218)
    positions, coms, expected = _flat_tipping_cases(rng, 300)
    n = len(positions)
    weight = 20.0 * 9.81
    force = np.tile([0.0, 0.0, -weight], (n, 1))
    moment = np.cross(coms, force)  # about the origin of the positions
    normals = np.tile([0.0, 0.0, 1.0], (n, 3, 1))
    mu = rng.uniform(0.2, 1.0, size=(n, 3))
    edges = tipping_edges(positions, normals, mu, force, moment)
    np.testing.assert_array_equal(edges, expected)
    assert {-1, 0, 1, 2} <= set(edges.tolist())  # every answer occurs
    np.testing.assert_array_equal(
        tipping_infeasible(positions, normals, mu, force, moment), expected >= 0
    )
    # unbounded friction: each cone is the closed half-space n . F >= 0, whose boundary plane
    # is the edge plane on flat ground (angle(n, w) + atan(mu) = pi / 2 exactly): a needed pull
    # is still impossible
    unbounded = tipping_edges(positions, normals, np.full((n, 3), np.inf), force, moment)
    np.testing.assert_array_equal(unbounded, expected)
    # translating the stance (and its wrench's origin) changes nothing
    shift = np.array([1.5, -0.7, 0.2])
    moved = tipping_edges(positions + shift, normals, mu, force, np.cross(coms + shift, force))
    np.testing.assert_array_equal(moved, expected)
    # nor does turning the whole stance (contacts, normals, gravity) by a rotation: the edges
    # are geometry (here the normal and the edge-plane normal w are parallel to round-off, so
    # their unit dot product is +-1 within an ulp and must be clipped before the arccos)
    from scipy.spatial.transform import Rotation

    turn = Rotation.random(n, random_state=5).as_matrix()
    turned = tipping_edges(
        np.einsum("nij,nkj->nki", turn, positions),
        np.einsum("nij,nkj->nki", turn, normals),
        mu,
        np.einsum("nij,nj->ni", turn, force),
        np.einsum("nij,nj->ni", turn, moment),
    )
    np.testing.assert_array_equal(turned, expected)
    # other contact counts and an empty batch: no edge
    assert tipping_edges(positions[:0], normals[:0], mu[:0], force[:0], moment[:0]).shape == (0,)
    four = np.concatenate([positions, positions[:, :1] + 0.01], axis=1)
    assert np.all(
        tipping_edges(
            four, np.tile([0.0, 0.0, 1.0], (n, 4, 1)), np.full((n, 4), 0.5), force, moment
        )
        == -1
    )


def test_a_tipping_edge_is_a_proof_of_infeasibility_on_tilted_normals():
    """Tilted normals and cones (contact m's cone wholly on one side of the edge plane or not):
    wherever an edge is reported, the exact solver finds no force solution either."""
    from planner.stance import tipping_edges

    rng = np.random.default_rng(7)
    positions, coms, _ = _flat_tipping_cases(rng, 80)
    n = len(positions)
    normals = np.array([0.0, 0.0, 1.0]) + rng.normal(scale=0.35, size=(n, 3, 3))
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    mu = rng.uniform(0.1, 0.8, size=(n, 3))
    force = np.tile([0.0, 0.0, -50.0], (n, 1))
    moment = np.cross(coms, force)
    edges = tipping_edges(positions, normals, mu, force, moment)
    assert 10 <= np.count_nonzero(edges >= 0) < n  # both kinds occur
    for s in np.flatnonzero(edges >= 0):
        problem = ContactProblem.from_arrays(positions[s], normals[s], mu[s], force[s], moment[s])
        assert not solve_exact(problem, opening="angle").feasible, s
    # a normal is a direction: any length gives the same cones, so the same edges
    for scale in (0.25, 2.5):
        scaled = tipping_edges(positions, scale * normals, mu, force, moment)
        np.testing.assert_array_equal(scaled, edges)


def test_footholds_may_be_mappings_and_bad_ones_are_named(flat):
    """A foothold is a scenarios.Foothold or any mapping with position, normal, mu (same
    answer); a negative or NaN mu, a zero normal, a missing key are StanceFormatErrors."""
    from planner.errors import StanceFormatError

    evaluator = StanceEvaluator.from_scenario(flat)
    stance = _start_stance(flat)
    as_maps = {
        leg: {"position": f.position, "normal": f.normal, "mu": f.mu}
        for leg, f in stance.contacts.items()
    }
    by_object = evaluator.evaluate(stance)
    by_mapping = evaluator.evaluate(Stance(stance.base_pose, as_maps))
    assert by_mapping.ok and by_object.ok
    np.testing.assert_allclose(by_mapping.forces_in_world, by_object.forces_in_world, atol=1e-9)
    leg = next(iter(as_maps))
    for bad, message in [
        ({"mu": -0.1}, "mu must be >= 0, got -0.1"),
        ({"mu": math.nan}, "mu must be >= 0, got nan"),
        ({"normal": [0.0, 0.0, 0.0]}, "normal non-zero"),
        ({"position": [0.0, math.inf, 0.0]}, "must be finite"),
    ]:
        footholds = {**as_maps, leg: {**as_maps[leg], **bad}}
        with pytest.raises(StanceFormatError, match=re.escape(message)):
            evaluator.evaluate(Stance(stance.base_pose, footholds))
    missing = {**as_maps, leg: {"position": as_maps[leg]["position"], "mu": 0.5}}
    with pytest.raises(StanceFormatError, match=f"foothold of leg {leg} must have a position"):
        evaluator.evaluate(Stance(stance.base_pose, missing))


@pytest.mark.parametrize("value", [0.0, -1.0, math.inf, math.nan])
def test_a_priority_must_be_positive_and_finite(flat, value):
    from planner.errors import StanceFormatError

    with pytest.raises(StanceFormatError, match="priority of leg LF must be > 0"):
        StanceEvaluator.from_scenario(flat, priorities={"LF": value})


def _moved_foothold(stance, leg, shift):
    far = stance.contacts[leg]
    contacts = dict(stance.contacts)
    contacts[leg] = type(far)(
        position=np.asarray(far.position) + np.asarray(shift),
        normal=far.normal,
        mu=far.mu,
        surface=far.surface,
    )
    return Stance(stance.base_pose, contacts, stance.q_free)


def test_evaluate_many_is_evaluate_for_every_kind_of_stance(flat):
    """evaluate_many gives each stance the verdict, configuration and forces of evaluate: four
    and three legs, an unreachable stance (final before any force), a q_init on the other knee
    branch and a q_free seed of one contact leg on it (both honoured: solved one by one); every
    reachable stance's forces come from the batch solver (method "exact-batch")."""
    robot = flat.robot
    evaluator = StanceEvaluator.from_scenario(flat)
    stance = _start_stance(flat)
    standing = evaluator.evaluate(stance)
    flipped = standing.q.copy()
    for leg in robot.leg_names:
        flipped[robot.leg(leg).q_indices[1:]] *= -1.0  # hip and knee: the mirrored branch
    first = robot.leg_names[0]
    seeded = Stance(stance.base_pose, stance.contacts, {first: flipped[robot.leg(first).q_indices]})
    every = {leg: flipped[robot.leg(leg).q_indices] for leg in robot.leg_names}
    all_seeded = Stance(stance.base_pose, stance.contacts, every)  # every contact leg seeded
    stances = [
        stance,
        _start_stance(flat, drop=(robot.leg_names[3],)),
        _moved_foothold(stance, robot.leg_names[1], [1.0, 0.0, 0.0]),
        stance,
        seeded,
        all_seeded,
    ]
    q_inits = [None, None, None, flipped, None, None]
    many = evaluator.evaluate_many(stances, q_inits)
    for s, q0, batch in zip(stances, q_inits, many, strict=True):
        one = evaluator.evaluate(s, q_init=q0)
        assert (batch.ok, batch.reason, batch.reachable) == (one.ok, one.reason, one.reachable)
        np.testing.assert_allclose(batch.q, one.q, atol=1e-9)
        if one.reachable:
            np.testing.assert_allclose(batch.forces_in_world, one.forces_in_world, atol=1e-6)
            assert batch.distribution.method == "exact-batch"
        else:
            assert batch.forces_in_world is None and batch.distribution is None
    assert not many[2].reachable and many[2].reason.startswith(f"leg {robot.leg_names[1]} ")
    knee = robot.leg(first).q_indices[2]
    assert np.sign(many[3].q[knee]) == np.sign(many[4].q[knee]) == -np.sign(many[0].q[knee])
    for leg in robot.leg_names:  # all seeds honoured, not only the first leg's
        k = robot.leg(leg).q_indices[2]
        assert np.sign(many[5].q[k]) == -np.sign(many[0].q[k]), leg


def test_evaluate_many_batches_a_two_foot_stance_held_by_its_rope(slope):
    """Two feet and the rope are three contacts: one batch group with the other stances of two
    feet (the rope counts as a contact), not a one-by-one solve; same answer as evaluate."""
    evaluator = StanceEvaluator.from_scenario(slope, com_margin="off", min_com_margin=0.0)
    start = _start_stance(slope)
    two = Stance(start.base_pose, {leg: start.contacts[leg] for leg in ("LM", "RM")})
    (batch,) = evaluator.evaluate_many([two])
    one = evaluator.evaluate(two)
    assert batch.distribution.method == "exact-batch"
    assert len(batch.legs) == 2 and batch.tether_names == ("rope",)
    assert (batch.ok, batch.feasible, batch.reason) == (one.ok, one.feasible, one.reason)


def test_tether_jacobians_are_the_attachment_points_velocity(slope):
    """J_a v = d/dt a(q) for the base velocities (central differences of the attachment point
    a = o + R p_a through pin.integrate), zero on the leg joints; correct after the robot's
    Pinocchio data were last used at another configuration."""
    robot = slope.robot
    evaluator = StanceEvaluator.from_scenario(slope)
    q = evaluator.evaluate(_start_stance(slope)).q
    other = q.copy()
    other[3:7] = [0.0, 0.0, np.sin(0.4), np.cos(0.4)]  # the base turned 46 deg about z
    legs = tuple(robot.leg_names)
    evaluator.contact_statics(other, legs, np.tile([0.0, 0.0, 1.0], (len(legs), 1)))
    (J,) = evaluator.tether_jacobians(q)
    (rope,) = evaluator.tethers

    def attachment(qq):
        return rope.attachment_in_world(robots.BasePose(qq[:3], qq[3:7]))

    eps = 1e-6
    for i in range(robot.model.nv):
        v = np.zeros(robot.model.nv)
        v[i] = eps
        plus = attachment(pin.integrate(robot.model, q, v))
        minus = attachment(pin.integrate(robot.model, q, -v))
        np.testing.assert_allclose(J[:, i], (plus - minus) / (2 * eps), atol=1e-7)
    assert np.all(J[:, 6:] == 0.0) and np.linalg.norm(J[:, 3:6]) > 0.01


def test_a_lifted_foot_rises_along_the_terrain_normal(incline):
    """lifted_joints: the foot centre (FK) at p + h n, p the reference foot centre at the base
    pose, n the normal of the ramp below it (tilted: not world z)."""
    robot = incline.robot
    evaluator = StanceEvaluator.from_scenario(incline)
    pose = incline.start.base_pose
    q = evaluator.q_reference.copy()
    q[:7] = pose.q7
    h = 0.02
    for i, leg in enumerate(robot.leg_names):
        p = robots.foot_positions_in_world(robot, q)[i]
        n = np.asarray(incline.terrain.closest_points(p[None, :]).normal[0])
        assert n[2] < 0.99  # the ramp's normal
        lifted = q.copy()
        lifted[robot.leg(leg).q_indices] = evaluator.lifted_joints(leg, pose, height=h)
        foot = robots.foot_positions_in_world(robot, lifted)[i]
        np.testing.assert_allclose(foot, p + h * n, atol=2e-4)


def test_a_com_margin_exactly_at_its_threshold_is_accepted(flat):
    """``com_margin >= min_com_margin`` passes: a threshold equal to the stance's own exact CoM
    margin (the same float, from a first evaluation) accepts it; the next float above does not."""
    stance = _leaning_three_leg_stance(flat)
    settings = {"check_collisions": False, "com_margin": "exact"}
    margin = StanceEvaluator.from_scenario(flat, min_com_margin=0.0, **settings).evaluate(stance)
    assert margin.ok and margin.com_margin > 0.01
    cm = margin.com_margin
    at = StanceEvaluator.from_scenario(flat, min_com_margin=cm, **settings).evaluate(stance)
    assert at.com_margin == cm and at.ok, at.reason
    above = StanceEvaluator.from_scenario(
        flat, min_com_margin=float(np.nextafter(cm, 1.0)), **settings
    ).evaluate(stance)
    assert not above.ok and above.reason.startswith("CoM margin")


def test_reused_ik_seeds_start_the_next_stance_from_the_last_solution(flat):
    """reuse_ik_seeds: the contact legs of the next stance start from the last IK solution of
    each leg (here the mirrored knee branch, reached once from a q_init), in evaluate and in
    evaluate_many; without it every stance starts from the reference joints."""
    robot = flat.robot
    stance = _start_stance(flat)
    plain = StanceEvaluator.from_scenario(flat)
    standing = plain.evaluate(stance)
    flipped = standing.q.copy()
    for leg in robot.leg_names:
        flipped[robot.leg(leg).q_indices[1:]] *= -1.0
    reusing = StanceEvaluator.from_scenario(flat, reuse_ik_seeds=True)
    assert reusing.evaluate(stance, q_init=flipped).ok
    start = reusing.initial_configuration(stance)
    np.testing.assert_allclose(start[7:], flipped[7:], atol=1e-6)
    np.testing.assert_allclose(plain.initial_configuration(stance)[7:], plain.q_reference[7:])
    knee = robot.leg(robot.leg_names[0]).q_indices[2]
    again = reusing.evaluate(stance)
    (batch,) = reusing.evaluate_many([stance])
    assert again.ok and batch.ok
    assert np.sign(again.q[knee]) == np.sign(batch.q[knee]) == -np.sign(standing.q[knee])
    assert np.sign(plain.evaluate(stance).q[knee]) == np.sign(standing.q[knee])


def test_contacts_at_one_point_are_solved_one_by_one(flat):
    """evaluate_many sends a degenerate contact set (here both front feet on one point, spread
    0) to the one-by-one solver, as evaluate does, not to the batch solver."""
    evaluator = StanceEvaluator.from_scenario(flat, check_collisions=False)
    feet = dict(flat.start.footholds)
    middle = (np.asarray(feet["LF"].position) + np.asarray(feet["RF"].position)) / 2
    point = type(feet["LF"])(
        position=middle, normal=feet["LF"].normal, mu=feet["LF"].mu, surface=feet["LF"].surface
    )
    stance = Stance(flat.start.base_pose, {"LF": point, "RF": point})
    one = evaluator.evaluate(stance)
    (batch,) = evaluator.evaluate_many([stance])
    assert one.reachable and not one.feasible
    assert (batch.ok, batch.feasible, batch.reason) == (one.ok, one.feasible, one.reason)
    assert batch.distribution.method == one.distribution.method != "exact-batch"


def test_a_foot_at_the_centroid_of_the_others_is_no_degenerate_set(hexapod_flat):
    """Four hexapod feet with LM exactly at the centroid of LF, LH and RM span a plane (they are
    neither coincident nor collinear): evaluate_many solves them with the batch solver (method
    "exact-batch", as every non-degenerate set), with evaluate's answer. The spread that scales
    the collinearity test is the largest distance from the centroid, which is not 0 here even
    though one contact's distance is."""
    feet = dict(hexapod_flat.start.footholds)

    def at(leg, position):
        f = feet[leg]
        return type(f)(position=position, normal=f.normal, mu=f.mu, surface=f.surface)

    rm = at("RM", np.asarray(feet["RM"].position) + np.array([0.0, 0.1, 0.0]))
    centroid = (np.asarray(feet["LF"].position) + np.asarray(feet["LH"].position) + rm.position) / 3
    contacts = {"LF": feet["LF"], "LM": at("LM", centroid), "LH": feet["LH"], "RM": rm}
    points = np.array([np.asarray(f.position) for f in contacts.values()])
    assert np.linalg.norm(points[1] - points.mean(axis=0)) < 1e-15
    stance = Stance(hexapod_flat.start.base_pose, contacts)
    evaluator = StanceEvaluator.from_scenario(hexapod_flat, check_collisions=False)
    one = evaluator.evaluate(stance)
    (batch,) = evaluator.evaluate_many([stance])
    assert one.ok and batch.ok and batch.legs == one.legs
    assert batch.distribution.method == "exact-batch"
    assert batch.min_margin == pytest.approx(one.min_margin, abs=1e-6)
    np.testing.assert_allclose(batch.forces_in_world, one.forces_in_world, atol=1e-6)


def test_an_evaluator_with_every_default_accepts_the_flat_start(flat, incline):
    """StanceEvaluator(robot, terrain) alone: no CoM-margin threshold (0 m), margin threshold 0
    (the incline's start, margin below 1, stands), the documented defaults of every other
    argument (priority 1 for every leg, "angle" opening, collisions checked, no IK seed reuse,
    no force cap, exact CoM margins, torque limits inside the forces, no tethers)."""
    evaluator = StanceEvaluator(flat.robot, flat.terrain)
    assert evaluator.min_com_margin == 0.0 and evaluator.margin_threshold == 0.0
    assert evaluator.priorities == {leg: 1.0 for leg in flat.robot.leg_names}
    assert evaluator.opening == "angle" and evaluator.check_collisions is True
    assert evaluator.reuse_ik_seeds is False and evaluator.max_normal_force is None
    assert evaluator.com_margin_mode == "exact" and evaluator.torque_limits is True
    assert evaluator.tethers == () and evaluator.com_margin_cap == 0.01
    np.testing.assert_array_equal(evaluator.q_reference, flat.robot.q_standing)
    ev = evaluator.evaluate(_start_stance(flat))
    assert ev.ok, ev.reason
    assert ev.com_margin > 0.05  # computed (mode "exact"), and no threshold rejects it
    tilted = StanceEvaluator(incline.robot, incline.terrain).evaluate(_start_stance(incline))
    assert tilted.ok, tilted.reason
    assert 0.0 < tilted.min_margin < 1.0


def test_completed_plan_states_keep_the_ropes_tension_limit():
    """complete_plan_states caps each tether contact at its max_tension: with the slope's rope
    limited just above its tension at the CoM, the CoM region shrinks (a CoM further out needs
    more rope), and the completed margin is verify_plan's recomputed one, not the uncapped."""
    from dataclasses import replace

    from _plan_helpers import tethered_plan

    from planner.verify import verify_plan

    plan = tethered_plan()
    evaluator = StanceEvaluator.from_scenario(load_scenario("tethered-slope"))

    def rope_limited(state, limit):
        contacts = tuple(
            replace(c, max_tension=limit) if c.kind == "tether" else c for c in state.contacts
        )
        return replace(state, contacts=contacts, com_margin=None)

    state = plan.states[0]
    tension = state.tether_tensions["rope"]
    tight = evaluator.complete_plan_states([rope_limited(state, 1.05 * tension)])[0]
    loose = evaluator.complete_plan_states([rope_limited(state, 1e6)])[0]
    assert tight.com_margin < loose.com_margin - 1e-3
    recomputed = verify_plan(replace(plan, states=(tight,)), require_goal=False).states[0]
    assert tight.com_margin == pytest.approx(recomputed.com_margin, abs=2e-4)


def test_two_diagonal_feet_under_the_com_stand_with_a_zero_com_margin(flat):
    """Two contacts: solo12's start pose is symmetric, so its CoM lies exactly above the LF-RH
    diagonal and the two feet balance it; the feasible CoM region is that line, so the CoM
    margin is computed and is 0 (any positive threshold rejects the stance)."""
    feet = dict(flat.start.footholds)
    stance = Stance(flat.start.base_pose, {leg: feet[leg] for leg in ("LF", "RH")})
    settings = {"check_collisions": False, "com_margin": "exact"}
    ev = StanceEvaluator.from_scenario(flat, min_com_margin=0.0, **settings).evaluate(stance)
    assert ev.feasible and ev.ok, ev.reason
    assert ev.com_margin == pytest.approx(0.0, abs=1e-9)
    judged = StanceEvaluator.from_scenario(flat, min_com_margin=0.01, **settings).evaluate(stance)
    assert not judged.ok and judged.reason.startswith("CoM margin")
    # the threshold test of the search's evaluators judges two-contact stances too
    settings["com_margin"] = "threshold"
    judged = StanceEvaluator.from_scenario(flat, min_com_margin=0.01, **settings).evaluate(stance)
    assert not judged.ok and judged.reason == "CoM margin below threshold 10.0 mm"


# found by a fresh sample after the seed-5 fixes (session 4, tools/mutate.py --seed 6)


def test_a_tethered_evaluation_writes_the_ropes_force_and_tension(slope):
    """to_dict of a stance held by its rope: the rope's force and tension are the evaluation's
    (T d along the cable); without forces (a 0.1 N rope cannot hold it) both are null."""
    from dataclasses import replace

    evaluator = StanceEvaluator.from_scenario(slope, com_margin="off", min_com_margin=0.0)
    ev = evaluator.evaluate(_start_stance(slope))
    assert ev.ok, ev.reason
    (row,) = ev.to_dict()["tethers"]
    (tension,) = ev.tether_tensions
    assert 0.0 < tension <= ev.tether_max_tensions[0]
    assert row["tension"] == pytest.approx(tension, abs=1e-12)
    np.testing.assert_allclose(row["force"], ev.tether_forces_in_world[0], atol=1e-12)
    np.testing.assert_allclose(row["force"], tension * np.asarray(row["direction"]), atol=1e-9)
    failed = StanceEvaluator.from_scenario(
        slope, tethers=(replace(slope.tethers[0], max_tension=0.1),)
    ).evaluate(_start_stance(slope))
    (row,) = failed.to_dict()["tethers"]
    assert not failed.ok and row["force"] is None and row["tension"] is None


def test_the_default_com_margin_cap_is_twice_the_threshold_or_one_centimetre(flat):
    """Mode "capped" with no com_margin_cap: 2 min_com_margin (where the search cost
    min(1, com_margin / (2 min_com_margin)) saturates; also below 1 cm: 4 mm -> 8 mm), 1 cm when
    the threshold is 0; the flat start's CoM margin (17 cm exactly) is then reported as a lower
    bound of at least the cap and at most the exact value."""
    exact = StanceEvaluator.from_scenario(flat, min_com_margin=0.0).evaluate(_start_stance(flat))
    for threshold, cap in ((0.0, 0.01), (0.004, 0.008), (0.02, 0.04)):
        evaluator = StanceEvaluator.from_scenario(
            flat, com_margin="capped", min_com_margin=threshold
        )
        assert evaluator.com_margin_cap == pytest.approx(cap, abs=1e-15)
        ev = evaluator.evaluate(_start_stance(flat))
        assert cap - 1e-4 <= ev.com_margin <= exact.com_margin + 1e-4


def test_an_unreachable_stance_is_no_unbounded_squeeze(flat):
    """``bounded`` is False only for an optimum at infinite internal squeeze: a stance that
    never reached its forces (a foothold out of reach) is bounded, like every other stance
    without forces."""
    evaluator = StanceEvaluator.from_scenario(flat)
    stance = _start_stance(flat)
    far = _moved_foothold(stance, flat.robot.leg_names[1], [1.0, 0.0, 0.0])
    tipped = _start_stance(flat, drop=flat.robot.leg_names[:2])
    for ev in (evaluator.evaluate(far), *evaluator.evaluate_many([far])):
        assert not ev.reachable and ev.bounded is True
    assert evaluator.evaluate(tipped).bounded is True


def test_completed_plan_states_fill_only_the_missing_com_margins(flat):
    """complete_plan_states fills com_margin where it is None (two or more contacts) and keeps
    a written one as it is; a one-contact state keeps None."""
    from dataclasses import replace

    from _plan_helpers import standing_plan

    states = list(standing_plan(n_states=3).states)
    assert all(s.com_margin is None for s in states)
    states[0] = replace(states[0], com_margin=0.0123)
    one = states[2]
    states[2] = replace(
        one, contacts=one.contacts[:1], forces=one.forces[:1], margins=one.margins[:1]
    )
    done = StanceEvaluator.from_scenario(flat).complete_plan_states(states)
    assert done[0].com_margin == 0.0123
    assert done[1].com_margin == pytest.approx(0.1689, abs=2e-3)
    assert done[2].com_margin is None


# ---------------------------------------------------------------------------------------------
# found by the full mutation run of planner/stance.py (session 5, all 515 mutants in chunks)


def _shifted_stance(stance, shift):
    """The same stance moved by ``shift`` (m, world): base and every foothold."""
    shift = np.asarray(shift, dtype=float)
    pose = robots.BasePose(
        np.asarray(stance.base_pose.position) + shift, stance.base_pose.quaternion
    )
    contacts = {
        leg: type(f)(
            position=np.asarray(f.position) + shift, normal=f.normal, mu=f.mu, surface=f.surface
        )
        for leg, f in stance.contacts.items()
    }
    return Stance(pose, contacts, stance.q_free)


def test_json_wrench_moment_is_about_the_world_origin(flat):
    """``to_dict()["wrench"]["moment"]`` is M_W = c x m g about the world origin (c: Pinocchio's
    whole-body CoM, world), not M_O about the base: checked on the flat start moved 0.4 m along
    x and -0.3 m along y (at the origin both agree: o x F_O = 0 for a vertical F_O under the
    base); its min_margin and com_margin keys are the evaluation's values."""
    stance = _shifted_stance(_start_stance(flat), [0.4, -0.3, 0.0])
    ev = StanceEvaluator.from_scenario(flat).evaluate(stance)
    assert ev.ok, ev.reason
    data = ev.to_dict()
    model = flat.robot.model
    com = pin.centerOfMass(model, model.createData(), ev.q)
    weight = np.array([0.0, 0.0, -9.81 * pin.computeTotalMass(model)])
    np.testing.assert_allclose(data["wrench"]["force"], weight, atol=1e-9)
    np.testing.assert_allclose(data["wrench"]["moment"], np.cross(com, weight), atol=1e-9)
    assert abs(data["wrench"]["moment"][0]) > 5.0  # o x F_O matters here (0.3 m x 24.5 N)
    assert data["min_margin"] == ev.min_margin and 0.0 < ev.min_margin <= 1.0
    assert ev.reachable is True and ev.feasible is True
    assert data["com_margin"] == ev.com_margin and ev.com_margin > 0.1


def test_an_unreachable_stance_has_no_force_solution_and_its_json_says_so(flat):
    """A stance stopped at the IK has feasible False, no forces, min_margin -inf (JSON null)."""
    stance = _moved_foothold(_start_stance(flat), flat.robot.leg_names[1], [1.0, 0.0, 0.0])
    for ev in (StanceEvaluator.from_scenario(flat).evaluate(stance),):
        assert not ev.reachable and not ev.feasible and ev.forces_in_world is None
        assert ev.min_margin == -math.inf and ev.opening_scale is None and ev.torques is None
        data = ev.to_dict()
        assert data["min_margin"] is None and data["com_margin"] is None and not data["ok"]


def test_the_force_problem_drops_exactly_the_padding_rows(flat):
    """StanceEvaluation.problem(): a contact's torque rows without its zero padding rows (a leg
    with fewer limited joints: two rows of foot 0 zero, bound 0), every row of the others, and
    no rows for a contact with padding only; the problem's contacts carry those rows."""
    from dataclasses import replace

    ev = StanceEvaluator.from_scenario(flat).evaluate(_start_stance(flat))
    A, b = np.array(ev.limit_matrices), np.array(ev.limit_bounds)
    k, m = A.shape[:2]
    assert m == 6 and np.all(np.any(A != 0.0, axis=2))  # solo12: 3 limited joints a leg
    A[0, 4:], b[0, 4:] = 0.0, 0.0  # foot 0: four rows and two padding rows
    A[1], b[1] = 0.0, 0.0  # foot 1: padding only
    padded = replace(ev, limit_matrices=A, limit_bounds=b)
    contacts = padded.problem().contacts
    np.testing.assert_array_equal(contacts[0].limit_matrix, A[0, :4])
    np.testing.assert_array_equal(contacts[0].limit_bounds, b[0, :4])
    assert contacts[1].limit_matrix is None and contacts[1].limit_bounds is None
    for i in range(2, k):
        np.testing.assert_array_equal(contacts[i].limit_matrix, A[i])
        np.testing.assert_array_equal(contacts[i].limit_bounds, b[i])


def test_a_foothold_normal_is_a_direction_and_mu_zero_is_allowed(flat):
    """A foothold's normal of any length above 1e-12 is its direction (a normal (0, 0, 2)
    evaluates as (0, 0, 1), same forces); length exactly 1e-12 is refused (the rule is
    length > 1e-12), 2e-12 is kept; mu = 0 (a frictionless foothold) is allowed (mu >= 0)."""
    from planner.errors import StanceFormatError

    evaluator = StanceEvaluator.from_scenario(flat)
    stance = _start_stance(flat)
    maps = {
        leg: {"position": f.position, "normal": f.normal, "mu": f.mu}
        for leg, f in stance.contacts.items()
    }
    unit = evaluator.evaluate(stance)
    long = evaluator.evaluate(
        Stance(stance.base_pose, {leg: {**m, "normal": [0.0, 0.0, 2.0]} for leg, m in maps.items()})
    )
    np.testing.assert_array_equal(long.normals, np.tile([0.0, 0.0, 1.0], (len(maps), 1)))
    assert long.ok and unit.ok
    np.testing.assert_allclose(long.forces_in_world, unit.forces_in_world, atol=1e-9)
    leg = next(iter(maps))
    with pytest.raises(StanceFormatError, match="normal non-zero"):
        evaluator.evaluate(
            Stance(stance.base_pose, {**maps, leg: {**maps[leg], "normal": [1e-12, 0.0, 0.0]}})
        )
    tiny = evaluator.evaluate(
        Stance(stance.base_pose, {**maps, leg: {**maps[leg], "normal": [0.0, 0.0, 2e-12]}})
    )
    np.testing.assert_array_equal(tiny.normals[0], [0.0, 0.0, 1.0])
    frictionless = evaluator.evaluate(
        Stance(stance.base_pose, {**maps, leg: {**maps[leg], "mu": 0.0}})
    )
    assert frictionless.mu[0] == 0.0 and np.all(frictionless.mu[1:] == unit.mu[1:])


def test_torque_rows_of_no_contact_or_no_limited_joint_have_no_rows():
    """torque_limit_rows: m = twice the largest number of limited joints of a contact leg, so
    no contacts give (0, 0, 3) / (0, 0) and legs without a limited joint (inf, 0) give
    (k, 0, 3) / (k, 0)."""
    from planner.stance import torque_limit_rows

    A, b = torque_limit_rows(np.zeros(12), np.zeros((0, 3, 12)), [], [])
    assert A.shape == (0, 0, 3) and b.shape == (0, 0)
    cols = [np.array([6, 7, 8]), np.array([9, 10, 11])]
    free = [np.array([np.inf, 0.0, np.inf]), np.array([0.0, 0.0, np.inf])]
    A, b = torque_limit_rows(np.ones(12), np.ones((2, 3, 12)), cols, free)
    assert A.shape == (2, 0, 3) and b.shape == (2, 0)


def test_tipping_needs_the_required_force_beyond_its_relative_tolerance():
    """tipping_edges reports an edge only when the required F_m . w_hat has the wrong sign by
    more than 1e-9 |F_O| (its documented round-off tolerance): a right triangle with legs of
    2 m (w_hat = +z for contacts counter-clockwise, -z clockwise; h = |w| = 2, so
    required = -(M_O . e) / 2) and a moment about edge 0 that needs 0.5, 1 and 2 tolerances of
    pull, at two load scales (the tolerance is relative); a stance without any load (F = 0
    balances it) never tips."""
    from planner.stance import tipping_edges

    up = np.tile([0.0, 0.0, 1.0], (1, 3, 1))
    mu = np.full((1, 3), 0.5)
    ccw = np.array([[[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]]])  # w_hat = +z: above
    cw = np.array([[[0.0, 0.0, 0.0], [0.0, 2.0, 0.0], [2.0, 0.0, 0.0]]])  # w_hat = -z: below
    for weight in (1.0, 50.0):
        force = np.array([[0.0, 0.0, -weight]])
        tol = 1e-9 * weight
        # ccw: e = x, required = -M_x / 2 (a pull for M_x > 0); cw: e = y, required = -M_y / 2
        # (beyond the cone's side for M_y < 0); the other two edges need nothing of the kind
        for positions, axis, sign in ((ccw, 0, 1.0), (cw, 1, -1.0)):
            for times, edge in ((0.5, -1), (1.0, -1), (2.0, 0)):
                moment = np.zeros((1, 3))
                moment[0, axis] = 2.0 * sign * times * tol
                got = tipping_edges(positions, up, mu, force, moment)
                assert got.tolist() == [edge], (weight, axis, times)
    for positions in (ccw, cw):
        assert tipping_edges(positions, up, mu, np.zeros((1, 3)), np.zeros((1, 3))).tolist() == [-1]


def test_the_base_rows_of_the_torque_residual_balance(flat, slope):
    """JointTorques.base_residual is the 6 base rows of g(q) - sum_i J_i^T F_i (- the ropes'
    J_a^T F_t): zero at equilibrium (Eqs. 1-4 again, in generalized coordinates), so it is
    (6,) and vanishes to the solver's tolerance, with and without a rope."""
    for scenario in (flat, slope):
        evaluator = StanceEvaluator.from_scenario(
            scenario, check_collisions=False, com_margin="off", min_com_margin=0.0
        )
        ev = evaluator.evaluate(_start_stance(scenario))
        assert ev.feasible, ev.reason
        weight = 9.81 * pin.computeTotalMass(scenario.robot.model)
        residual = np.asarray(ev.torques.base_residual)
        assert residual.shape == (6,)
        assert np.max(np.abs(residual)) < 1e-6 * weight, (scenario.name, residual)
        assert len(ev.torques.tau) == scenario.robot.model.nv - 6


def test_a_lift_without_terrain_is_along_z_and_halves_at_most_three_times(flat):
    """lifted_joints without terrain: the foot centre rises along world z, by 4 cm by default;
    an unreachable height is halved up to three times (h, h/2, h/4, h/8 are tried), else the
    reference joints come back. L, the highest reachable lift of the leg, is found here by
    bisection with robots.solve_leg_ik (the oracle); then 1.5 L lifts by 0.75 L (the first
    halving) and 12 L keeps the reference joints (12 L / 8 = 1.5 L is still out of reach)."""
    robot = flat.robot
    evaluator = StanceEvaluator(robot)  # no terrain
    pose = flat.start.base_pose
    q = evaluator.q_reference.copy()
    q[:7] = pose.q7
    leg = robot.leg_names[0]
    spec = robot.leg(leg)
    reference = q[spec.q_indices].copy()
    p = robots.foot_positions_in_world(robot, q)[0]
    z = np.array([0.0, 0.0, 1.0])

    def foot_after(joints):
        lifted = q.copy()
        lifted[spec.q_indices] = joints
        return robots.foot_positions_in_world(robot, lifted)[0]

    np.testing.assert_allclose(
        foot_after(evaluator.lifted_joints(leg, pose)), p + 0.04 * z, atol=2e-4
    )

    def reachable(h):
        target = p + h * z - spec.foot_radius * z
        return robots.solve_leg_ik(robot, leg, pose, target, z, q_leg_init=reference).success

    lo, hi = 0.04, 1.0
    assert reachable(lo) and not reachable(hi)
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if reachable(mid) else (lo, mid)
    reach = lo  # 0.04 < L < 1 m
    assert not reachable(1.5 * reach) and reachable(0.75 * reach)  # the first try fails
    first = evaluator.lifted_joints(leg, pose, height=1.5 * reach)
    np.testing.assert_allclose(foot_after(first), p + 0.75 * reach * z, atol=2e-4)
    np.testing.assert_array_equal(
        evaluator.lifted_joints(leg, pose, height=12.0 * reach), reference
    )


def test_contact_statics_are_those_of_the_configuration_asked_for(flat):
    """contact_statics(q) after the robot's shared data were used at another configuration
    (an evaluation): g(q) equals Pinocchio's on a fresh Data, and each contact-point Jacobian
    (the point c = p - r n fixed on the foot) equals central differences of that body-fixed
    point along random joint velocities (pin.integrate, fresh Data), to 1e-6."""
    robot = flat.robot
    model = robot.model
    evaluator = StanceEvaluator.from_scenario(flat)
    stance = _start_stance(flat)
    ev = evaluator.evaluate(stance)
    rng = np.random.default_rng(5)
    q = ev.q.copy()
    q[7:] += rng.uniform(-0.3, 0.3, size=model.nq - 7)
    q[:3] += [0.1, -0.05, 0.02]
    gravity, jacobians = evaluator.contact_statics(q, ev.legs, ev.normals)
    fresh = model.createData()
    np.testing.assert_allclose(gravity, pin.computeGeneralizedGravity(model, fresh, q), atol=1e-9)

    def placement(qq, frame):
        data = model.createData()
        pin.framesForwardKinematics(model, data, qq)
        return data.oMf[frame]

    eps = 1e-6
    for i, leg in enumerate(ev.legs):
        spec = robot.leg(leg)
        M = placement(q, spec.foot_frame_id)
        c_local = M.actInv(M.translation - spec.foot_radius * ev.normals[i])
        for _ in range(3):
            v = rng.normal(size=model.nv)
            plus = placement(pin.integrate(model, q, eps * v), spec.foot_frame_id).act(c_local)
            minus = placement(pin.integrate(model, q, -eps * v), spec.foot_frame_id).act(c_local)
            np.testing.assert_allclose(jacobians[i] @ v, (plus - minus) / (2 * eps), atol=1e-6)


def test_a_margin_exactly_at_its_threshold_is_accepted(incline):
    """``min_margin >= margin_threshold`` passes (the reason is "margin ... below threshold"):
    a threshold equal to the incline start's own min margin (below 1) accepts it, the next
    float above rejects it with that reason."""
    stance = _start_stance(incline)
    settings = {"check_collisions": False, "com_margin": "off", "min_com_margin": 0.0}
    own = StanceEvaluator.from_scenario(incline, **settings).evaluate(stance).min_margin
    assert 0.0 < own < 1.0
    at = StanceEvaluator.from_scenario(incline, margin_threshold=own, **settings).evaluate(stance)
    assert at.ok and at.min_margin == own, at.reason
    above = math.nextafter(own, 2.0)
    over = StanceEvaluator.from_scenario(incline, margin_threshold=above, **settings)
    ev = over.evaluate(stance)
    assert not ev.ok and ev.reason == f"margin {own:.3g} below threshold {above:.3g}"


def test_plan_contacts_of_a_tethered_stance_end_with_the_rope(slope):
    """plan_contacts: the feet, then the rope as a plan contact of kind "tether" (mu 0,
    priority 1, its anchor, largest tension and attachment frame), the forces of every contact
    (the rope's last) and the margins with the rope's margin 1 (plan.py's convention)."""
    evaluator = StanceEvaluator.from_scenario(
        slope, check_collisions=False, com_margin="off", min_com_margin=0.0
    )
    ev = evaluator.evaluate(_start_stance(slope))
    assert ev.feasible, ev.reason
    contacts, forces, margins = evaluator.plan_contacts(ev)
    k = len(ev.legs)
    assert [c.leg for c in contacts] == [*ev.legs, *ev.tether_names]
    assert all(c.kind == "foot" for c in contacts[:k])
    rope, tether = contacts[k], slope.tethers[0]
    assert rope.kind == "tether" and rope.mu == 0.0 and rope.priority == 1.0
    assert rope.frame == tether.frame and rope.max_tension == tether.max_tension
    np.testing.assert_array_equal(rope.anchor, tether.anchor_in_world)
    np.testing.assert_array_equal(rope.normal, ev.tether_directions[0])
    for i, c in enumerate(contacts[:k]):
        assert c.mu == ev.mu[i] and c.priority == ev.priorities[i]
    np.testing.assert_array_equal(forces, ev.all_forces_in_world)
    np.testing.assert_array_equal(margins, [*ev.margins, 1.0])


def test_one_foot_held_by_two_ropes_is_batched_like_any_plane_spanning_set(slope):
    """evaluate_many batches every stance with at least one foot and two contacts that span a
    plane: one foot and two ropes (attached at two points of the base) go to the batch solver
    (method "exact-batch"), with evaluate's verdict."""
    from dataclasses import replace

    rope = slope.tethers[0]
    second = replace(
        rope, name="rope2", attachment_in_base=rope.attachment_in_base + np.array([0.1, 0.06, 0.0])
    )
    evaluator = StanceEvaluator.from_scenario(
        slope, tethers=(rope, second), check_collisions=False, com_margin="off", min_com_margin=0.0
    )
    leg = slope.robot.leg_names[1]  # RF: not proven to tip (LF would be: edge LF-rope)
    stance = Stance(slope.start.base_pose, {leg: slope.start.footholds[leg]})
    (batch,) = evaluator.evaluate_many([stance])
    one = evaluator.evaluate(stance)
    assert batch.reachable and len(batch.legs) == 1 and len(batch.tether_names) == 2
    assert batch.distribution.method == "exact-batch"
    assert (batch.ok, batch.feasible, batch.reason) == (one.ok, one.feasible, one.reason)


def test_bad_evaluator_arguments_and_stances_are_named_errors(flat):
    """Every input check of the evaluator names the bad value: a priority for a leg the robot
    does not have, a q_reference or q_init of the wrong length, a CoM threshold that is not a
    distance, q_free for an unknown leg or with the wrong number of joints, one q_init too
    few for evaluate_many."""
    from planner.errors import StanceFormatError

    robot = flat.robot
    with pytest.raises(UnknownLegError, match="unknown leg 'XX'"):
        StanceEvaluator.from_scenario(flat, priorities={"XX": 2.0})
    with pytest.raises(StanceFormatError, match=f"q_reference must have nq = {robot.model.nq}"):
        StanceEvaluator.from_scenario(flat, q_reference=np.zeros(robot.model.nq - 1))
    with pytest.raises(StanceFormatError, match="min_com_margin must be a distance in m"):
        StanceEvaluator.from_scenario(flat, min_com_margin="2 cm")
    evaluator = StanceEvaluator.from_scenario(flat)
    stance = _start_stance(flat)
    leg = robot.leg_names[0]
    with pytest.raises(UnknownLegError, match="unknown leg 'XX'"):
        evaluator.evaluate(Stance(stance.base_pose, stance.contacts, {"XX": np.zeros(3)}))
    with pytest.raises(StanceFormatError, match=f"q_free of leg {leg} needs 3 joint values"):
        evaluator.evaluate(Stance(stance.base_pose, {}, {leg: np.zeros(2)}))
    with pytest.raises(StanceFormatError, match=f"q_init must have nq = {robot.model.nq}"):
        evaluator.evaluate(stance, q_init=np.zeros(3))
    with pytest.raises(StanceFormatError, match=r"q_inits must have one entry per stance \(2\)"):
        evaluator.evaluate_many([stance, stance], [None])
    with pytest.raises(UnknownLegError, match=f"unknown leg 'XX' of robot {robot.name}"):
        evaluator.lifted_joints("XX", stance.base_pose)


# ---------------------------------------------------------------------------------------------
# found by the full mutation run of planner/stance.py, chunk 5 (#412-#513 of main c00880a,
# mut-stance2): the module's small helpers against values worked out by hand


def test_torque_ratio_reads_only_the_joints_with_a_positive_limit():
    """torque_ratio = max_j |tau_j| / tau_max_j over the joints with tau_max_j > 0: a joint
    with limit 0 (no limit) is skipped, a limit below 1 N m counts, |tau| is used, and a model
    with no limited joint (or no joint) has ratio 0."""
    from planner.stance import torque_ratio

    # joint 0 unlimited (3 N m would give inf), joint 1: 0.4 / 0.5, joint 2: 5 / 10
    assert torque_ratio([3.0, -0.4, 5.0], [0.0, 0.5, 10.0]) == pytest.approx(0.8, abs=1e-15)
    assert torque_ratio([0.3, -2.0], [2.0, 4.0]) == pytest.approx(0.5, abs=1e-15)
    assert torque_ratio([1.0, 2.0], [0.0, 0.0]) == 0.0
    assert torque_ratio([], []) == 0.0


def test_degenerate_contact_sets_are_coincident_or_collinear_at_any_place_and_scale():
    """_degenerate (the batch routing of evaluate_many): True for coincident points (spread
    <= 1e-9 m: four points exactly 1e-9 m from their centroid count as one point) and for
    collinear points away from the origin; False for every set spanning a plane: a unit-size
    triangle, a 1 x 0.2 m rectangle (second singular value 0.39 of the normalised set), a
    10 um triangle at (10, 10, 0) (the test is relative to the set's spread) and three
    collinear points plus one off the line. Three points have three singular values, so the
    collinearity test reads the second one (the third is 0 for every planar set)."""
    from planner.stance import _degenerate

    offset = np.array([3.0, -2.0, 0.5])
    square = np.array([[1e-9, 0.0, 0.0], [0.0, 1e-9, 0.0], [-1e-9, 0.0, 0.0], [0.0, -1e-9, 0.0]])
    assert np.all(np.linalg.norm(square - square.mean(axis=0), axis=1) == 1e-9)
    line = np.array([[10.0, 5.0, 2.0], [11.0, 5.0, 2.0], [12.0, 5.0, 2.0]])
    degenerate = {
        "one point twice": np.array([[1.0, 2.0, 0.3], [1.0, 2.0, 0.3]]),
        "three points 1e-10 m apart": 0.1 * square[:3] + offset,
        "four points 1e-9 m from their centroid": square,
        "three collinear points": line,
        "four collinear points": np.vstack([line, [[13.5, 5.0, 2.0]]]),
        "two points": np.array([[0.0, 0.0, 0.0], [0.3, 0.1, 0.0]]) + offset,
    }
    for name, points in degenerate.items():
        assert _degenerate(points), name
    spanning = {
        "unit triangle": np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]) + offset,
        "1 x 0.2 m rectangle": np.array(
            [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.2, 0.0], [0.0, 0.2, 0.0]]
        )
        + offset,
        "10 um triangle": np.array(
            [[10.0, 10.0, 0.0], [10.00001, 10.0, 0.0], [10.0, 10.00001, 0.0]]
        ),
        "a line and a point off it": np.vstack([line, [[11.0, 5.3, 2.0]]]),
    }
    for name, points in spanning.items():
        assert not _degenerate(points), name


def test_stacked_limits_pad_each_stance_to_the_most_rows_with_zeros():
    """_stacked_limits: per-stance (k, m_s, ...) arrays of unequal m_s stacked to
    (S, k, max m_s, ...), each stance's rows first and zero rows after them (all-zero rows
    with bound 0 constrain nothing); a stance without limits (None) is all zeros; None when no
    stance has any."""
    from planner.stance import _stacked_limits

    rng = np.random.default_rng(17)
    a2, a4 = rng.normal(size=(3, 2, 3)), rng.normal(size=(3, 4, 3))
    b2, b4 = rng.normal(size=(3, 2)), rng.normal(size=(3, 4))
    for small, large in ((a2, a4), (b2, b4)):
        out = _stacked_limits([large, None, small])
        assert out.shape == (3, 3, 4, *small.shape[2:])
        np.testing.assert_array_equal(out[0], large)
        np.testing.assert_array_equal(out[1], 0.0)
        np.testing.assert_array_equal(out[2, :, :2], small)
        np.testing.assert_array_equal(out[2, :, 2:], 0.0)
        np.testing.assert_array_equal(_stacked_limits([small, large])[0, :, :2], small)
    assert _stacked_limits([None, None]) is None


def _plan_state(evaluator, ev):
    """The plan state of an evaluation as the search writes it (planner.search's ``state``),
    with ``com_margin`` left to fill (None)."""
    from dataclasses import replace

    return replace(evaluator.plan_state(ev, "start", 0, None), com_margin=None)


def test_completed_plan_states_keep_the_torque_limits(flat):
    """complete_plan_states builds each state's torque rows (API.md A) from its q: with 80 N of
    payload solo12's knees bind at 2.7 N m, which shrinks the feasible CoM region, so the
    completed margin is the evaluation's own (computed with the evaluation's rows) and well
    below the margin of an evaluator without torque limits on the same state."""
    payload = robots.Payload(np.array([0.0, 0.0, -80.0]), np.zeros(3))
    limited = StanceEvaluator.from_scenario(flat, payload=payload)
    ev = limited.evaluate(_start_stance(flat))
    assert ev.ok and ev.com_margin is not None and limited.torque_limits
    state = _plan_state(limited, ev)
    (done,) = limited.complete_plan_states([state])
    assert done.com_margin == pytest.approx(ev.com_margin, abs=2e-4)
    free = StanceEvaluator.from_scenario(flat, payload=payload, torque_limits=False)
    (loose,) = free.complete_plan_states([state])
    assert loose.com_margin > done.com_margin + 0.1


def test_two_contacts_get_their_com_margin_in_every_mode(flat):
    """Two diagonal feet under solo12's CoM (CoM margin 0, see above) are a stance of two
    contacts: complete_plan_states fills its margin (0, not None), and mode "threshold" judges
    it like mode "exact": rejected at 1 cm (reason naming the threshold), accepted at 0."""
    feet = dict(flat.start.footholds)
    stance = Stance(flat.start.base_pose, {leg: feet[leg] for leg in ("LF", "RH")})
    evaluator = StanceEvaluator.from_scenario(flat, check_collisions=False, min_com_margin=0.0)
    ev = evaluator.evaluate(stance)
    assert ev.ok and len(ev.legs) == 2
    (done,) = evaluator.complete_plan_states([_plan_state(evaluator, ev)])
    assert done.com_margin == pytest.approx(0.0, abs=1e-9)
    for threshold, ok in ((0.01, False), (0.0, True)):
        judge = StanceEvaluator.from_scenario(
            flat, check_collisions=False, min_com_margin=threshold, com_margin="threshold"
        )
        for verdict in (judge.evaluate(stance), *judge.evaluate_many([stance])):
            assert verdict.ok == ok and verdict.com_margin is None, verdict.reason
            if not ok:
                assert verdict.reason == "CoM margin below threshold 10.0 mm"


# found by the full mutation run of planner/stance.py, chunk 4 (main 7a516b9 #307-#407,
# mut-stance2)


def test_capped_com_margins_at_exactly_the_closed_form_bound_and_in_a_mixed_group(flat):
    """com_margins(cap=): a stance whose closed-form bound rho (linear_com_margin_bound from its
    own forces) is exactly the cap is done by it (rho >= cap: distance rho, upper inf, no
    program); in one group (same contact count) a stance above the cap by rho and one below it
    get each their own margin: the solver's stays within [cap, its exact margin]."""
    from planner.com_margin import linear_com_margin_bound

    start = _start_stance(flat)
    pose = start.base_pose
    moved = robots.BasePose(
        np.asarray(pose.position) + np.array([0.05, 0.03, 0.0]), pose.quaternion
    )
    evaluator = StanceEvaluator.from_scenario(flat, check_collisions=False, min_com_margin=0.0)
    evals = evaluator.evaluate_many([start, Stance(moved, start.contacts)])
    assert all(e.ok for e in evals) and len({len(e.legs) for e in evals}) == 1
    arrays = evaluator._com_arrays(evals)
    rho = linear_com_margin_bound(
        arrays["positions"],
        arrays["normals"],
        arrays["mu"],
        np.array([e.all_forces_in_world for e in evals]),
        arrays["weight"],
        max_force=arrays["max_force"],
        limit_matrices=arrays["limit_matrices"],
        limit_bounds=arrays["limit_bounds"],
    )
    exact = [e.com_margin for e in evals]
    assert exact[1] < exact[0] and rho[1] < rho[0] < exact[1]  # 9.8 < 12.8 < 14.2 < 16.9 cm
    for cap in (float(rho[0]), float(np.mean(rho))):
        closed, solved = evaluator.com_margins(evals, cap=cap)
        assert closed.distance == float(rho[0]) and closed.upper == math.inf
        assert closed.programs == 0
        assert cap <= solved.distance <= exact[1] + 1e-9 and solved.programs > 0


def test_cables_report_every_tether_after_one_at_its_anchor(slope):
    """cables() with three tethers: one at its anchor (no direction), the rope, and a rope
    shorter than its distance to the anchor: every tether gets its attachment point and unit
    direction (the cable's, or +z for the one without), and the reason is the first tether's
    that fails, in tether order."""
    from dataclasses import replace

    rope = slope.tethers[0]
    pose = slope.start.base_pose
    cable = rope.cable(pose)
    slack = replace(rope, name="slack", anchor_in_world=rope.attachment_in_world(pose))
    short = replace(rope, name="short", max_length=0.5 * cable.length)
    points, directions, why = StanceEvaluator.from_scenario(
        slope, tethers=(slack, rope, short)
    ).cables(pose)
    np.testing.assert_allclose(points, np.tile(cable.attachment_in_world, (3, 1)), atol=1e-15)
    np.testing.assert_allclose(directions[0], [0.0, 0.0, 1.0], atol=0.0)
    np.testing.assert_allclose(directions[1:], np.tile(cable.direction_in_world, (2, 1)), atol=0)
    assert why.startswith("tether slack: ") and "at its anchor" in why
    _, _, why = StanceEvaluator.from_scenario(slope, tethers=(rope, short, slack)).cables(pose)
    assert why.startswith("tether short cannot reach: ")


def test_the_com_margin_of_an_evaluation_keeps_the_ropes_tension_limit(slope):
    """The CoM margin of a tethered evaluation (mode "exact") caps the rope at its max_tension
    (16 N on the slope, where the rope pulls its full 16 N): the CoM region is smaller than
    with a rope of 1e6 N, and equal to complete_plan_states' margin of the same state."""
    from dataclasses import replace

    stance = _start_stance(slope)
    rope = slope.tethers[0]
    capped = StanceEvaluator.from_scenario(slope)
    ev = capped.evaluate(stance)
    assert ev.ok and ev.tether_tensions[0] == pytest.approx(rope.max_tension, rel=1e-6)
    loose = StanceEvaluator.from_scenario(slope, tethers=(replace(rope, max_tension=1e6),))
    assert ev.com_margin < loose.evaluate(stance).com_margin - 5e-3
    (done,) = capped.complete_plan_states([_plan_state(capped, ev)])
    assert done.com_margin == pytest.approx(ev.com_margin, abs=2e-4)


def test_evaluate_many_of_stances_all_without_the_first_leg(flat):
    """evaluate_many when no stance of the batch has the robot's first leg (its batched IK is
    skipped, the other legs' still run): every stance gets evaluate's verdict and joints."""
    three = _leaning_three_leg_stance(flat)
    assert flat.robot.leg_names[0] not in three.contacts
    evaluator = StanceEvaluator.from_scenario(flat, check_collisions=False, min_com_margin=0.0)
    one = evaluator.evaluate(three)
    (batch,) = evaluator.evaluate_many([three])
    assert one.ok and batch.ok and batch.legs == one.legs
    np.testing.assert_allclose(batch.q, one.q, atol=1e-9)
    assert batch.min_margin == pytest.approx(one.min_margin, abs=1e-6)


def test_capped_mode_stops_at_the_closed_form_bound_above_the_cap(flat):
    """Mode "capped" (4 cm cap at a 2 cm threshold): the flat start's CoM margin (17 cm) is
    far above the cap, so evaluate reports the closed-form certificate of its own forces (a
    lower bound >= the cap, upper inf, no program), not the exact margin of mode "exact"."""
    stance = _start_stance(flat)
    exact = StanceEvaluator.from_scenario(flat, min_com_margin=0.02).evaluate(stance)
    capped = StanceEvaluator.from_scenario(flat, min_com_margin=0.02, com_margin="capped")
    ev = capped.evaluate(stance)
    result = ev.com_margin_result
    assert ev.ok and capped.com_margin_cap == pytest.approx(0.04, abs=1e-15)
    assert result.upper == math.inf and result.programs == 0 and result.calls == 0
    assert capped.com_margin_cap <= ev.com_margin == result.distance < exact.com_margin - 1e-3
    assert exact.com_margin_result.upper < math.inf


def test_stances_tipping_over_their_second_and_third_edge_name_it_in_their_certificate(flat):
    """The edge-moment proof of a tipping three-leg stance names the edge's two contacts
    (legs[e], legs[(e + 1) % 3]) for every edge e, also the last one (contacts 2 and 0): the
    flat start without RF pushed 10 cm forwards tips over RH-LF (edge 2), without RH pushed
    10 cm backwards over RF-LH (edge 1); evaluate_many gives the same reason (its batch path
    keeps no certificate)."""
    evaluator = StanceEvaluator.from_scenario(flat, check_collisions=False)
    start = flat.start.base_pose
    for drop, shift, legs, pair in (
        ("RF", 0.1, ("LF", "LH", "RH"), ["RH", "LF"]),
        ("RH", -0.1, ("LF", "RF", "LH"), ["RF", "LH"]),
    ):
        pose = robots.BasePose(start.position + np.array([shift, 0.0, 0.0]), start.quaternion)
        stance = Stance(pose, {leg: f for leg, f in flat.start.footholds.items() if leg != drop})
        (batch,) = evaluator.evaluate_many([stance])
        ev = evaluator.evaluate(stance)
        assert ev.reachable and ev.legs == legs and ev.distribution.method == "edge-moment"
        assert ev.distribution.extras["certificate"] == {"kind": "edge_moment", "edge": pair}
        for e in (ev, batch):
            assert e.reason == f"no force solution (tips over the edge {pair[0]}-{pair[1]})"
            assert e.min_margin == -math.inf and e.forces_in_world is None


def test_an_unbounded_squeeze_is_accepted_as_it_is(slope, monkeypatch):
    """An optimum at infinite internal squeeze (bounded False) is never certified by design: the
    evaluator keeps it (feasible, bounded False) without solving again by the general path."""
    import dataclasses

    import planner.stance as stance_module

    real = stance_module.solve_exact
    calls = []

    def unbounded(problem, opening="angle", fast=True):
        calls.append(fast)
        result = real(problem, opening=opening, fast=fast)
        extras = {**result.extras, "certified": False, "uncertified_reason": "unbounded"}
        return dataclasses.replace(result, bounded=False, extras=extras)

    monkeypatch.setattr(stance_module, "solve_exact", unbounded)
    ev = StanceEvaluator.from_scenario(slope).evaluate(_slope_stances(slope)["six feet"])
    assert calls == [True] and ev.feasible and ev.bounded is False, ev.reason


def test_the_com_threshold_test_leaves_every_other_reason_alone(flat):
    """Mode "threshold" tests the CoM margin only on stances that pass everything else (API.md
    F): at a 1 m threshold (no stance has that margin) a stance whose knee is overloaded keeps
    its torque-limit reason, a tipping stance its tipping reason, and the flat start fails by
    its CoM margin; evaluate and evaluate_many alike."""
    payload = robots.Payload(np.array([0.0, 0.0, -150.0]), np.zeros(3))
    settings = {"check_collisions": False, "com_margin": "threshold", "min_com_margin": 1.0}
    heavy = StanceEvaluator.from_scenario(flat, payload=payload, torque_limits=False, **settings)
    judge = StanceEvaluator.from_scenario(flat, **settings)
    start = flat.start.base_pose
    pose = robots.BasePose(start.position + np.array([0.1, 0.0, 0.0]), start.quaternion)
    tipping = Stance(pose, {leg: f for leg, f in flat.start.footholds.items() if leg != "RF"})
    for evaluator, stance, prefix in (
        (heavy, _start_stance(flat), "torque limit at joint "),
        (judge, tipping, "no force solution (tips over the edge "),
        (judge, _start_stance(flat), "CoM margin below threshold 1000.0 mm"),
    ):
        (batch,) = evaluator.evaluate_many([stance])
        for ev in (evaluator.evaluate(stance), batch):
            assert not ev.ok and ev.reason.startswith(prefix), ev.reason


def test_the_com_threshold_test_counts_the_rope_as_a_contact(slope):
    """Two middle feet and the rope (1 kN: the stance needs 17.5 N, more than the slope's
    16 N) are three contacts with a CoM margin of 2.4 cm: mode "threshold" accepts them at
    2 cm and rejects them at 3 cm, like mode "exact" (evaluate and evaluate_many)."""
    from dataclasses import replace

    start = _start_stance(slope)
    two = Stance(start.base_pose, {leg: start.contacts[leg] for leg in ("LM", "RM")})
    tethers = (replace(slope.tethers[0], max_tension=1e3),)
    settings = {"tethers": tethers, "check_collisions": False}
    exact = StanceEvaluator.from_scenario(slope, min_com_margin=0.0, **settings).evaluate(two)
    assert exact.ok and 0.02 < exact.com_margin < 0.03, exact.reason
    for threshold, ok in ((0.02, True), (0.03, False)):
        judge = StanceEvaluator.from_scenario(
            slope, min_com_margin=threshold, com_margin="threshold", **settings
        )
        (batch,) = judge.evaluate_many([two])
        for ev in (judge.evaluate(two), batch):
            assert ev.ok == ok and len(ev.legs) == 2 and ev.tether_names == ("rope",), ev.reason


def test_a_stance_needs_a_foot_and_two_contacts(flat, slope):
    """No force solution without a foot or with fewer than two contacts, said in the reason:
    one foot alone (solo12), and two ropes without a foot (the slope with a second rope), by
    evaluate and evaluate_many."""
    from dataclasses import replace

    rope = slope.tethers[0]
    second = replace(
        rope, name="rope2", attachment_in_base=rope.attachment_in_base + np.array([0.1, 0.06, 0.0])
    )
    ropes = StanceEvaluator.from_scenario(
        slope, tethers=(rope, second), check_collisions=False, com_margin="off", min_com_margin=0.0
    )
    feet = StanceEvaluator.from_scenario(flat, check_collisions=False)
    one = Stance(flat.start.base_pose, {"LF": flat.start.footholds["LF"]})
    for evaluator, stance, counts in (
        (feet, one, "1 foot contact(s), 0 tether(s)"),
        (ropes, Stance(slope.start.base_pose, {}), "0 foot contact(s), 2 tether(s)"),
    ):
        (batch,) = evaluator.evaluate_many([stance])
        for ev in (evaluator.evaluate(stance), batch):
            assert not ev.feasible and not ev.ok and ev.forces_in_world is None
            assert ev.reason == (
                f"no force solution ({counts}; at least one foot and two contacts needed)"
            )


def test_a_stance_without_a_force_solution_has_no_margins(flat, slope):
    """A reachable stance with no force solution (three feet that tip over an edge) has
    min_margin -inf (JSON null) and no forces; a tethered one (the rope's tension cap at 0.1 N)
    gives plan_contacts no forces and no margins, not the rope's margin alone."""
    from dataclasses import replace

    tipped = _start_stance(flat, drop=flat.robot.leg_names[:1])
    tipped = Stance(
        robots.BasePose(
            np.asarray(tipped.base_pose.position) + np.array([0.12, 0.0, 0.0]),
            tipped.base_pose.quaternion,
        ),
        tipped.contacts,
    )
    ev = StanceEvaluator.from_scenario(flat, check_collisions=False).evaluate(tipped)
    assert ev.reachable and not ev.feasible, ev.reason
    assert ev.min_margin == -math.inf and ev.margins is None and ev.to_dict()["min_margin"] is None
    weak = StanceEvaluator.from_scenario(
        slope,
        tethers=(replace(slope.tethers[0], max_tension=0.1),),
        check_collisions=False,
        com_margin="off",
        min_com_margin=0.0,
    )
    failed = weak.evaluate(_start_stance(slope))
    assert failed.reachable and not failed.feasible, failed.reason
    contacts, forces, margins = weak.plan_contacts(failed)
    assert contacts[-1].kind == "tether" and forces is None and margins is None


def test_an_unreachable_stance_has_a_nan_wrench_of_three_components(flat):
    """A stance stopped at the IK has no wrench yet: F_O and M_O are (3,) vectors of NaN (the
    documented shapes), from evaluate and from evaluate_many."""
    stance = _moved_foothold(_start_stance(flat), flat.robot.leg_names[1], [1.0, 0.0, 0.0])
    evaluator = StanceEvaluator.from_scenario(flat)
    (batch,) = evaluator.evaluate_many([stance])
    for ev in (evaluator.evaluate(stance), batch):
        assert not ev.reachable
        for vector in (ev.wrench_force_in_world, ev.wrench_moment_about_base_in_world):
            assert vector.shape == (3,) and np.all(np.isnan(vector))
