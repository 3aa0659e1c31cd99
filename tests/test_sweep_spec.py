"""The sweep file: grid, overrides, tolerances, the shipped example, and its errors."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest

from planner.errors import SweepSpecError
from planner.search import SearchSettings
from planner.sweep import load_point_scenario, validate_overrides
from planner.sweep_spec import (
    DEFAULT_METRICS,
    SCENARIO_ROBOT,
    Tolerance,
    example_sweep_path,
    load_sweep_spec,
    parse_sweep_spec,
    search_settings_from,
)
from robots import list_robots
from scenarios import list_scenarios


def _spec(**tables):
    data = {"grid": {"scenarios": ["flat"], "robots": ["solo12"], "seeds": [0]}}
    data.update(tables)
    return data


def test_grid_is_the_product_in_order_and_keys_are_unique():
    spec = parse_sweep_spec(
        _spec(
            grid={"scenarios": ["flat", "incline"], "robots": ["solo12", "go1"], "seeds": [0, 5]},
            settings=[{"name": "default"}, {"name": "strict", "margin_threshold": 0.2}],
        )
    )
    points = spec.points()
    assert len(points) == 2 * 2 * 2 * 2
    assert points[0].key == "flat|solo12|default|0"
    assert points[1].key == "flat|solo12|default|5"
    assert points[2].key == "flat|solo12|strict|0"
    assert points[-1].key == "incline|go1|strict|5"
    assert len({p.key for p in points}) == len(points)
    assert len({p.slug for p in points}) == len(points)
    assert points[2].settings.planner == {"margin_threshold": 0.2}


def test_overrides_are_split_into_scenario_and_search_settings():
    spec = parse_sweep_spec(
        _spec(
            planner={"time_limit": 20, "max_expansions": 50, "children": 5},
            settings=[
                {"name": "a"},
                {"name": "b", "time_limit": 5, "phase": {"first_evaluations": 10}},
            ],
        )
    )
    a, b = spec.settings
    # max_expansions is a scenario [planner] key (the search budget), children a search setting
    assert a.planner == {"time_limit": 20, "max_expansions": 50} and a.search == {"children": 5}
    # the variant's own value wins over the common [planner] table
    assert b.planner == {"time_limit": 5, "max_expansions": 50}
    kwargs = search_settings_from(b.search)
    assert kwargs["children"] == 5
    assert kwargs["phase"].first_evaluations == 10
    assert kwargs["phase"].max_step == SearchSettings().phase.max_step


def test_planner_override_reaches_the_loaded_scenario():
    spec = parse_sweep_spec(_spec(planner={"margin_threshold": 0.25, "time_limit": 7}))
    scenario = load_point_scenario(spec.points()[0])
    assert scenario.settings.margin_threshold == 0.25
    assert scenario.settings.time_limit == 7
    assert scenario.robot_name == "solo12"


def test_scenario_robot_keeps_the_file_robot():
    spec = parse_sweep_spec(_spec(grid={"scenarios": ["flat"], "robots": [SCENARIO_ROBOT]}))
    assert spec.seeds == (0,)
    assert load_point_scenario(spec.points()[0]).robot_name == "solo12"


def test_star_lists_every_shipped_scenario_and_paths_resolve_from_the_file(tmp_path):
    (tmp_path / "sub").mkdir()
    own = tmp_path / "sub" / "mine.toml"
    own.write_text((Path(__file__).parent / "scenario_files" / "negative_mu.toml").read_text())
    sweep = tmp_path / "s.toml"
    sweep.write_text('[grid]\nscenarios = ["*", "sub/mine.toml"]\nseeds = {start = 3, count = 2}\n')
    spec = load_sweep_spec(sweep)
    names = [s for s, _ in spec.scenarios]
    assert names == [*list_scenarios(), "sub/mine.toml"]
    assert spec.scenarios[-1][1] == str(own.resolve())
    assert spec.seeds == (3, 4)
    assert spec.name == "s"
    # a path scenario's directory: its stem and a hash of the path as written
    slug = spec.points()[-1].slug
    assert re.fullmatch(r"mine-[0-9a-f]{8}/scenario/default/seed-4", slug)


def test_example_covers_every_shipped_scenario_two_robots_three_seeds():
    spec = load_sweep_spec(example_sweep_path())
    assert [s for s, _ in spec.scenarios] == list(list_scenarios())
    assert len(spec.robots) == 2 and set(spec.robots) <= set(list_robots())
    assert len(spec.seeds) == 3
    # two robots per scenario except those only one catalog robot can run (robots_for)
    assert set(spec.robots_for) == {"chimney", "tethered-slope", "wall-holds"}
    expected = sum(len(spec.robots_of(s)) for s, _ in spec.scenarios) * 3
    assert len(spec.points()) == expected == (len(list_scenarios()) * 2 - 3) * 3
    assert set(spec.metrics) <= set(DEFAULT_METRICS) | {"max_torque_ratio"}
    assert spec.tolerances["min_margin"] == Tolerance(0.01, 0.0)
    validate_overrides(spec)


@pytest.mark.slow
def test_every_example_point_loads_for_its_robot():
    """No point of the example sweep is an error row: each scenario loads for each of its robots
    (start stance reachable, legs and tether frames present)."""
    spec = load_sweep_spec(example_sweep_path())
    pairs = {(p.scenario, p.robot): p for p in spec.points()}
    for (scenario, robot), point in pairs.items():
        loaded = load_point_scenario(point)
        assert loaded.robot_name == robot, (scenario, robot)


def test_robots_for_replaces_the_grid_robots_for_its_scenario():
    spec = parse_sweep_spec(
        _spec(
            grid={
                "scenarios": ["flat", "tethered-slope"],
                "robots": ["solo12", "go1"],
                "robots_for": {"tethered-slope": ["hexapod"]},
                "seeds": [0],
            }
        )
    )
    assert [p.key for p in spec.points()] == [
        "flat|solo12|default|0",
        "flat|go1|default|0",
        "tethered-slope|hexapod|default|0",
    ]
    assert spec.robots_of("flat") == ("solo12", "go1")
    assert spec.to_dict()["robots_for"] == {"tethered-slope": ["hexapod"]}
    # the grid's shape is part of the fingerprint a resumed sweep must match
    other = parse_sweep_spec(
        _spec(grid={"scenarios": ["flat", "tethered-slope"], "robots": ["solo12", "go1"]})
    )
    assert spec.fingerprint() != other.fingerprint()


def test_tolerance_allowed_worsening():
    assert Tolerance(0.5, 0.1).allowed(-10.0) == pytest.approx(1.5)
    spec = parse_sweep_spec(_spec(tolerances={"seconds": {"relative": 0.5}, "steps": 2}))
    assert spec.tolerances == {"seconds": Tolerance(0.0, 0.5), "steps": Tolerance(2.0, 0.0)}


def test_fingerprint_changes_with_the_grid_only():
    a = parse_sweep_spec(_spec())
    b = parse_sweep_spec(_spec(description="other words", tolerances={"steps": 1}))
    c = parse_sweep_spec(_spec(planner={"time_limit": 3}))
    assert a.fingerprint() == b.fingerprint()
    assert a.fingerprint() != c.fingerprint()


@pytest.mark.parametrize(
    ("tables", "message"),
    [
        ({"grid": {"robots": ["solo12"]}}, "grid.scenarios: missing"),
        ({"grid": {"scenarios": ["nowhere"]}}, "grid.scenarios[0]: unknown scenario 'nowhere'"),
        ({"grid": {"scenarios": ["flat"], "robots": ["robbie"]}}, "grid.robots[0]: unknown robot"),
        ({"grid": {"scenarios": ["flat"], "seeds": [0, 0]}}, "grid.seeds: has duplicates"),
        ({"grid": {"scenarios": ["flat"], "seeds": [-1]}}, "grid.seeds[0]: must be an integer"),
        ({"grid": {"scenarios": ["flat"], "colour": 1}}, "grid.colour: unknown key"),
        ({"planner": {"speed": 3}}, "planner.speed: unknown planner setting"),
        ({"planner": {"seed": 3}}, "planner.seed: the seed is a grid axis"),
        ({"planner": {"children": "many"}}, "children must be a number"),
        ({"settings": [{"name": "a"}, {"name": "a"}]}, "variant names must be unique"),
        ({"settings": [{"name": "a"}, {"time_limit": 2}]}, "settings[1].name"),
        ({"report": {"metrics": ["speed"]}}, "report.metrics[0]: unknown metric 'speed'"),
        ({"tolerances": {"min_margin": -0.1}}, "absolute must be >= 0"),
        ({"tolerances": {"colour": 1}}, "tolerances.colour: unknown key"),
        ({"output": {"html": "yes"}}, "output.html: must be true or false"),
        (
            {"grid": {"scenarios": ["flat"], "robots_for": {"incline": ["go1"]}}},
            "grid.robots_for.incline: not a scenario of grid.scenarios; those are: flat",
        ),
        (
            {"grid": {"scenarios": ["flat"], "robots_for": {"flat": ["robbie"]}}},
            "grid.robots_for.flat[0]: unknown robot 'robbie'",
        ),
        (
            {"grid": {"scenarios": ["flat"], "robots_for": {"flat": []}}},
            "grid.robots_for.flat: must be a non-empty list",
        ),
        ({"grid": {"scenarios": ["flat"], "robots_for": ["go1"]}}, "grid.robots_for: must be a"),
    ],
)
def test_bad_sweep_files_name_the_key(tables, message):
    data = _spec()
    data.update(tables)
    with pytest.raises(SweepSpecError) as info:
        parse_sweep_spec(data)
    assert message in str(info.value)


def test_bad_planner_value_is_an_error_before_any_task(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(
        '[grid]\nscenarios = ["flat"]\n[[settings]]\nname = "broken"\nmargin_threshold = 1.5\n'
    )
    spec = load_sweep_spec(path)
    with pytest.raises(SweepSpecError, match=r"settings 'broken': planner.margin_threshold"):
        validate_overrides(spec)


def test_unreadable_or_invalid_toml(tmp_path):
    with pytest.raises(SweepSpecError, match="cannot read sweep file"):
        load_sweep_spec(tmp_path / "missing.toml")
    path = tmp_path / "x.toml"
    path.write_text("[grid\n")
    with pytest.raises(SweepSpecError, match="invalid TOML"):
        load_sweep_spec(path)


def test_example_file_is_valid_toml_with_comments():
    text = example_sweep_path().read_text()
    assert tomllib.loads(text)["grid"]["scenarios"] == ["*"]
