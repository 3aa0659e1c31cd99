"""plan.json contract: round trip, exact keys, malformed input named."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _plan_helpers import standing_plan

from planner.plan import Plan, PlanFormatError, PlanState, read_plan, write_plan

STATE_KEYS = {
    "base", "q", "contacts", "wrench", "forces", "margins", "opening_scale", "swing_leg",
}  # fmt: skip
TOP_KEYS = {
    "scenario", "robot", "seed", "margin_threshold", "foot_radius", "goal", "payload", "states",
    "summary",
}  # fmt: skip


@pytest.fixture(scope="module")
def plan() -> Plan:
    return standing_plan(n_states=3)


def test_contract_keys(plan, tmp_path):
    path = write_plan(plan, tmp_path / "out" / "plan.json")
    data = json.loads(path.read_text())
    assert set(data) >= TOP_KEYS
    assert set(data["goal"]) >= {"position", "tolerance"}
    assert data["payload"] is None
    assert set(data["foot_radius"]) == {"LF", "RF", "LH", "RH"}
    for state in data["states"]:
        assert set(state) >= STATE_KEYS
        assert set(state["base"]) >= {"position", "quaternion"}
        assert set(state["wrench"]) >= {"force", "moment"}
        assert len(state["q"]) == 19  # solo12: 7 + 12
        assert np.allclose(state["q"][:7], state["base"]["position"] + state["base"]["quaternion"])
        for c in state["contacts"]:
            assert set(c) >= {"leg", "frame", "position", "normal", "mu", "priority"}
        assert len(state["forces"]) == len(state["contacts"]) == len(state["margins"])


def test_round_trip_is_exact(plan, tmp_path):
    path = write_plan(plan, tmp_path / "plan.json")
    again = read_plan(path)
    assert again.to_dict() == plan.to_dict()
    assert again.states[1].contact("LF").frame == "FL_FOOT"
    assert again.min_margin == pytest.approx(1.0)
    assert again.num_stances == 1
    assert again.distance_to_goal() == pytest.approx(0.01)


def test_payload_and_xy_goal_round_trip():
    plan = standing_plan(n_states=2)
    data = plan.to_dict()
    data["payload"] = {"force": [0.0, 0.0, -5.0], "moment": [0.1, 0.0, 0.0]}
    data["goal_metric"] = "xy"
    again = Plan.from_dict(data)
    assert np.allclose(again.payload[0], [0, 0, -5])
    assert np.allclose(again.payload.moment_about_base_in_world, [0.1, 0, 0])
    assert again.to_dict()["payload"] == data["payload"]
    assert again.goal_metric == "xy"


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.pop("states"), "missing key 'states'"),
        (lambda d: d["states"][0].pop("forces"), "states[0] is missing key 'forces'"),
        (lambda d: d["states"][1]["contacts"][0].pop("mu"), "states[1].contacts[0]"),
        (lambda d: d["states"][0].__setitem__("forces", [[1, 2, 3]]), "forces must have shape"),
        (lambda d: d["states"][0]["base"].__setitem__("quaternion", [0, 0, 0, 2]), "unit norm"),
        (lambda d: d["goal"].pop("tolerance"), "plan.goal is missing key 'tolerance'"),
        (lambda d: d["states"][0].__setitem__("phase", "flying"), "phase must be one of"),
        (lambda d: d.__setitem__("seed", "zero"), "seed must be an integer"),
        (lambda d: d["states"][1].__setitem__("stance", 1.5), "states[1].stance must be an"),
    ],
)
def test_malformed_plans_are_named(plan, edit, message):
    data = json.loads(json.dumps(plan.to_dict()))
    edit(data)
    with pytest.raises(PlanFormatError, match=message.replace("[", r"\[").replace("]", r"\]")):
        Plan.from_dict(data)


def test_read_plan_errors(tmp_path):
    with pytest.raises(PlanFormatError, match="cannot read"):
        read_plan(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(PlanFormatError, match="not JSON"):
        read_plan(bad)


def test_state_accessors(plan):
    state: PlanState = plan.states[0]
    assert state.legs == ("LF", "RF", "LH", "RH")
    assert state.contact("XX") is None
    assert state.min_margin == pytest.approx(1.0)


# -- tethers (issue 14) -------------------------------------------------------------------------


def test_tether_contacts_round_trip_with_their_keys(tmp_path):
    """A tether contact is listed among the state's contacts after the feet with ``"kind":
    "tether"``, its anchor, offset, largest tension and tension (d . F); every foot says
    ``"kind": "foot"``; reading the file gives the same plan."""
    from _plan_helpers import tethered_plan

    plan = tethered_plan()
    path = write_plan(plan, tmp_path / "plan.json")
    data = json.loads(path.read_text())
    for state in data["states"]:
        *feet, rope = state["contacts"]
        assert {c["kind"] for c in feet} == {"foot"}
        assert set(rope) >= {"leg", "frame", "position", "normal", "mu", "priority", "kind"}
        assert rope["kind"] == "tether" and rope["leg"] == "rope" and rope["mu"] == 0.0
        assert rope["anchor"] == [0.7154, 0.0, 1.6525] and rope["max_tension"] == 16.0
        assert rope["offset"] == [0.0, 0.0, 0.03]
        force = np.array(state["forces"][-1])
        assert rope["tension"] == pytest.approx(float(np.dot(rope["normal"], force)), rel=1e-12)
        assert state["margins"][-1] == 1.0  # a cable has no cone: N = 1 (plan.py docstring)
        assert len(state["forces"]) == len(state["contacts"]) == len(state["margins"])
    again = read_plan(path)
    assert again.to_dict() == plan.to_dict()
    first = again.states[0]
    assert first.legs == ("LF", "RF", "LM", "RM", "LH", "RH") and len(first.tethers) == 1
    assert first.min_margin == pytest.approx(min(first.margins[:-1]))
    assert again.states[1].legs == ("RF", "LM", "RM", "LH", "RH")


def test_malformed_tether_contacts_are_named():
    from _plan_helpers import tethered_plan

    data = tethered_plan(lifted=()).to_dict()

    def edited(edit):
        copy = json.loads(json.dumps(data))
        edit(copy["states"][0]["contacts"])
        return Plan.from_dict(copy)

    with pytest.raises(PlanFormatError, match=r"contacts\[6\].tension 99 N differs from its force"):
        edited(lambda c: c[6].update(tension=99.0))
    with pytest.raises(PlanFormatError, match="missing key 'anchor'"):
        edited(lambda c: c[6].pop("anchor"))
    with pytest.raises(PlanFormatError, match="max_tension must be > 0 N"):
        edited(lambda c: c[6].update(max_tension=-1.0))
    with pytest.raises(PlanFormatError, match=r"kind must be one of \['foot', 'tether'\]"):
        edited(lambda c: c[0].update(kind="hand"))
