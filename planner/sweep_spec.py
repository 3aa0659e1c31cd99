"""The sweep file: a grid of plans (scenario x robot x seed x settings) and what to report.

A sweep file is TOML (unknown keys are errors; paths are relative to the file)::

    name = "nightly"                      # optional, default: the file name without .toml
    description = "What it checks."       # optional

    [grid]
    scenarios = ["*"]                     # shipped names, paths of scenario files, or "*" (every
                                          # shipped scenario, as ``stanceplan scenarios`` lists)
    robots = ["solo12", "go1"]            # catalog robots; "scenario": the robot the file names
    seeds = [0, 1, 2]                     # or { start = 0, count = 3 }

    [grid.robots_for]                     # optional: scenarios planned with other robots than
    tethered-slope = ["hexapod"]          # grid.robots (a scenario written for one robot)

    [planner]                             # overrides applied to every point
    time_limit = 30

    [[settings]]                          # optional named variants, crossed with the grid
    name = "default"
    [[settings]]
    name = "strict"
    margin_threshold = 0.2

    [output]
    html = true                           # write each point's plan.html

    [report]
    metrics = ["success", "seconds", "steps", "min_margin", "min_com_margin",
               "distance_to_goal"]

    [tolerances]                          # regression mode (``--baseline``): allowed worsening
    seconds = { relative = 0.5, absolute = 2.0 }
    min_margin = 0.01                     # a number is an absolute tolerance

An override key is either a ``[planner]`` key of a scenario file (it replaces the scenario's own
value and is validated by the scenario parser, e.g. ``margin_threshold``, ``time_limit``,
``foothold_spacing``) or a field of :class:`planner.search.SearchSettings` (``max_expansions``,
``heuristic_weight``, ``phase = { ... }`` for :class:`planner.support_phase.PhaseSettings`).

A grid point's key, ``"<scenario>|<robot>|<settings>|<seed>"``, identifies it across runs: the
results of ``--resume`` and of ``--baseline`` are matched by it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, NamedTuple

from planner.errors import SweepSpecError

__all__ = [
    "ALL_SHIPPED",
    "DEFAULT_METRICS",
    "METRICS",
    "SCENARIO_ROBOT",
    "GridPoint",
    "Metric",
    "SettingsVariant",
    "SweepSpec",
    "Tolerance",
    "example_sweep_path",
    "load_sweep_spec",
    "parse_sweep_spec",
]

#: In ``grid.scenarios``: every shipped scenario (``scenarios.list_scenarios()`` at run time).
ALL_SHIPPED = "*"
#: In ``grid.robots``: the robot the scenario file names.
SCENARIO_ROBOT = "scenario"


class Metric(NamedTuple):
    """A reported quantity of a sweep row.

    Attributes:
        name: the row key.
        better: ``"higher"`` or ``"lower"``: which direction is an improvement.
        unit: unit for display (``""``: none).
        label: column title.
    """

    name: str
    better: str
    unit: str
    label: str


#: The metrics a row carries (``[report] metrics`` chooses among them, in this order).
METRICS: dict[str, Metric] = {
    m.name: m
    for m in (
        Metric("success", "higher", "", "success"),
        Metric("seconds", "lower", "s", "planning time"),
        Metric("steps", "lower", "", "steps"),
        Metric("states", "lower", "", "states"),
        Metric("stances", "lower", "", "stances explored"),
        Metric("min_margin", "higher", "", "min margin"),
        Metric("min_com_margin", "higher", "m", "min CoM margin"),
        Metric("max_torque_ratio", "lower", "", "max torque ratio"),
        Metric("distance_to_goal", "lower", "m", "distance to goal"),
    )
}
DEFAULT_METRICS: tuple[str, ...] = (
    "success",
    "seconds",
    "steps",
    "min_margin",
    "min_com_margin",
    "distance_to_goal",
)

_TOP_KEYS = ("name", "description", "grid", "planner", "settings", "output", "report", "tolerances")
_GRID_KEYS = ("scenarios", "robots", "robots_for", "seeds")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")


@dataclass(frozen=True)
class Tolerance:
    """How much a metric may worsen against the baseline before it is a regression.

    A value v worse than the baseline b (lower for a "higher is better" metric, higher for a
    "lower is better" one) is a regression when ``|v - b| > absolute + relative * |b|``.
    """

    absolute: float = 0.0
    relative: float = 0.0

    def allowed(self, baseline: float) -> float:
        """The largest allowed worsening from ``baseline``."""
        return self.absolute + self.relative * abs(baseline)


@dataclass(frozen=True)
class SettingsVariant:
    """A named set of planner-setting overrides.

    Attributes:
        name: the variant's name (part of the grid point key).
        planner: ``[planner]`` keys of a scenario file, replacing the scenario's values.
        search: fields of :class:`planner.search.SearchSettings` (``plan_scenario`` overrides).
    """

    name: str
    planner: Mapping[str, Any] = field(default_factory=dict)
    search: Mapping[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "planner": dict(self.planner), "search": dict(self.search)}


@dataclass(frozen=True)
class GridPoint:
    """One point of the grid: plan ``scenario`` for ``robot`` with ``seed`` and ``settings``.

    Attributes:
        scenario: the scenario as the sweep names it (a shipped name or the path as written).
        scenario_ref: what ``scenarios.load_scenario`` gets (the name, or the resolved path).
        robot: a catalog robot name, or :data:`SCENARIO_ROBOT` for the scenario's own robot.
        seed: the search's seed.
        settings: the settings variant.
    """

    scenario: str
    scenario_ref: str
    robot: str
    seed: int
    settings: SettingsVariant

    @property
    def key(self) -> str:
        """``"<scenario>|<robot>|<settings>|<seed>"``: the point's identity across runs."""
        return f"{self.scenario}|{self.robot}|{self.settings.name}|{self.seed}"

    @property
    def slug(self) -> str:
        """A directory name for the point: ``<scenario>/<robot>/<settings>/seed-<n>`` made of
        safe characters (a path scenario becomes its file stem and a short hash of the path)."""
        scenario = self.scenario
        if not _NAME.match(scenario):
            digest = hashlib.sha1(scenario.encode()).hexdigest()[:8]
            scenario = f"{_safe(Path(scenario).stem)}-{digest}"
        return f"{scenario}/{_safe(self.robot)}/{_safe(self.settings.name)}/seed-{self.seed}"


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.+-]", "_", text) or "_"


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep file (module docstring).

    Attributes:
        name, description: from the file.
        path: the file (``None`` when parsed from a mapping).
        scenarios: ``(as written, load reference)`` pairs, ``*`` expanded.
        robots: robot names (or :data:`SCENARIO_ROBOT`).
        robots_for: scenario (as written) -> its robots, replacing ``robots`` for it.
        seeds: the seeds.
        settings: the variants (one ``"default"`` variant without overrides when the file has
            none), each with the file's ``[planner]`` overrides merged under its own.
        html: write plan.html per point.
        metrics: the reported metrics (keys of :data:`METRICS`).
        tolerances: metric -> :class:`Tolerance` for regression mode; a metric without one
            is compared exactly (any worsening is a regression), except ``seconds`` which is
            only compared when it has a tolerance (wall time is noise by default).
    """

    name: str
    description: str
    path: Path | None
    scenarios: tuple[tuple[str, str], ...]
    robots: tuple[str, ...]
    seeds: tuple[int, ...]
    settings: tuple[SettingsVariant, ...]
    html: bool = True
    metrics: tuple[str, ...] = DEFAULT_METRICS
    tolerances: Mapping[str, Tolerance] = field(default_factory=dict)
    robots_for: Mapping[str, tuple[str, ...]] = field(default_factory=dict)

    def robots_of(self, scenario: str) -> tuple[str, ...]:
        """The robots ``scenario`` (as written) is planned with: ``robots_for`` or ``robots``."""
        return self.robots_for.get(scenario, self.robots)

    def points(self) -> tuple[GridPoint, ...]:
        """The grid in order: scenario, robot, settings, seed (the last varies fastest)."""
        return tuple(
            GridPoint(scenario, ref, robot, seed, variant)
            for scenario, ref in self.scenarios
            for robot in self.robots_of(scenario)
            for variant in self.settings
            for seed in self.seeds
        )

    def fingerprint(self) -> str:
        """SHA-256 of the grid (points and their overrides): a resumed sweep must match it."""
        grid = [[p.key, p.scenario_ref, p.settings.to_dict(), self.html] for p in self.points()]
        return hashlib.sha256(json.dumps(grid, sort_keys=True).encode()).hexdigest()

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "description": self.description,
            "path": None if self.path is None else str(self.path),
            "scenarios": [s for s, _ in self.scenarios],
            "robots": list(self.robots),
            "robots_for": {k: list(v) for k, v in self.robots_for.items()},
            "seeds": list(self.seeds),
            "settings": [v.to_dict() for v in self.settings],
            "html": self.html,
            "metrics": list(self.metrics),
            "tolerances": {k: dataclasses.asdict(t) for k, t in self.tolerances.items()},
            "points": len(self.points()),
        }


# -- parsing ------------------------------------------------------------------------------------


class _Reader:
    def __init__(self, path: Path | None) -> None:
        self.path = path

    def fail(self, key: str, message: str) -> SweepSpecError:
        where = "<sweep>" if self.path is None else str(self.path)
        return SweepSpecError(f"{where}: {key}: {message}" if key else f"{where}: {message}")

    def table(self, value: Any, key: str, allowed: Sequence[str]) -> dict[str, Any]:
        if not isinstance(value, Mapping):
            raise self.fail(key, f"must be a table, got {_type(value)}")
        unknown = [k for k in value if k not in allowed]
        if unknown:
            raise self.fail(
                f"{key}.{unknown[0]}" if key else unknown[0],
                f"unknown key; allowed: {', '.join(allowed)}",
            )
        return dict(value)

    def string_list(self, value: Any, key: str) -> list[str]:
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list) or not value:
            raise self.fail(key, f"must be a non-empty list of strings, got {value!r}")
        for i, item in enumerate(value):
            if not isinstance(item, str) or not item:
                raise self.fail(f"{key}[{i}]", f"must be a non-empty string, got {item!r}")
        if len(set(value)) != len(value):
            raise self.fail(key, f"has duplicates: {value}")
        return list(value)


def _type(value: Any) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string"}.get(
        type(value), type(value).__name__
    )


def _planner_keys() -> frozenset[str]:
    from scenarios import PlannerSettings

    return frozenset(f.name for f in dataclasses.fields(PlannerSettings))


def _search_keys() -> dict[str, Any]:
    from planner.search import SearchSettings

    return {f.name: f for f in dataclasses.fields(SearchSettings)}


def _split_overrides(r: _Reader, table: Mapping[str, Any], key: str) -> tuple[dict, dict]:
    """Split overrides into scenario ``[planner]`` keys and ``SearchSettings`` fields; the
    search ones are checked by building the settings (tables become nested dataclasses)."""
    planner_keys, search_fields = _planner_keys(), _search_keys()
    planner: dict[str, Any] = {}
    search: dict[str, Any] = {}
    for name, value in table.items():
        if name == "seed":
            raise r.fail(f"{key}.seed", "the seed is a grid axis: set grid.seeds instead")
        if name in planner_keys:
            planner[name] = value
        elif name in search_fields:
            search[name] = value
        else:
            allowed = sorted(planner_keys | set(search_fields) - {"seed"})
            raise r.fail(f"{key}.{name}", f"unknown planner setting; allowed: {', '.join(allowed)}")
    try:
        search_settings_from(search)
    except (TypeError, ValueError) as e:
        raise r.fail(key, f"bad search setting: {e}") from e
    return planner, search


def search_settings_from(overrides: Mapping[str, Any]) -> dict[str, Any]:
    """``plan_scenario`` keyword overrides from sweep-file values: lists become tuples, a table
    for a dataclass field (``phase``) replaces fields of its default."""
    from planner.search import SearchSettings

    defaults = SearchSettings()
    out: dict[str, Any] = {}
    for name, value in overrides.items():
        current = getattr(defaults, name)
        if dataclasses.is_dataclass(current) and isinstance(value, Mapping):
            out[name] = dataclasses.replace(current, **value)
        elif isinstance(value, list):
            out[name] = tuple(value)
        elif isinstance(current, (int, float)) and not isinstance(current, bool):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{name} must be a number, got {value!r}")
            out[name] = value
        else:
            out[name] = value
    dataclasses.replace(defaults, **out)  # raises TypeError on a bad nested field
    return out


def _seeds(r: _Reader, value: Any) -> tuple[int, ...]:
    if isinstance(value, Mapping):
        table = r.table(value, "grid.seeds", ("start", "count"))
        start, count = table.get("start", 0), table.get("count")
        for k, v in (("start", start), ("count", count)):
            if isinstance(v, bool) or not isinstance(v, int) or v < (1 if k == "count" else 0):
                raise r.fail(f"grid.seeds.{k}", f"must be an integer >= {int(k == 'count')}")
        return tuple(range(start, start + count))
    if not isinstance(value, list) or not value:
        raise r.fail("grid.seeds", f"must be a non-empty list of integers, got {value!r}")
    for i, s in enumerate(value):
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise r.fail(f"grid.seeds[{i}]", f"must be an integer >= 0, got {s!r}")
    if len(set(value)) != len(value):
        raise r.fail("grid.seeds", f"has duplicates: {value}")
    return tuple(value)


def _scenarios(r: _Reader, value: Any, base_dir: Path) -> tuple[tuple[str, str], ...]:
    from scenarios import list_scenarios
    from scenarios.errors import UnknownScenarioError
    from scenarios.scenario import scenario_path

    out: list[tuple[str, str]] = []
    for i, item in enumerate(r.string_list(value, "grid.scenarios")):
        if item == ALL_SHIPPED:
            out.extend((name, name) for name in list_scenarios())
            continue
        local = base_dir / item
        if local.is_file():
            out.append((item, str(local.resolve())))
            continue
        try:
            scenario_path(item)
        except UnknownScenarioError as e:
            raise r.fail(f"grid.scenarios[{i}]", str(e)) from e
        out.append((item, item))
    seen: set[str] = set()
    unique = []
    for pair in out:
        if pair[0] not in seen:
            seen.add(pair[0])
            unique.append(pair)
    return tuple(unique)


def _robots(r: _Reader, value: Any, key: str = "grid.robots") -> tuple[str, ...]:
    from robots import list_robots

    names = r.string_list(value, key)
    catalog = list_robots()
    for i, name in enumerate(names):
        if name != SCENARIO_ROBOT and name not in catalog:
            raise r.fail(
                f"{key}[{i}]",
                f"unknown robot {name!r}; catalog: {', '.join(catalog)} "
                f"(or {SCENARIO_ROBOT!r} for the scenario's own robot)",
            )
    return tuple(names)


def _robots_for(
    r: _Reader, value: Any, scenarios: Sequence[tuple[str, str]]
) -> dict[str, tuple[str, ...]]:
    if not isinstance(value, Mapping):
        raise r.fail("grid.robots_for", f"must be a table scenario -> robots, got {_type(value)}")
    names = [s for s, _ in scenarios]
    out = {}
    for scenario, robots in value.items():
        key = f"grid.robots_for.{scenario}"
        if scenario not in names:
            raise r.fail(key, f"not a scenario of grid.scenarios; those are: {', '.join(names)}")
        out[scenario] = _robots(r, robots, key)
    return out


def _tolerances(r: _Reader, value: Any) -> dict[str, Tolerance]:
    table = r.table(value, "tolerances", tuple(METRICS))
    out = {}
    for name, raw in table.items():
        key = f"tolerances.{name}"
        if isinstance(raw, Mapping):
            t = r.table(raw, key, ("absolute", "relative"))
            values = {k: t.get(k, 0.0) for k in ("absolute", "relative")}
        else:
            values = {"absolute": raw, "relative": 0.0}
        for k, v in values.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise r.fail(f"{key}", f"{k} must be a finite number >= 0, got {v!r}")
            if v < 0:
                raise r.fail(f"{key}", f"{k} must be >= 0, got {v!r}")
        out[name] = Tolerance(float(values["absolute"]), float(values["relative"]))
    return out


def parse_sweep_spec(
    data: Mapping[str, Any], path: str | Path | None = None, base_dir: str | Path | None = None
) -> SweepSpec:
    """Validate a sweep file given as the mapping ``tomllib`` returns (module docstring).

    Raises:
        SweepSpecError: the first problem, as ``"<file>: <key>: <what is wrong, what is
            allowed>"``.
    """
    path = None if path is None else Path(path)
    base = Path(base_dir) if base_dir is not None else (path.parent if path else Path.cwd())
    r = _Reader(path)
    top = r.table(data, "", _TOP_KEYS)
    if "grid" not in top:
        raise r.fail("grid", "missing required table [grid] (scenarios, robots, seeds)")
    name = top.get("name", path.stem if path else "sweep")
    if not isinstance(name, str) or not _NAME.match(name):
        raise r.fail("name", f"must be letters, digits and _.+- , got {name!r}")
    description = top.get("description", "")
    if not isinstance(description, str):
        raise r.fail("description", f"must be a string, got {_type(description)}")
    grid = r.table(top["grid"], "grid", _GRID_KEYS)
    if "scenarios" not in grid:
        raise r.fail("grid.scenarios", 'missing: shipped names, paths, or "*" for all')
    scenarios = _scenarios(r, grid["scenarios"], base)
    robots = _robots(r, grid.get("robots", [SCENARIO_ROBOT]))
    robots_for = _robots_for(r, grid.get("robots_for", {}), scenarios)
    seeds = _seeds(r, grid.get("seeds", [0]))

    common = top.get("planner", {})
    if not isinstance(common, Mapping):
        raise r.fail("planner", f"must be a table, got {_type(common)}")
    common_planner, common_search = _split_overrides(r, common, "planner")
    raw_variants = top.get("settings", [{"name": "default"}])
    if not isinstance(raw_variants, list) or not raw_variants:
        raise r.fail("settings", "must be a non-empty array of tables ([[settings]])")
    variants = []
    for i, raw in enumerate(raw_variants):
        key = f"settings[{i}]"
        if not isinstance(raw, Mapping):
            raise r.fail(key, f"must be a table, got {_type(raw)}")
        raw = dict(raw)
        vname = raw.pop("name", "default" if len(raw_variants) == 1 else None)
        if not isinstance(vname, str) or not _NAME.match(vname):
            raise r.fail(f"{key}.name", f"must be letters, digits and _.+- , got {vname!r}")
        planner, search = _split_overrides(r, raw, key)
        variants.append(
            SettingsVariant(vname, {**common_planner, **planner}, {**common_search, **search})
        )
    names = [v.name for v in variants]
    if len(set(names)) != len(names):
        raise r.fail("settings", f"variant names must be unique, got {names}")

    output = r.table(top.get("output", {}), "output", ("html",))
    html = output.get("html", True)
    if not isinstance(html, bool):
        raise r.fail("output.html", f"must be true or false, got {html!r}")
    report = r.table(top.get("report", {}), "report", ("metrics",))
    metrics = tuple(r.string_list(report.get("metrics", list(DEFAULT_METRICS)), "report.metrics"))
    for i, m in enumerate(metrics):
        if m not in METRICS:
            raise r.fail(
                f"report.metrics[{i}]", f"unknown metric {m!r}; known: {', '.join(METRICS)}"
            )
    tolerances = _tolerances(r, top.get("tolerances", {}))
    return SweepSpec(
        name=name,
        description=description,
        path=path,
        scenarios=scenarios,
        robots=robots,
        seeds=seeds,
        settings=tuple(variants),
        html=html,
        metrics=metrics,
        tolerances=tolerances,
        robots_for=robots_for,
    )


def load_sweep_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file (:func:`parse_sweep_spec`)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise SweepSpecError(f"cannot read sweep file {path}: {e}") from e
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SweepSpecError(f"{path}: invalid TOML: {e}") from e
    return parse_sweep_spec(data, path=path)


def example_sweep_path() -> Path:
    """The shipped example sweep (package data): every shipped scenario x 2 robots (one where
    only one catalog robot can run it, ``grid.robots_for``) x 3 seeds."""
    return Path(str(resources.files("planner") / "data" / "example-sweep.toml"))
