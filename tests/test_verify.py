"""verify_plan: passes an exact synthetic plan, catches each kind of wrong plan."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _plan_helpers import standing_plan, with_physics

from planner.plan import Plan, read_plan, write_plan
from planner.verify import PlanVerificationError, Tolerances, verify_plan
from scenarios import list_scenarios


@pytest.fixture(scope="module")
def data() -> dict:
    return standing_plan(n_states=4).to_dict()


def _edited(data: dict, edit) -> Plan:
    copy = json.loads(json.dumps(data))
    edit(copy)
    return Plan.from_dict(copy)


def test_exact_plan_passes_from_file(data, tmp_path):
    path = write_plan(Plan.from_dict(data), tmp_path / "plan.json")
    report = verify_plan(path)
    assert report.ok, report.failures
    assert report.reached_goal
    assert report.max_base_step == pytest.approx(0.01)
    assert report.worst["equilibrium_residual"] < 1e-12
    assert report.worst["fk_error"] < 1e-9
    report.raise_if_failed()


def _tilt_force(d):
    # shear between two feet: equilibrium keeps, but the forces leave the zero-angle cones
    d["states"][1]["forces"][0][0] += 0.5
    d["states"][1]["forces"][1][0] -= 0.5
    d["states"][1]["forces"][0][1] += 0.0


def _two_contacts_change(d):
    s = d["states"][2]
    s["contacts"] = s["contacts"][:2]
    s["forces"] = s["forces"][:2]
    s["margins"] = s["margins"][:2]


def _jump(d):
    for s in d["states"][2:]:
        s["base"]["position"][0] += 0.05
        s["q"][0] += 0.05


def _slide(d):
    d["states"][2]["contacts"][0]["position"][1] += 0.004


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (_tilt_force, "outside its cone of margin"),
        (lambda d: d["states"][1]["forces"][0].__setitem__(2, 7.0), "do not balance"),
        (lambda d: d["states"][0]["q"].__setitem__(8, 0.9), "mm from its contact point"),
        (lambda d: d["states"][0]["wrench"]["moment"].__setitem__(0, 0.05), "wrench differs"),
        (lambda d: d.__setitem__("margin_threshold", 1.5), "below threshold"),
        (lambda d: d["states"][3].__setitem__("opening_scale", 0.5), "opening scale"),
        (_two_contacts_change, "2 contacts change"),
        (_jump, "base moves 6.00 cm"),
        (_slide, "slides"),
        (lambda d: d["states"][1]["q"].__setitem__(7, 11.0), "outside"),
        (lambda d: d["goal"].__setitem__("position", [5.0, 0.0, 0.2]), "from the goal"),
    ],
)
def test_wrong_plans_fail(data, edit, message):
    report = verify_plan(_edited(data, edit))
    assert not report.ok
    assert any(message in f for f in report.failures), report.failures
    with pytest.raises(PlanVerificationError, match="failed verification"):
        report.raise_if_failed()


def test_goal_not_required_for_partial_plans(data):
    plan = _edited(data, lambda d: d["goal"].__setitem__("position", [5.0, 0.0, 0.2]))
    report = verify_plan(plan, require_goal=False)
    assert report.ok and not report.reached_goal


def test_payload_changes_the_expected_wrench(data):
    plan = _edited(
        data, lambda d: d.__setitem__("payload", {"force": [0, 0, -2.0], "moment": [0] * 3})
    )
    report = verify_plan(plan)
    assert any("wrench differs" in f for f in report.failures)


def test_payload_moment_enters_the_expected_wrench(data):
    """A payload's moment about the base is part of the wrench verify expects (gravity on the CoM
    plus the payload): states that carry it verify it (no wrench failure, +M_p), states that
    leave it out fail."""
    moment = [0.05, -0.02, 0.0]

    def with_payload(d, written: bool):
        d["payload"] = {"force": [0.0, 0.0, 0.0], "moment": moment}
        if written:
            for state in d["states"]:
                state["wrench"]["moment"] = (np.add(state["wrench"]["moment"], moment)).tolist()

    carried = verify_plan(_edited(data, lambda d: with_payload(d, True)))
    assert not any("wrench differs" in f for f in carried.failures), carried.failures
    assert any("do not balance" in f for f in carried.failures)  # the forces were not redone
    missing = verify_plan(_edited(data, lambda d: with_payload(d, False)))
    assert any("wrench differs" in f for f in missing.failures)


def test_worst_values_are_the_worst_state(data):
    """``report.worst`` holds the largest error of each kind over the states (the smallest CoM
    margin): one state's knee set to 1 rad (its foot off its contact point), another state's
    forces unbalanced; each worst value is that state's, not the others' round-off."""

    def edit(d):
        d["states"][2]["q"][8] = 1.0
        d["states"][1]["forces"][0][2] += 3.0

    report = verify_plan(_edited(data, edit))
    states = report.states
    for key, bad in (("fk_error", 2), ("equilibrium_residual", 1)):
        values = [getattr(r, key) for r in states]
        assert values[bad] > 1e-3 and max(v for i, v in enumerate(values) if i != bad) < 1e-9
        assert report.worst[key] == values[bad], key
    for key in ("wrench_error", "cone_violation", "torque_ratio"):
        assert report.worst[key] == max(getattr(r, key) for r in states), key
    com = [r.com_margin for r in states if np.isfinite(r.com_margin)]
    assert len(set(com)) > 1 and report.worst["com_margin"] == min(com)


def test_base_quaternion_must_match_q(data):
    """The base orientation written beside q must be q[3:7] (up to the sign of a quaternion)."""
    import math

    def turn(d):
        half = 0.5 * math.radians(3.0)
        d["states"][1]["base"]["quaternion"] = [0.0, 0.0, math.sin(half), math.cos(half)]

    report = verify_plan(_edited(data, turn))
    assert any(f == "state 1: q[3:7] differs from the base quaternion" for f in report.failures)

    def flip(d):  # -q is the same rotation
        d["states"][1]["base"]["quaternion"] = [-x for x in d["states"][1]["base"]["quaternion"]]

    assert verify_plan(_edited(data, flip)).ok


def test_torque_limit_is_checked(data):
    # a 1000 N m limit (solo12 URDF) is far; a tight tolerance model shows the check acts
    from robots import load_robot

    model = load_robot("solo12").model.copy()
    model.effortLimit[6:] = 1e-3
    report = verify_plan(Plan.from_dict(data), model=model)
    assert any("beyond the limit" in f for f in report.failures)


def test_collision_and_optimality_hooks(data):
    plan = Plan.from_dict(data)
    hit = verify_plan(plan, collision_check=lambda q, legs: [("FL_LOWER_LEG", "terrain:ground")])
    assert any("collision between FL_LOWER_LEG" in f for f in hit.failures)
    better = verify_plan(plan, resolve=lambda s: 0.5)
    assert any("not the optimum" in f for f in better.failures)
    same = verify_plan(plan, resolve=lambda s: 1.0)
    assert same.ok


def test_base_step_tolerance_is_a_parameter(data):
    report = verify_plan(Plan.from_dict(data), tolerances=Tolerances(max_base_step=0.005))
    assert any("at most 0.5 cm" in f for f in report.failures)
    assert np.isfinite(report.distance_to_goal)


def test_torques_act_at_the_contact_points(data):
    """With tangential forces the torque ratio is that of the contact-point Jacobian
    (robots.joint_torques with normals), not of the foot-centre one."""
    from dataclasses import replace

    from robots import joint_torques, load_robot

    robot = load_robot("solo12")
    plan = Plan.from_dict(data)
    state = plan.states[0]
    points = np.array([c.position for c in state.contacts])
    edge = (points[1] - points[0]) / np.linalg.norm(points[1] - points[0])
    forces = np.array(state.forces)
    forces[0] += 5.0 * edge  # an internal squeeze along C1C2: equilibrium is unchanged
    forces[1] -= 5.0 * edge
    squeezed = replace(plan, states=(replace(state, forces=forces),))
    report = verify_plan(squeezed, require_goal=False).states[0]
    assert report.equilibrium_residual < 1e-9
    by_leg = {c.leg: forces[i] for i, c in enumerate(state.contacts)}
    normals = {c.leg: c.normal for c in state.contacts}

    def ratio(torques):
        return float(np.max(np.abs(torques.tau) / torques.effort_limits))

    at_contacts = ratio(joint_torques(robot, state.q, by_leg, normals_in_world=normals))
    at_centres = ratio(joint_torques(robot, state.q, by_leg))
    assert report.torque_ratio == pytest.approx(at_contacts, rel=1e-9)
    assert abs(at_contacts - at_centres) > 1e-3 * at_contacts  # the two Jacobians differ


@pytest.fixture(scope="module")
def physics() -> dict:
    return with_physics(standing_plan(n_states=4), threshold=0.05).to_dict()


def test_com_margin_and_torques_are_recomputed(physics, tmp_path):
    path = write_plan(Plan.from_dict(physics), tmp_path / "plan.json")
    report = verify_plan(path)
    assert report.ok, report.failures
    # the recomputed CoM margin is the hand-computed distance to the rectangle's edge
    for state, written in zip(report.states, physics["states"], strict=True):
        assert state.com_margin == pytest.approx(written["com_margin"], abs=1e-4)
    assert 0.05 < report.worst["com_margin"] < 0.2


def _set_state(i: int, key: str, value):
    return lambda d: d["states"][i].__setitem__(key, value)


def _scale_torques(d):
    leg = next(iter(d["states"][1]["torques"]))
    d["states"][1]["torques"][leg] = [t * 1.01 + 0.01 for t in d["states"][1]["torques"][leg]]


def _limit_torques(d):
    d["effort_limits"] = dict.fromkeys(d["effort_limits"], 0.5)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d["states"][2].__setitem__("com_margin", d["states"][2]["com_margin"] + 0.005),
         "differs from the recomputed"),
        (lambda d: d.__setitem__("min_com_margin", 0.5), "below the threshold"),
        (_set_state(0, "com_margin", None), "no com_margin written"),
        (_scale_torques, "written torques of leg"),
        (_set_state(3, "torque_ratio", 0.9), "written torque ratio"),
        (_limit_torques, "beyond the limit 0.50"),
        (lambda d: d["effort_limits"].__setitem__("FL_KFE", 9.0), "exceeds the robot model's"),
    ],
)  # fmt: skip
def test_wrong_com_margins_and_torques_fail(physics, edit, message):
    report = verify_plan(_edited(physics, edit))
    assert not report.ok
    assert any(message in f for f in report.failures), report.failures


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("name", list_scenarios())
def test_shipped_plans_keep_the_com_margin_and_real_torque_limits(planned, name, seed, tmp_path):
    """Every shipped scenario and seed plans; every state of the plan keeps its CoM margin
    threshold and the robot's real actuator limits, re-checked from plan.json alone
    (verify_plan: the CoM margin recomputed from the state's numbers, the torques from q and the
    forces with Pinocchio)."""
    from robots import load_robot

    scenario, result = planned(name, seed)
    assert result.success, result.message
    plan = read_plan(write_plan(result.plan, tmp_path / "plan.json"))
    report = verify_plan(plan)
    assert report.ok, report.failures[:5]
    robot = load_robot(plan.robot)
    real = {
        joint: float(limit)
        for leg in robot.legs
        for joint, limit in zip(leg.joint_names, leg.effort_limits, strict=True)
    }
    assert plan.effort_limits == pytest.approx(real)  # the catalog's limits, not raised
    assert plan.com_margin_threshold == pytest.approx(scenario.settings.min_com_margin)
    assert plan.com_margin_threshold > 0.0
    for state, checked in zip(plan.states, report.states, strict=True):
        # the written value is the lower end of a bracket at most 1e-4 m wide around the truth
        assert state.com_margin >= plan.com_margin_threshold - 1e-4
        assert checked.com_margin >= plan.com_margin_threshold - 1e-4
        assert checked.torque_ratio <= 1.0 + 1e-6
        for leg, tau in state.torques.items():
            assert np.all(np.abs(tau) <= robot.leg(leg).effort_limits * (1 + 1e-6))
    assert plan.summary["min_com_margin"] == pytest.approx(plan.smallest_com_margin)
    assert plan.summary["max_torque_ratio"] == pytest.approx(plan.largest_torque_ratio)


def test_an_unloaded_foot_is_inside_its_cone(data):
    """A foot that touches without load (F = 0, e.g. just placed) passes: the state's weight is
    carried by the other three feet (vertical forces balancing it exactly); a pulling foot
    fails."""
    from _plan_helpers import vertical_forces

    plan = Plan.from_dict(data)
    state = plan.states[1]
    points = np.array([c.position for c in state.contacts])
    com_moment = state.wrench_moment  # M_O = (c - o) x m g: recover c - o (horizontal part)
    weight = -state.wrench_force[2]
    com = state.base_position + np.array([com_moment[1], -com_moment[0], 0.0]) / weight
    for foot in range(len(points)):  # a foot whose three others carry the CoM pushing
        rest = [i for i in range(len(points)) if i != foot]
        forces = np.zeros_like(state.forces)
        forces[rest] = vertical_forces(points[rest], state.base_position, com, weight)
        if np.all(forces[rest, 2] > 0.0):
            break
    assert np.all(forces[rest, 2] > 0.0) and np.all(forces[foot] == 0.0)

    def unload(d):
        d["states"][1]["forces"] = forces.tolist()

    report = verify_plan(_edited(data, unload))
    assert report.ok, report.failures
    pulled = verify_plan(_edited(data, lambda d: d["states"][1]["forces"][0].__setitem__(2, -1.0)))
    assert any("does not push" in f for f in pulled.failures)


# -- real plans: every phase, the footholds against the terrain ---------------------------------


@pytest.fixture(scope="module")
def incline(planned):
    """The shared incline plan (margins 0.33 < 1, opening scale > 0: real cones) as plan.json
    data, and its scenario."""
    scenario, result = planned("incline")
    assert result.success, result.message
    return scenario, result.plan.to_dict()


def _first_state(data: dict, phase: str) -> dict:
    """A one-state plan: the first state of ``phase`` of the plan ``data`` (a lift or swing
    state has 3 contacts, a place state 4 with the new foothold)."""
    index = next(i for i, s in enumerate(data["states"]) if s["phase"] == phase)
    one = json.loads(json.dumps(data))
    one["states"] = [one["states"][index]]
    return one


def _squeeze(d):
    """An internal force along the line between contacts 0 and 1: equilibrium holds, the two
    forces leave every cone (the squeeze is twice the larger force)."""
    s = d["states"][0]
    p = np.array([c["position"] for c in s["contacts"]])
    edge = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])
    t = 2.0 * max(np.linalg.norm(f) for f in s["forces"])
    s["forces"][0] = (np.array(s["forces"][0]) - t * edge).tolist()
    s["forces"][1] = (np.array(s["forces"][1]) + t * edge).tolist()


def _claim_larger_margins(d):
    """Claim margins 0.05 larger than the optimum's: the optimal forces lie on the boundary of
    the cones of the true margins, so they leave the narrower claimed cones."""
    s = d["states"][0]
    s["margins"] = [m + 0.05 for m in s["margins"]]


def _unbalance(d):
    s = d["states"][0]
    s["forces"][0][2] += 0.05 * abs(s["wrench"]["force"][2])


def _pull(d):
    s = d["states"][0]
    i = int(np.argmax([np.linalg.norm(f) for f in s["forces"]]))  # a loaded foot
    s["forces"][i] = [-x for x in s["forces"][i]]


def _raise_contact(d):
    d["states"][0]["contacts"][0]["position"][2] += 0.005


def _tilt_normal(d):
    c = d["states"][0]["contacts"][0]
    n = np.array(c["normal"])
    axis = np.cross(n, [0.0, 1.0, 0.0] if abs(n[1]) < 0.9 else [1.0, 0.0, 0.0])
    axis /= np.linalg.norm(axis)
    angle = np.radians(5.0)
    c["normal"] = (n * np.cos(angle) + np.cross(axis, n) * np.sin(angle)).tolist()


def _wrong_swing_leg(d):
    s = d["states"][0]
    s["swing_leg"] = next(c["leg"] for c in s["contacts"])


PHASE_EDITS = [
    (_unbalance, "do not balance"),
    (_squeeze, "outside its cone of margin"),
    (_claim_larger_margins, "outside its cone of margin"),
    (_pull, "does not push"),
    (lambda d: d.__setitem__("margin_threshold", d["states"][0]["margins"][0] + 0.01),
     "below threshold"),
    (lambda d: d["states"][0].__setitem__("opening_scale", 0.5 * d["states"][0]["opening_scale"]),
     "opening scale"),
    (lambda d: d["states"][0]["q"].__setitem__(8, d["states"][0]["q"][8] + 0.2),
     "mm from its contact point"),
    (lambda d: d["states"][0]["wrench"]["moment"].__setitem__(1, 0.5), "wrench differs"),
    (lambda d: d["states"][0]["q"].__setitem__(1, d["states"][0]["q"][1] + 0.01),
     "differs from the base position"),
    (lambda d: d.__setitem__("effort_limits", dict.fromkeys(d["effort_limits"], 0.05)),
     "beyond the limit 0.05"),
    (lambda d: d["states"][0].__setitem__("com_margin", d["states"][0]["com_margin"] + 0.003),
     "differs from the recomputed"),
    (_raise_contact, "mm off the terrain"),
    (_tilt_normal, "deg from the normal of surface"),
    (lambda d: d["states"][0]["contacts"][1].__setitem__("mu", 1.5), "differs from surface"),
    (lambda d: d["states"][0]["contacts"][1].__setitem__(
        "mu", 0.5 * d["states"][0]["contacts"][1]["mu"]), "differs from surface"),  # lower mu too
]  # fmt: skip


@pytest.mark.parametrize("phase", ["lift", "swing", "place"])
def test_states_of_every_phase_pass(incline, phase):
    scenario, data = incline
    one = _first_state(data, phase)
    assert len(one["states"][0]["contacts"]) == (4 if phase == "place" else 3)
    report = verify_plan(Plan.from_dict(one), require_goal=False, terrain=scenario.terrain)
    assert report.ok, report.failures


@pytest.mark.parametrize("phase", ["lift", "swing", "place"])
@pytest.mark.parametrize(
    ("edit", "message"), PHASE_EDITS, ids=[message for _, message in PHASE_EDITS]
)
def test_bad_states_of_every_phase_fail(incline, phase, edit, message):
    """Each kind of wrong state is caught in a lift, a swing (3 contacts) and a place state,
    and the failure names that state."""
    scenario, data = incline
    report = verify_plan(
        _edited(_first_state(data, phase), edit), require_goal=False, terrain=scenario.terrain
    )
    assert any(f.startswith("state 0: ") and message in f for f in report.failures), report.failures


@pytest.mark.parametrize("phase", ["lift", "swing"])
def test_a_lifted_leg_must_be_the_swing_leg(incline, phase):
    report = verify_plan(
        _edited(_first_state(incline[1], phase), _wrong_swing_leg), require_goal=False
    )
    assert any("is off the ground but swing_leg is" in f for f in report.failures), report.failures


def test_the_whole_plan_lies_on_the_terrain(incline):
    """Every state of the shared incline plan passes, footholds included; the check needs the
    terrain: without it a floating foot is only caught by kinematics."""
    scenario, data = incline
    plan = Plan.from_dict(data)
    report = verify_plan(plan, terrain=scenario.terrain)
    assert report.ok, report.failures[:5]
    moved = _edited(_first_state(data, "support"), _raise_contact)
    assert not any("off the terrain" in f for f in verify_plan(moved, require_goal=False).failures)


# -- tethers (issue 14) -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tethered():
    from _plan_helpers import tethered_plan

    return tethered_plan().to_dict()


def test_tethered_plan_verifies_from_file(tethered, tmp_path):
    """The slope's states with the rope as a contact pass every check from plan.json alone:
    the rope's attachment from the frame and offset, its force along the cable within 16 N,
    equilibrium with every contact, torques with the cable on the base rows, the CoM margin
    recomputed with the cable."""
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(tethered))
    report = verify_plan(path, require_goal=False)
    assert report.ok, report.failures
    # the feet against the terrain (check 8); the rope's point is on the robot, not a foothold
    from scenarios import load_scenario

    terrain = load_scenario("tethered-slope").terrain
    on_terrain = verify_plan(path, require_goal=False, terrain=terrain)
    assert on_terrain.ok, on_terrain.failures
    plan = read_plan(path)
    for state, checked in zip(plan.states, report.states, strict=True):
        (rope,) = state.tethers
        assert rope.kind == "tether" and rope.leg == "rope" and rope.mu == 0.0
        assert rope.max_tension == 16.0
        assert 0.0 < state.tether_tensions["rope"] <= 16.0 * (1 + 1e-12)
        assert "rope" not in state.legs and state.min_margin < 1.0  # the feet's margins
        assert checked.com_margin >= plan.com_margin_threshold - 1e-4


def _tether(d: dict, state: int = 0) -> int:
    return next(i for i, c in enumerate(d["states"][state]["contacts"]) if c["kind"] == "tether")


def _push(d):
    i = _tether(d)
    d["states"][0]["forces"][i] = (-np.array(d["states"][0]["forces"][i])).tolist()
    d["states"][0]["contacts"][i].pop("tension")


def _overload(d):
    d["states"][0]["contacts"][_tether(d)]["max_tension"] = 10.0


def _skew(d):
    i = _tether(d)
    f = np.array(d["states"][0]["forces"][i])
    d["states"][0]["forces"][i] = (f + np.array([0.0, 0.05 * np.linalg.norm(f), 0.0])).tolist()
    d["states"][0]["contacts"][i].pop("tension")


def _redirect(d):
    d["states"][0]["contacts"][_tether(d)]["anchor"] = [0.9, 0.3, 1.5]


def _detach(d):
    d["states"][0]["contacts"][_tether(d)]["offset"] = [0.0, 0.0, 0.05]


@pytest.mark.parametrize(
    "edit, message",
    [
        (_push, "tether rope pushes"),
        (_overload, "tether rope tension 16.000 N beyond its largest 10.000 N"),
        (_skew, "deg off its cable"),
        (_redirect, "deg off the line to its anchor"),
        (_detach, "tether rope is 20.00 mm from its attachment point"),
    ],
    ids=["pushing", "over its limit", "off the cable", "wrong anchor", "wrong attachment"],
)
def test_wrong_tethers_fail(tethered, edit, message):
    report = verify_plan(_edited(tethered, edit), require_goal=False)
    assert not report.ok
    assert any(message in f for f in report.failures), report.failures


# ---------------------------------------------------------------------------------------------
# boundaries and branches found by mutation testing (session 4, tools/mutate.py --seed 4)


def _one_state(data: dict) -> Plan:
    plan = Plan.from_dict(data)
    from dataclasses import replace

    return replace(plan, states=plan.states[:1])


@pytest.mark.parametrize(
    ("tolerance", "measured", "message"),
    [
        ("fk", "fk_error", "mm from its contact point"),
        ("wrench", "wrench_error", "wrench differs from gravity"),
        ("equilibrium", "equilibrium_residual", "do not balance"),
        ("cone_angle", "cone_violation", "outside its cone"),
    ],
)
def test_a_tolerance_admits_exactly_its_measured_error(data, tolerance, measured, message):
    """Each check is ``error > tolerance`` (inclusive tolerances): with the tolerance set to the
    plan's own worst error (the same floating-point value, read from a first run) the plan
    passes; one ulp below it, that check fails."""
    plan = Plan.from_dict(data)
    worst = verify_plan(plan).worst[measured]
    at = verify_plan(plan, tolerances=Tolerances(**{tolerance: worst}))
    assert at.ok, at.failures
    below = verify_plan(
        plan, tolerances=Tolerances(**{tolerance: float(np.nextafter(worst, -np.inf))})
    )
    assert any(message in f for f in below.failures), below.failures


def test_a_margin_exactly_at_the_threshold_is_accepted(data):
    """``min margin >= threshold`` is enough: margins of 1 (zero-angle cones, opening scale 0)
    against a threshold of exactly 1 with no slack pass; the next float above 1 fails."""
    tight = Tolerances(margin=0.0)
    at = verify_plan(
        _edited(data, lambda d: d.__setitem__("margin_threshold", 1.0)), tolerances=tight
    )
    assert at.ok, at.failures
    above = verify_plan(
        _edited(data, lambda d: d.__setitem__("margin_threshold", float(np.nextafter(1.0, 2.0)))),
        tolerances=tight,
    )
    assert any("below threshold" in f for f in above.failures), above.failures


def test_a_torque_exactly_at_its_limit_is_allowed(data):
    """With every limit 1 N m the torque ratio is the largest |tau_j| itself (division by 1 is
    exact); with every limit set to that value the largest ratio is exactly 1: allowed with no
    slack, and beyond the limit one ulp lower."""
    from robots import load_robot

    one = _one_state(data)
    model = load_robot("solo12").model.copy()
    model.effortLimit[6:] = 1.0
    peak = verify_plan(one, model=model, require_goal=False).states[0].torque_ratio
    assert 0.1 < peak < 10.0  # N m: a standing solo12's largest joint torque
    tight = Tolerances(torque=0.0)
    model.effortLimit[6:] = peak
    at = verify_plan(one, model=model, tolerances=tight, require_goal=False)
    assert at.states[0].torque_ratio == 1.0
    assert at.ok, at.failures
    model.effortLimit[6:] = np.nextafter(peak, 0.0)
    below = verify_plan(one, model=model, tolerances=tight, require_goal=False)
    assert any("beyond the limit" in f for f in below.failures), below.failures


def test_a_plan_may_claim_exactly_the_models_limits(physics):
    """The plan's ``effort_limits`` (here the model's own) may equal the model's with no slack;
    the next float above one of them is a raised limit."""
    tight = Tolerances(torque=0.0)
    at = verify_plan(Plan.from_dict(physics), tolerances=tight)
    assert at.ok, at.failures
    joint = "FL_KFE"
    limit = physics["effort_limits"][joint]
    raised = _edited(
        physics, lambda d: d["effort_limits"].__setitem__(joint, float(np.nextafter(limit, 1e9)))
    )
    report = verify_plan(raised, tolerances=tight)
    assert report.sequence_failures == (
        f"the plan's actuator limit of joint {joint} ({np.nextafter(limit, 1e9):g} N m) exceeds "
        f"the robot model's ({limit:g} N m)",
    )


def test_joints_without_a_limit_do_not_count_in_the_torque_ratio(data):
    """An infinite or zero effort limit means "no limit": the ratio is the largest |tau_j| /
    limit_j over the other joints, with tau from robots.joint_torques (at the contact points)."""
    from robots import joint_torques, load_robot

    robot = load_robot("solo12")
    one = _one_state(data)
    state = one.states[0]
    tau = joint_torques(
        robot,
        state.q,
        {c.leg: state.forces[i] for i, c in enumerate(state.contacts)},
        {c.leg: c.normal for c in state.contacts},
    )
    by_joint = dict(zip(tau.names, np.abs(tau.tau), strict=True))
    unlimited = {"FL_KFE": np.inf, "FR_KFE": np.inf, "HL_KFE": 0.0, "HR_KFE": 0.0}
    model = robot.model.copy()
    model.effortLimit[6:] = 100.0
    for joint, limit in unlimited.items():
        model.effortLimit[model.joints[model.getJointId(joint)].idx_v] = limit
    expected = max(t / 100.0 for j, t in by_joint.items() if j not in unlimited)
    assert expected < 0.9 * max(by_joint.values()) / 100.0  # the knees carry the peak torque
    report = verify_plan(one, model=model, require_goal=False)
    assert report.states[0].torque_ratio == pytest.approx(expected, rel=1e-9)


def test_a_written_com_margin_below_the_recomputed_one_fails(physics):
    """The written CoM margin must match in both directions (|written - recomputed|)."""
    lower = _set_state(2, "com_margin", physics["states"][2]["com_margin"] - 0.005)
    report = verify_plan(_edited(physics, lower))
    assert any(f.startswith("state 2: written CoM margin") for f in report.failures), (
        report.failures
    )


def test_actuator_limits_of_the_plan_shrink_the_recomputed_com_margin(physics):
    """With the plan's ``effort_limits`` just above the standing torques, moving the CoM needs
    more torque than the joints have: the recomputed CoM region (torque rows included) is
    smaller than the rigid-body rectangle the written margins were measured on, so the written
    margins no longer match; with the model's own limits (far) they do."""
    worst = max(
        max(abs(t) for t in s["torques"][leg]) for s in physics["states"] for leg in s["torques"]
    )

    def tight(d):
        d["effort_limits"] = dict.fromkeys(d["effort_limits"], 1.02 * worst)

    report = verify_plan(_edited(physics, tight))
    assert not any("beyond the limit" in f for f in report.failures)  # the states themselves fit
    for state, written in zip(report.states, physics["states"], strict=True):
        assert state.com_margin < written["com_margin"] - 0.005
    assert any("differs from the recomputed" in f for f in report.failures)


