"""Session-wide test set-up shared by every test module.

- stanceplan's user cache (simplified robot meshes, :mod:`planner.mesh_cache`) points to a
  temporary folder for the whole run (shared by the xdist workers), also for the command-line
  subprocesses (they inherit ``os.environ``), so the suite never reads or writes the user's
  ``~/.cache/stanceplan``.
- ``planned(name, seed=0, robot=None, displacement=None)``: ``(scenario, result)`` (a
  :class:`PlannedScenario`, also ``.scenario`` / ``.result``), the
  :class:`planner.search.SearchResult` of ``stanceplan plan NAME`` with that seed, catalog robot
  and goal displacement (``None``: the scenario's own goal), planned at most once per session
  (planning is the suite's most expensive step: every test that needs a plan shares these;
  under xdist once per run, see below).
  Treat the result as read-only (plans are frozen dataclasses; do not mutate the summary dict).
- ``shipped_plan(name)``: ``planned(name).result``, the plan of a shipped scenario with its own
  settings (every shipped scenario's seed is 0).
- ``dask_cluster``: one real ``distributed.LocalCluster`` (2 worker processes, one thread each,
  no dashboard) for the whole session, started by the first test that asks for it and closed
  at the end; the sweep and terrain-map tests run their tasks on it.

Parallel runs (pytest-xdist, ``-n auto --dist loadgroup --no-loadscope-reorder`` in
pyproject's addopts; ``-n 0`` runs in one process):

- every worker has its own session, so ``planned`` keeps its plans on disk too, in a folder all
  workers of the run share (the workers' basetemps' parent), one pickle per plan written under a
  file lock: a plan is computed once per run, by the first worker that asks, and read by the
  others (a worker asking while another computes it waits for the lock);
- the work is handed out in units, heaviest first (``pytest_collection_modifyitems``): the
  tests marked ``slow`` (they plan whole scenarios) are handed out first, so that the long ones
  never start last: the slow tests of one shipped plan (parametrized by the scenario ``name``
  and ``seed``, see ``_plan_unit``) in one unit, so that no worker waits for a plan the other
  one computes, every other slow test a unit of its own; then every other test in its module's
  unit (module fixtures are set up once, on one worker). The modules in ``WHOLE_MODULES`` stay
  one unit even with slow tests (their module fixtures are expensive) and go with the slow ones.
"""

from __future__ import annotations

import hashlib
import os
import pickle
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import pytest

# planner.mesh_cache.CACHE_DIR_ENV (spelled out: importing the module loads trimesh and Pinocchio,
# which a forcedist-only run does not need; tests/test_mesh_cache.py checks the two agree)
CACHE_DIR_ENV = "STANCEPLAN_CACHE_DIR"

#: modules whose tests stay one xdist unit, slow tests included (module fixtures that run a
#: whole sweep on the Dask cluster: split over two workers they would run twice)
WHOLE_MODULES = ("test_sweep.py",)


def _xdist_worker() -> str | None:
    """The xdist worker id (``gw0``, ...) of this process, ``None`` outside xdist."""
    return os.environ.get("PYTEST_XDIST_WORKER")


def pytest_collection_modifyitems(config, items):
    """Under xdist: group each test into its unit and put the heavy units first (module
    docstring). Every worker collects the same items and sorts them the same way (the sort is
    stable and depends only on the items), as xdist requires. Outside xdist nothing changes."""
    if _xdist_worker() is None:
        return
    heavy = []
    for item in items:
        module = item.path.name
        slow = item.get_closest_marker("slow") is not None
        plan = _plan_unit(item)
        if module in WHOLE_MODULES:
            item.add_marker(pytest.mark.xdist_group(module))
            heavy.append(True)
        elif slow and plan is not None:
            item.add_marker(pytest.mark.xdist_group(plan))
            heavy.append(True)
        elif slow:  # its own unit
            heavy.append(True)
        else:
            item.add_marker(pytest.mark.xdist_group(module))
            heavy.append(False)
    order = sorted(range(len(items)), key=lambda i: (not heavy[i], i))
    items[:] = [items[i] for i in order]


#: parameters a test of one shipped plan may have besides the scenario ``name`` and ``seed``
_PLAN_UNIT_PARAMS = {"name", "seed", "resolve_every"}


def _plan_unit(item) -> str | None:
    """``plan:NAME:SEED`` for a test parametrized by a scenario ``name`` (and a ``seed``, else
    0; nothing else that could change the plan) that asks for ``planned`` or ``shipped_plan``:
    the tests of one plan run in one unit, so no worker waits for a plan another computes."""
    callspec = getattr(item, "callspec", None)
    fixtures = getattr(item, "fixturenames", ())
    if callspec is None or not {"planned", "shipped_plan"} & set(fixtures):
        return None
    params = callspec.params
    if "name" not in params or not set(params) <= _PLAN_UNIT_PARAMS:
        return None
    return f"plan:{params['name']}:{params.get('seed', 0)}"


def _shared_folder(tmp_path_factory) -> Path:
    """A folder shared by every xdist worker of this run (the parent of the workers' basetemps,
    fresh for every run), the basetemp itself outside xdist."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if _xdist_worker() is not None else base


@pytest.fixture(scope="session", autouse=True)
def _stanceplan_cache_in_tmp(tmp_path_factory):
    old = os.environ.get(CACHE_DIR_ENV)
    # one folder for all xdist workers of the run (entries are written atomically)
    folder = _shared_folder(tmp_path_factory) / "stanceplan-cache"
    folder.mkdir(exist_ok=True)
    os.environ[CACHE_DIR_ENV] = str(folder)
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
def planned(tmp_path_factory) -> Callable:
    from filelock import FileLock

    from planner.search import plan_scenario
    from scenarios import load_scenario

    folder = _shared_folder(tmp_path_factory) / "planned"
    folder.mkdir(exist_ok=True)
    cache: dict[tuple, PlannedScenario] = {}

    def plan(name: str, seed: int = 0, robot: str | None = None, displacement=None):
        key = (name, seed, robot, None if displacement is None else tuple(displacement))
        if key not in cache:
            scenario = load_scenario(name, robot=robot)
            if displacement is not None:
                scenario = scenario.with_goal(displacement=displacement)
            digest = hashlib.sha256(repr(key).encode()).hexdigest()[:16]
            path = folder / f"{name}-{seed}-{robot}-{digest}.pickle"
            with FileLock(f"{path}.lock"):  # another worker may be planning it right now
                if path.exists():
                    result = pickle.loads(path.read_bytes())
                else:
                    result = plan_scenario(scenario, seed=seed)
                    partial = path.with_suffix(".partial")
                    partial.write_bytes(pickle.dumps(result))
                    partial.replace(path)
            cache[key] = PlannedScenario(scenario, result)
        return cache[key]

    return plan
