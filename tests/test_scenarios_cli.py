"""``stanceplan scenarios``: the table, the JSON contract, ``show``, user paths and errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from planner.cli import main
from scenarios import load_scenario, start_force_distribution, start_min_margin
from scenarios.scenario import SHIPPED_SCENARIOS, scenario_path

FILES = Path(__file__).parent / "scenario_files"


def test_json_lists_every_shipped_scenario_with_computed_margins(capsys):
    assert main(["scenarios", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [row["name"] for row in rows] == list(SHIPPED_SCENARIOS)
    for row in rows:
        scenario = load_scenario(row["name"])
        assert row["robot"] == scenario.robot_name
        assert row["surfaces"] == len(scenario.terrain.surfaces)
        # computed, not stored: equal to the exact margin of the start stance
        assert row["start_min_margin"] == pytest.approx(start_min_margin(scenario), abs=1e-9)
        assert 0.0 < row["start_min_margin"] <= 1.0
        assert row["start_feasible"] is True
        assert row["status"] == "ok"
    by_name = {row["name"]: row for row in rows}
    assert by_name["incline"]["start_min_margin"] < 0.5
    assert by_name["mixed-friction"]["mu"] == [0.1, 0.65, 0.8]  # ice, ramp, ground


def test_table_lists_names_and_margins(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert lines[0].split()[:4] == ["name", "robot", "status", "surfaces"]
    for name in SHIPPED_SCENARIOS:
        assert any(line.startswith(name + " ") for line in lines)
    chimney = next(line for line in lines if line.startswith("chimney "))
    margin = start_min_margin(load_scenario("chimney"))
    assert f"{margin:.3f}" in chimney


def test_show_a_shipped_scenario(capsys):
    assert main(["scenarios", "show", "chimney"]) == 0
    out = capsys.readouterr().out
    assert "left_wall" in out and "right_wall" in out
    assert "max normal force none" in out  # the real torque limits bound the squeeze
    assert "actuator limits 2.7 / 2.7 / 2.7 N m (hip to knee, every leg; 12 joints)" in out
    assert "CoM margin >= 20.9 mm" in out
    result = start_force_distribution(load_scenario("chimney"))
    assert f"start min margin {np.min(result.margins):.3f}" in out


def test_show_json_of_a_user_path(tmp_path, capsys):
    mine = tmp_path / "my_scene.toml"
    text = scenario_path("stairs").read_text()
    mine.write_text(text.replace('name = "stairs"\ndescription', 'name = "mine"\ndescription'))
    assert main(["scenarios", "show", str(mine), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["name"] == "mine" and data["path"] == str(mine)
    assert [s["name"] for s in data["surfaces"]] == ["ground", "stairs"]
    assert data["start_forces"]["feasible"] is True
    assert set(data["start"]["footholds"]) == {"LF", "RF", "LH", "RH"}
    # and a user path in the list form
    assert main(["scenarios", str(mine), "flat", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rows] == ["mine", "flat"]


def test_errors_exit_2_with_one_line(capsys):
    assert main(["scenarios", "show", "no-such-scenario"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown scenario 'no-such-scenario'" in err
    broken = FILES / "negative_mu.toml"
    assert main(["scenarios", "show", str(broken)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"{broken}: surfaces[1].mu: friction coefficient" in err
    assert main(["scenarios", "show"]) == 2
    capsys.readouterr()


def test_entry_point_runs():
    out = subprocess.run(
        [sys.executable, "-m", "planner", "scenarios", "--json", "flat"],
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    ).stdout
    assert json.loads(out)[0]["name"] == "flat"


def test_rows_that_cannot_run_are_listed_with_the_reason(capsys):
    """A scenario whose start a robot cannot reach is a row with status "error" and the reason;
    the other rows are still listed, and the exit status is 1 (the list is complete but not
    every row can run)."""
    unreachable = FILES / "unreachable_foot.toml"
    assert main(["scenarios", "flat", str(unreachable), "stairs", "--json"]) == 1
    rows = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rows] == ["flat", "unreachable_foot", "stairs"]
    assert [r["status"] for r in rows] == ["ok", "error", "ok"]
    assert "start.footholds.RH" in rows[1]["error"] and "cannot reach" in rows[1]["error"]
    assert rows[1]["path"] == str(unreachable)
    assert main(["scenarios", "flat", str(unreachable)]) == 1
    table = capsys.readouterr().out.splitlines()
    row = next(line for line in table if line.startswith("unreachable_foot "))
    assert "cannot run" in row and "start.footholds.RH" in row and str(unreachable) not in row


def test_another_robot_lists_every_shipped_scenario(capsys):
    status = main(["scenarios", "--robot", "go1", "--json"])
    rows = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rows] == list(SHIPPED_SCENARIOS)
    assert {r["robot"] for r in rows} == {"go1"}
    assert status == (0 if all(r["status"] == "ok" for r in rows) else 1)
    for r in rows:
        assert r["status"] in ("ok", "error") and (r["status"] == "ok") == ("error" not in r)


def test_unknown_robot_or_scenario_is_bad_input(capsys):
    assert main(["scenarios", "--robot", "no_such_robot"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no_such_robot" in err
    assert main(["scenarios", "flat", "no-such-scenario"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown scenario 'no-such-scenario'" in err
