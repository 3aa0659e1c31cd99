"""Foothold maps (planner.foothold_map): batch margins against forcedist, Pinocchio and physics.

Oracles: each best stance re-solved directly with forcedist.exact.solve_exact from the JSON alone;
a sample of infeasible (and feasible) combinations re-solved exactly; the numpy-assembled wrench
and torques against Pinocchio (robots.body_wrench / robots.joint_torques) for the assembled
configuration; the per-candidate best margin against a brute-force maximum; and leaning the body
toward a lifted leg lowering the margin.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from forcedist.exact import solve_exact

import robots
from forcedist.problem import ContactProblem
from planner.foothold_map import build_foothold_map
from planner.stance import Stance, StanceEvaluator
from scenarios import load_scenario

SWING = "RH"


@pytest.fixture(scope="module", params=["flat", "incline"])
def scenario_map(request):
    scenario = load_scenario(request.param)
    evaluator = StanceEvaluator.from_scenario(scenario)
    fmap = build_foothold_map(
        evaluator,
        scenario.start.base_pose,
        [SWING],
        spacing=float(scenario.settings.foothold_spacing),
    )
    return scenario, evaluator, fmap


def _problem_from_json(entry, base_position):
    """forcedist problem from a map's best entry: base origin, world axes."""
    o = np.asarray(base_position, dtype=float)
    force = np.asarray(entry["wrench"]["force"], dtype=float)
    moment_world = np.asarray(entry["wrench"]["moment"], dtype=float)
    contacts = entry["contacts"]
    return ContactProblem.from_arrays(
        [np.asarray(c["position"]) - o for c in contacts],
        [c["normal"] for c in contacts],
        [c["mu"] for c in contacts],
        force,
        moment_world - np.cross(o, force),  # M_O = M_W - o x F
        priorities=[c["priority"] for c in contacts],
    )


def _row_problem(fmap, evaluator, smap, row):
    """forcedist problem of one map row, rebuilt from the candidates (base origin, world axes)."""
    o = np.asarray(fmap.base_pose.position, dtype=float)
    picks = [(fmap.candidates[leg], smap.combos[row, j]) for j, leg in enumerate(smap.support_legs)]
    return ContactProblem.from_arrays(
        np.array([c.positions[i] for c, i in picks]) - o,
        np.array([c.normals[i] for c, i in picks]),
        np.array([c.mu[i] for c, i in picks]),
        smap.force_in_world[row],
        smap.moment_about_base_in_world[row],
        priorities=[evaluator.priorities[leg] for leg in smap.support_legs],
    )


@pytest.fixture()
def context(scenario_map):
    return scenario_map


def test_map_shape_and_json_keys(context):
    _scenario, _, fmap = context
    data = fmap.to_dict()
    assert set(data) == {"base", "swing_leg", "evaluated", "seconds", "candidates", "best"}
    assert data["swing_leg"] == SWING
    smap = fmap.maps[0]
    sizes = [len(fmap.candidates[leg]) for leg in smap.support_legs]
    assert all(s >= 4 for s in sizes), sizes
    assert data["evaluated"] == len(smap) == math.prod(sizes)
    assert 10**3 <= data["evaluated"] <= 10**5
    for c in data["candidates"]:
        assert set(c) == {"leg", "position", "normal", "mu", "best_margin"}
    assert data["best"], "a start pose must have standable three-leg stances"
    for b in data["best"]:
        assert set(b) == {"contacts", "wrench", "forces", "margins", "opening_scale"}
        assert set(b["wrench"]) == {"force", "moment"}
        for c in b["contacts"]:
            assert set(c) == {"leg", "position", "normal", "mu", "priority"}
            assert c["leg"] != SWING
    margins = [min(b["margins"]) for b in data["best"]]
    assert margins == sorted(margins, reverse=True)


def test_best_stances_resolved_by_forcedist(context):
    """Each best stance re-solved directly with solve_exact (from the JSON) gives its margin."""
    _, _, fmap = context
    data = fmap.to_dict()
    for entry in data["best"]:
        direct = solve_exact(_problem_from_json(entry, data["base"]["position"]), opening="angle")
        assert direct.feasible
        np.testing.assert_allclose(direct.margins, entry["margins"], atol=1e-6)
        assert direct.opening_scale == pytest.approx(entry["opening_scale"], abs=1e-6)
        # the reported forces balance the reported wrench
        problem = _problem_from_json(entry, data["base"]["position"])
        assert np.max(np.abs(problem.residual(entry["forces"]))) < 1e-6 * np.linalg.norm(
            entry["wrench"]["force"]
        )


def test_best_stances_pass_the_full_evaluation(context):
    _, _, fmap = context
    for best in fmap.best:
        ev = best.evaluation
        assert ev is not None and ev.reachable and ev.feasible and not ev.collision_pairs
        # full Pinocchio evaluation agrees with the leg-statics assembly
        np.testing.assert_allclose(ev.wrench_force_in_world, best.force_in_world, atol=1e-9)
        np.testing.assert_allclose(
            ev.wrench_moment_about_base_in_world, best.moment_about_base_in_world, atol=1e-6
        )
        np.testing.assert_allclose(ev.margins, best.margins, atol=1e-6)


