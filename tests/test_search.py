"""The stance-sequence search: plans for the shipped scenarios, re-verified from plan.json alone.

The slow tests plan each shipped scenario, write plan.json, and re-verify every state from the
file with Pinocchio (planner.verify: equilibrium, cones with the claimed margins, forward
kinematics on the contact points, wrench = gravity on the CoM, at most one contact change, base
steps <= 2 cm, goal reached), plus collisions with the scenario's terrain and the optimality of
the written margins re-solved by forcedist's exact solver. Plans are shared through the
session-scoped ``planned`` fixture (tests/conftest.py).

Determinism is tested with the process slowed down (a stance evaluator that sleeps): the budget is
counted in expansions and evaluations, so the plan must not change. The free body: on the 22
degree ramp the last state's base pitch is the ramp's within 1 degree, and support phases rotate
the body.
"""

from __future__ import annotations

import itertools
import json
import math
import time

import numpy as np
import pinocchio as pin
import pytest

from forcedist.exact import solve_exact
from forcedist.problem import Contact, ContactProblem
from planner.errors import PlannerError, SearchSettingsError
from planner.plan import read_plan, write_plan
from planner.search import SearchSettings, plan_scenario
from planner.stance import StanceEvaluator
from planner.support_phase import rotation_angle
from planner.verify import verify_plan
from robots import CollisionChecker
from scenarios import load_scenario

RAMP = math.radians(22.0)


def _resolver(scenario):
    """State -> optimal min margin, re-solved by forcedist.exact from the state's numbers and
    the leg joints' torque limits at its q (scenarios.scenario.torque_limit_rows)."""
    from robots import BasePose
    from scenarios.scenario import Foothold, torque_limit_rows

    cap = scenario.settings.max_normal_force

    def resolve(state) -> float:
        o = state.base_position
        feet = {c.leg: Foothold(c.position, c.normal, c.mu, "") for c in state.contacts}
        rows = torque_limit_rows(scenario.robot, BasePose.from_q(state.q), state.q, feet)
        contacts = tuple(
            Contact(c.position - o, c.normal, c.mu, c.priority, cap, c.leg, *rows.get(c.leg, ()))
            for c in state.contacts
        )
        problem = ContactProblem(contacts, state.wrench_force, state.wrench_moment)
        result = solve_exact(problem, opening=scenario.settings.opening)
        return float(np.min(result.margins)) if result.feasible else -math.inf

    return resolve


def _pitch(state) -> float:
    """Base pitch (rad, about y; negative = nose up) of a plan state."""
    x, y, z, w = state.base_quaternion
    rotation = pin.Quaternion(w, x, y, z).toRotationMatrix()
    return float(pin.rpy.matrixToRpy(rotation)[1])


def _check(scenario, result, tmp_path, resolve_every: int) -> None:
    assert result.success, result.message
    assert result.failure is None and result.plan.summary["failure"] is None
    path = write_plan(result.plan, tmp_path / "plan.json")
    plan = read_plan(path)
    checker = CollisionChecker(scenario.robot, scenario.terrain.meshes())
    resolve = _resolver(scenario)
    sampled = {id(s) for i, s in enumerate(plan.states) if i % resolve_every == 0}
    report = verify_plan(
        path,
        collision_check=lambda q, legs: checker.check(q, contact_legs=legs).pairs,
        resolve=lambda s: resolve(s) if id(s) in sampled else s.min_margin,
    )
    assert report.ok, report.failures[:5]
    assert report.reached_goal
    # the goal within its tolerance, and every shipped tolerance is <= 2 cm
    assert scenario.goal.tolerance <= 0.02
    last = plan.states[-1].base_position
    assert np.linalg.norm(last - scenario.goal.position) <= scenario.goal.tolerance + 1e-12
    assert plan.min_margin >= scenario.settings.margin_threshold
    assert report.max_base_step <= 0.02 + 1e-12
    # a walk, not a slide: feet moved, each change one contact at a time
    phases = [s.phase for s in plan.states]
    assert phases[0] == "start" and phases.count("lift") == phases.count("place") >= 4
    assert {len(s.contacts) for s in plan.states} == {3, 4}
    # the budget is counted: within it, and reported
    summary = plan.summary
    assert summary["expansions"] <= summary["max_expansions"]
    assert summary["evaluations"] <= summary["max_evaluations"]
    _check_ompl_summary(summary)


