"""scenarios: terrain meshes with friction, scenario files and foothold candidates.

A scenario is what a user hands the planner: a robot, the terrain it stands on (named triangle
mesh surfaces, each with its friction coefficient), where it starts and where it must go. Shipped
scenarios are package data (``scenarios/data/*.toml``); users pass a path to their own TOML file.

Names are imported lazily (on first access, as in :mod:`planner`), so that importing a submodule
(``robots.cli``, ``scenarios.cli``, ``*.errors``) does not load Pinocchio or trimesh: the
``stanceplan`` command line starts in well under a second.
"""

from __future__ import annotations

from forcedist.lazy import lazy_attributes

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
    "Tether",
    "TetherCable",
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

_LAZY = {
    "ClosestPoints": "scenarios.terrain",
    "Foothold": "scenarios.scenario",
    "FootholdSet": "scenarios.footholds",
    "Goal": "scenarios.scenario",
    "PlannerSettings": "scenarios.scenario",
    "RayHits": "scenarios.terrain",
    "ReachableFootholds": "scenarios.footholds",
    "Scenario": "scenarios.scenario",
    "ScenarioError": "scenarios.errors",
    "ScenarioFileError": "scenarios.errors",
    "StartStance": "scenarios.scenario",
    "Surface": "scenarios.terrain",
    "Terrain": "scenarios.terrain",
    "Tether": "scenarios.tether",
    "TetherCable": "scenarios.tether",
    "list_scenarios": "scenarios.scenario",
    "load_scenario": "scenarios.scenario",
    "reachable_footholds": "scenarios.footholds",
    "sample_footholds": "scenarios.footholds",
    "settle_on_terrain": "scenarios.scenario",
    "stance_problem": "scenarios.scenario",
    "start_force_distribution": "scenarios.scenario",
    "start_min_margin": "scenarios.scenario",
    "start_stance_problem": "scenarios.scenario",
}


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())
