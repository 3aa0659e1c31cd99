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