def _check_ompl_summary(summary) -> None:
    """Every support phase was planned by OMPL (BIT*, RRTConnect as fallback), and the
    optimiser's report is consistent: it never makes a phase's cost worse."""
    assert summary["ompl_calls"] == sum(summary["support_phases"].values())
    assert set(summary["support_phases"]) <= {"BITstar", "RRTConnect", "trivial", "failed"}
    opt = summary["optimizer"]
    assert opt["plan_phases"] >= 1 and sum(opt["plan_phase_rules"].values()) == opt["plan_phases"]
    assert set(opt["plan_phase_rules"]) <= {"satisfied", "constant", "dip", "polish", "fallback"}
    assert opt["cost_after"] <= opt["cost_before"] + 1e-9
    assert 0.0 <= opt["min_margin_after"] <= 1.0 and 0.0 <= opt["min_margin_before"] <= 1.0


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "resolve_every"),
    [
        ("flat", 1),
        ("stepping-stones", 2),
        ("stairs", 6),
        ("chimney", 4),
        ("incline", 8),
        ("rough", 8),
        ("mixed-friction", 8),
    ],
)
def test_shipped_scenario_plans_verify(name, resolve_every, tmp_path, planned):
    scenario, result = planned(name)
    _check(scenario, result, tmp_path, resolve_every)


# -- the free body --------------------------------------------------------------------------------


@pytest.mark.slow
def test_incline_body_pitches_with_the_ramp(planned):
    """Start pitched -15 deg; the body ends pitched with the 22 deg ramp (nose up: -22 deg)."""
    _, result = planned("incline")
    assert result.success, result.message
    states = result.plan.states
    assert _pitch(states[0]) == pytest.approx(math.radians(-15.0), abs=1e-6)
    assert _pitch(states[-1]) == pytest.approx(-RAMP, abs=math.radians(1.0))
    # the support phases rotate the body: consecutive support states differ in orientation
    rotations = [
        rotation_angle(a.base_quaternion, b.base_quaternion)
        for a, b in itertools.pairwise(states)
        if b.phase == "support"
    ]
    assert max(rotations) > 1e-3 and max(rotations) <= 0.05 + 1e-9


@pytest.mark.slow
def test_stairs_body_tilts_with_the_treads_and_all_feet_reach_the_landing(planned):
    _, result = planned("stairs")
    assert result.success, result.message
    pitches = [_pitch(s) for s in result.plan.states]
    # climbing: front feet higher than hind feet, the body pitched nose up on the way
    assert min(pitches) < math.radians(-3.0)
    # on the landing: level again, every foot on the landing (z = 0.15, x >= 0.7)
    last = result.plan.states[-1]
    assert abs(pitches[-1]) < math.radians(1.0)
    assert len(last.contacts) == 4
    for c in last.contacts:
        assert c.position[2] == pytest.approx(0.15, abs=1e-6), c.leg
        assert c.position[0] >= 0.7 + 0.02, c.leg


# -- determinism: the budget is counted, the clock is only a backstop ------------------------------


def _slowed(monkeypatch, seconds: float) -> list:
    """Every stance evaluation sleeps ``seconds`` first (a busy machine); returns the list that
    counts the sleeps."""
    original = StanceEvaluator.evaluate
    sleeps = []

    def slow(self, stance, q_init=None):
        time.sleep(seconds)
        sleeps.append(seconds)
        return original(self, stance, q_init)

    monkeypatch.setattr(StanceEvaluator, "evaluate", slow)
    return sleeps


def _same_states(a, b) -> None:
    assert len(a.plan.states) == len(b.plan.states)
    for sa, sb in zip(a.plan.states, b.plan.states, strict=True):
        assert np.array_equal(sa.q, sb.q)
        assert sa.legs == sb.legs and sa.phase == sb.phase
        assert np.array_equal(sa.forces, sb.forces)


