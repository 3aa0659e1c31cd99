"""``stanceplan robots`` command line."""

from __future__ import annotations

import json

import pytest

from planner.cli import main
from robots import list_robots, load_robot


def test_table(capsys):
    assert main(["robots"]) == 0
    out = capsys.readouterr().out
    for name in list_robots():
        assert name in out
        robot = load_robot(name)
        assert f"{robot.mass:.3f}" in out
        assert f"{robot.standing_height:.4f}" in out


def test_json(capsys):
    assert main(["robots", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [row["name"] for row in rows] == list(list_robots())
    for row in rows:
        robot = load_robot(row["name"])
        assert row["mass"] == pytest.approx(robot.mass, rel=1e-12)
        assert row["feet"] == list(robot.foot_frames)
        assert row["standing_height"] == pytest.approx(robot.standing_height)


def test_show(capsys):
    assert main(["robots", "show", "hyq"]) == 0
    out = capsys.readouterr().out
    robot = load_robot("hyq")
    for leg in robot.legs:
        for joint in leg.joint_names:
            assert joint in out
    assert "0.02175" in out
    assert main(["robots", "show", "laikago", "--json"]) == 0
    details = json.loads(capsys.readouterr().out)
    assert details["srdf"] is None
    assert [j["name"] for j in details["legs"][0]["joints"]] == list(
        load_robot("laikago").legs[0].joint_names
    )
    assert len(details["q_standing"]) == 19


def test_unknown_name_exits_2(capsys):
    assert main(["robots", "show", "spot"]) == 2
    err = capsys.readouterr().err
    assert "spot" in err
    assert err.count("\n") == 1
    for name in list_robots():
        assert name in err
