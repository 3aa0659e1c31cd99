"""scenarios: terrain meshes with friction, scenario files and foothold candidates.

A scenario is what a user hands the planner: a robot, the terrain it stands on (named triangle
mesh surfaces, each with its friction coefficient), where it starts and where it must go. Shipped
scenarios are package data (``scenarios/data/*.toml``); users pass a path to their own TOML file.
"""

from scenarios.errors import ScenarioError, ScenarioFileError
from scenarios.footholds import (
    FootholdSet,
    ReachableFootholds,
    reachable_footholds,
    sample_footholds,
)
from scenarios.scenario import (
    Foothold,
    Goal,
    PlannerSettings,
    Scenario,
    StartStance,
    list_scenarios,
    load_scenario,
    settle_on_terrain,
    stance_problem,
    start_force_distribution,
    start_min_margin,
    start_stance_problem,
)
from scenarios.terrain import ClosestPoints, RayHits, Surface, Terrain

__all__ = [
    "ClosestPoints",
    "Foothold",
    "FootholdSet",
    "Goal",
    "PlannerSettings",
    "RayHits",
    "ReachableFootholds",
    "Scenario",
    "ScenarioError",
    "ScenarioFileError",
    "StartStance",
    "Surface",
    "Terrain",
    "list_scenarios",
    "load_scenario",
    "reachable_footholds",
    "sample_footholds",
    "settle_on_terrain",
    "stance_problem",
    "start_force_distribution",
    "start_min_margin",
    "start_stance_problem",
]