def test_same_seed_same_plan_on_a_slowed_machine(monkeypatch):
    """A budget-limited partial plan (4 expansions) is the same when every evaluation is slowed
    down: nothing in the search looks at the clock except the backstop."""
    fast = plan_scenario("incline", max_expansions=4)
    sleeps = _slowed(monkeypatch, 0.004)
    slow = plan_scenario("incline", max_expansions=4)
    assert fast.expansions == slow.expansions == 4
    assert fast.evaluations == slow.evaluations
    assert fast.failure.stage == slow.failure.stage == "budget"
    _same_states(fast, slow)
    assert len(sleeps) >= slow.evaluations / 2  # it really was slowed down
    report = verify_plan(slow.plan, require_goal=False)
    assert report.ok, report.failures[:3]


def test_backstop_stops_the_search_and_says_so(monkeypatch):
    _slowed(monkeypatch, 0.02)
    result = plan_scenario("flat", time_limit=0.5)
    assert not result.success
    assert result.failure.stage == "backstop"
    assert "backstop 0.5 s reached" in result.message
    assert result.plan.summary["failure"]["stage"] == "backstop"
    report = verify_plan(result.plan, require_goal=False)
    assert report.ok, report.failures[:3]


#: plan.json summary keys that measure the run (wall clock, the backstop setting), not the plan
_CLOCK_KEYS = ("seconds", "time_limit", "message")


def _plan_json_without_clock(plan, path) -> dict:
    """The plan.json object written to ``path`` and read back, without the clock's summary
    keys (the message quotes the seconds)."""
    data = json.loads(write_plan(plan, path).read_text())
    for key in _CLOCK_KEYS:
        data["summary"].pop(key)
    return data


def test_flat_plan_is_deterministic_and_valid(planned, tmp_path):
    """The same seed gives the same plan.json with a different wall-clock backstop (600 s in the
    scenario, 250 s here; neither is reached): byte for byte, apart from the summary's clock
    keys."""
    _, a = planned("flat")
    b = plan_scenario("flat", time_limit=250.0)
    assert a.success and b.success
    assert a.plan.summary["time_limit"] == 600.0 and b.plan.summary["time_limit"] == 250.0
    assert max(a.seconds, b.seconds) < 250.0  # the backstop was not reached
    _same_states(a, b)
    assert _plan_json_without_clock(a.plan, tmp_path / "a.json") == _plan_json_without_clock(
        b.plan, tmp_path / "b.json"
    )
    report = verify_plan(a.plan)
    assert report.ok, report.failures[:3]
    summary = a.plan.summary
    assert summary["success"] and summary["states"] == len(a.plan.states)
    assert summary["min_margin"] == pytest.approx(a.plan.min_margin)
    assert summary["distance_to_goal"] <= 0.02  # flat arrives at its goal
    _check_ompl_summary(summary)
    # flat ground, vertical forces: margin 1 along every phase, the optimiser is skipped
    opt = summary["optimizer"]
    assert opt["plan_phase_rules"] == {"satisfied": opt["plan_phases"]}
    assert opt["search_optimizer_evaluations"] == 0


# -- why it failed ------------------------------------------------------------------------------


def test_infeasible_start_names_its_check():
    """The incline's start margin is 0.334 (analytic: 1 - 22 deg / atan 0.65); a threshold of 0.5
    makes the start infeasible, and the failure says so with the evaluator's reason."""
    scenario = load_scenario("incline")
    from dataclasses import replace

    strict = replace(scenario, settings=replace(scenario.settings, margin_threshold=0.5))
    result = plan_scenario(strict)
    assert not result.success and len(result.plan.states) == 0
    assert result.failure.stage == "start"
    assert result.failure.check.startswith("margin 0.334 below threshold 0.5")
    assert result.message.startswith("no plan: start stance infeasible: margin 0.334")
    assert result.plan.summary["failure"]["check"] == result.failure.check


def test_tipping_start_names_the_edge():
    """A payload moment that tips the robot over its front feet at the start."""
    import robots

    scenario = load_scenario("flat")
    from dataclasses import replace

    tipping = replace(scenario, payload=robots.Payload([0.0, 0.0, 0.0], [0.0, 20.0, 0.0]))
    result = plan_scenario(tipping)
    assert result.failure.stage == "start"
    assert "no force solution" in result.failure.check
    assert "start stance infeasible: no force solution" in result.message