def test_the_collision_check_sees_a_lifted_foot_as_touching(incline):
    """In a lift state the foot just lifted still rests on the ground (it may touch it); in a
    swing state it is off, and a standing state passes its own contacts."""
    data = incline[1]
    for phase in ("lift", "swing", "start"):
        one = Plan.from_dict(_first_state(data, phase))
        state = one.states[0]
        seen: list[tuple[str, ...]] = []

        def record(q, legs, seen=seen):
            seen.append(legs)
            return []

        verify_plan(one, require_goal=False, collision_check=record)
        if phase == "lift":
            assert state.swing_leg is not None and state.swing_leg not in state.legs
            assert seen == [(*state.legs, state.swing_leg)]
        else:
            assert seen == [state.legs], phase


def test_a_contact_on_the_base_has_no_joint_torques(tethered):
    """The rope hangs on base_link: no joint below it, so its (empty) written torques match."""

    def rope_torques(d):
        d["states"][0]["torques"]["rope"] = []

    report = verify_plan(_edited(tethered, rope_torques), require_goal=False)
    assert report.ok, report.failures


def test_an_empty_plan_fails_with_neutral_worst_values(data):
    empty = _edited(data, lambda d: d.__setitem__("states", []))
    report = verify_plan(empty, require_goal=False)
    assert report.sequence_failures == ("the plan has no states",)
    worst = report.worst
    assert worst["fk_error"] == worst["wrench_error"] == worst["equilibrium_residual"] == 0.0
    assert worst["torque_ratio"] == 0.0 and worst["cone_violation"] == -np.inf
    assert np.isnan(worst["com_margin"])


