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

import robots
from forcedist.exact import solve_exact
from forcedist.problem import ContactProblem
from planner.foothold_map import best_stance, build_foothold_map, load_share, stance_of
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
    assert set(data) == {
        "base",
        "swing_leg",
        "evaluated",
        "stances_total",
        "seconds",
        "candidates",
        "best",
    }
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
        assert set(b) == {"contacts", "wrench", "forces", "margins", "opening_scale", "com_margin"}
        assert set(b["wrench"]) == {"force", "moment"}
        for c in b["contacts"]:
            assert set(c) == {"leg", "position", "normal", "mu", "priority"}
            assert c["leg"] != SWING
    # ranked: stances meeting the CoM margin threshold first, then by margin (compared to
    # 1e-9), ties by CoM margin; each CoM margin is the full evaluation's (1e-4 m bracket)
    threshold = context[1].min_com_margin
    passing = [b["com_margin"] >= threshold for b in data["best"]]
    assert passing == sorted(passing, reverse=True)
    for group in (True, False):
        pairs = zip(data["best"], passing, strict=True)
        margins = [min(b["margins"]) for b, p in pairs if p is group]
        assert all(a >= b - 1e-9 for a, b in itertools.pairwise(margins))
    for best in fmap.best:
        assert best.com_margin == pytest.approx(best.evaluation.com_margin, abs=1e-4)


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
        q[robot.leg(smap.swing_leg).q_indices] = smap.q_swing  # the lifted swing leg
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


def test_ties_in_margin_go_to_the_stance_farthest_from_tipping(context):
    """Among stances of equal margin the best is the one with the largest CoM margin: at least
    that of the stance whose least loaded foot carries the largest share (the pre-ranking), and
    on level ground the distance from its CoM to the support triangle's nearest edge."""
    scenario, evaluator, fmap = context
    smap = fmap.maps[0]
    share = load_share(smap, fmap.candidates)
    value = np.where(smap.standable, smap.min_margin, -np.inf)
    best = fmap.best[0]
    assert best.com_margin >= evaluator.min_com_margin
    for other in fmap.best[1:]:
        if abs(other.min_margin - best.min_margin) <= 1e-9:
            assert other.com_margin <= best.com_margin + 1e-12
    tied = smap.standable & (np.abs(value - best.min_margin) <= 1e-9)
    row = int(np.flatnonzero(tied)[np.argmax(share[tied])])  # the best load share
    entry = best_stance(evaluator, fmap.base_pose, fmap.candidates, smap, row)
    shared = evaluator.evaluate(stance_of(evaluator, entry, fmap.base_pose, fmap.candidates))
    if shared.ok:
        assert best.com_margin >= shared.com_margin - 1e-4
    if scenario.name == "flat":
        # vertical forces on level ground: the feasible CoM region is the support triangle
        assert best.min_margin == pytest.approx(1.0, abs=1e-12)
        tri = best.positions[:, :2]
        c = best.evaluation.com_in_world[:2]
        edges = []
        for i in range(3):
            p0, p1 = tri[i], tri[(i + 1) % 3]
            e = (p1 - p0) / np.linalg.norm(p1 - p0)
            edges.append(abs(e[0] * (c - p0)[1] - e[1] * (c - p0)[0]))
        assert best.com_margin == pytest.approx(min(edges), abs=1e-4)


def _toward(scenario, leg):
    """Horizontal unit vector from the start base toward the start foothold of ``leg``."""
    d = np.asarray(scenario.start.footholds[leg].position) - scenario.start.base_pose.position
    d[2] = 0.0
    return d / np.linalg.norm(d)


@pytest.mark.parametrize("name", ["incline", "flat"])
def test_leaning_toward_a_lifted_leg_ends_its_stance(name):
    """Fixed footholds, the body shifted toward the lifted leg: once the CoM's gravity line leaves
    the support triangle the stance has no force solution, and it never comes back (the triangle
    is convex). Margins are positive before. Every leg, flat and incline."""
    scenario = load_scenario(name)
    evaluator = StanceEvaluator.from_scenario(scenario, check_collisions=False)
    start = scenario.start.base_pose
    for swing in scenario.robot.leg_names:
        contacts = {leg: f for leg, f in scenario.start.footholds.items() if leg != swing}
        toward = _toward(scenario, swing)
        margins = []
        for shift in np.arange(-0.04, 0.16, 0.015):
            pose = robots.BasePose(start.position + shift * toward, start.quaternion)
            ev = evaluator.evaluate(Stance(pose, contacts))
            if not ev.reachable:  # the legs' workspace ends the scan
                break
            margins.append(ev.min_margin)
        feasible = np.isfinite(margins)
        assert feasible[0] and not feasible[-1], (swing, margins)
        first_fail = int(np.argmin(feasible))
        assert not np.any(feasible[first_fail:]), (swing, margins)
        assert min(margins[:first_fail]) > 0.0


