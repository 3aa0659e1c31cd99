"""``stanceplan score``: footholds.json, heat map PNG, --json on stdout with the contract's keys."""

from __future__ import annotations

import json

import numpy as np
import pytest

from forcedist.exact import solve_exact
from planner.cli import main
from planner.explain import problem_from_entry

TOP_KEYS = {"base", "swing_leg", "evaluated", "stances_total", "seconds", "candidates", "best"}
CANDIDATE_KEYS = {"leg", "position", "normal", "mu", "best_margin"}
BEST_KEYS = {"contacts", "wrench", "forces", "margins", "opening_scale", "com_margin"}
CONTACT_KEYS = {"leg", "position", "normal", "mu", "priority"}


@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    out = tmp_path_factory.mktemp("score")
    return out


def test_score_json_contract(scored, capsys):
    status = main(
        [
            "score",
            "incline",
            "--swing",
            "LH",
            "--out",
            str(scored),
            "--json",
            "--max-candidates",
            "16",
        ]
    )
    captured = capsys.readouterr()
    assert status == 0, captured.err
    data = json.loads(captured.out)
    assert set(data) == TOP_KEYS
    assert data["swing_leg"] == "LH"
    assert data["evaluated"] > 0 and data["seconds"] > 0
    assert data["candidates"] and data["best"]
    for c in data["candidates"]:
        assert set(c) == CANDIDATE_KEYS
    for b in data["best"]:
        assert set(b) == BEST_KEYS
        assert set(b["wrench"]) == {"force", "moment"}
        for c in b["contacts"]:
            assert set(c) == CONTACT_KEYS
    assert set(data["base"]) == {"position", "quaternion"}
    # files: footholds.json equals stdout, heatmap.png is a PNG
    assert json.loads((scored / "footholds.json").read_text()) == data
    assert (scored / "heatmap.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the moment is about the world origin: converted back, forcedist gives the same margins
    for b in data["best"]:
        direct = solve_exact(problem_from_entry(b, data["base"]["position"]))
        np.testing.assert_allclose(direct.margins, b["margins"], atol=1e-6)


def test_score_base_option_and_summary(tmp_path, capsys):
    status = main(
        [
            "score",
            "flat",
            "--swing",
            "RF",
            "--base",
            "0.02,0.0,0.24,0.05",
            "--out",
            str(tmp_path),
            "--max-candidates",
            "12",
        ]
    )
    captured = capsys.readouterr()
    assert status == 0, captured.err
    assert "stances" in captured.out and "footholds.json" in captured.out
    data = json.loads((tmp_path / "footholds.json").read_text())
    np.testing.assert_allclose(data["base"]["position"], [0.02, 0.0, 0.24])
    yaw = 2 * np.arctan2(data["base"]["quaternion"][2], data["base"]["quaternion"][3])
    assert yaw == pytest.approx(0.05)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["score", "no-such-scenario"], "no-such-scenario"),
        (["score", "flat", "--base", "1,2"], "--base"),
        (["score", "flat", "--swing", "XX"], "XX"),
    ],
)
def test_score_bad_input_is_one_line(argv, message, capsys, tmp_path):
    status = main([*argv, "--out", str(tmp_path)])
    captured = capsys.readouterr()
    assert status == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], captured.err


def test_score_reports_stances_done_of_the_real_total(tmp_path, capsys):
    """The map's progress counts stances: its total is the map's number of stances, it ends
    finished at that total, and the candidate step counts legs (no 0/None, no freeze at 3/5)."""
    import logging

    from forcedist.progress import LOGGER_NAME

    updates = []

    class Collect(logging.Handler):
        def emit(self, record):
            updates.append(record.progress)

    logger = logging.getLogger(LOGGER_NAME)
    handler = Collect(level=logging.INFO)
    logger.addHandler(handler)
    try:
        argv = ["--progress", "lines", "score", "flat", "--swing", "RF", "--out", str(tmp_path)]
        assert main([*argv, "--max-candidates", "9", "--json"]) == 0
    finally:
        logger.removeHandler(handler)
    data = json.loads(capsys.readouterr().out)
    stances = [u for u in updates if u.description == "solving stances"]
    assert stances and stances[0].total == data["evaluated"] == data["stances_total"] == 9**3
    assert [u.completed for u in stances] == sorted(u.completed for u in stances)
    assert stances[-1].finished and stances[-1].ok and stances[-1].completed == 9**3
    legs = [u for u in updates if u.description == "candidate footholds (IK)"]
    assert legs[-1].finished and legs[-1].total == 3 and legs[-1].unit == "legs"
    assert all(u.total is not None for u in stances + legs)