def test_configuration_indices_are_named_by_their_joint():
    """A joint with nq = 2 (a continuous joint: cos, sin) names both of its q entries, so a
    joint-limit failure names the joint; the free flyer owns q[0:7]."""
    import pinocchio as pin

    from planner.verify import _Model

    model = pin.Model()
    root = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "root")
    wheel = model.addJoint(root, pin.JointModelRUBY(), pin.SE3.Identity(), "wheel")
    model.addJoint(wheel, pin.JointModelRY(), pin.SE3.Identity(), "knee")
    names = _Model(model)
    assert names.q_names == {**dict.fromkeys(range(7), "root"), 7: "wheel", 8: "wheel", 9: "knee"}
    assert names.v_names == {**dict.fromkeys(range(6), "root"), 6: "wheel", 7: "knee"}


# found by a fresh sample after the fixes (session 4, tools/mutate.py --seed 5)


def test_the_equilibrium_residual_is_in_units_of_the_weight(data):
    """An extra vertical force dF on one foot leaves the residual (dF, (p - o) x dF): reported
    as |residual| / (m g), m from Pinocchio."""
    import pinocchio as pin

    from robots import load_robot

    weight = pin.computeTotalMass(load_robot("solo12").model) * 9.81
    push = np.array([0.0, 0.0, 0.05 * weight])

    def unbalance(d):
        d["states"][1]["forces"][0] = (np.add(d["states"][1]["forces"][0], push)).tolist()

    plan = _edited(data, unbalance)
    state = plan.states[1]
    lever = state.contacts[0].position - state.base_position
    expected = np.linalg.norm(np.concatenate([push, np.cross(lever, push)])) / weight
    report = verify_plan(plan).states[1]
    assert report.equilibrium_residual == pytest.approx(expected, rel=1e-6, abs=1e-12)