def test_unreachable_goal_reports_the_frontier():
    scenario = load_scenario("flat").with_goal(displacement=[0.3, 0.0, 0.4])
    result = plan_scenario(scenario, max_expansions=12)
    assert not result.success
    assert result.failure.stage in ("budget", "frontier")
    assert "no plan" in result.message and "from the goal" in result.message
    assert "the best stance" in result.message
    assert result.distance_to_goal > scenario.goal.tolerance
    assert len(result.plan.states) >= 1
    report = verify_plan(result.plan, require_goal=False)
    assert report.ok, report.failures[:3]


def test_bad_settings_are_errors():
    with pytest.raises(PlannerError, match="gait"):
        plan_scenario("flat", SearchSettings(gait=("LF", "RF")))
    with pytest.raises(SearchSettingsError, match="max_expansions must be an integer >= 1"):
        plan_scenario("flat", max_expansions=0)
    with pytest.raises(SearchSettingsError, match="max_evaluations"):
        plan_scenario("flat", max_evaluations=2.5)
    with pytest.raises(SearchSettingsError, match="time_limit"):
        plan_scenario("flat", time_limit=-1.0)
    with pytest.raises(SearchSettingsError, match="alignment"):
        plan_scenario("flat", body_alignment=1.5)


# -- longer goals and other robots (slow; plans shared through the ``planned`` fixture) ----------


def _along(name: str, distance: float) -> list[float]:
    """The goal displacement ``distance`` m along a scenario's way (up the ramp / the chimney)."""
    if name == "incline":
        return [distance, 0.0, distance * math.tan(RAMP)]
    if name == "chimney":
        return [0.0, 0.0, distance]
    return [distance, 0.0, 0.0]


@pytest.mark.slow
@pytest.mark.parametrize(("name", "distance"), [("incline", 1.2), ("flat", 2.4), ("chimney", 0.24)])
def test_longer_goals_plan_verify_and_arrive(name, distance, tmp_path, planned):
    scenario, result = planned(name, displacement=_along(name, distance))
    _check(scenario, result, tmp_path, resolve_every=25)
    assert result.distance_to_goal <= 0.02
    if name == "incline":
        assert _pitch(result.plan.states[-1]) == pytest.approx(-RAMP, abs=math.radians(1.0))


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "robot"),
    [("stairs", "go1"), ("incline", "a1"), ("incline", "anymal_c"), ("flat", "hyq")],
)
def test_other_robots_plan_at_their_own_height(name, robot, tmp_path, planned):
    """One case per catalog robot (every robot x flat, incline, stairs plans: status-search.md,
    session 3). The goal is relative to each robot's settled start: go1 climbs the stairs to
    the landing at its standing height (0.274 m above it) instead of crouching to solo12's
    0.232 m, anymal_c climbs the ramp at its 0.54 m, hyq walks at its own height.
    (incline with anymal_c failed while the body kept the settled start's in-plane offset: the
    start pitched 15 degrees puts anymal_c's base 0.14 m behind its feet, and no hind foot could
    lift: "tips over the edge RH-LF"; :func:`planner.body_pose.standing_offset`.)"""
    scenario, result = planned(name, robot=robot)
    _check(scenario, result, tmp_path, resolve_every=25)
    last = result.plan.states[-1].base_position
    start = scenario.start.base_pose.position
    assert last[2] - start[2] == pytest.approx(scenario.goal.displacement[2], abs=0.02)
    if name == "stairs":  # every foot on the landing (z = 0.15, x >= 0.7)
        for c in result.plan.states[-1].contacts:
            assert c.position[2] == pytest.approx(0.15, abs=1e-6), c.leg
            assert c.position[0] >= 0.7 + 0.02, c.leg