def test_sampled_rows_agree_with_forcedist(context):
    """Infeasible rows are infeasible for forcedist too; feasible rows have the same margins."""
    _, evaluator, fmap = context
    smap = fmap.maps[0]
    rng = np.random.default_rng(7)
    infeasible = np.flatnonzero(~smap.feasible)
    feasible = np.flatnonzero(smap.feasible)
    assert feasible.size
    for row in rng.choice(infeasible, size=min(10, infeasible.size), replace=False):
        assert not solve_exact(_row_problem(fmap, evaluator, smap, row)).feasible
    for row in rng.choice(feasible, size=min(10, feasible.size), replace=False):
        direct = solve_exact(_row_problem(fmap, evaluator, smap, row))
        assert direct.feasible
        np.testing.assert_allclose(direct.margins, smap.margins[row], atol=1e-6)


def test_infeasible_rows_exist_on_flat():
    """On flat ground some candidate triangles leave the CoM outside: the map must mark them."""
    scenario = load_scenario("flat")
    evaluator = StanceEvaluator.from_scenario(scenario)
    fmap = build_foothold_map(
        evaluator, scenario.start.base_pose, [SWING], spacing=0.03, radius=0.15, verify_best=False
    )
    smap = fmap.maps[0]
    assert np.any(~smap.feasible) and np.any(smap.feasible)
    # flat: the optimum of a standable stance needs no friction at all (margin 1)
    np.testing.assert_allclose(smap.min_margin[smap.feasible], 1.0, atol=1e-6)
    rng = np.random.default_rng(3)
    for row in rng.choice(np.flatnonzero(~smap.feasible), size=5, replace=False):
        assert not solve_exact(_row_problem(fmap, evaluator, smap, row)).feasible


def test_assembled_statics_match_pinocchio(context):
    """Wrench and torques assembled from leg statics equal Pinocchio's for the assembled q."""
    scenario, evaluator, fmap = context
    robot = scenario.robot
    smap = fmap.maps[0]
    rng = np.random.default_rng(11)
    rows = rng.choice(np.flatnonzero(smap.feasible), size=min(5, int(smap.feasible.sum())))
    for row in rows:
        q = evaluator.q_reference.copy()
        q[:7] = fmap.base_pose.q7
        forces, normals = {}, {}
        for j, leg in enumerate(smap.support_legs):
            cand = fmap.candidates[leg]
            i = smap.combos[row, j]
            q[robot.leg(leg).q_indices] = cand.q_leg[i]
            forces[leg] = smap.forces_in_world[row, j]
            normals[leg] = cand.normals[i]
        wrench = robots.body_wrench(robot, q, evaluator.payload)
        np.testing.assert_allclose(smap.force_in_world[row], wrench.force_in_world, atol=1e-9)
        np.testing.assert_allclose(
            smap.moment_about_base_in_world[row], wrench.moment_about_base_in_world, atol=1e-9
        )
        torques = robots.joint_torques(robot, q, forces, normals_in_world=normals)
        assert bool(smap.torque_ok[row]) == torques.within_limits
        # the feet are on the candidates
        feet = robots.contact_points_in_world(
            robot, q, np.array([normals.get(leg, (0, 0, 1)) for leg in robot.leg_names])
        )
        for j, leg in enumerate(smap.support_legs):
            np.testing.assert_allclose(
                feet[robot.leg_names.index(leg)],
                fmap.candidates[leg].positions[smap.combos[row, j]],
                atol=1e-6,
            )


def test_best_margin_per_candidate_is_the_maximum(context):
    _, _, fmap = context
    smap = fmap.maps[0]
    value = np.where(smap.standable, smap.min_margin, -np.inf)
    for j, leg in enumerate(smap.support_legs):
        expected = np.full(len(fmap.candidates[leg]), -np.inf)
        for i in range(len(expected)):
            rows = smap.combos[:, j] == i
            if np.any(rows):
                expected[i] = value[rows].max()
        np.testing.assert_array_equal(fmap.best_margin[leg], expected)
    assert fmap.best[0].min_margin == pytest.approx(value.max())


@pytest.mark.parametrize("name", ["incline", "flat"])
def test_leaning_toward_a_lifted_leg_lowers_its_margins(name):
    """Shifting the base toward the lifted leg's foot lowers the margin of the stance lifting it.

    The footholds stay fixed; only the body (and so the centre of mass) moves. On the incline the
    margin decreases strictly until the stance fails; on flat ground it is 1 while the CoM is
    inside the support triangle and then the stance fails.
    """
    scenario = load_scenario(name)
    evaluator = StanceEvaluator.from_scenario(scenario, check_collisions=False)
    start = scenario.start.base_pose
    for swing in scenario.robot.leg_names:
        contacts = {leg: f for leg, f in scenario.start.footholds.items() if leg != swing}
        lifted = np.asarray(scenario.start.footholds[swing].position)
        toward = lifted - np.asarray(start.position)
        toward[2] = 0.0
        toward /= np.linalg.norm(toward)
        margins = []
        for shift in np.arange(0.0, 0.16, 0.01):
            pose = robots.BasePose(np.asarray(start.position) + shift * toward, start.quaternion)
            ev = evaluator.evaluate(Stance(pose, contacts))
            if not ev.reachable:
                break
            margins.append(ev.min_margin)
            if not ev.feasible:
                break
        assert len(margins) >= 3, (swing, margins)
        assert margins[-1] < margins[0], (swing, margins)
        finite = [m for m in margins if math.isfinite(m)]
        assert all(b <= a + 1e-9 for a, b in itertools.pairwise(finite)), (
            swing,
            margins,
        )
        if name == "incline":
            assert all(b < a for a, b in itertools.pairwise(finite)), (swing, margins)