def test_a_payload_force_adds_to_gravity(data):
    """The expected wrench is gravity plus the payload's force (its moment about the base too):
    states that carry +F_p (and its moment r x F_p) have no wrench failure."""
    plan = Plan.from_dict(data)
    force = np.array([1.0, -0.5, -3.0])
    offset = np.array([0.05, 0.02, 0.1])  # where the payload's force acts, from the base

    def carried(d):
        d["payload"] = {"force": force.tolist(), "moment": np.cross(offset, force).tolist()}
        for state in d["states"]:
            state["wrench"]["force"] = np.add(state["wrench"]["force"], force).tolist()
            state["wrench"]["moment"] = np.add(
                state["wrench"]["moment"], np.cross(offset, force)
            ).tolist()

    report = verify_plan(_edited(data, carried))
    assert not any("wrench differs" in f for f in report.failures), report.failures
    assert max(r.wrench_error for r in report.states) < 1e-12
    assert len(plan.states) == len(report.states)


def test_a_leg_first_in_contact_in_a_later_state_has_its_torques_checked(incline):
    """Legs come from every state's contacts: a plan that starts with a lift state (its swing
    leg off the ground) still checks that leg's written torques in the place state after it."""
    data = incline[1]
    lift = next(i for i, s in enumerate(data["states"]) if s["phase"] == "lift")
    place = next(i for i, s in enumerate(data["states"]) if s["phase"] == "place" and i > lift)
    two = json.loads(json.dumps(data))
    two["states"] = [two["states"][lift], two["states"][place]]
    leg = two["states"][0]["swing_leg"]
    assert leg not in {c["leg"] for c in two["states"][0]["contacts"]}
    fine = verify_plan(Plan.from_dict(two), require_goal=False)
    assert not any("written torques" in f for f in fine.failures), fine.failures
    two["states"][1]["torques"][leg] = [t * 1.01 + 0.01 for t in two["states"][1]["torques"][leg]]
    report = verify_plan(Plan.from_dict(two), require_goal=False)
    assert any(f"state 1: written torques of leg {leg}" in f for f in report.failures)


def test_a_tether_listed_first_does_not_stop_the_foot_checks(tethered):
    """Contacts in any order: with the rope first, the feet after it are still checked (a foot
    moved off its contact point fails), and the rope's attachment error counts in fk_error."""

    def rope_first(d):
        s = d["states"][0]
        i = _tether(d)
        order = [i] + [j for j in range(len(s["contacts"])) if j != i]
        for key in ("contacts", "forces", "margins"):
            s[key] = [s[key][j] for j in order]

    assert verify_plan(_edited(tethered, rope_first), require_goal=False).ok

    def rope_first_foot_moved(d):
        rope_first(d)
        d["states"][0]["q"][8] += 0.2

    report = verify_plan(_edited(tethered, rope_first_foot_moved), require_goal=False)
    assert any("mm from its contact point" in f for f in report.failures), report.failures
    detached = verify_plan(_edited(tethered, _detach), require_goal=False).states[0]
    assert detached.fk_error == pytest.approx(0.02, abs=1e-6)  # the rope's 20 mm


def test_a_two_contact_state_gets_its_com_margin_recomputed(physics):
    """The CoM margin is recomputed for every state with two or more contacts (NaN only for
    fewer): two diagonal feet of the symmetric standing solo12 have their CoM over the diagonal,
    a CoM region that is that line: margin 0, not the four feet's written one."""

    def diagonal(d):
        s = d["states"][0]
        for key in ("contacts", "forces", "margins"):
            s[key] = [s[key][0], s[key][3]]
        d["states"] = [s]

    report = verify_plan(_edited(physics, diagonal), require_goal=False).states[0]
    assert report.com_margin == pytest.approx(0.0, abs=1e-9)
    assert any("differs from the recomputed 0.00 mm" in f for f in report.failures), report.failures


def test_a_rope_may_pull_weakly_and_exactly_at_its_largest_tension(tethered):
    """A cable pulling 0.5 N along itself is not pushing; a tension exactly at max_tension is
    allowed with no slack (the same d . F the plan computes), one ulp above it is not."""
    tethered = {**tethered, "states": tethered["states"][:1]}  # its own tension only
    plan = Plan.from_dict(tethered)
    tension = plan.states[0].tether_tensions["rope"]
    tight = Tolerances(torque=0.0)

    def limit(value):
        return lambda d: d["states"][0]["contacts"][_tether(d)].__setitem__("max_tension", value)

    def messages(report):
        return [f for f in report.failures if "tether rope" in f]

    at = verify_plan(_edited(tethered, limit(tension)), require_goal=False, tolerances=tight)
    assert messages(at) == []
    below = float(np.nextafter(tension, 0.0))
    over = verify_plan(_edited(tethered, limit(below)), require_goal=False, tolerances=tight)
    assert any("beyond its largest" in f for f in messages(over)), over.failures

    def weak(d):
        i = _tether(d)
        direction = np.array(d["states"][0]["contacts"][i]["normal"])
        d["states"][0]["forces"][i] = (0.5 * direction / np.linalg.norm(direction)).tolist()
        d["states"][0]["contacts"][i].pop("tension", None)

    report = verify_plan(_edited(tethered, weak), require_goal=False)
    assert not any("pushes" in f for f in report.failures), report.failures
    assert any("do not balance" in f for f in report.failures)  # 0.5 N is not the rope's share


# found by a fresh sample after the seed-5 fixes (session 4, tools/mutate.py --seed 6)


@pytest.mark.parametrize("n", [5, 6])
def test_a_failed_plan_names_its_first_five_failures_and_counts_the_rest(n):
    from planner.verify import PlanVerification

    failures = tuple(f"failure {i}" for i in range(n))
    report = PlanVerification((), failures, 0.0, 0.0, True, False)
    with pytest.raises(PlanVerificationError) as raised:
        report.raise_if_failed()
    shown = "; ".join(failures[:5])
    more = "" if n == 5 else " (+1 more)"
    assert str(raised.value) == f"plan failed verification: {shown}{more}"


def test_the_optimality_and_com_margin_tolerances_admit_exactly_their_error(physics):
    """|resolved - written min margin| <= optimality and |written - recomputed CoM margin| <=
    com_margin pass when equal (the same floating-point differences the check forms); one ulp
    less fails."""
    plan = Plan.from_dict(physics)
    gap = 0.25  # the written margins are 1: 1 - 0.75 is exact

    def resolve(s):
        return s.min_margin - gap

    at = verify_plan(plan, resolve=resolve, tolerances=Tolerances(optimality=gap))
    assert at.ok, at.failures
    below = Tolerances(optimality=float(np.nextafter(gap, 0.0)))
    report = verify_plan(plan, resolve=resolve, tolerances=below)
    assert any("is not the optimum" in f for f in report.failures), report.failures

    recomputed = [r.com_margin for r in verify_plan(plan).states]
    worst = max(abs(s.com_margin - r) for s, r in zip(plan.states, recomputed, strict=True))
    assert 0.0 < worst < 1e-4
    at = verify_plan(plan, tolerances=Tolerances(com_margin=worst))
    assert at.ok, at.failures
    report = verify_plan(plan, tolerances=Tolerances(com_margin=float(np.nextafter(worst, 0.0))))
    assert any("differs from the recomputed" in f for f in report.failures), report.failures


def test_the_com_margin_threshold_holds_for_the_smaller_of_written_and_recomputed(physics):
    """A written CoM margin within tolerance above the recomputed one: the threshold applies to
    the recomputed (the smaller) one, so a threshold between them (net of the slack) fails."""
    tol = Tolerances().com_margin
    recomputed = verify_plan(Plan.from_dict(physics)).states[2].com_margin

    def edit(d):
        d["states"][2]["com_margin"] = recomputed + 0.5 * tol
        d["min_com_margin"] = recomputed + 1.25 * tol  # threshold - tol is between the two
        for s in d["states"]:
            s["com_margin"] = max(s["com_margin"], d["min_com_margin"] + tol)
        d["states"][2]["com_margin"] = recomputed + 0.5 * tol

    report = verify_plan(_edited(physics, edit))
    assert any(f.startswith("state 2: CoM margin") and "below the threshold" in f
               for f in report.failures), report.failures  # fmt: skip
    assert not any(f.startswith("state 2: written CoM margin") for f in report.failures)


def test_an_empty_com_region_is_a_failure(physics):
    """Effort limits far below the standing torques: no force solution at the CoM at all, and
    verify_plan says so."""
    tiny = _edited(
        physics, lambda d: d.__setitem__("effort_limits", dict.fromkeys(d["effort_limits"], 1e-3))
    )
    report = verify_plan(tiny)
    assert all(not np.isfinite(r.com_margin) for r in report.states)
    for i in range(len(report.states)):
        assert f"state {i}: the recomputed CoM region is empty: no force solution at the CoM" in (
            report.failures
        )


def test_the_plans_limit_of_the_first_joint_counts(physics):
    """effort_limits by joint name, the first actuated joint (v index 6) included: a limit of
    FL_HAA below its torque fails at FL_HAA."""
    one = _one_state(physics)
    from dataclasses import replace

    tight = replace(one, effort_limits={**one.effort_limits, "FL_HAA": 1e-3})
    report = verify_plan(tight, require_goal=False)
    assert any("at joint FL_HAA" in f for f in report.failures), report.failures


def test_a_joint_outside_its_limits_is_named(data):
    """q[7 + j] beyond its upper limit names joint j (here the third, FL_KFE)."""
    from robots import load_robot

    model = load_robot("solo12").model

    def bend(d):
        d["states"][0]["q"][9] = float(model.upperPositionLimit[9]) + 0.1

    report = verify_plan(_edited(data, bend))
    assert any(f.startswith("state 0: joint FL_KFE = ") for f in report.failures), report.failures