def test_a_tall_robot_on_the_ramp_stands_over_its_feet_and_lifts_a_hind_foot():
    """The incline's start is settled pitched 15 degrees: anymal_c's feet land H sin(15 deg) ~
    0.14 m ahead of its hips, so the start's own in-plane offset puts the base that far behind
    the feet's centroid. The search's body carries the robot's level standing offset instead
    (``planner.body_pose.standing_offset``), and from there the left hind foot lifts at the
    first step with the CoM margin above the threshold (before, every lean tipped over RH-LF)."""
    from planner.body_pose import BodyModel
    from planner.search import SearchSettings, _Node, _Search

    scenario = load_scenario("incline", robot="anymal_c")
    start = scenario.start
    legs = scenario.leg_names
    own = BodyModel.from_start(
        start.base_pose.position, start.base_pose.rotation,
        {leg: start.footholds[leg].position for leg in legs},
    )  # fmt: skip
    assert own.offset_in_plane[0] < -0.12  # the settling's artefact
    search = _Search(scenario, SearchSettings(prescore_pool=1))
    np.testing.assert_allclose(search.body.offset_in_plane, search._standing_offset(), atol=1e-12)
    assert abs(search.body.offset_in_plane[0]) < 0.01
    ev = search.evaluate(search.x0, start.footholds)
    root = _Node(feet=dict(start.footholds), x=search.x0.copy(), q=np.asarray(ev.q), states=[],
                 parent=None, g=0.0, last_leg=-1, depth=0, min_margin=ev.min_margin)  # fmt: skip
    scored = search._prescore(root, "LH")
    assert scored, dict(root.rejections)
    _score, _beta, xb, _h, _feet = scored[0]
    support = {leg: f for leg, f in start.footholds.items() if leg != "LH"}
    q_lh = search.leg_on(xb, "LH", start.footholds["LH"])
    lift = search.evaluate(xb, support, q_free={"LH": q_lh}, touching=("LH",))
    assert lift.ok and lift.min_margin >= scenario.settings.margin_threshold


# -- leg choice (issue 14 item 2) ---------------------------------------------------------------

MUD_ISLAND = """name = "mud-island"
description = "LH stands on the only hold in a patch of mud; walk 0.09 m forward."

[robot]
name = "solo12"

[[surfaces]]
name = "mud"
type = "box"
mu = 0.8
size = [0.48, 0.45, 0.1]
center = [-0.21, 0.225, -0.05]
foothold = false

[[surfaces]]
name = "ground_front"
type = "plane"
mu = 0.8
size = [0.97, 1.0]
center = [0.515, 0.0, 0.0]

[[surfaces]]
name = "ground_right"
type = "plane"
mu = 0.8
size = [0.48, 0.5]
center = [-0.21, -0.25, 0.0]

[[surfaces]]
name = "pad"
type = "box"
mu = 0.8
size = [0.04, 0.04, 0.01]
center = [-0.1446, 0.1689, 0.005]

[start]
position = [0.0, 0.0, 0.2319]
[start.footholds]
LF = [0.1946, 0.1689, 0.0]
RF = [0.1946, -0.1689, 0.0]
LH = [-0.1446, 0.1689, 0.01]
RH = [-0.1946, -0.1689, 0.0]

[goal]
displacement = [0.09, 0.0, 0.0]
tolerance = 0.02

[planner]
margin_threshold = 0.1
time_limit = 600
max_expansions = 40
seed = 0
foothold_spacing = 0.03
"""


def _placed_legs(plan) -> list[str]:
    return [s.swing_leg for s in plan.states if s.phase == "place"]


def test_non_gaited_search_steps_another_leg_where_the_crawl_fails(tmp_path):
    """Solo-12's left hind foot stands on the only hold in a patch of mud (no foothold within a
    step) and needs no step: the strict crawl (LH first) has no child; the non-gaited search
    ranks LH last (within its arrival slack), steps the three others and arrives, every state
    re-verified from plan.json."""
    path = tmp_path / "mud-island.toml"
    path.write_text(MUD_ISLAND)
    scenario = load_scenario(path)
    crawl = plan_scenario(scenario, leg_order="cycle")
    assert not crawl.success
    assert crawl.failure.stage == "frontier"
    assert crawl.failure.check == "leg LH: no candidate foothold within one step"
    free = plan_scenario(scenario)
    assert free.plan.summary["leg_order"] == "free"
    assert free.success, free.message
    placed = _placed_legs(free.plan)
    assert "LH" not in placed and {"LF", "RF", "RH"} <= set(placed)
    report = verify_plan(write_plan(free.plan, tmp_path / "plan.json"), terrain=scenario.terrain)
    assert report.ok, report.failures[:5]
    assert report.reached_goal
    lh = [s for s in free.plan.states if "LH" in s.legs]
    assert len(lh) == len(free.plan.states)  # LH never leaves its pad
    points = np.array([c.position for s in free.plan.states for c in s.contacts])
    nearest = scenario.terrain.closest_points(points)
    names = {scenario.terrain.names[k] for k in nearest.surface_index}
    assert names <= {"ground_front", "ground_right", "pad"}  # no foot in the mud


