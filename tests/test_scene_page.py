"""The page's readout data and template: steps, phases, pace, missing keys, safe embedding."""

from __future__ import annotations

import json
import re
from dataclasses import replace

import numpy as np
import pytest
from _plan_helpers import standing_plan

from planner.scene_page import (
    HOLD_SECONDS,
    MOVE_SECONDS,
    frame_readouts,
    page_html,
    plan_title,
    state_value,
)


def _walk():
    """A standing plan relabelled as two steps: start, support, lift, swing, place, ..."""
    plan = standing_plan(n_states=9)
    phases = ["start", "support", "lift", "swing", "place", "support", "lift", "swing", "place"]
    states = []
    for s, phase in zip(plan.states, phases, strict=True):
        leg = "LF" if phase in ("lift", "swing", "place") else None
        states.append(replace(s, phase=phase, swing_leg=leg))
    return replace(plan, states=tuple(states), summary={"success": True, "steps": 2})


def test_steps_phases_and_pace():
    plan = _walk()
    frames = frame_readouts(plan, range(len(plan.states)), unloaded_below=0.01)
    assert [f["step"] for f in frames] == [0, 0, 1, 1, 1, 1, 2, 2, 2]
    assert [f["phase"] for f in frames] == [s.phase for s in plan.states]
    assert frames[3]["leg"] == "LF" and frames[1]["leg"] is None
    holds = [f["hold"] for f in frames]
    assert holds == [HOLD_SECONDS if p in ("start", "lift", "place") else MOVE_SECONDS
                     for p in (s.phase for s in plan.states)]  # fmt: skip
    # a step (lift .. place) lasts long enough to follow at 1x
    assert sum(holds[2:5]) >= 1.0
    for f, s in zip(frames, plan.states, strict=True):
        assert f["min_margin"] == pytest.approx(s.min_margin)
        assert [c["force"] for c in f["contacts"]] == pytest.approx(
            np.linalg.norm(s.forces, axis=1), abs=1e-3
        )
        assert f["com_margin"] is None and f["torque_ratio"] is None


def test_values_the_plan_carries_are_read_and_bad_ones_are_absent():
    s = standing_plan(n_states=1).states[0]

    class WithPhysics:  # the attributes the physics change adds to PlanState
        com_margin = 0.031
        torque_ratio = np.float64(0.62)

    class Extra:
        def __init__(self):
            self.extra = {"com_margin": 0.02, "torque_ratio": float("nan")}

    assert state_value(WithPhysics(), "com_margin") == 0.031
    assert state_value(WithPhysics(), "torque_ratio") == pytest.approx(0.62)
    assert state_value(Extra(), "com_margin") == 0.02
    assert state_value(Extra(), "torque_ratio") is None  # not finite: shown as a dash
    assert state_value(s, "com_margin") is None
    plan = _walk()
    title = plan_title(plan)
    assert title["result"] == "plan found" and title["steps"] == 2 and title["states"] == 9
    assert title["min_com_margin"] is None and title["max_torque_ratio"] is None
    partial = plan_title(replace(plan, summary={"success": False, "min_com_margin": 0.012,
                                                "distance_to_goal": 0.07}))  # fmt: skip
    assert partial["result"] == "no plan (partial)" and partial["min_com_margin"] == 0.012
    assert partial["steps"] == 2  # counted from the lifts when the summary has none


def test_page_embeds_data_safely_and_loads_nothing():
    info = {"title": {"scenario": "</script><b>x", "robot": "r", "result": "ok"}, "frames": []}
    page = page_html("var MeshCat = {}; // </script> in a string", ["QUJD"], info)
    scripts = re.findall(r"<script>(.*?)</script>", page, flags=re.S)
    assert len(scripts) == 3  # viewer, commands + data, page script: none cut short
    assert "&lt;/script&gt;&lt;b&gt;x" in page.split("<body>")[0]  # the <title> is escaped
    data = re.search(r"var stanceplanInfo = (.*?);\n", page).group(1)
    assert json.loads(data)["title"]["scenario"] == "</script><b>x"
    assert not re.search(r"<(script|link|img)[^>]+(src|href)=", page)
    assert "http://" not in page and "https://" not in page


def test_each_contact_reads_its_own_force_and_margin():
    """Contact rows carry the leg's own |F_i|, N_i and unloaded flag (forces and margins that
    differ per contact, one foot unloaded), in the state's contact order, for every frame kept."""
    plan = standing_plan(n_states=3)
    s0 = plan.states[0]
    forces = s0.forces * np.array([0.0, 1.0, 1.5, 2.0])[:, None]  # LF unloaded
    margins = np.array([0.15, 0.35, 0.65, 0.95])
    plan = replace(plan, states=(replace(s0, forces=forces, margins=margins), *plan.states[1:]))
    frames = frame_readouts(plan, [0, 2], unloaded_below=0.01)
    assert [f["state"] for f in frames] == [0, 2]
    for f in frames:
        s = plan.states[f["state"]]
        assert [c["leg"] for c in f["contacts"]] == list(s.legs)
        assert [c["margin"] for c in f["contacts"]] == pytest.approx(s.margins, abs=1e-4)
        assert [c["force"] for c in f["contacts"]] == pytest.approx(
            np.linalg.norm(s.forces, axis=1), abs=1e-3
        )
        unloaded = np.linalg.norm(s.forces, axis=1) < 0.01
        assert [c["unloaded"] for c in f["contacts"]] == unloaded.tolist()
    assert [c["unloaded"] for c in frames[0]["contacts"]] == [True, False, False, False]