def test_a_one_contact_state_is_checked_not_called_contactless(data):
    """k = 1 is a contact: its forces are checked (one foot cannot balance the wrench), it is
    not reported as "no contacts"; k = 0 is."""

    def one_foot(d):
        s = d["states"][1]
        for key in ("contacts", "forces", "margins"):
            s[key] = s[key][:1]

    def no_foot(d):
        s = d["states"][1]
        for key in ("contacts", "forces", "margins"):
            s[key] = []

    one = verify_plan(_edited(data, one_foot))
    assert not any("no contacts" in f for f in one.failures)
    assert any(f.startswith("state 1: forces do not balance") for f in one.failures)
    none = verify_plan(_edited(data, no_foot))
    assert "state 1: no contacts" in none.failures


def test_a_nearly_unloaded_foot_is_inside_its_cone(data):
    """A foot whose force is at most tol.equilibrium * m g (here 0.4 of it, sideways: outside
    its zero-angle cone) counts as unloaded, like F = 0; the state still balances within tol."""
    from _plan_helpers import vertical_forces

    plan = Plan.from_dict(data)
    state = plan.states[1]
    points = np.array([c.position for c in state.contacts])
    weight = -state.wrench_force[2]
    com_moment = state.wrench_moment
    com = state.base_position + np.array([com_moment[1], -com_moment[0], 0.0]) / weight
    for foot in range(len(points)):
        rest = [i for i in range(len(points)) if i != foot]
        forces = np.zeros_like(state.forces)
        forces[rest] = vertical_forces(points[rest], state.base_position, com, weight)
        if np.all(forces[rest, 2] > 0.0):
            break
    forces[foot] = [0.4 * Tolerances().equilibrium * weight, 0.0, 0.0]

    def unload(d):
        d["states"][1]["forces"] = forces.tolist()

    report = verify_plan(_edited(data, unload))
    assert report.ok, report.failures


def test_a_tight_limit_on_one_knee_shrinks_the_com_margin_like_its_mirror_image(physics):
    """The torque rows of the CoM region use each joint's own limit. Only the LF knee (FL_KFE)
    limited just above its standing torque shrinks the recomputed region by centimetres; the
    standing plan is symmetric under y -> -y (LF <-> RF; the base moves along x), so the same
    limit on the RF knee (FR_KFE) alone gives the same CoM margin in every state."""
    knee = max(abs(s["torques"]["LF"][2]) for s in physics["states"])
    written = [s["com_margin"] for s in physics["states"]]

    def margins(joint):
        edit = lambda d: d["effort_limits"].__setitem__(joint, 1.02 * knee)  # noqa: E731
        return [r.com_margin for r in verify_plan(_edited(physics, edit)).states]

    left, right = margins("FL_KFE"), margins("FR_KFE")
    assert all(m < w - 0.02 for m, w in zip(left, written, strict=True)), (left, written)
    assert right == pytest.approx(left, abs=2e-4)


def test_the_written_torque_tolerance_admits_exactly_its_error(physics):
    """|written - recomputed| <= torque_value passes when equal. The recomputed FL_KFE torque r
    is read exactly as the torque ratio against a 1 N m limit on that joint alone (|tau| / 1,
    the other joints' ratios far smaller); writing r + 0.5 makes the gap fl(r + 0.5) - r."""
    from dataclasses import replace

    one = _one_state(physics)
    state = one.states[0]
    limits = {**one.effort_limits, "FL_KFE": 1.0}
    probe = verify_plan(replace(one, effort_limits=limits), require_goal=False).states[0]
    r = probe.torque_ratio
    assert r == pytest.approx(state.torques["LF"][2], abs=1e-9)
    torques = dict(state.torques)
    torques["LF"] = np.array([*state.torques["LF"][:2], r + 0.5])
    moved = replace(one, states=(replace(state, torques=torques),))
    gap = float(abs(np.float64(r + 0.5) - r))

    def messages(t):
        report = verify_plan(moved, require_goal=False, tolerances=Tolerances(torque_value=t))
        return [f for f in report.failures if "written torques of leg" in f]

    assert messages(gap) == []
    assert messages(float(np.nextafter(gap, 0.0))) == [
        f"state 0: written torques of leg LF differ from the recomputed by {gap:.2e} N m"
    ]


def test_the_base_step_tolerance_admits_exactly_its_step(data):
    """step > max_base_step + 1e-12 fails: a tolerance T with T + 1e-12 exactly the plan's
    largest step passes, the float below it fails."""
    plan = Plan.from_dict(data)
    step = verify_plan(plan).max_base_step
    t = step - 1e-12
    while t + 1e-12 > step:
        t = float(np.nextafter(t, 0.0))
    while t + 1e-12 < step:
        t = float(np.nextafter(t, 1.0))
    assert t + 1e-12 == step
    assert verify_plan(plan, tolerances=Tolerances(max_base_step=t)).ok
    below = verify_plan(plan, tolerances=Tolerances(max_base_step=float(np.nextafter(t, 0.0))))
    assert any("base moves" in f for f in below.failures), below.failures


def test_one_wrong_margin_among_right_ones_fails(data):
    """The written margins must all be those of the opening scale: one foot's margin 0.9 where
    the scale gives 1 (its cone only widens, so only this check can see it) fails, while the
    other three feet match exactly."""

    def lower(d):
        d["states"][1]["margins"][2] = 0.9

    report = verify_plan(_edited(data, lower))
    assert report.failures == ("state 1: margins differ from those of opening scale 0 by 1.00e-01",)


# ---------------------------------------------------------------------------------------------
# found by the full run of planner/verify.py's mutants (session 5, tools/mutate.py, all of them)


def _state_edit(plan: Plan, **changes) -> Plan:
    from dataclasses import replace

    return replace(plan, states=(replace(plan.states[0], **changes),))


def test_each_state_reports_its_own_verdict(data):
    """``StateReport.ok`` is the state's own verdict: the failing state is not ok, the others
    are."""
    report = verify_plan(_edited(data, lambda d: d["states"][2]["q"].__setitem__(8, 1.0)))
    assert [r.ok for r in report.states] == [True, True, False, True]


def test_the_base_pose_tolerance_admits_exactly_its_error(data):
    """``|q[:3] - base position| > base_pose`` and ``quaternion distance > base_pose`` fail:
    a q whose base is off by a measured d passes with the tolerance d (the same floating-point
    value verify computes: a norm of the same difference) and fails one ulp below it."""
    one = _one_state(data)
    state = one.states[0]
    q = np.array(state.q, dtype=float)
    q[0] += 3e-8  # the base position of q, 30 nm along x
    shifted = _state_edit(one, q=q)
    moved = np.asarray(shifted.states[0].q, dtype=float)[:3]
    d = float(np.linalg.norm(moved - state.base_position))
    assert 1e-8 < d < 1e-7
    at = verify_plan(shifted, require_goal=False, tolerances=Tolerances(base_pose=d))
    assert at.ok, at.failures
    below = Tolerances(base_pose=float(np.nextafter(d, 0.0)))
    report = verify_plan(shifted, require_goal=False, tolerances=below)
    assert report.failures == ("state 0: q[:3] differs from the base position",)

    half = 0.5e-8  # q's base turned by 1e-8 rad about z
    q = np.array(state.q, dtype=float)
    q[3:7] = [0.0, 0.0, np.sin(half), np.cos(half)]
    turned = _state_edit(one, q=q)
    a, b = np.asarray(turned.states[0].q, dtype=float)[3:7], state.base_quaternion
    d = float(min(np.linalg.norm(a - b), np.linalg.norm(a + b)))
    assert 1e-9 < d < 1e-7
    at = verify_plan(turned, require_goal=False, tolerances=Tolerances(base_pose=d))
    assert at.ok, at.failures
    below = Tolerances(base_pose=float(np.nextafter(d, 0.0)))
    report = verify_plan(turned, require_goal=False, tolerances=below)
    assert report.failures == ("state 0: q[3:7] differs from the base quaternion",)


def _limit_reaching(q: float, slack: float, side: str) -> float:
    """The joint limit L whose slackened bound is exactly q in floating point (``L + slack ==
    q`` for an upper limit, ``L - slack == q`` for a lower one) and the farthest such L, so the
    next float beyond L puts q outside."""
    sign = 1.0 if side == "upper" else -1.0
    limit = q - sign * slack
    while limit + sign * slack > q:
        limit = float(np.nextafter(limit, -np.inf))
    while limit + sign * slack < q:
        limit = float(np.nextafter(limit, np.inf))
    step = -np.inf if side == "upper" else np.inf
    while float(np.nextafter(limit, step)) + sign * slack == q:
        limit = float(np.nextafter(limit, step))
    assert limit + sign * slack == q
    return limit


@pytest.mark.parametrize("side", ["lower", "upper"])
def test_a_joint_exactly_at_its_slackened_limit_is_allowed(data, side):
    """Joint limits hold with the slack ``joint_limit``: the knee FL_KFE (q[9]) exactly at its
    limit widened by the slack passes (also at the limit itself), one ulp further fails and is
    named."""
    from robots import load_robot

    one = _one_state(data)
    q = float(one.states[0].q[9])
    slack = Tolerances().joint_limit
    model = load_robot("solo12").model.copy()
    limits = model.upperPositionLimit if side == "upper" else model.lowerPositionLimit
    for value in (q, _limit_reaching(q, slack, side)):
        limits[9] = value
        report = verify_plan(one, model=model, require_goal=False)
        assert report.ok, (value, report.failures)
    beyond = float(np.nextafter(limits[9], -np.inf if side == "upper" else np.inf))
    limits[9] = beyond
    report = verify_plan(one, model=model, require_goal=False)
    assert len(report.failures) == 1 and report.failures[0].startswith(
        "state 0: joint FL_KFE = "
    ), report.failures


def test_a_plan_may_name_the_limits_of_some_joints_only(physics):
    """``effort_limits`` by joint name, the model's limits for the joints the plan does not
    name: FL_KFE limited to 1 N m alone gives the torque ratio max(|tau_FL_KFE| / 1, |tau_j| /
    2.7 over the others) with tau from robots.joint_torques."""
    from dataclasses import replace

    from robots import joint_torques, load_robot

    robot = load_robot("solo12")
    one = _one_state(physics)
    state = one.states[0]
    tau = joint_torques(
        robot,
        state.q,
        {c.leg: state.forces[i] for i, c in enumerate(state.contacts)},
        {c.leg: c.normal for c in state.contacts},
    )
    by_joint = dict(zip(tau.names, np.abs(tau.tau), strict=True))
    model_limit = float(robot.model.effortLimit[6])
    expected = max(t / (1.0 if j == "FL_KFE" else model_limit) for j, t in by_joint.items())
    assert expected == pytest.approx(by_joint["FL_KFE"])  # the named joint's limit decides
    partial = replace(one, effort_limits={"FL_KFE": 1.0})
    report = verify_plan(partial, require_goal=False).states[0]
    assert report.torque_ratio == pytest.approx(expected, rel=1e-9)