def test_free_leg_order_walks_the_crawl_on_level_ground(planned):
    """Where every foot is a full step behind, all legs tie and the free ranking keeps the
    crawl cycle: the default (non-gaited) plan on flat steps LH, LF, RH, RF, LH, ..."""
    _scenario, result = planned("flat")
    assert result.success and result.plan.summary["leg_order"] == "free"
    placed = _placed_legs(result.plan)
    crawl = ("LH", "LF", "RH", "RF")
    assert placed == [crawl[i % 4] for i in range(len(placed))]


def test_three_contact_mode_moves_the_body_on_three_feet_only(tmp_path):
    """contact_mode "three" (Hong & Cipra Section 3.1): after the start (all feet down) lifts
    one foot, the body moves only while exactly three feet are in contact; each step places the
    free limb and lifts another at the same body pose. Re-verified from plan.json."""
    scenario = load_scenario("flat").with_goal(displacement=[0.12, 0.0, 0.0])
    result = plan_scenario(scenario, contact_mode="three", max_expansions=40)
    assert result.success, result.message
    plan = result.plan
    assert plan.summary["contact_mode"] == "three"
    report = verify_plan(write_plan(plan, tmp_path / "plan.json"), terrain=scenario.terrain)
    assert report.ok, report.failures[:5]
    _assert_body_moves_on_three_feet_only(plan.states)
    assert len(set(_placed_legs(plan))) == 4  # every foot stepped


def _assert_body_moves_on_three_feet_only(states) -> None:
    """After the first lift the base moves (1e-9 m, 1e-6 rad) only between two states with
    exactly three contacts, and every place is followed by a lift of another leg at the same
    base pose (place the free limb, lift another): never four feet down while the body moves."""
    first_lift = next(i for i, s in enumerate(states) if s.phase == "lift")
    moving = [
        i
        for i in range(first_lift + 1, len(states))
        if np.linalg.norm(states[i].base_position - states[i - 1].base_position) > 1e-9
        or rotation_angle(states[i].base_quaternion, states[i - 1].base_quaternion) > 1e-6
    ]
    assert moving, "the body moved"
    for i in moving:
        assert len(states[i].contacts) == 3 and len(states[i - 1].contacts) == 3, i
    for i, s in enumerate(states):
        if s.phase == "place":
            nxt = states[i + 1]
            assert nxt.phase == "lift" and nxt.swing_leg != s.swing_leg
            np.testing.assert_allclose(nxt.base_position, s.base_position, atol=1e-12)


@pytest.mark.slow  # ~20 s on a busy machine (26 expansions, 1,096 evaluations)
def test_three_contact_mode_reaches_the_flat_scenarios_own_goal(tmp_path):
    """contact_mode "three" walks the flat scenario's own 0.3 m: each step places the leg held
    in the air, so the search lifts legs that still need a step (a lift of an arrived leg wastes
    the next step; before that fix it shuffled the left legs and stopped 0.091 m short at 80
    expansions with RH never moved). The plan arrives within the 2 cm goal tolerance, every foot
    steps, and plan.json re-verifies with the terrain."""
    scenario = load_scenario("flat")
    result = plan_scenario(scenario, contact_mode="three", max_expansions=80)
    assert result.success, result.message
    path = write_plan(result.plan, tmp_path / "plan.json")
    plan = read_plan(path)
    last = plan.states[-1].base_position
    assert np.linalg.norm(last - scenario.goal.position) <= 0.02 + 1e-12
    report = verify_plan(path, terrain=scenario.terrain)
    assert report.ok, report.failures[:5]
    _assert_body_moves_on_three_feet_only(plan.states)
    assert len(set(_placed_legs(plan))) == 4


