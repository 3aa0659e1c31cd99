"""``stanceplan explain`` and planner.explain: forcedist figures of a three-contact stance."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from forcedist.exact import solve_exact
from forcedist.problem import ContactProblem
from planner.cli import main
from planner.errors import PlannerError
from planner.explain import explain_problem, problem_from_entry, stance_from_dict
from planner.stance import StanceEvaluator
from scenarios import load_scenario


def _not_blank(path):
    pixels = np.asarray(Image.open(path).convert("L"), dtype=float)
    return pixels.std() > 5.0


@pytest.fixture(scope="module")
def incline_stance():
    scenario = load_scenario("incline")
    contacts = {leg: f for leg, f in scenario.start.footholds.items() if leg != "RF"}
    data = {
        "base": {
            "position": np.asarray(scenario.start.base_pose.position).tolist(),
            "quaternion": np.asarray(scenario.start.base_pose.quaternion).tolist(),
        },
        "contacts": [{"leg": leg, "position": f.position.tolist()} for leg, f in contacts.items()],
    }
    return scenario, data


def test_problem_from_entry_inverts_the_world_moment():
    rng = np.random.default_rng(5)
    o = rng.normal(size=3)
    problem = ContactProblem.from_arrays(
        rng.normal(size=(3, 3)), [[0, 0, 1]] * 3, [0.7] * 3, [0, 0, -50.0], rng.normal(size=3)
    )
    entry = {
        "contacts": [
            {
                "leg": f"L{i}",
                "position": (c.position + o).tolist(),
                "normal": c.normal.tolist(),
                "mu": c.mu,
                "priority": c.priority,
            }
            for i, c in enumerate(problem.contacts)
        ],
        "wrench": {
            "force": problem.force.tolist(),
            "moment": (problem.moment + np.cross(o, problem.force)).tolist(),
        },
    }
    back = problem_from_entry(entry, o)
    np.testing.assert_allclose(back.positions, problem.positions, atol=1e-12)
    np.testing.assert_allclose(back.moment, problem.moment, atol=1e-12)


def test_explain_stance_figures(incline_stance, tmp_path):
    scenario, data = incline_stance
    stance = stance_from_dict(data, scenario)
    ev = StanceEvaluator.from_scenario(scenario).evaluate(stance)
    assert ev.reachable
    result = explain_problem(ev.problem(), tmp_path, formats=("png", "svg"))
    names = sorted(p.name for p in result.files)
    assert names == sorted(
        [
            "force_space_graph.png",
            "force_space_graph.svg",
            "solution_volume.png",
            "solution_volume.svg",
        ]
    )
    for path in result.files:
        assert path.stat().st_size > 1000
        if path.suffix == ".png":
            assert _not_blank(path)
    # the figures' distribution is the stance's
    assert ev.feasible, ev.reason
    np.testing.assert_allclose(result.distribution.margins, ev.margins, atol=1e-6)
    assert result.distribution.margins == pytest.approx(solve_exact(ev.problem()).margins, abs=1e-9)
    # and its forces balance the stance's wrench (Eqs. 1-4, base origin, world axes)
    problem = ev.problem()
    forces = np.asarray(result.distribution.forces)
    residual_force = forces.sum(axis=0) + problem.force
    residual_moment = np.cross(problem.positions, forces).sum(axis=0) + problem.moment
    weight = np.linalg.norm(problem.force)
    assert np.linalg.norm(residual_force) < 1e-6 * weight
    assert np.linalg.norm(residual_moment) < 1e-6 * weight


def test_explain_refuses_four_contacts(tmp_path):
    scenario = load_scenario("flat")
    ev = StanceEvaluator.from_scenario(scenario).evaluate(
        stance_from_dict(
            {
                "base": list(scenario.start.base_pose.position),
                "contacts": [
                    {"leg": leg, "position": f.position.tolist()}
                    for leg, f in scenario.start.footholds.items()
                ],
            },
            scenario,
        )
    )
    with pytest.raises(PlannerError, match="exactly 3 contacts"):
        explain_problem(ev.problem(), tmp_path)


def test_explain_cli_from_stance_file_and_map(incline_stance, tmp_path, capsys):
    _, data = incline_stance
    stance_file = tmp_path / "stance.json"
    stance_file.write_text(json.dumps(data))
    out = tmp_path / "figs"
    status = main(
        ["explain", "incline", "--stance", str(stance_file), "--out", str(out), "--format", "png"]
    )
    captured = capsys.readouterr()
    assert status == 0, captured.err
    assert (out / "force_space_graph.png").exists() and (out / "solution_volume.png").exists()
    assert "wrote" in captured.out
    # an entry of a foothold map
    score_dir = tmp_path / "score"
    argv = ["score", "incline", "--swing", "RH", "--out", str(score_dir), "--best", "2"]
    assert main([*argv, "--max-candidates", "12"]) == 0
    capsys.readouterr()
    out2 = tmp_path / "figs2"
    status = main(
        [
            "explain",
            "incline",
            "--map",
            str(score_dir / "footholds.json"),
            "--entry",
            "1",
            "--out",
            str(out2),
            "--format",
            "png",
        ]
    )
    captured = capsys.readouterr()
    assert status == 0, captured.err
    assert _not_blank(out2 / "force_space_graph.png")
    status = main(
        [
            "explain",
            "incline",
            "--map",
            str(score_dir / "footholds.json"),
            "--entry",
            "99",
            "--out",
            str(out2),
        ]
    )
    assert status == 2
    assert "--entry" in capsys.readouterr().err
