"""Session-wide test set-up shared by every test module.

- stanceplan's user cache (simplified robot meshes, :mod:`planner.mesh_cache`) points to a
  temporary folder for the whole session, also for the command-line subprocesses (they inherit
  ``os.environ``), so the suite never reads or writes the user's ``~/.cache/stanceplan``.
- ``planned(name, seed=0, robot=None, displacement=None)``: ``(scenario, result)`` (a
  :class:`PlannedScenario`, also ``.scenario`` / ``.result``), the
  :class:`planner.search.SearchResult` of ``stanceplan plan NAME`` with that seed, catalog robot
  and goal displacement (``None``: the scenario's own goal), planned at most once per session
  (planning is the suite's most expensive step: every test that needs a plan shares these).
  Treat the result as read-only (plans are frozen dataclasses; do not mutate the summary dict).
- ``shipped_plan(name)``: ``planned(name).result``, the plan of a shipped scenario with its own
  settings (every shipped scenario's seed is 0).
- ``dask_cluster``: one real ``distributed.LocalCluster`` (2 worker processes, one thread each,
  no dashboard) for the whole session, started by the first test that asks for it and closed
  at the end; the sweep and terrain-map tests run their tasks on it.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, NamedTuple

import pytest

# planner.mesh_cache.CACHE_DIR_ENV (spelled out: importing the module loads trimesh and Pinocchio,
# which a forcedist-only run does not need; tests/test_mesh_cache.py checks the two agree)
CACHE_DIR_ENV = "STANCEPLAN_CACHE_DIR"


@pytest.fixture(scope="session", autouse=True)
def _stanceplan_cache_in_tmp(tmp_path_factory):
    old = os.environ.get(CACHE_DIR_ENV)
    os.environ[CACHE_DIR_ENV] = str(tmp_path_factory.mktemp("stanceplan-cache"))
    yield
    if old is None:
        os.environ.pop(CACHE_DIR_ENV, None)
    else:
        os.environ[CACHE_DIR_ENV] = old


@pytest.fixture(scope="session")
def shipped_plan(planned):
    """``shipped_plan(name)``: the search result of a shipped scenario with its own settings
    (``plan_scenario(name)``, seed 0), computed once per session and shared by every test that
    asks (the same run as ``planned(name, 0)``).

    Treat the result as read-only (plans are frozen dataclasses; do not mutate the summary).
    """

    def plan(name: str):
        return planned(name, 0).result

    return plan


@pytest.fixture(scope="session")
def dask_cluster():
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        yield cluster


class PlannedScenario(NamedTuple):
    """A scenario planned once per session: the loaded scenario and the search result."""

    scenario: Any
    result: Any


@pytest.fixture(scope="session")
def planned() -> Callable:
    from planner.search import plan_scenario
    from scenarios import load_scenario

    cache: dict[tuple, PlannedScenario] = {}

    def plan(name: str, seed: int = 0, robot: str | None = None, displacement=None):
        key = (name, seed, robot, None if displacement is None else tuple(displacement))
        if key not in cache:
            scenario = load_scenario(name, robot=robot)
            if displacement is not None:
                scenario = scenario.with_goal(displacement=displacement)
            cache[key] = PlannedScenario(scenario, plan_scenario(scenario, seed=seed))
        return cache[key]

    return plan