def test_leg_order_and_contact_mode_are_checked():
    with pytest.raises(SearchSettingsError, match="leg_order must be one of free, gait, cycle"):
        plan_scenario("flat", leg_order="wave")
    with pytest.raises(SearchSettingsError, match="contact_mode must be one of all, three"):
        plan_scenario("flat", contact_mode="two")


# -- climbing (issue 14 items 3-5) ---------------------------------------------------------------


def _arrived_and_verified(planned, name: str, tmp_path):
    """(scenario, result, plan read back from plan.json) of the shipped ``name`` (seed 0): the
    plan arrives and verify_plan with the terrain passes."""
    scenario, result = planned(name)
    assert result.success, result.message
    plan = read_plan(write_plan(result.plan, tmp_path / "plan.json"))
    report = verify_plan(plan, terrain=scenario.terrain)
    assert report.ok, report.failures[:5]
    assert report.reached_goal
    return scenario, result, plan


@pytest.mark.slow
def test_tethered_slope_is_climbed_on_its_rope(planned, tmp_path):
    """The hexapod climbs the 65 deg slab (mu 0.7) held by its 16 N rope: the plan arrives, and
    from plan.json alone (verify_plan: equilibrium with every contact, the cable's force along
    the line to its anchor and within its tension, torques within the XM430's real limits, the
    CoM margin recomputed) every state holds; every state carries the rope, and without it (the
    same feet, forces re-solved by forcedist) no state of the climb has a force solution."""
    from robots import load_robot

    scenario, _, plan = _arrived_and_verified(planned, "tethered-slope", tmp_path)
    robot = load_robot("hexapod")
    (tether,) = scenario.tethers
    assert plan.min_margin >= scenario.settings.margin_threshold
    for i, state in enumerate(plan.states):
        (rope,) = state.tethers
        assert rope.leg == "rope" and rope.max_tension == tether.max_tension
        np.testing.assert_allclose(rope.anchor, tether.anchor_in_world, atol=1e-12)
        tension = state.tether_tensions["rope"]
        assert 0.0 <= tension <= tether.max_tension * (1 + 1e-6), (i, tension)
        assert state.com_margin >= plan.com_margin_threshold - 1e-4
        for leg, tau in state.torques.items():
            assert np.all(np.abs(tau) <= robot.leg(leg).effort_limits * (1 + 1e-6)), (i, leg)
    # the rope carries most of the downhill pull W sin 65 = 21.2 N in every state
    tensions = np.array([s.tether_tensions["rope"] for s in plan.states])
    assert np.all(tensions >= 0.5 * tether.max_tension)
    # the feet alone cannot hold any state of the climb: drop the cable, re-solve exactly
    for state in plan.states[:: max(1, len(plan.states) // 8)]:
        # (no torque rows either: a relaxation, so infeasible here is infeasible with them)
        feet = [c for c in state.contacts if not c.is_tether]
        problem = ContactProblem(
            tuple(
                Contact(position=c.position - state.base_position, normal=c.normal, mu=c.mu)
                for c in feet
            ),
            state.wrench_force,
            state.wrench_moment,
        )
        assert not solve_exact(problem).feasible


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "displacement", "levels"),
    [("flat", None, {0.0}), ("stairs", (0.4, 0.0, 0.05), {0.0, 0.05, 0.1})],
    ids=["flat", "stairs-0.4"],
)
def test_hexapod_walks_flat_and_climbs_stairs(planned, tmp_path, name, displacement, levels):
    """The six-legged robot plans the shipped flat scenario (its goal is relative to the start,
    so the hexapod walks 0.3 m at its own height) and the stairs up onto the second tread (0.4 m
    ahead, 5 cm up; the whole 1.2 m climb onto the landing plans too, 59 steps, but takes ~5 min:
    benchmarks/bench_plan.py --climbing): re-verified from plan.json, every foot stepped, feet on
    every level on the way (ground, first and second tread), five or six feet down in every state
    (contact_mode "all"), torques within the XM430's 4.1 N m."""
    scenario, result = planned(name, robot="hexapod", displacement=displacement)
    assert result.success, result.message
    plan = read_plan(write_plan(result.plan, tmp_path / "plan.json"))
    assert plan.robot == "hexapod"
    report = verify_plan(plan, terrain=scenario.terrain)
    assert report.ok, report.failures[:5]
    assert report.reached_goal
    assert {len(s.contacts) for s in plan.states} == {5, 6}
    assert set(_placed_legs(plan)) == set(scenario.robot.leg_names)
    heights = {round(float(c.position[2]), 6) for s in plan.states for c in s.contacts}
    assert heights == levels
    assert plan.summary["max_torque_ratio"] <= 1.0 + 1e-6
    assert plan.min_margin >= scenario.settings.margin_threshold