def test_a_frame_the_model_lacks_is_a_named_error(data):
    def rename(d):
        d["states"][1]["contacts"][0]["frame"] = "NO_SUCH_FOOT"

    with pytest.raises(PlanVerificationError, match="robot model has no frame 'NO_SUCH_FOOT'"):
        verify_plan(_edited(data, rename))


def test_a_leg_without_a_foot_radius_fails_and_the_other_feet_are_still_checked(data):
    """No foot radius for LF (the first contact): that is a failure, and RF after it is still
    checked against its contact point (here 2 mm off)."""

    def edit(d):
        del d["foot_radius"]["LF"]
        d["states"][0]["contacts"][1]["position"][0] += 0.002

    report = verify_plan(_edited(data, edit))
    assert "state 0: no foot radius for leg LF" in report.failures
    assert any(f.startswith("state 0: foot RF is 2.00 mm") for f in report.failures), (
        report.failures
    )


@pytest.fixture(scope="module")
def stepped_ground():
    """Flat ground (z = 0, mu 0.8, the standing plan's) and a 30 cm step whose side is 5 cm in
    front of LF's contact point."""
    from scenarios import Terrain
    from scenarios.primitives import box, plane

    lf = np.array([0.1946, 0.16891047, 0.0])
    step = box("step", 0.8, size=(0.2, 0.2, 0.3), center=(lf[0] + 0.15, lf[1], 0.15))
    return Terrain((plane("ground", 0.8, size=(2.0, 2.0)), step))


def test_the_foothold_probe_is_a_millimetre_along_the_normal(data, stepped_ground):
    """The terrain point matched to a contact is the one closest to ``p + 1 mm n``: a foot on
    the ground 5 cm from a 30 cm step is on the ground (a probe a metre up would be nearest the
    step's top)."""
    plan = Plan.from_dict(data)
    assert plan.states[0].contacts[0].leg == "LF"
    report = verify_plan(plan, terrain=stepped_ground)
    assert report.ok, report.failures[:3]


def test_the_wrench_error_is_in_units_of_the_weight(data):
    """A written wrench off by dF (or dM) has ``wrench_error = |dF| / (m g)`` (``|dM| / (m g)``,
    metres), m g from Pinocchio."""
    import pinocchio as pin

    from robots import load_robot

    weight = pin.computeTotalMass(load_robot("solo12").model) * 9.81
    for key, offset in (("force", [0.3, 0.0, -0.4]), ("moment", [0.0, 0.004, 0.003])):

        def edit(d, key=key, offset=offset):
            w = d["states"][1]["wrench"]
            w[key] = np.add(w[key], offset).tolist()

        report = verify_plan(_edited(data, edit)).states[1]
        assert report.wrench_error == pytest.approx(0.5 / weight if key == "force" else
                                                    0.005 / weight, rel=1e-9), key  # fmt: skip


def test_the_cone_violation_is_the_largest_angle_beyond_the_claimed_cone(data):
    """``cone_violation`` = max_i angle(F_i, n_i) - phi*_i: 0 for the vertical forces of
    margin 1 (phi* = 0), the larger tilt atan(0.5 N / f_z) of the two sheared feet otherwise;
    the plan's worst is that state's."""
    plan = _edited(data, _tilt_force)
    report = verify_plan(plan)
    assert [r.cone_violation for r in report.states] == [0.0, pytest.approx(max(
        np.arctan2(0.5, f[2]) for f in plan.states[1].forces[:2])), 0.0, 0.0]  # fmt: skip
    assert report.worst["cone_violation"] == report.states[1].cone_violation


def _balanced(state, fixed: dict[int, list[float]], free: list[int]) -> np.ndarray:
    """Contact forces: the ``fixed`` ones as given, vertical loads on the three ``free`` feet
    (added to any fixed part) solving the z force and the x, y moments about the base origin
    exactly; the fixed forces' horizontal parts must balance among themselves."""
    r = np.array([c.position for c in state.contacts]) - state.base_position
    forces = np.zeros((len(state.contacts), 3))
    for i, f in fixed.items():
        forces[i] = f
    rest_f = -state.wrench_force - forces.sum(axis=0)
    rest_m = -state.wrench_moment - np.cross(r, forces).sum(axis=0)
    A = np.array([[1.0] * 3, [r[i, 1] for i in free], [-r[i, 0] for i in free]])
    forces[free, 2] += np.linalg.solve(A, [rest_f[2], rest_m[0], rest_m[1]])
    return forces


def _weight() -> float:
    """m g exactly as verify_plan forms it (Pinocchio's total mass times |g|)."""
    import pinocchio as pin

    from robots import load_robot

    model = load_robot("solo12").model
    return float(pin.computeTotalMass(model)) * float(np.linalg.norm(model.gravity.linear))


def _forward_state(data: dict) -> Plan:
    """A one-state plan: the standing plan's state 2 (base 2 cm forward: the CoM is inside the
    triangle LF, RF, LH)."""
    from dataclasses import replace

    plan = Plan.from_dict(data)
    return replace(plan, states=plan.states[2:3])


def test_a_foot_loaded_exactly_at_the_unloaded_threshold_counts_as_unloaded(data):
    """|F_i| <= tol.equilibrium m g is an unloaded foot: RH pulled sideways by exactly that much
    (RF takes the opposite pull: equilibrium holds exactly) is inside every cone; one ulp more
    and RH's force, with n . F = 0, does not push."""
    from dataclasses import replace

    one = _forward_state(data)
    state = one.states[0]
    tau = Tolerances().equilibrium * _weight()

    def pulled(t):
        forces = _balanced(state, {3: [t, 0.0, 0.0], 1: [-t, 0.0, 0.0]}, free=[0, 1, 2])
        assert np.all(forces[:3, 2] > 1.0)
        # margins 0.5 (no opening scale): RF's tilt of 4e-5 rad stays inside its cone
        return replace(one, states=(replace(
            state, forces=forces, margins=np.full(4, 0.5), opening_scale=None),))  # fmt: skip

    at = verify_plan(pulled(tau), require_goal=False)
    assert at.ok, at.failures
    assert at.states[0].equilibrium_residual < 1e-12
    over = verify_plan(pulled(float(np.nextafter(tau, np.inf))), require_goal=False)
    assert over.failures == ("state 0: contact RH force does not push (n . F = 0 N)",)


def test_a_lightly_loaded_foot_pushes(data):
    """A foot carrying 0.5 N along its normal (less than one newton, more than the unloaded
    threshold) pushes and is inside its cone: the state passes."""
    from dataclasses import replace

    one = _forward_state(data)
    state = one.states[0]
    forces = _balanced(state, {3: [0.0, 0.0, 0.5]}, free=[0, 1, 2])
    assert np.all(forces[:3, 2] > 1.0)
    report = verify_plan(replace(one, states=(replace(state, forces=forces),)), require_goal=False)
    assert report.ok, report.failures


@pytest.mark.parametrize(
    ("lf_force", "lf_failure"),
    [([0.0, 0.0, 0.0], None), ([0.0, 0.0, -5.0], "contact LF force does not push")],
    ids=["after an unloaded foot", "after a pulling foot"],
)
def test_every_foot_is_checked(data, lf_force, lf_failure):
    """The cone check goes on after an unloaded or a pulling foot: RF, after LF, sheared
    outside its zero-angle cone is named."""

    def edit(d):
        d["states"][1]["forces"][0] = lf_force
        d["states"][1]["forces"][1][0] += 0.5

    failures = verify_plan(_edited(data, edit)).failures
    assert any(f.startswith("state 1: contact RF force is") and "outside its cone" in f
               for f in failures), failures  # fmt: skip
    if lf_failure is not None:
        assert any(f.startswith(f"state 1: {lf_failure}") for f in failures), failures


def test_the_margin_threshold_has_its_slack(data):
    """``min margin >= threshold - tol.margin``: margins 1 pass a threshold half the default
    slack above 1, and fail one twice the slack above."""
    slack = Tolerances().margin
    ok = _edited(data, lambda d: d.__setitem__("margin_threshold", 1.0 + 0.5 * slack))
    assert verify_plan(ok).ok
    bad = _edited(data, lambda d: d.__setitem__("margin_threshold", 1.0 + 2.0 * slack))
    assert any("below threshold" in f for f in verify_plan(bad).failures)


def test_a_state_without_an_opening_scale_skips_the_opening_check(data):
    """The margins are compared with an opening scale's only when the state has one
    (``opening_scale = null``: solved another way); the cones with the claimed margins are
    still checked."""
    edit = _set_state(1, "opening_scale", None)
    assert verify_plan(_edited(data, edit)).ok

    def tilted(d):
        edit(d)
        _tilt_force(d)

    assert any("outside its cone" in f for f in verify_plan(_edited(data, tilted)).failures)


def test_the_feet_of_a_tethered_state_have_the_margins_of_its_opening_scale(tethered):
    """With a rope among the contacts, the feet's margins are still those of the opening
    scale: a scale halved is caught."""

    def halve(d):
        d["states"][0]["opening_scale"] *= 0.5

    report = verify_plan(_edited(tethered, halve), require_goal=False)
    assert any(f.startswith("state 0: margins differ from those of opening scale")
               for f in report.failures), report.failures  # fmt: skip


def test_a_torque_ratio_within_the_default_slack_passes(data):
    """``torque ratio <= 1 + tol.torque``: every limit at the largest torque / (1 + half the
    slack) passes with the default tolerances, the limit at largest torque / (1 + twice the
    slack) fails."""
    from robots import load_robot

    one = _one_state(data)
    model = load_robot("solo12").model.copy()
    model.effortLimit[6:] = 1.0
    peak = verify_plan(one, model=model, require_goal=False).states[0].torque_ratio
    slack = Tolerances().torque
    model.effortLimit[6:] = peak / (1.0 + 0.5 * slack)
    assert verify_plan(one, model=model, require_goal=False).ok
    model.effortLimit[6:] = peak / (1.0 + 2.0 * slack)
    report = verify_plan(one, model=model, require_goal=False)
    assert any("beyond the limit" in f for f in report.failures), report.failures