def _score(argv, tmp_path, capsys) -> dict:
    status = main(["score", *argv, "--out", str(tmp_path), "--json"])
    captured = capsys.readouterr()
    assert status == 0, captured.err
    data = json.loads(captured.out)
    assert json.loads((tmp_path / "footholds.json").read_text()) == data
    return data


def test_score_without_swing_lifts_each_leg_in_turn(tmp_path, capsys):
    """No --swing: one map per lifted leg; every leg has candidates (it supports the others'
    maps) and the stances solved are the sum over lifted legs of the product of the other
    legs' candidate counts."""
    data = _score(["flat", "--max-candidates", "3"], tmp_path, capsys)
    assert data["swing_leg"] is None
    counts = {}
    for c in data["candidates"]:
        counts[c["leg"]] = counts.get(c["leg"], 0) + 1
    assert sorted(counts) == ["LF", "LH", "RF", "RH"] and set(counts.values()) == {3}
    assert data["evaluated"] == data["stances_total"] == 4 * 3**3
    lifted = {({"LF", "RF", "LH", "RH"} - {c["leg"] for c in b["contacts"]}).pop()
              for b in data["best"]}  # fmt: skip
    assert all(len(b["contacts"]) == 3 for b in data["best"]) and lifted
    single = _score(["flat", "--swing", "RH", "--max-candidates", "3"], tmp_path / "rh", capsys)
    assert single["swing_leg"] == "RH" and single["evaluated"] == 3**3


def test_score_spacing_and_radius(tmp_path, capsys):
    """--spacing 0.05 --radius 0.07 on flat: every candidate within 0.07 m of its leg's start
    foothold (the nominal one at the start base), on a grid of pitch 0.05 m (not flat's 0.03)."""
    from scenarios import load_scenario

    data = _score(
        ["flat", "--swing", "RF", "--spacing", "0.05", "--radius", "0.07"], tmp_path, capsys
    )
    start = load_scenario("flat").start.footholds
    by_leg = {}
    for c in data["candidates"]:
        by_leg.setdefault(c["leg"], []).append(np.array(c["position"]))
    assert sorted(by_leg) == ["LF", "LH", "RH"]
    for leg, points in by_leg.items():
        points = np.array(points)
        assert len(points) >= 2
        assert np.all(np.linalg.norm(points - start[leg].position, axis=1) <= 0.07 + 1e-9)
        steps = (points[:, None, :2] - points[None, :, :2]).reshape(-1, 2) / 0.05
        np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
        assert np.max(np.abs(steps)) >= 1 - 1e-6


def test_score_no_collisions_keeps_colliding_best_stances(tmp_path, capsys):
    """A base 12 cm over flat ground folds solo12's knees into the floor: every stance
    collides, so the collision-checked map keeps no best stance; --no-collisions keeps them
    (and the full evaluation says why the first one is rejected)."""
    from planner.stance import Stance, StanceEvaluator
    from robots import BasePose
    from scenarios import load_scenario

    argv = ["flat", "--swing", "RF", "--base", "0,0,0.12", "--max-candidates", "4"]
    checked = _score(argv, tmp_path / "checked", capsys)
    unchecked = _score([*argv, "--no-collisions"], tmp_path / "unchecked", capsys)
    assert checked["evaluated"] == unchecked["evaluated"] == 4**3
    assert checked["best"] == [] and len(unchecked["best"]) == 5
    scenario = load_scenario("flat")
    best = unchecked["best"][0]
    base = np.array(unchecked["base"]["position"])
    assert base[2] == pytest.approx(0.12)
    footholds = {
        c["leg"]: {"position": c["position"], "normal": c["normal"], "mu": c["mu"]}
        for c in best["contacts"]
    }
    stance = Stance(BasePose(base, np.array([0.0, 0.0, 0.0, 1.0])), footholds)
    verdict = StanceEvaluator.from_scenario(scenario).evaluate(stance)
    assert not verdict.ok and verdict.reason.startswith("collision between")
    # (the map lifts RF 4 cm, this evaluation leaves it at its reference joints: its CoM
    # differs a little, hence no CoM threshold here)
    free = StanceEvaluator.from_scenario(scenario, check_collisions=False, min_com_margin=0.0)
    assert free.evaluate(stance).ok