@pytest.mark.slow
def test_wall_with_holds_is_climbed_facing_the_wall(planned, tmp_path):
    """The hexapod climbs the vertical wall on its 3 cm holds, body facing the wall: the plan
    arrives and every state holds from plan.json alone (verify_plan with the terrain: equilibrium,
    cones, every contact on the surface it names with that surface's normal and mu, torques within
    the XM430's real 4.1 N m, the CoM margin recomputed). Every contact is on a hold (a top,
    front or side face; never the wall, never an underside: ``max_foothold_tilt_deg = 90``);
    the body faces the wall (base z within 10 deg of the wall's normal) in every state; each
    swing backs its foot off the wall by at least the scenario's ``swing_retreat`` beyond the
    hold it left; and every
    sampled state needs the holds' friction: with frictionless holds (the same feet, forces
    re-solved without torque rows, a relaxation) none has a force solution."""
    from robots import load_robot

    scenario, result, plan = _arrived_and_verified(planned, "wall-holds", tmp_path)
    assert result.plan.summary["steps"] >= 3
    robot = load_robot("hexapod")
    holds = {s.name for s in scenario.terrain.surfaces if s.name.startswith("hold_")}
    assert len(holds) == 52
    wall_normal = np.array([1.0, 0.0, 0.0])
    retreat = float(scenario.settings.swing_retreat)
    assert retreat > 0.0
    data = robot.model.createData()
    for i, state in enumerate(plan.states):
        R = pin.Quaternion(np.array(state.base_quaternion, dtype=float)).toRotationMatrix()
        assert R[:, 2] @ wall_normal >= math.cos(math.radians(10.0)), i
        points = np.array([c.position for c in state.contacts])
        normals = np.array([c.normal for c in state.contacts])
        named = scenario.terrain.closest_points(points + 1e-3 * normals)
        for j, c in enumerate(state.contacts):
            surface = scenario.terrain.surfaces[int(named.surface_index[j])].name
            assert surface in holds, (i, c.leg, surface)
            assert c.normal[2] >= -1e-9, (i, c.leg, c.normal)  # max_foothold_tilt_deg 90
        assert state.com_margin >= plan.com_margin_threshold - 1e-4
        for leg, tau in state.torques.items():
            assert np.all(np.abs(tau) <= robot.leg(leg).effort_limits * (1 + 1e-6)), (i, leg)
    # the wall swing: the swinging foot backs off the wall by >= swing_retreat (u = base z is
    # within 10 deg of the wall's normal) beyond the contact point it left
    left_at: dict[str, float] = {}
    farthest: dict[tuple[int, str], tuple[float, float]] = {}
    for state in plan.states:
        if state.phase == "swing":
            pin.framesForwardKinematics(robot.model, data, np.asarray(state.q, dtype=float))
            leg = state.swing_leg
            x = float(data.oMf[robot.leg(leg).foot_frame_id].translation[0])
            key = (state.stance, leg)
            farthest[key] = (left_at[leg], max(x, farthest.get(key, (0.0, -np.inf))[1]))
        for c in state.contacts:
            left_at[c.leg] = float(c.position[0])
    assert farthest
    for key, (x0, x) in farthest.items():
        assert x - x0 >= retreat * math.cos(math.radians(10.0)) - 1e-6, (key, x0, x)
    # friction is needed: frictionless holds hold no state of the climb
    for state in plan.states[:: max(1, len(plan.states) // 8)]:
        problem = ContactProblem(
            tuple(
                Contact(position=c.position - state.base_position, normal=c.normal, mu=0.0)
                for c in state.contacts
            ),
            state.wrench_force,
            state.wrench_moment,
        )
        assert not solve_exact(problem).feasible