def test_a_rope_on_a_leg_link_loads_that_legs_joints(tethered):
    """A tether fixed to a leg link (here the rope's attachment point, unchanged, fixed on
    RF_tibia instead of the base) adds -J_a^T F to that leg's joint torques, J_a the point's
    Jacobian. Oracle: Pinocchio's Jacobian of a frame added to the model at that point."""
    import pinocchio as pin

    from robots import load_robot

    one = {**tethered, "states": tethered["states"][1:]}  # LF lifted, RF in contact
    plan = Plan.from_dict(one)
    state = plan.states[0]
    rope = _tether(one)
    model = load_robot("hexapod").model.copy()
    data = model.createData()
    pin.framesForwardKinematics(model, data, state.q)
    link = model.getFrameId("RF_tibia")
    a = state.contacts[rope].position
    offset = data.oMf[link].actInv(a)
    frame = model.frames[link]
    placement = frame.placement * pin.SE3(np.eye(3), offset)
    point = pin.Frame("rope_point", frame.parentJoint, link, placement, pin.FrameType.OP_FRAME)
    model.addFrame(point)
    data = model.createData()
    pin.computeJointJacobians(model, data, state.q)
    pin.framesForwardKinematics(model, data, state.q)
    assert np.allclose(data.oMf[model.getFrameId("rope_point")].translation, a, atol=1e-12)
    J = pin.getFrameJacobian(
        model, data, model.getFrameId("rope_point"), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    )[:3]
    extra = -J.T @ state.forces[rope]
    rf = [model.joints[model.getJointId(f"RF_{j}_joint")].idx_v for j in ("coxa", "femur", "tibia")]
    assert np.max(np.abs(extra[rf])) > 0.1  # N m: the rope loads RF's joints
    assert np.max(np.abs(np.delete(extra[6:], np.subtract(rf, 6)))) == 0.0  # and no other

    def on_the_link(d, torques):
        c = d["states"][0]["contacts"][rope]
        c["frame"], c["offset"] = "RF_tibia", np.asarray(offset).tolist()
        d["states"][0]["torques"]["RF"] = torques
        d["states"][0]["torque_ratio"] = None

    moved = np.asarray(state.torques["RF"]) + extra[rf]

    def torque_failures(torques):
        edit = lambda d: on_the_link(d, list(torques))  # noqa: E731
        report = verify_plan(_edited(one, edit), require_goal=False)
        return [f for f in report.failures if "torques" in f or "fk" in f or "tether" in f]

    assert torque_failures(moved) == []
    assert torque_failures(state.torques["RF"]) == [
        "state 0: written torques of leg RF differ from the recomputed by "
        f"{np.max(np.abs(extra[rf])):.2e} N m"
    ]


def test_limits_of_a_joint_the_model_lacks_are_named(physics):
    def edit(d):
        d["effort_limits"]["FL_WHEEL"] = 1.0

    report = verify_plan(_edited(physics, edit))
    assert report.sequence_failures == (
        "the plan names actuator limits of joint FL_WHEEL, not in the model",
    )


def test_a_written_torque_ratio_below_the_recomputed_one_fails(physics):
    """The written torque ratio must match in both directions."""
    ratio = physics["states"][1]["torque_ratio"]
    report = verify_plan(_edited(physics, _set_state(1, "torque_ratio", 0.5 * ratio)))
    assert any(f.startswith("state 1: written torque ratio") for f in report.failures), (
        report.failures
    )


def test_the_torque_ratio_tolerance_admits_exactly_its_error(physics):
    """|written - recomputed torque ratio| <= torque_value passes when equal (the written ratio
    r + 0.25, the gap the same float difference verify forms), fails one ulp lower."""
    from dataclasses import replace

    one = _one_state(physics)
    r = verify_plan(one, require_goal=False).states[0].torque_ratio
    off = replace(one, states=(replace(one.states[0], torque_ratio=r + 0.25),))
    gap = abs((r + 0.25) - r)
    assert verify_plan(off, require_goal=False, tolerances=Tolerances(torque_value=gap)).ok
    below = Tolerances(torque_value=float(np.nextafter(gap, 0.0)))
    report = verify_plan(off, require_goal=False, tolerances=below)
    assert report.failures == (
        f"state 0: written torque ratio {r + 0.25:.6f} differs from the recomputed {r:.6f}",
    )


def test_written_torques_of_every_leg_are_checked(tethered):
    """The written torques list every leg: a leg never in contact (LF, lifted in the only
    state) has no joint columns in the plan and is skipped, even with the wrong number of
    values; the legs after it are still checked (RF's torques 0.1 N m off)."""
    one = {**tethered, "states": tethered["states"][1:]}
    rf = "state 0: written torques of leg RF differ from the recomputed by 1.00e-01 N m"
    for short in (False, True):

        def edit(d, short=short):
            torques = d["states"][0]["torques"]
            assert list(torques)[:2] == ["LF", "RF"]
            if short:
                torques["LF"] = torques["LF"][:2]
            torques["RF"] = [t + 0.1 for t in torques["RF"]]

        failures = verify_plan(_edited(one, edit), require_goal=False).failures
        assert [f for f in failures if "written torques" in f] == [rf], failures


def test_written_torques_with_the_wrong_number_of_joints_are_named(physics):
    """A contact leg's written torques must have one value per leg joint; RF after it is
    still checked."""

    def edit(d):
        torques = d["states"][1]["torques"]
        assert list(torques)[:2] == ["LF", "RF"]
        torques["LF"] = torques["LF"][:2]
        torques["RF"] = [t + 0.1 for t in torques["RF"]]

    failures = [f for f in verify_plan(_edited(physics, edit)).failures if "written torques" in f]
    assert failures == [
        "state 1: written torques of leg LF have 2 joints, not 3",
        "state 1: written torques of leg RF differ from the recomputed by 1.00e-01 N m",
    ]


def test_com_margins_do_not_depend_on_the_other_states_of_the_plan(physics):
    """The CoM margins are batched per contact count: a state's recomputed margin is the one
    it has verified alone, also when the states of one batch have torque rows of different
    sizes (effort limits on RH's joints only: a three-foot state without RH has none)."""
    from dataclasses import replace

    knee = max(abs(t) for s in physics["states"] for t in s["torques"]["RH"])

    def edit(d):
        d["effort_limits"] = {
            j: (1.02 * knee if j.startswith("HR_") else 0.0) for j in d["effort_limits"]
        }
        for i, leg in ((1, 2), (2, 3), (3, 2)):  # states 1, 3 without LH, 2 without RH
            s = d["states"][i]
            for key in ("contacts", "forces", "margins"):
                s[key] = [x for j, x in enumerate(s[key]) if j != leg]

    plan = _edited(physics, edit)
    together = [r.com_margin for r in verify_plan(plan, require_goal=False).states]
    alone = [
        verify_plan(replace(plan, states=(s,)), require_goal=False).states[0].com_margin
        for s in plan.states
    ]
    assert together == pytest.approx(alone, abs=1e-9)
    unlimited = replace(plan, effort_limits=None)
    free = [r.com_margin for r in verify_plan(unlimited, require_goal=False).states]
    assert np.all(np.isfinite(free)) and min(free[1:]) > 0.005, free
    assert together[1] < free[1] - 0.002  # RH's limits shrink the states with RH
    assert together[2] == pytest.approx(free[2], abs=1e-9)  # and not the one without it


def _rope(d: dict) -> dict:
    return d["states"][0]["contacts"][_tether(d)]


def _rope_messages(report) -> list[str]:
    return [f for f in report.failures if "tether rope" in f]


def _angle_as_verify(a, b) -> float:
    """The angle between a and b by the formula (and floating-point steps) verify uses."""
    import math

    return math.atan2(float(np.linalg.norm(np.cross(a, b))), float(np.dot(a, b)))


def test_a_rope_within_a_nanometre_of_its_anchor_is_at_the_anchor(tethered):
    """An attachment point at most 1e-9 m from the anchor has no cable direction: "at the
    anchor"; 2e-9 m away it has one, here perpendicular to the written direction."""
    one = {**tethered, "states": tethered["states"][:1]}
    position = _rope(one)["position"]
    assert position[1] == 0.0  # the rope hangs in the x-z plane

    def anchor(dy):
        return lambda d: _rope(d).__setitem__("anchor", [position[0], dy, position[2]])

    at = _rope_messages(verify_plan(_edited(one, anchor(1e-9)), require_goal=False))
    assert at == ["state 0: tether rope: the attachment is at the anchor"]
    off = _rope_messages(verify_plan(_edited(one, anchor(2e-9)), require_goal=False))
    assert off == ["state 0: tether rope direction is 90.0000 deg off the line to its anchor"]


def test_the_rope_tolerances_admit_exactly_their_errors(tethered):
    """The rope's attachment error (fk), its direction's and its force's angle (cone_angle)
    each pass a tolerance equal to the error verify measures and fail one ulp below it."""
    one = {**tethered, "states": tethered["states"][:1]}

    def skew(d):
        _skew(d)
        _redirect(d)

    def check(plan, tolerance, value, message):
        at = verify_plan(plan, require_goal=False, tolerances=Tolerances(**{tolerance: value}))
        assert _rope_messages(at) == [], (tolerance, at.failures)
        below = Tolerances(**{tolerance: float(np.nextafter(value, 0.0))})
        messages = _rope_messages(verify_plan(plan, require_goal=False, tolerances=below))
        assert len(messages) == 1 and message in messages[0], (tolerance, messages)

    detached = _edited(one, _detach)
    err = verify_plan(detached, require_goal=False).states[0].fk_error
    check(detached, "fk", err, "mm from its attachment point")

    redirected = _edited(one, _redirect)
    rope = redirected.states[0].contacts[_tether(one)]
    span = np.asarray(rope.anchor, dtype=float) - rope.position
    check(redirected, "cone_angle", _angle_as_verify(span, rope.normal), "off the line")

    skewed = _edited(one, _skew)
    i = _tether(one)
    rope, force = skewed.states[0].contacts[i], skewed.states[0].forces[i]
    check(skewed, "cone_angle", _angle_as_verify(force, rope.normal), "off its cable")


def test_a_rope_force_at_the_unloaded_threshold_is_slack(tethered):
    """A rope force of at most tol.equilibrium m g is a slack cable (it carries nothing): one
    of exactly that size, across the cable, passes the rope's checks; one ulp more is a force
    off its cable."""
    import pinocchio as pin

    from robots import load_robot

    model = load_robot("hexapod").model
    weight = float(pin.computeTotalMass(model)) * float(np.linalg.norm(model.gravity.linear))
    tau = Tolerances().equilibrium * weight
    one = {**tethered, "states": tethered["states"][:1]}

    def force(f):
        def edit(d):
            d["states"][0]["forces"][_tether(d)] = [f, 0.0, 0.0]
            _rope(d).pop("tension")

        return _edited(one, edit)

    assert _rope_messages(verify_plan(force(tau), require_goal=False)) == []
    over = _rope_messages(verify_plan(force(float(np.nextafter(tau, 1.0))), require_goal=False))
    assert len(over) == 1 and "deg off its cable" in over[0], over