def test_incline_margin_is_the_slope_angle_with_equal_priorities():
    """Equal priorities, one plane, one mu: every foot at the slope angle is optimal, so the
    margin is 1 - 22 deg / atan(0.65) wherever the CoM lies inside the triangle (Eq. 24)."""
    scenario = load_scenario("incline")
    evaluator = StanceEvaluator.from_scenario(scenario, check_collisions=False, priorities={})
    start = scenario.start.base_pose
    slope = math.radians(22.0)
    expected = 1.0 - slope / math.atan(0.65)
    seen = 0
    for swing in scenario.robot.leg_names:
        contacts = {leg: f for leg, f in scenario.start.footholds.items() if leg != swing}
        found = 0
        for shift in np.arange(-0.12, 0.0, 0.02):
            pose = robots.BasePose(
                start.position + shift * _toward(scenario, swing), start.quaternion
            )
            ev = evaluator.evaluate(Stance(pose, contacts))
            if ev.feasible:
                np.testing.assert_allclose(ev.margins, expected, atol=1e-6)
                found += 1
        assert found >= 2, swing
        seen += found
    assert seen >= 8


def test_leaning_toward_the_lifted_leg_lowers_the_map():
    """The foothold map of the stances lifting LF, on the same candidate footholds, with the body
    leaned 4 cm toward LF: fewer stances stand and the candidates' best margins drop."""
    scenario = load_scenario("flat")
    evaluator = StanceEvaluator.from_scenario(scenario, check_collisions=False)
    start = scenario.start.base_pose
    swing = "LF"
    shifted = robots.BasePose(start.position + 0.04 * _toward(scenario, swing), start.quaternion)
    base_map = build_foothold_map(evaluator, start, [swing], spacing=0.03, verify_best=False)
    footholds = {leg: c.footholds for leg, c in base_map.candidates.items()}
    leaned = build_foothold_map(
        evaluator, shifted, [swing], verify_best=False, candidate_footholds=footholds
    )
    for leg, cand in base_map.candidates.items():
        assert len(leaned.candidates[leg]) == len(cand)  # all still reachable
    before = base_map.maps[0].standable
    after = leaned.maps[0].standable
    assert after.sum() < 0.8 * before.sum(), (after.sum(), before.sum())

    def score(fmap):
        values = np.concatenate(list(fmap.best_margin.values()))
        return np.where(np.isfinite(values), values, 0.0)

    assert score(leaned).mean() < score(base_map).mean()


def test_time_budget_keeps_a_uniform_sample_with_lower_bound_margins(context, monkeypatch):
    """A budget too small for the map: a sample of every swing map's rows (each row solved as in
    the full map), ``stances_total`` counts all of them, and each candidate's best margin over
    the sample is at most its best over the full map. The clock is simulated: the solve of each
    chunk takes 1 s, so the 2.5 s budget keeps the first chunk and the one that still fits."""
    import planner.foothold_map as fm

    scenario, evaluator, fmap = context
    clock = [0.0]
    solve = fm.solve_stances_batch

    def slow_solve(*args, **kwargs):
        clock[0] += 1.0
        return solve(*args, **kwargs)

    monkeypatch.setattr(fm.time, "monotonic", lambda: clock[0])
    monkeypatch.setattr(fm, "solve_stances_batch", slow_solve)
    sample = build_foothold_map(
        evaluator,
        scenario.start.base_pose,
        [SWING],
        spacing=float(scenario.settings.foothold_spacing),
        verify_best=False,
        time_budget=2.5,
    )
    full = fmap.maps[0]
    part = sample.maps[0]
    assert sample.stances_total == len(full) == fmap.evaluated
    assert 0 < sample.evaluated == len(part) < len(full)
    # the rows kept are rows of the full map, with the same answers
    index = {tuple(c): r for r, c in enumerate(full.combos.tolist())}
    rows = np.array([index[tuple(c)] for c in part.combos.tolist()])
    assert np.all(np.diff(rows) > 0)
    np.testing.assert_array_equal(part.feasible, full.feasible[rows])
    np.testing.assert_allclose(part.min_margin, full.min_margin[rows], atol=1e-12)
    # spread over the map, not a prefix: rows from both halves of the meshgrid order
    assert rows.min() < len(full) // 2 < rows.max()
    for leg, best in sample.best_margin.items():
        assert np.all(best <= fmap.best_margin[leg] + 1e-12)


def test_chunked_solve_equals_one_batch(context):
    """Progress chunks (adaptive sizes) give exactly the one-call answer."""
    import planner.foothold_map as fm
    from forcedist.progress import progress_task

    _scenario, evaluator, fmap = context
    smap = fmap.maps[0]
    rows = np.arange(min(len(smap), 700))
    o = np.asarray(fmap.base_pose.position, dtype=float)
    picks = [(fmap.candidates[leg], j) for j, leg in enumerate(smap.support_legs)]
    positions = np.stack([c.positions[smap.combos[rows, j]] - o for c, j in picks], axis=1)
    normals = np.stack([c.normals[smap.combos[rows, j]] for c, j in picks], axis=1)
    mu = np.stack([c.mu[smap.combos[rows, j]] for c, j in picks], axis=1)
    priorities = np.array([evaluator.priorities[leg] for leg in smap.support_legs])
    args = (
        positions, normals, mu, priorities, smap.force_in_world[rows],
        smap.moment_about_base_in_world[rows], evaluator.opening, evaluator.max_normal_force,
    )  # fmt: skip
    task = progress_task("test", total=len(rows))
    done_rows, chunked = fm._solve_in_chunks(task, None, *args)
    _, whole = fm._solve_in_chunks(None, None, *args)
    np.testing.assert_array_equal(done_rows, rows)
    assert task.completed == len(rows)
    for a, b in zip(chunked, whole, strict=True):
        np.testing.assert_array_equal(a, b)