def test_a_rope_force_across_the_cable_pushes(tethered):
    """A rope force with d . F = 0 (here exactly, 3.9 N across the cable) does not pull: it is
    called pushing, as a cable only pulls."""
    one = {**tethered, "states": tethered["states"][:1]}

    def across(d):
        n = _rope(d)["normal"]
        assert n[1] == 0.0
        d["states"][0]["forces"][_tether(d)] = [8.0 * n[1], -8.0 * n[0], 0.0]
        _rope(d).pop("tension")

    messages = _rope_messages(verify_plan(_edited(one, across), require_goal=False))
    assert messages == ["state 0: tether rope pushes (d . F = 0 N): a cable only pulls"]


def test_a_rope_exactly_at_its_largest_tension_passes_the_default_slack(tethered):
    one = {**tethered, "states": tethered["states"][:1]}
    tension = Plan.from_dict(one).states[0].tether_tensions["rope"]
    at = _edited(one, lambda d: _rope(d).__setitem__("max_tension", tension))
    assert _rope_messages(verify_plan(at, require_goal=False)) == []
    over = _edited(one, lambda d: _rope(d).__setitem__("max_tension", tension * (1.0 - 1e-5)))
    messages = _rope_messages(verify_plan(over, require_goal=False))
    assert len(messages) == 1 and "beyond its largest" in messages[0], messages


def test_a_leg_without_a_foot_radius_has_its_force_at_the_foot_centre(physics):
    """Without a foot radius for LF (a failure) its force acts at the foot frame centre (r = 0)
    in the torques and in the CoM margin's torque rows: the torque ratio and CoM margin of a
    plan whose LF radius is 0, not those of LF's real radius."""
    from dataclasses import replace

    worst = max(abs(t) for s in physics["states"] for t in s["torques"]["LF"])

    def tight(d):  # LF's joints just above their torques (they decide the ratio), others free
        d["effort_limits"] = {j: 1.02 * worst if j.startswith("FL_") else limit
                              for j, limit in d["effort_limits"].items()}  # fmt: skip

    plan = _edited(physics, tight)
    state = plan.states[1]
    points = np.array([c.position for c in state.contacts])
    edge = (points[2] - points[0]) / np.linalg.norm(points[2] - points[0])
    forces = np.array(state.forces)
    forces[0] += 3.0 * edge  # LF to LH, along x: the knee's torque depends on r
    forces[2] -= 3.0 * edge
    plan = replace(plan, states=(replace(state, forces=forces, torque_ratio=None),))

    def numbers(radius):
        radii = {**plan.foot_radius}
        if radius is None:
            del radii["LF"]
        else:
            radii["LF"] = radius
        report = verify_plan(replace(plan, foot_radius=radii), require_goal=False).states[0]
        return report.torque_ratio, report.com_margin

    missing, centre, real = numbers(None), numbers(0.0), numbers(plan.foot_radius["LF"])
    assert missing == centre
    assert abs(real[0] - centre[0]) > 1e-4 and abs(real[1] - centre[1]) > 1e-6, (real, centre)


@pytest.fixture(scope="module")
def ground():
    """Flat ground at z = 0 with the standing plan's mu 0.8."""
    from scenarios import Terrain
    from scenarios.primitives import plane

    return Terrain((plane("ground", 0.8, size=(2.0, 2.0)),))


def _foothold_messages(report) -> list[str]:
    return [f for f in report.failures if "terrain" in f or "surface" in f]


def test_a_foot_on_the_edge_of_a_ledge_belongs_to_its_top(data):
    """The probe point is 1 mm *along* the written normal: the front feet stand exactly on the
    front edge of a ledge (its top at z = 0, its side face below the edge), and their normal
    +z is the top's (a probe below the edge would lie on the side face, normal +x)."""
    from scenarios import Terrain
    from scenarios.primitives import box

    front = data["states"][0]["contacts"][0]["position"][0]
    ledge = box("ledge", 0.8, size=(0.4, 2.0, 0.5), center=(front - 0.2, 0.0, -0.25))
    terrain = Terrain((ledge,))
    assert np.max(terrain.mesh.vertices[:, 0]) == pytest.approx(front, abs=1e-15)
    report = verify_plan(Plan.from_dict(data), terrain=terrain)
    assert report.ok, report.failures[:3]


def test_the_foothold_tolerances_admit_exactly_their_errors(data, ground):
    """Check 8's distance, normal angle and mu gap each pass a tolerance equal to the error
    verify measures (the same floating-point steps: the terrain point closest to the probe,
    the angle formula, the mu difference) and fail one ulp below it."""
    probe = Tolerances().foothold_probe

    def closest(plan):
        c = plan.states[0].contacts[0]
        return c, ground.closest_points((c.position + probe * c.normal)[None])

    def check(plan, tolerance, value, message):
        at = verify_plan(plan, require_goal=False, terrain=ground,
                         tolerances=Tolerances(**{tolerance: value}))  # fmt: skip
        assert _foothold_messages(at) == [], (tolerance, at.failures)
        below = Tolerances(**{tolerance: float(np.nextafter(value, 0.0))})
        report = verify_plan(plan, require_goal=False, terrain=ground, tolerances=below)
        messages = _foothold_messages(report)
        assert len(messages) == 1 and messages[0].startswith(f"state 0: contact LF {message}"), (
            tolerance, messages)  # fmt: skip

    def lf(edit):
        one = json.loads(json.dumps(data))
        one["states"] = one["states"][:1]
        edit(one["states"][0]["contacts"][0])
        return Plan.from_dict(one)

    raised = lf(lambda c: c["position"].__setitem__(2, 5e-5))
    c, hits = closest(raised)
    check(raised, "foothold", float(np.linalg.norm(hits.position[0] - c.position)), "is 0.05 mm")

    a = 5e-5
    tilted = lf(lambda c: c.__setitem__("normal", [np.sin(a), 0.0, np.cos(a)]))
    c, hits = closest(tilted)
    check(tilted, "foothold_normal", _angle_as_verify(c.normal, hits.normal[0]), "normal is")

    rough = lf(lambda c: c.__setitem__("mu", 0.8 + 3e-9))
    gap = abs(rough.states[0].contacts[0].mu - float(ground.mu[0]))
    check(rough, "foothold_mu", gap, "mu")


def test_a_rope_listed_first_does_not_stop_the_foothold_checks(tethered):
    """The rope's point is on the robot, not a foothold; the feet after it are still matched
    to the terrain (a foot raised 5 mm is off it)."""
    from scenarios import load_scenario

    terrain = load_scenario("tethered-slope").terrain

    def rope_first_foot_raised(d):
        s = d["states"][0]
        i = _tether(d)
        order = [i] + [j for j in range(len(s["contacts"])) if j != i]
        for key in ("contacts", "forces", "margins"):
            s[key] = [s[key][j] for j in order]
        s["contacts"][1]["position"][2] += 0.005

    one = {**tethered, "states": tethered["states"][:1]}
    report = verify_plan(_edited(one, rope_first_foot_raised), require_goal=False, terrain=terrain)
    assert any("mm off the terrain" in f for f in report.failures), report.failures


def test_the_com_margin_threshold_has_its_slack(physics):
    """``CoM margin >= min_com_margin - tol.com_margin``: a threshold T whose slackened value
    T - tol is exactly the plan's smallest CoM margin passes; the next float above T fails."""
    plan = Plan.from_dict(physics)
    tol = Tolerances().com_margin
    recomputed = [r.com_margin for r in verify_plan(plan).states]
    worst = min(min(s.com_margin, r) for s, r in zip(plan.states, recomputed, strict=True))
    t = worst + tol
    while t - tol > worst:
        t = float(np.nextafter(t, 0.0))
    while t - tol < worst:
        t = float(np.nextafter(t, 1.0))
    while float(np.nextafter(t, 1.0)) - tol == worst:
        t = float(np.nextafter(t, 1.0))
    assert t - tol == worst

    def threshold(value):
        edit = lambda d: d.__setitem__("min_com_margin", value)  # noqa: E731
        return [f for f in verify_plan(_edited(physics, edit)).failures if "below the thr" in f]

    assert threshold(t) == []
    assert len(threshold(float(np.nextafter(t, 1.0)))) == 1


def test_the_contact_fixed_tolerance_admits_exactly_its_slide(data):
    """A kept contact may move by at most ``contact_fixed``: LF's 4 mm slide into state 2 (and
    back in state 3) passes a tolerance of exactly that distance, fails one ulp below it."""
    plan = _edited(data, _slide)
    before, after = plan.states[1].contact("LF"), plan.states[2].contact("LF")
    moved = float(np.linalg.norm(after.position - before.position))

    def slides(t):
        report = verify_plan(plan, tolerances=Tolerances(contact_fixed=t))
        return [f for f in report.failures if "slides" in f]

    assert slides(moved) == []
    assert slides(float(np.nextafter(moved, 0.0))) == [
        f"states 1->2: contact LF slides by {moved:.3g} m",
        f"states 2->3: contact LF slides by {moved:.3g} m",
    ]


def test_a_goal_exactly_at_its_tolerance_is_reached(data):
    plan = Plan.from_dict(data)
    from dataclasses import replace

    edge = replace(plan, goal_tolerance=plan.distance_to_goal())
    report = verify_plan(edge)
    assert report.reached_goal and report.ok, report.failures


def test_a_rope_listed_first_does_not_stop_the_cone_checks(tethered):
    """With the rope first among the contacts, the feet after it are still checked against
    their cones: margins claimed 0.05 larger than the optimum's put the optimal forces outside
    the narrower claimed cones."""

    def rope_first_larger_margins(d):
        s = d["states"][0]
        i = _tether(d)
        order = [i] + [j for j in range(len(s["contacts"])) if j != i]
        for key in ("contacts", "forces", "margins"):
            s[key] = [s[key][j] for j in order]
        s["margins"] = [s["margins"][0]] + [m + 0.05 for m in s["margins"][1:]]

    one = {**tethered, "states": tethered["states"][:1]}
    report = verify_plan(_edited(one, rope_first_larger_margins), require_goal=False)
    assert any("outside its cone of margin" in f for f in report.failures), report.failures
