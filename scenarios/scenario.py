"""Scenarios: a robot, the terrain it stands on, where it starts and where it must go.

A scenario is read from a TOML file (``tomllib``; format in the README, "Scenario files").
:func:`load_scenario` takes the name of a shipped scenario (package data ``scenarios/data``) or
the path of the user's own file; every problem is reported with the file and the key
(:class:`scenarios.errors.ScenarioFileError`).

The start stance is built while loading, so a scenario that loads is a scenario that stands:

- explicit: base pose ``(position, rpy)`` and a contact point per leg; each must lie on a surface
  (distance <= 1e-3 m); its normal and mu are the surface's there; stance IK gives ``q``.
- ``footholds = "auto"``: the standing configuration is placed with its base above the start
  ``(x, y)`` with the start orientation, dropped vertically until the feet reach the terrain (the
  mean of the per-foot drops, so feet above and below balance), each contact point is the first
  terrain hit straight below its foot centre, and stance IK places the feet there
  (:func:`settle_on_terrain`). "auto" is meant for ground-like terrain under the feet; give walls
  and ceilings as explicit footholds.

Conventions: world frame z up, metres, newtons; angles in the file in degrees (``*_deg`` keys),
in the API in radians; quaternions ``(x, y, z, w)``; a contact point is the foot sphere's point on
the surface, ``contact = foot_centre - r n``.
"""

from __future__ import annotations

import logging
import math
import os
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from forcedist.errors import StanceplanError
from scenarios import primitives
from scenarios.errors import (
    EmptyTerrainFileError,
    FootholdError,
    FootholdNotAllowedError,
    FootNotOnSurfaceError,
    InvalidValueError,
    MeshFileNotFoundError,
    MissingKeyError,
    NegativeFrictionError,
    PathNotAllowedError,
    ScenarioError,
    ScenarioFileError,
    StartStanceError,
    TerrainError,
    TetherError,
    TomlSyntaxError,
    UnknownKeyError,
    UnknownScenarioError,
    WrongTypeError,
)
from scenarios.terrain import Surface, Terrain

__all__ = [
    "ALLOW_PATHS_ENV",
    "DEFAULT_SCENARIO",
    "SHIPPED_SCENARIOS",
    "Foothold",
    "Goal",
    "PlannerSettings",
    "RobotSpec",
    "Scenario",
    "SettleError",
    "StartStance",
    "allowed_paths",
    "default_min_com_margin",
    "list_scenarios",
    "load_scenario",
    "min_margin",
    "parse_scenario",
    "scenario_path",
    "settle_on_terrain",
    "solve_margin",
    "stance_problem",
    "start_force_distribution",
    "start_min_margin",
    "start_stance_problem",
    "torque_limit_rows",
]

#: Environment variable of the folders a scenario file's paths may name besides its own folder
#: tree (``os.pathsep``-separated), set by ``stanceplan ... --allow-paths DIR``.
ALLOW_PATHS_ENV = "STANCEPLAN_ALLOW_PATHS"

logger = logging.getLogger(__name__)

#: Shipped scenarios, in the order ``stanceplan scenarios`` lists them; ``flat`` is the default.
SHIPPED_SCENARIOS: tuple[str, ...] = (
    "flat",
    "incline",
    "stepping-stones",
    "stairs",
    "chimney",
    "rough",
    "mixed-friction",
    "tethered-slope",
    "wall-holds",
)

#: The scenario ``stanceplan plan`` uses when given none.
DEFAULT_SCENARIO = "flat"

#: A start foothold must be this close to a surface (m).
ON_SURFACE_TOLERANCE = 1e-3


# -- results --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Foothold:
    """A contact point on the terrain (world frame).

    Attributes:
        position: contact point (3,), m (the foot sphere's point on the surface).
        normal: outward unit surface normal there (3,) (from the surface into the robot).
        mu: friction coefficient of the surface.
        surface: surface name.
    """

    position: np.ndarray
    normal: np.ndarray
    mu: float
    surface: str

    def __post_init__(self) -> None:
        try:
            position = np.array(self.position, dtype=float).reshape(3)
            normal = np.array(self.normal, dtype=float).reshape(3)
            mu = float(self.mu)
        except (TypeError, ValueError) as e:
            raise FootholdError(
                f"a foothold needs a position (3,), a normal (3,) and a number mu, got "
                f"{self.position!r}, {self.normal!r}, {self.mu!r}"
            ) from e
        length = float(np.linalg.norm(normal))
        if not (np.all(np.isfinite(position)) and math.isfinite(length) and length > 1e-12):
            raise FootholdError(
                f"a foothold needs a finite position and a finite non-zero normal, got "
                f"{position.tolist()} and {normal.tolist()}"
            )
        normal = normal / length + 0.0  # + 0.0 turns -0.0 into 0.0
        position.setflags(write=False)
        normal.setflags(write=False)
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "normal", normal)
        object.__setattr__(self, "mu", mu)

    def to_dict(self) -> dict[str, Any]:
        return {
            "position": self.position.tolist(),
            "normal": self.normal.tolist(),
            "mu": self.mu,
            "surface": self.surface,
        }


@dataclass(frozen=True, eq=False)
class StartStance:
    """The start stance: all legs in contact.

    Attributes:
        base_pose: ``robots.BasePose`` of the base in the world.
        q: full configuration (nq,), Pinocchio order, ``q[:7] == base_pose.q7``.
        footholds: leg name -> :class:`Foothold`, in the robot's leg order.
        mode: ``"explicit"`` or ``"auto"`` (how the file gave it).
    """

    base_pose: Any
    q: np.ndarray
    footholds: dict[str, Foothold]
    mode: str = "explicit"


@dataclass(frozen=True)
class Goal:
    """Goal region of the base: ``|base_position - position| <= tolerance`` (m, world frame).

    Attributes:
        position: the goal base position (world, m), always absolute.
        tolerance: largest distance of the final base position from ``position`` (m).
        displacement: when the file states the goal relative to the start (``[goal]
            displacement``), that displacement ``position - start base position`` (world axes,
            m), so that any robot's goal lies at its own standing height; ``None`` for an
            absolute ``[goal] position``.
    """

    position: np.ndarray
    tolerance: float
    displacement: np.ndarray | None = None

    def reached(self, base_position: Any) -> bool:
        """Whether a base position (3,) is within the tolerance ball."""
        delta = np.asarray(base_position, dtype=float).reshape(3) - self.position
        return bool(np.linalg.norm(delta) <= self.tolerance)

    def to_dict(self) -> dict[str, Any]:
        return {
            "position": self.position.tolist(),
            "tolerance": self.tolerance,
            "displacement": None if self.displacement is None else self.displacement.tolist(),
        }


@dataclass(frozen=True)
class PlannerSettings:
    """Planner settings of a scenario (the ``[planner]`` table).

    Attributes:
        margin_threshold: smallest acceptable exact optimal margin (min over contacts, Eq. 24)
            of every state, in [0, 1).
        priorities: leg -> contact point priority P_i > 0 (Eq. 15), every leg present (default 1).
        time_limit: wall-clock backstop of the search, s: a generous limit that stops a search
            the budget below would let run too long on a slow machine; it never changes a plan
            that is found (the search is deterministic in its counts).
        max_expansions: search budget, node expansions (deterministic count).
        max_evaluations: search budget, stance evaluations (deterministic count: distinct
            stances evaluated, OMPL's validity checks included).
        seed: random seed of the search.
        foothold_spacing: spacing of the candidate foothold grid on the terrain, m.
        step_length: largest horizontal distance a foot moves in one step, m.
        base_step: largest base translation between consecutive plan states, m.
        max_normal_force: optional cap on each contact's normal force, N (``None``: none; the
            actuator limits bound every foot's force anyway, inside the force distribution).
        opening: cone opening of the margin, ``"angle"`` (Eq. 15) or ``"friction"``.
        min_com_margin: smallest CoM margin (m) of every state (``planner.com_margin``: how far
            the centre of mass can move horizontally before no force solution exists); ``None``
            in a mapping built by hand means the robot's default
            (:func:`default_min_com_margin`), which :func:`parse_scenario` fills in.
        probe_height, edge_clearance, edge_radius, shin_clearance: the search's candidate
            foothold filters (m; ``planner.search.SearchSettings``, same names), ``None`` for
            the search's defaults. Small holds need small values: a foot 8 mm from the front
            edge of a 3 cm deep hold next to a wall passes only ``edge_radius <= 0.007`` and
            ``edge_clearance`` below its distance to the wall.
        max_foothold_tilt_deg: largest angle (degrees) of a candidate foothold's normal from
            the world's up, ``None`` for the search's default 180 (every face; 90 keeps a
            hold's top and front, never its underside).
        swing_retreat: how far (m) a swinging foot backs away from the terrain the body faces
            (along the base's z axis) between lifting and placing (``planner.search``), ``None``
            for the search's default 0 (the floor swing); a robot climbing a wall on holds
            needs it to pass the hold above its foot.
    """

    margin_threshold: float = 0.05
    priorities: dict[str, float] = field(default_factory=dict)
    time_limit: float = 600.0
    max_expansions: int = 1000
    max_evaluations: int = 300_000
    seed: int = 0
    foothold_spacing: float = 0.03
    step_length: float = 0.15
    base_step: float = 0.02
    max_normal_force: float | None = None
    opening: str = "angle"
    min_com_margin: float | None = None
    probe_height: float | None = None
    edge_clearance: float | None = None
    edge_radius: float | None = None
    shin_clearance: float | None = None
    max_foothold_tilt_deg: float | None = None
    swing_retreat: float | None = None

    def priority_array(self, legs: Any) -> np.ndarray:
        """Priorities of ``legs`` (names) in that order."""
        return np.array([self.priorities.get(leg, 1.0) for leg in legs], dtype=float)


@dataclass(frozen=True)
class RobotSpec:
    """How the file names its robot: a catalog ``name``, or a ``urdf`` with its foot frames.

    ``actuator_limits``: (joint name or shell pattern, N m) pairs replacing the robot's joint
    torque limits (``[robot] actuator_limits``; :func:`robots.robot.resolve_effort_limits`).
    """

    name: str
    urdf: Path | None = None
    foot_frames: dict[str, str] | None = None
    srdf: Path | None = None
    package_dirs: tuple[Path, ...] = ()
    foot_radius: float = 0.02
    actuator_limits: tuple[tuple[str, float], ...] = ()

    def load(self) -> Any:
        """The ``robots.Robot`` (catalog robots are cached by :mod:`robots`)."""
        import robots
        from robots.robot import with_effort_limits

        limits = dict(self.actuator_limits)
        if self.urdf is None:
            return robots.load_robot(self.name, actuator_limits=limits or None)
        robot = _load_urdf_cached(self)
        return with_effort_limits(robot, limits) if limits else robot


_URDF_CACHE: dict[tuple, Any] = {}  # (spec fields, sorted foot frames) -> Robot


def _load_urdf_cached(spec: RobotSpec) -> Any:
    import robots

    frames = tuple(sorted((spec.foot_frames or {}).items()))
    key = (spec.name, spec.urdf, spec.srdf, spec.package_dirs, spec.foot_radius, frames)
    cached = _URDF_CACHE.get(key)
    if cached is None:
        cached = robots.load_urdf(
            spec.urdf,
            foot_frames=dict(spec.foot_frames or {}),
            srdf_path=spec.srdf,
            package_dirs=[str(p) for p in spec.package_dirs] or None,
            foot_radius=spec.foot_radius,
            name=spec.name,
        )
        _URDF_CACHE[key] = cached
    return cached


@dataclass(frozen=True, eq=False)
class Scenario:
    """A loaded, validated scenario.

    Attributes:
        name: scenario name (file ``name`` key, else the file stem).
        path: the TOML file (``None`` when parsed from a mapping).
        description: free text.
        robot_name: the robot's name (catalog name or the URDF robot's label).
        robot_spec: how to load it (:class:`RobotSpec`).
        robot: the ``robots.Robot``.
        terrain: the :class:`Terrain`.
        start: the :class:`StartStance` (validated: on surfaces, IK solved).
        goal: the :class:`Goal`.
        settings: the :class:`PlannerSettings`.
        payload: optional ``robots.Payload`` (external wrench on the base, world frame, moment
            about the base origin), added to gravity by ``robots.body_wrench``.
        tethers: the :class:`scenarios.tether.Tether` cables holding the robot (``[[tethers]]``),
            in file order; each is a contact of every stance (a cable: mu = 0, pulling toward its
            anchor with at most its ``max_tension``).
    """

    name: str
    path: Path | None
    description: str
    robot_name: str
    robot_spec: RobotSpec
    robot: Any
    terrain: Terrain
    start: StartStance
    goal: Goal
    settings: PlannerSettings
    payload: Any = None
    tethers: tuple[Any, ...] = ()

    @property
    def leg_names(self) -> tuple[str, ...]:
        return tuple(self.robot.leg_names)

    def with_goal(
        self,
        displacement: Any = None,
        position: Any = None,
        tolerance: float | None = None,
    ) -> Scenario:
        """This scenario with another goal: ``displacement`` (m, world axes) from the start
        base position, or an absolute ``position``; ``tolerance`` (m) replaces the file's.
        Used for longer goals on the same terrain (``stanceplan plan --goal-displacement``).

        Raises :class:`InvalidValueError` (key ``goal``) for a bad vector or tolerance.
        """
        where = "goal"
        if displacement is not None and position is not None:
            raise InvalidValueError(self.path, where, "give a displacement or a position, not both")
        if displacement is None and position is None and tolerance is None:
            raise InvalidValueError(
                self.path, where, "give a displacement or a position (exactly one), or a tolerance"
            )

        def vector(value: Any, name: str) -> np.ndarray:
            try:
                v = np.array(value, dtype=float).ravel()
            except (TypeError, ValueError) as e:
                raise InvalidValueError(
                    self.path, f"goal.{name}", f"must be 3 numbers, got {value!r}"
                ) from e
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise InvalidValueError(
                    self.path, f"goal.{name}", f"must be 3 finite numbers, got {value!r}"
                )
            return v

        tol = self.goal.tolerance if tolerance is None else float(tolerance)
        if not (math.isfinite(tol) and tol > 0.0):
            raise InvalidValueError(self.path, "goal.tolerance", f"must be > 0, got {tolerance}")
        if displacement is not None:
            goal = _resolve_goal(None, vector(displacement, "displacement"), tol, self.start)
        elif position is not None:
            goal = _resolve_goal(vector(position, "position"), None, tol, self.start)
        else:
            goal = Goal(self.goal.position, tol, self.goal.displacement)
        return replace(self, goal=goal)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready summary (used by ``stanceplan scenarios show --json``)."""
        s = self.settings
        return {
            "name": self.name,
            "path": None if self.path is None else str(self.path),
            "description": self.description,
            "robot": self.robot_name,
            "mass": float(self.robot.mass),
            "surfaces": [
                {
                    "name": surf.name,
                    "mu": surf.mu,
                    "faces": len(surf.mesh.faces),
                    "area": surf.area,
                    "foothold": surf.foothold,
                }
                for surf in self.terrain.surfaces
            ],
            "bounds": self.terrain.bounds.tolist(),
            "start": {
                "mode": self.start.mode,
                "base": {
                    "position": np.asarray(self.start.base_pose.position).tolist(),
                    "quaternion": np.asarray(self.start.base_pose.quaternion).tolist(),
                },
                "q": np.asarray(self.start.q).tolist(),
                "footholds": {leg: f.to_dict() for leg, f in self.start.footholds.items()},
            },
            "goal": self.goal.to_dict(),
            "planner": {
                "margin_threshold": s.margin_threshold,
                "priorities": dict(s.priorities),
                "time_limit": s.time_limit,
                "max_expansions": s.max_expansions,
                "max_evaluations": s.max_evaluations,
                "seed": s.seed,
                "foothold_spacing": s.foothold_spacing,
                "step_length": s.step_length,
                "base_step": s.base_step,
                "max_normal_force": s.max_normal_force,
                "opening": s.opening,
                "min_com_margin": s.min_com_margin,
                **{
                    key: getattr(s, key)
                    for key in CANDIDATE_FILTER_KEYS
                    if getattr(s, key) is not None
                },
            },
            "payload": None
            if self.payload is None
            else {
                "force": np.asarray(self.payload.force_in_world).tolist(),
                "moment": np.asarray(self.payload.moment_about_base_in_world).tolist(),
            },
            "tethers": [t.to_dict() for t in self.tethers],
        }


# -- finding files ----------------------------------------------------------------------------


def _data_dir() -> Path:
    return Path(str(resources.files("scenarios") / "data"))


def list_scenarios() -> tuple[str, ...]:
    """Names of the shipped scenarios (``flat`` first, then any extra data files sorted)."""
    data = _data_dir()
    present = {p.stem for p in data.glob("*.toml")}
    ordered = [n for n in SHIPPED_SCENARIOS if n in present]
    return tuple(ordered + sorted(present - set(ordered)))


def scenario_path(name_or_path: str | Path) -> Path:
    """The TOML file of a shipped scenario name, or an existing path given by the user.

    A string naming an existing file is a path; otherwise it must be a shipped name.
    """
    candidate = Path(name_or_path)
    if candidate.is_file():
        return candidate
    if (
        isinstance(name_or_path, str)
        and "/" not in name_or_path
        and not name_or_path.endswith(".toml")
    ):
        shipped = _data_dir() / f"{name_or_path}.toml"
        if shipped.is_file():
            return shipped
    raise UnknownScenarioError(
        f"unknown scenario {str(name_or_path)!r}: not a file, and not a shipped scenario "
        f"({', '.join(list_scenarios())})"
    )


def allowed_paths() -> tuple[Path, ...]:
    """Folders outside a scenario file's own folder tree that its paths may name: the entries
    of the :data:`ALLOW_PATHS_ENV` environment variable (``os.pathsep``-separated; set by
    ``stanceplan ... --allow-paths DIR``)."""
    value = os.environ.get(ALLOW_PATHS_ENV, "")
    return tuple(Path(p) for p in value.split(os.pathsep) if p.strip())


def load_scenario(
    name_or_path: str | Path,
    robot: str | None = None,
    allow_paths: Sequence[str | Path] = (),
) -> Scenario:
    """Load and validate a shipped scenario (by name) or the user's TOML file (by path).

    Args:
        name_or_path: a shipped name (:func:`list_scenarios`) or a path to a ``.toml`` file.
        robot: optional catalog robot name replacing the file's robot (the start stance is then
            rebuilt for it: explicit footholds must be reachable by it).
        allow_paths: folders outside the file's folder tree that its mesh, image, URDF, SRDF
            and package paths may name (besides :func:`allowed_paths`). By default a scenario
            file may name files only inside its own folder tree, so that a scenario from
            someone else cannot make stanceplan read any file the user can.

    Raises:
        UnknownScenarioError: neither a file nor a shipped name.
        ScenarioFileError: (subclasses) the file is invalid; the message names file and key;
            :class:`PathNotAllowedError` for a path outside the allowed folders.
    """
    path = scenario_path(name_or_path)
    try:
        text = path.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioFileError(path, "", f"cannot read the file: {e}") from e
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise TomlSyntaxError(path, "", f"invalid TOML: {e}") from e
    return parse_scenario(data, path=path, robot=robot, allow_paths=allow_paths)


# -- validation helpers -----------------------------------------------------------------------


class _Reader:
    """Typed access to the TOML tables; every error names the file and the key.

    Paths the file names are confined to ``base_dir``'s folder tree and the ``allowed`` folders
    (:func:`allowed_paths`), after resolving ``..`` and symbolic links.
    """

    def __init__(self, path: Path | None, base_dir: Path, allowed: tuple[Path, ...] = ()) -> None:
        self.path = path
        self.base_dir = base_dir
        self.roots = (base_dir.resolve(), *(Path(a).resolve() for a in allowed))

    def confine(self, path: Path, key: str, what: str, text: str) -> Path:
        """``path`` if it resolves inside one of ``self.roots``, else PathNotAllowedError."""
        resolved = path.resolve()
        if any(resolved.is_relative_to(root) for root in self.roots):
            return path
        raise self.fail(
            PathNotAllowedError,
            key,
            f"{what} {text!r} resolves to {resolved}, outside the scenario's folder "
            f"{self.roots[0]}: a scenario file may name files only inside its own folder tree; "
            f"to allow another folder, pass --allow-paths DIR (or set {ALLOW_PATHS_ENV})",
        )

    def fail(self, cls: type[ScenarioFileError], key: str, detail: str) -> ScenarioFileError:
        return cls(self.path, key, detail)

    def optional(
        self, table: Mapping[str, Any], key: str, name: str, read: Any, default: Any, *args: Any
    ) -> Any:
        """``read(table[name], "<key>.<name>", *args)`` when ``name`` is in ``table``, else
        ``default`` (``read`` is one of the typed readers below)."""
        if name not in table:
            return default
        return read(table[name], f"{key}.{name}" if key else name, *args)

    def table(
        self,
        value: Any,
        key: str,
        allowed: tuple[str, ...],
        required: tuple[str, ...] = (),
    ) -> dict[str, Any]:
        if not isinstance(value, Mapping):
            raise self.fail(
                WrongTypeError, key, f"must be a table, got {_type_name(value)} {value!r}"
            )
        unknown = sorted(set(value) - set(allowed))
        if unknown:
            where = f"{key}." if key else ""
            raise self.fail(
                UnknownKeyError,
                f"{where}{unknown[0]}",
                f"unknown key {unknown[0]!r}{_in_table(key)}; allowed keys: {', '.join(allowed)}",
            )
        for name in required:
            if name not in value:
                where = f"{key}." if key else ""
                raise self.fail(
                    MissingKeyError, f"{where}{name}", f"missing required key{_in_table(key)}"
                )
        return dict(value)

    def number(
        self,
        value: Any,
        key: str,
        minimum: float | None = None,
        maximum: float | None = None,
        strict_minimum: bool = False,
    ) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(
                WrongTypeError, key, f"must be a number, got {_type_name(value)} {value!r}"
            )
        number = float(value)
        if not math.isfinite(number):
            raise self.fail(InvalidValueError, key, f"must be finite, got {number}")
        if minimum is not None and (number < minimum or (strict_minimum and number == minimum)):
            bound = ">" if strict_minimum else ">="
            raise self.fail(InvalidValueError, key, f"must be {bound} {minimum}, got {number}")
        if maximum is not None and number > maximum:
            raise self.fail(InvalidValueError, key, f"must be <= {maximum}, got {number}")
        return number

    def integer(self, value: Any, key: str, minimum: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(
                WrongTypeError, key, f"must be an integer, got {_type_name(value)} {value!r}"
            )
        if minimum is not None and value < minimum:
            raise self.fail(InvalidValueError, key, f"must be >= {minimum}, got {value}")
        return int(value)

    def string(self, value: Any, key: str, choices: tuple[str, ...] | None = None) -> str:
        if not isinstance(value, str):
            raise self.fail(
                WrongTypeError, key, f"must be a string, got {_type_name(value)} {value!r}"
            )
        if choices is not None and value not in choices:
            raise self.fail(
                InvalidValueError, key, f"must be one of {', '.join(choices)}; got {value!r}"
            )
        return value

    def boolean(self, value: Any, key: str) -> bool:
        if not isinstance(value, bool):
            raise self.fail(
                WrongTypeError, key, f"must be true or false, got {_type_name(value)} {value!r}"
            )
        return value

    def vector(self, value: Any, key: str, sizes: tuple[int, ...] = (3,)) -> np.ndarray:
        wanted = " or ".join(str(n) for n in sizes)
        if not isinstance(value, list):
            raise self.fail(
                WrongTypeError,
                key,
                f"must be a list of {wanted} numbers, got {_type_name(value)} {value!r}",
            )
        if len(value) not in sizes:
            raise self.fail(
                InvalidValueError, key, f"must have {wanted} numbers, got {len(value)}: {value!r}"
            )
        return np.array([self.number(v, f"{key}[{i}]") for i, v in enumerate(value)])

    def matrix(self, value: Any, key: str, columns: int | None = None) -> np.ndarray:
        if not isinstance(value, list) or not value:
            raise self.fail(
                WrongTypeError, key, f"must be a non-empty list of lists of numbers, got {value!r}"
            )
        rows = []
        for i, row in enumerate(value):
            if not isinstance(row, list) or not row:
                raise self.fail(
                    WrongTypeError, f"{key}[{i}]", f"must be a list of numbers, got {row!r}"
                )
            if columns is not None and len(row) != columns:
                raise self.fail(
                    InvalidValueError, f"{key}[{i}]", f"must have {columns} numbers, got {len(row)}"
                )
            rows.append([self.number(v, f"{key}[{i}][{j}]") for j, v in enumerate(row)])
        widths = {len(r) for r in rows}
        if len(widths) != 1:
            raise self.fail(InvalidValueError, key, "rows must all have the same length")
        return np.array(rows, dtype=float)

    def file(self, value: Any, key: str, what: str) -> Path:
        text = self.string(value, key)
        path = Path(text)
        if not path.is_absolute():
            path = self.base_dir / path
        path = self.confine(path, key, what, text)
        if not path.is_file():
            raise self.fail(
                MeshFileNotFoundError,
                key,
                f"{what} {text!r} not found (looked for {path}; paths are relative to the "
                "scenario file)",
            )
        return path


def _type_name(value: Any) -> str:
    return {
        bool: "boolean",
        int: "integer",
        float: "number",
        str: "string",
        list: "list",
        dict: "table",
    }.get(type(value), type(value).__name__)


def _in_table(key: str) -> str:
    return f" in [{key}]" if key else " at the top level"


# -- surfaces ---------------------------------------------------------------------------------

_COMMON_SURFACE_KEYS = ("name", "type", "mu", "foothold")
_SURFACE_KEYS: dict[str, tuple[str, ...]] = {
    "plane": ("size", "center", "rpy_deg", "holes"),
    "box": ("size", "center", "rpy_deg", "bottom"),
    "incline": ("angle_deg", "length", "width", "start", "yaw_deg", "sides"),
    "stairs": ("steps", "rise", "run", "width", "start", "yaw_deg", "top_length"),
    "stepping_stones": ("centers", "size", "height", "bottom_z", "yaw_deg"),
    "heightfield": ("heights", "image", "size", "origin", "height_scale"),
    "mesh": ("path", "scale", "position", "rpy_deg", "flip_normals"),
}
_SURFACE_REQUIRED: dict[str, tuple[str, ...]] = {
    "plane": ("size",),
    "box": ("size", "center"),
    "incline": ("angle_deg", "length", "width"),
    "stairs": ("steps", "rise", "run", "width"),
    "stepping_stones": ("centers", "size", "height"),
    "heightfield": ("size",),
    "mesh": ("path",),
}


def _rpy(r: _Reader, table: dict, key: str, name: str = "rpy_deg") -> np.ndarray:
    if name not in table:
        return np.zeros(3)
    return np.radians(r.vector(table[name], f"{key}.{name}"))


def _yaw(r: _Reader, table: dict, key: str) -> float:
    return math.radians(r.optional(table, key, "yaw_deg", r.number, 0.0))


def _surface(r: _Reader, raw: Any, index: int) -> Surface:
    """One ``[[surfaces]]`` table: its primitive, with ``foothold = false`` making it an
    obstacle only (:attr:`Surface.foothold`)."""
    surface = _surface_shape(r, raw, index)
    foothold = r.optional(raw, f"surfaces[{index}]", "foothold", r.boolean, True)
    return surface if foothold else replace(surface, foothold=False)


def _surface_shape(r: _Reader, raw: Any, index: int) -> Surface:
    key = f"surfaces[{index}]"
    if not isinstance(raw, Mapping):
        raise r.fail(WrongTypeError, key, f"must be a table, got {_type_name(raw)} {raw!r}")
    if "type" not in raw:
        raise r.fail(
            MissingKeyError,
            f"{key}.type",
            f"missing required key in [{key}]; types: {', '.join(_SURFACE_KEYS)}",
        )
    kind = r.string(raw["type"], f"{key}.type", tuple(_SURFACE_KEYS))
    table = r.table(
        raw,
        key,
        _COMMON_SURFACE_KEYS + _SURFACE_KEYS[kind],
        ("mu", *_SURFACE_REQUIRED[kind]),
    )
    name = r.optional(table, key, "name", r.string, f"{kind}{index}")
    if not name:
        raise r.fail(InvalidValueError, f"{key}.name", "must not be empty")
    mu_value = table["mu"]
    mu = r.number(mu_value, f"{key}.mu")
    if mu < 0.0:
        raise r.fail(
            NegativeFrictionError,
            f"{key}.mu",
            f"friction coefficient of surface {name!r} must be >= 0, got {mu}",
        )
    try:
        if kind == "plane":
            holes = []
            if "holes" in table:
                holes = list(r.matrix(table["holes"], f"{key}.holes", columns=4))
            center = r.optional(table, key, "center", r.vector, np.zeros(3))
            return primitives.plane(
                name,
                mu,
                size=r.vector(table["size"], f"{key}.size", (2,)),
                center=center,
                rpy=_rpy(r, table, key),
                holes=holes,
            )
        if kind == "box":
            bottom = r.optional(table, key, "bottom", r.boolean, False)
            return primitives.box(
                name,
                mu,
                size=r.vector(table["size"], f"{key}.size"),
                center=r.vector(table["center"], f"{key}.center"),
                rpy=_rpy(r, table, key),
                bottom=bottom,
            )
        if kind == "incline":
            angle = r.number(table["angle_deg"], f"{key}.angle_deg", 0.0, 89.0, strict_minimum=True)
            start = r.optional(table, key, "start", r.vector, np.zeros(3))
            sides = r.optional(table, key, "sides", r.boolean, True)
            return primitives.incline(
                name,
                mu,
                angle=math.radians(angle),
                length=r.number(table["length"], f"{key}.length", 0.0, strict_minimum=True),
                width=r.number(table["width"], f"{key}.width", 0.0, strict_minimum=True),
                start=start,
                yaw=_yaw(r, table, key),
                sides=sides,
            )
        if kind == "stairs":
            start = r.optional(table, key, "start", r.vector, np.zeros(3))
            top = r.optional(table, key, "top_length", r.number, None, 0.0, None, True)
            return primitives.stairs(
                name,
                mu,
                steps=r.integer(table["steps"], f"{key}.steps", 1),
                rise=r.number(table["rise"], f"{key}.rise", 0.0, strict_minimum=True),
                run=r.number(table["run"], f"{key}.run", 0.0, strict_minimum=True),
                width=r.number(table["width"], f"{key}.width", 0.0, strict_minimum=True),
                start=start,
                yaw=_yaw(r, table, key),
                top_length=top,
            )
        if kind == "stepping_stones":
            centers = r.matrix(table["centers"], f"{key}.centers", columns=2)
            height_value = table["height"]
            if isinstance(height_value, list):
                height: Any = r.vector(height_value, f"{key}.height", (len(centers),))
            else:
                height = r.number(height_value, f"{key}.height")
            bottom_z = r.optional(table, key, "bottom_z", r.number, 0.0)
            return primitives.stepping_stones(
                name,
                mu,
                centers=centers,
                size=r.vector(table["size"], f"{key}.size", (2,)),
                height=height,
                bottom_z=bottom_z,
                yaw=_yaw(r, table, key),
            )
        if kind == "heightfield":
            has_heights, has_image = "heights" in table, "image" in table
            if has_heights == has_image:
                raise r.fail(
                    MissingKeyError if not has_heights else InvalidValueError,
                    f"{key}.heights",
                    "a heightfield needs exactly one of 'heights' (a 2-D list) or 'image' "
                    "(a grey-scale image path)",
                )
            if has_image:
                heights: Any = r.file(table["image"], f"{key}.image", "heightfield image")
            else:
                heights = r.matrix(table["heights"], f"{key}.heights")
            origin = r.optional(table, key, "origin", r.vector, np.zeros(3))
            scale = r.optional(table, key, "height_scale", r.number, 1.0)
            return primitives.heightfield(
                name,
                mu,
                heights=heights,
                size=r.vector(table["size"], f"{key}.size", (2,)),
                origin=origin,
                height_scale=scale,
            )
        # mesh
        path = r.file(table["path"], f"{key}.path", "mesh file")
        scale_value = table.get("scale", 1.0)
        scale: Any = (
            r.vector(scale_value, f"{key}.scale")
            if isinstance(scale_value, list)
            else r.number(scale_value, f"{key}.scale")
        )
        position = r.optional(table, key, "position", r.vector, np.zeros(3))
        flip = r.optional(table, key, "flip_normals", r.boolean, False)
        return primitives.mesh_file(
            name,
            mu,
            path=path,
            scale=scale,
            position=position,
            rpy=_rpy(r, table, key),
            flip_normals=flip,
        )
    except ScenarioFileError:
        raise
    except TerrainError as e:
        raise r.fail(InvalidValueError, key, f"surface {name!r}: {e}") from e


def _terrain(r: _Reader, raw: Any) -> Terrain:
    if not isinstance(raw, list):
        raise r.fail(
            WrongTypeError,
            "surfaces",
            f"must be an array of tables ([[surfaces]]), got {_type_name(raw)}",
        )
    if not raw:
        raise r.fail(
            EmptyTerrainFileError,
            "surfaces",
            "the terrain is empty: give at least one [[surfaces]]",
        )
    surfaces = [_surface(r, item, i) for i, item in enumerate(raw)]
    names = [s.name for s in surfaces]
    for i, name in enumerate(names):
        if name in names[:i]:
            raise r.fail(
                InvalidValueError, f"surfaces[{i}].name", f"surface name {name!r} is used twice"
            )
    # Terrain's own checks (at least one surface, each a Surface, unique names) are made above
    return Terrain(tuple(surfaces))


# -- robot ------------------------------------------------------------------------------------


def _actuator_limits(r: _Reader, table: Mapping[str, Any]) -> tuple[tuple[str, float], ...]:
    """``[robot] actuator_limits = { "*_KFE" = 2.0, FL_HFE = 2.5 }``: joint name or shell
    pattern -> torque limit (N m, > 0); which joints they name is checked when the robot loads."""
    if "actuator_limits" not in table:
        return ()
    value = table["actuator_limits"]
    if not isinstance(value, Mapping) or not value:
        raise r.fail(
            WrongTypeError,
            "robot.actuator_limits",
            'must be a table joint name or pattern -> N m, e.g. { "*_KFE" = 2.0 }',
        )
    return tuple(
        (str(joint), r.number(limit, f"robot.actuator_limits.{joint}", 0.0, None, True))
        for joint, limit in value.items()
    )


def _robot_spec(r: _Reader, raw: Any) -> RobotSpec:
    table = r.table(
        raw,
        "robot",
        ("name", "urdf", "foot_frames", "srdf", "package_dirs", "foot_radius", "actuator_limits"),
    )
    limits = _actuator_limits(r, table)
    if "urdf" not in table:
        if "name" not in table:
            raise r.fail(
                MissingKeyError,
                "robot.name",
                "missing required key in [robot]: a catalog robot name, or 'urdf' with "
                "'foot_frames'",
            )
        for extra in ("foot_frames", "srdf", "package_dirs", "foot_radius"):
            if extra in table:
                raise r.fail(
                    InvalidValueError, f"robot.{extra}", "only allowed with 'urdf' (a user robot)"
                )
        return RobotSpec(name=r.string(table["name"], "robot.name"), actuator_limits=limits)
    urdf = r.file(table["urdf"], "robot.urdf", "URDF file")
    if "foot_frames" not in table:
        raise r.fail(MissingKeyError, "robot.foot_frames", "a URDF robot needs its foot frames")
    frames_raw = table["foot_frames"]
    if not isinstance(frames_raw, Mapping) or not frames_raw:
        raise r.fail(
            WrongTypeError,
            "robot.foot_frames",
            'must be a table leg name -> URDF frame name, e.g. { LF = "lf_foot", ... }',
        )
    frames = {leg: r.string(v, f"robot.foot_frames.{leg}") for leg, v in frames_raw.items()}
    srdf = r.optional(table, "robot", "srdf", r.file, None, "SRDF file")
    dirs: list[Path] = []
    if "package_dirs" in table:
        value = table["package_dirs"]
        if not isinstance(value, list):
            raise r.fail(WrongTypeError, "robot.package_dirs", "must be a list of folder paths")
        for i, item in enumerate(value):
            text = r.string(item, f"robot.package_dirs[{i}]")
            p = Path(text) if Path(text).is_absolute() else r.base_dir / text
            dirs.append(r.confine(p, f"robot.package_dirs[{i}]", "package folder", text))
    radius = r.optional(table, "robot", "foot_radius", r.number, 0.02, 0.0)
    name = r.optional(table, "robot", "name", r.string, urdf.stem)
    return RobotSpec(name, urdf, frames, srdf, tuple(dirs), radius, limits)


# -- start, goal, planner, payload -------------------------------------------------------------


def _start(r: _Reader, raw: Any, robot: Any, terrain: Terrain) -> StartStance:
    import robots

    table = r.table(raw, "start", ("position", "rpy_deg", "footholds"), ("position", "footholds"))
    rpy = _rpy(r, table, "start")
    footholds_raw = table["footholds"]
    legs = tuple(robot.leg_names)
    if isinstance(footholds_raw, str):
        if footholds_raw != "auto":
            raise r.fail(
                InvalidValueError,
                "start.footholds",
                f'must be "auto" or a table leg -> contact point; got {footholds_raw!r}',
            )
        xy = r.vector(table["position"], "start.position", (2,))
        return _auto_start(r, robot, terrain, xy, rpy)
    if not isinstance(footholds_raw, Mapping):
        raise r.fail(
            WrongTypeError,
            "start.footholds",
            f'must be "auto" or a table leg -> [x, y, z]; got {_type_name(footholds_raw)}',
        )
    position = r.vector(table["position"], "start.position", (3,))
    unknown = sorted(set(footholds_raw) - set(legs))
    if unknown:
        raise r.fail(
            UnknownKeyError,
            f"start.footholds.{unknown[0]}",
            f"robot {robot.name} has no leg {unknown[0]!r}; legs: {', '.join(legs)}",
        )
    missing = [leg for leg in legs if leg not in footholds_raw]
    if missing:
        raise r.fail(
            MissingKeyError,
            f"start.footholds.{missing[0]}",
            f"every leg needs a start foothold; missing: {', '.join(missing)}",
        )
    base_pose = robots.BasePose.from_xyz_rpy(position, rpy)
    points = np.array(
        [r.vector(footholds_raw[leg], f"start.footholds.{leg}") for leg in legs], dtype=float
    )
    closest = terrain.closest_points(points)
    footholds: dict[str, Foothold] = {}
    for i, leg in enumerate(legs):
        if closest.distance[i] > ON_SURFACE_TOLERANCE:
            nearest = terrain.surfaces[int(closest.surface_index[i])].name
            raise r.fail(
                FootNotOnSurfaceError,
                f"start.footholds.{leg}",
                f"start foothold {points[i].tolist()} of leg {leg} is not on any surface: "
                f"{closest.distance[i]:.4g} m from the nearest, {nearest!r} (tolerance "
                f"{ON_SURFACE_TOLERANCE} m)",
            )
        surface = terrain.surfaces[int(closest.surface_index[i])]
        if not surface.foothold:
            raise r.fail(
                FootholdNotAllowedError,
                f"start.footholds.{leg}",
                f"start foothold {points[i].tolist()} of leg {leg} is on surface "
                f"{surface.name!r}, which has foothold = false (an obstacle, not a foothold)",
            )
        footholds[leg] = Foothold(points[i], closest.normal[i], surface.mu, surface.name)
    q = _stance_ik(r, robot, base_pose, footholds, "start.footholds")
    return StartStance(base_pose, q, footholds, "explicit")


def _stance_ik(
    r: _Reader, robot: Any, base_pose: Any, footholds: dict[str, Foothold], key: str
) -> np.ndarray:
    import robots

    result = robots.solve_stance_ik(
        robot, base_pose, {leg: (f.position, f.normal) for leg, f in footholds.items()}
    )
    if not result.success:
        leg = result.failed_leg
        detail = result.legs.get(leg)
        why = ""
        if detail is not None:
            why = f" (residual {detail.residual:.3g} m"
            why += f", {detail.reason})" if getattr(detail, "reason", None) else ")"
        raise r.fail(
            StartStanceError,
            f"{key}.{leg}",
            f"leg {leg} of {robot.name} cannot reach its start foothold "
            f"{footholds[leg].position.tolist()} from the base at "
            f"{np.asarray(base_pose.position).round(4).tolist()}{why}",
        )
    return np.array(result.q, dtype=float)


def _auto_start(
    r: _Reader, robot: Any, terrain: Terrain, xy: np.ndarray, rpy: np.ndarray
) -> StartStance:
    try:
        return settle_on_terrain(robot, terrain, xy, rpy)
    except SettleError as e:
        key = f"start.footholds.{e.leg}" if e.reached_terrain else "start.position"
        raise r.fail(StartStanceError, key, f"auto start: {e}") from e


def settle_on_terrain(
    robot: Any, terrain: Terrain, xy: Any, rpy: Any = (0.0, 0.0, 0.0)
) -> StartStance:
    """The standing configuration settled onto the terrain below ``xy`` (the "auto" start).

    1. Base at ``(x, y, z_top)`` (the terrain's top; the start height does not matter: the base
       only moves along z and the rays of step 2 start above the terrain) with orientation
       ``rpy`` (rad) and ``robot.q_standing``'s legs.
    2. Each foot centre c_i is projected vertically: the first terrain hit of the ray from high
       above c_i going down (-e_z) gives the point p_i and outward normal n_i.
    3. The base drops along -e_z by ``d = mean_i (n_i . (c_i - p_i) - r_i) / n_i,z``: foot i's
       sphere touches the plane of its hit after a drop of ``(s_i - r_i) / n_i,z`` (s_i the
       signed distance of its centre to that plane, decreasing at rate n_i,z), and the mean lets
       feet above and below the terrain balance. One drop is enough: the base only moves along
       z, so the feet keep their x, y and the vertical rays their hits, and each s_i is linear
       in the drop (the next drop would be 0 to round-off).
    4. The contact points are the hits p_i, and stance IK
       (``robots.solve_stance_ik``) places the feet on them.

    Raises :class:`SettleError` when a foot has no terrain below it, the terrain below faces
    downwards, or a leg cannot reach its projected foothold.
    """
    import robots

    legs = tuple(robot.leg_names)
    xy = np.asarray(xy, dtype=float).reshape(2)
    radii = np.array([robot.leg(leg).foot_radius for leg in legs])
    top = float(terrain.bounds[1, 2])  # any height: the base moves along z, the rays start above
    base_pose = robots.BasePose.from_xyz_rpy([xy[0], xy[1], top], rpy)
    down = np.array([0.0, 0.0, -1.0])
    rays = np.repeat(down[None, :], len(legs), axis=0)

    def project(pose):
        centres = robots.foot_positions_in_world(robot, robot.q_with(pose))
        origins = centres.copy()
        origins[:, 2] = top + 1.0  # above every surface: the first hit is the terrain's top there
        hits = terrain.ray_cast(origins, rays)
        if not np.all(hits.hit):
            i = int(np.argmin(hits.hit))
            raise SettleError(
                legs[i],
                f"no terrain below the foot of leg {legs[i]} at {centres[i, :2].round(3).tolist()}",
                False,
            )
        allowed = terrain.foothold[hits.surface_index]
        if not np.all(allowed):
            i = int(np.argmin(allowed))
            name = terrain.surfaces[int(hits.surface_index[i])].name
            raise SettleError(
                legs[i],
                f"the terrain under leg {legs[i]} is surface {name!r}, which has foothold = false",
                False,
            )
        rate = hits.normal[:, 2]
        if np.any(rate <= 1e-6):
            i = int(np.argmin(rate))
            raise SettleError(legs[i], f"the terrain under leg {legs[i]} faces downwards", False)
        return centres, hits, rate

    centres, hits, rate = project(base_pose)
    signed = np.einsum("ij,ij->i", hits.normal, centres - hits.position)
    drop = float(np.mean((signed - radii) / rate))
    base_pose = robots.BasePose(np.asarray(base_pose.position) + drop * down, base_pose.quaternion)
    footholds: dict[str, Foothold] = {}
    for i, leg in enumerate(legs):
        surface = terrain.surfaces[int(hits.surface_index[i])]
        footholds[leg] = Foothold(hits.position[i], hits.normal[i], surface.mu, surface.name)
    result = robots.solve_stance_ik(
        robot, base_pose, {leg: (f.position, f.normal) for leg, f in footholds.items()}
    )
    if not result.success:
        leg = result.failed_leg
        detail = result.legs.get(leg)
        residual = f" (residual {detail.residual:.3g} m)" if detail is not None else ""
        raise SettleError(
            leg,
            f"leg {leg} cannot reach the terrain below it at "
            f"{footholds[leg].position.round(4).tolist()}{residual}",
            True,
        )
    return StartStance(base_pose, np.array(result.q, dtype=float), footholds, "auto")


class SettleError(ScenarioError):
    """:func:`settle_on_terrain` failed: ``leg`` has no terrain below or cannot reach it."""

    def __init__(self, leg: str, message: str, reached_terrain: bool) -> None:
        super().__init__(message)
        self.leg = leg
        self.reached_terrain = reached_terrain


def _goal(r: _Reader, raw: Any) -> tuple[np.ndarray | None, np.ndarray | None, float]:
    """The ``[goal]`` table: (absolute position or None, displacement or None, tolerance);
    exactly one of ``position`` and ``displacement``. Resolved by :func:`_resolve_goal` once the
    start stance is built."""
    table = r.table(raw, "goal", ("position", "displacement", "tolerance"), ("tolerance",))
    given = [key for key in ("position", "displacement") if key in table]
    if not given:
        raise r.fail(
            MissingKeyError,
            "goal.position",
            "give exactly one of position (absolute base position, m) and displacement "
            "(relative to the settled start base position, m)",
        )
    if len(given) == 2:
        raise r.fail(
            InvalidValueError,
            "goal.displacement",
            "give exactly one of position and displacement, not both",
        )
    position = displacement = None
    if "position" in table:
        position = r.vector(table["position"], "goal.position")
    else:
        displacement = r.vector(table["displacement"], "goal.displacement")
    tolerance = r.number(table["tolerance"], "goal.tolerance", 0.0, strict_minimum=True)
    return position, displacement, tolerance


def _resolve_goal(
    position: np.ndarray | None, displacement: np.ndarray | None, tolerance: float, start: Any
) -> Goal:
    """The :class:`Goal`: ``position``, or the start base position plus ``displacement``."""
    if displacement is not None:
        displacement = np.array(displacement, dtype=float)
        position = np.asarray(start.base_pose.position, dtype=float) + displacement
        displacement.setflags(write=False)
    position = np.array(position, dtype=float)
    position.setflags(write=False)
    return Goal(position, float(tolerance), displacement)


#: ``[planner]`` keys that set the search's settings of the same names (its candidate foothold
#: filters and the swing retreat; :class:`PlannerSettings`, ``planner.search.SearchSettings``).
CANDIDATE_FILTER_KEYS = (
    "probe_height",
    "edge_clearance",
    "edge_radius",
    "shin_clearance",
    "max_foothold_tilt_deg",
    "swing_retreat",
)

_PLANNER_KEYS = (
    "margin_threshold",
    "priorities",
    "time_limit",
    "max_expansions",
    "max_evaluations",
    "seed",
    "foothold_spacing",
    "step_length",
    "base_step",
    "max_normal_force",
    "opening",
    "min_com_margin",
    *CANDIDATE_FILTER_KEYS,
)

#: The default CoM margin threshold is this fraction of the standing CoM height
#: (:func:`default_min_com_margin`).
COM_MARGIN_FRACTION = 0.1


def default_min_com_margin(robot: Any) -> float:
    """The default ``[planner] min_com_margin`` of a robot (m): ``0.1 h``, h the height of the
    whole-body centre of mass above the contact points in the standing configuration.

    Why: a horizontal acceleration a of the body (a push, a jerk of the base, a slope
    misjudged by atan(a/g)) moves the point where the gravito-inertial force crosses the
    support by h a / g, so a CoM margin of 0.1 h tolerates a = 0.1 g (about 1 m/s^2) on level
    ground before the stance loses its force solution. It scales with the robot: solo12
    (h = 0.209 m) 20.9 mm, go1 25.5 mm, a1 24.7 mm, anymal_c 48.4 mm, hyq 55.4 mm.
    """
    import robots

    wrench = robots.body_wrench(robot, robot.q_standing)
    height = float(wrench.com_in_world[2])  # q_standing puts its contact points on z = 0
    return COM_MARGIN_FRACTION * max(height, 0.0)


def _settings(r: _Reader, raw: Any, legs: tuple[str, ...], robot: Any) -> PlannerSettings:
    table = r.table(raw, "planner", _PLANNER_KEYS)
    defaults = PlannerSettings()
    priorities = dict.fromkeys(legs, 1.0)
    if "priorities" in table:
        value = table["priorities"]
        if not isinstance(value, Mapping):
            raise r.fail(
                WrongTypeError,
                "planner.priorities",
                f"must be a table leg -> priority, got {_type_name(value)}",
            )
        for leg, p in value.items():
            if leg not in legs:
                raise r.fail(
                    UnknownKeyError,
                    f"planner.priorities.{leg}",
                    f"no leg {leg!r}; legs: {', '.join(legs)}",
                )
            priorities[leg] = r.number(p, f"planner.priorities.{leg}", 0.0, strict_minimum=True)

    def num(name: str, default: Any, minimum: float = 0.0, strict: bool = True) -> Any:
        return r.optional(table, "planner", name, r.number, default, minimum, None, strict)

    max_force = num("max_normal_force", None)
    min_com = num("min_com_margin", None, 0.0, False)
    if min_com is None:
        min_com = default_min_com_margin(robot)
    margin = num("margin_threshold", defaults.margin_threshold, 0.0, False)
    if margin >= 1.0:
        raise r.fail(
            InvalidValueError, "planner.margin_threshold", f"must be in [0, 1), got {margin}"
        )
    return PlannerSettings(
        margin_threshold=margin,
        priorities=priorities,
        time_limit=num("time_limit", defaults.time_limit),
        max_expansions=r.optional(
            table, "planner", "max_expansions", r.integer, defaults.max_expansions, 1
        ),
        max_evaluations=r.optional(
            table, "planner", "max_evaluations", r.integer, defaults.max_evaluations, 1
        ),
        seed=r.optional(table, "planner", "seed", r.integer, defaults.seed, 0),
        foothold_spacing=num("foothold_spacing", defaults.foothold_spacing),
        step_length=num("step_length", defaults.step_length),
        base_step=num("base_step", defaults.base_step),
        max_normal_force=max_force,
        opening=r.optional(
            table, "planner", "opening", r.string, defaults.opening, ("angle", "friction")
        ),
        min_com_margin=float(min_com),
        **{key: num(key, None, 0.0, False) for key in CANDIDATE_FILTER_KEYS},
    )


def _payload(r: _Reader, raw: Any) -> Any:
    import robots

    table = r.table(raw, "payload", ("force", "moment"), ("force",))
    force = r.vector(table["force"], "payload.force")
    moment = r.optional(table, "payload", "moment", r.vector, np.zeros(3))
    return robots.Payload(force, moment)


_TOP_KEYS = (
    "name",
    "description",
    "robot",
    "surfaces",
    "tethers",
    "start",
    "goal",
    "planner",
    "payload",
)

_TETHER_KEYS = ("name", "anchor", "frame", "offset", "max_tension", "max_length")


def _tethers(r: _Reader, raw: Any, robot: Any) -> tuple[Any, ...]:
    """The ``[[tethers]]`` tables (:class:`scenarios.tether.Tether`, module docstring there)."""
    from scenarios.tether import make_tether

    if not isinstance(raw, list):
        raise r.fail(
            WrongTypeError,
            "tethers",
            f"must be an array of tables ([[tethers]]), got {_type_name(raw)}",
        )
    out = []
    for i, item in enumerate(raw):
        key = f"tethers[{i}]"
        table = r.table(item, key, _TETHER_KEYS, ("anchor", "max_tension"))
        name = r.optional(table, key, "name", r.string, f"tether{i}")
        if not name:
            raise r.fail(InvalidValueError, f"{key}.name", "must not be empty")
        if name in [t.name for t in out]:
            raise r.fail(InvalidValueError, f"{key}.name", f"tether name {name!r} is used twice")
        if name in tuple(robot.leg_names):
            raise r.fail(
                InvalidValueError,
                f"{key}.name",
                f"tether name {name!r} is a leg of {robot.name} (legs: "
                f"{', '.join(robot.leg_names)}); a tether needs a name of its own",
            )
        anchor = r.vector(table["anchor"], f"{key}.anchor")
        tension = r.number(table["max_tension"], f"{key}.max_tension", 0.0, strict_minimum=True)
        length = r.optional(table, key, "max_length", r.number, None, 0.0, None, True)
        offset = r.optional(table, key, "offset", r.vector, np.zeros(3))
        frame = r.optional(table, key, "frame", r.string, None)
        try:
            out.append(make_tether(robot, name, anchor, tension, frame, offset, length))
        except TetherError as e:  # the frame: unknown, or not on the base body
            raise r.fail(InvalidValueError, f"{key}.frame", str(e)) from e
    return tuple(out)


def parse_scenario(
    data: Mapping[str, Any],
    path: str | Path | None = None,
    robot: str | None = None,
    base_dir: str | Path | None = None,
    allow_paths: Sequence[str | Path] = (),
) -> Scenario:
    """Validate a scenario given as the mapping ``tomllib`` returns and build it.

    Args:
        data: the parsed TOML document.
        path: the file it came from (for messages, the default name and relative paths).
        robot: optional catalog robot name replacing ``[robot]``.
        base_dir: folder relative paths resolve in (default: the file's folder, else cwd);
            every path must resolve inside its tree or an allowed folder (:func:`load_scenario`).
        allow_paths: more allowed folders (besides :func:`allowed_paths`).
    """
    path = None if path is None else Path(path)
    if base_dir is None:
        base_dir = path.parent if path is not None else Path.cwd()
    r = _Reader(path, Path(base_dir), (*allowed_paths(), *(Path(p) for p in allow_paths)))
    table = r.table(data, "", _TOP_KEYS, ("robot", "surfaces", "start", "goal"))
    name = r.optional(table, "", "name", r.string, path.stem if path else "scenario")
    description = r.optional(table, "", "description", r.string, "")
    spec = _robot_spec(r, table["robot"])
    if robot is not None:
        if spec.actuator_limits:
            logger.warning(
                "--robot %s: the file's [robot] actuator_limits (for %s) are not applied",
                robot,
                spec.name,
            )
        spec = RobotSpec(name=robot)
    terrain = _terrain(r, table["surfaces"])
    try:
        robot_obj = spec.load()
    except ScenarioError:
        raise
    except StanceplanError as e:  # robots errors: unknown name, bad URDF, missing foot frame
        from robots.errors import ActuatorLimitError

        key = "robot.urdf" if spec.urdf is not None else "robot.name"
        if isinstance(e, ActuatorLimitError):
            key = "robot.actuator_limits"
        raise r.fail(InvalidValueError, key, str(e)) from e
    legs = tuple(robot_obj.leg_names)
    settings = _settings(r, table.get("planner", {}), legs, robot_obj)
    goal_table = _goal(r, table["goal"])
    payload = _payload(r, table["payload"]) if "payload" in table else None
    tethers = _tethers(r, table["tethers"], robot_obj) if "tethers" in table else ()
    start = _start(r, table["start"], robot_obj, terrain)
    goal = _resolve_goal(*goal_table, start)
    logger.info("loaded scenario %s (%s, %d surfaces)", name, spec.name, len(terrain))
    return Scenario(
        name=name,
        path=path,
        description=description,
        robot_name=spec.name,
        robot_spec=spec,
        robot=robot_obj,
        terrain=terrain,
        start=start,
        goal=goal,
        settings=settings,
        payload=payload,
        tethers=tethers,
    )


# -- the start stance as a force distribution problem ------------------------------------------


def torque_limit_rows(
    robot: Any, base_pose: Any, q: Any, footholds: Mapping[str, Foothold]
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per contact leg, its actuator limits as linear limits on its foot's force (API.md A).

    With ``f`` the ground force at the contact point, the leg's quasistatic torques are
    ``tau = g - J_c^T f`` (:func:`robots.torques.leg_statics`: the leg rows of g(q) and the
    contact-point Jacobian ``J_c`` of the leg joints, world axes), so ``|tau_j| <= tau_max_j`` is
    ``[J_c^T; -J_c^T] f <= [tau_max + g; tau_max - g]`` (joints without a finite positive limit
    give no rows). Returns leg -> (matrix (2n, 3), bounds (2n,)).
    """
    import robots

    q = np.asarray(q, dtype=float)
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for leg_name, foothold in footholds.items():
        leg = robot.leg(leg_name)
        statics = robots.leg_statics(robot, leg, base_pose, q[leg.q_indices])
        J = np.asarray(statics.contact_jacobian(foothold.normal), dtype=float)  # (3, n)
        g = np.asarray(statics.gravity_torque, dtype=float)
        limits = np.asarray(leg.effort_limits, dtype=float)
        keep = np.isfinite(limits) & (limits > 0.0)
        if not keep.any():
            continue
        J, g, limits = J[:, keep], g[keep], limits[keep]
        out[leg_name] = (np.vstack([J.T, -J.T]), np.concatenate([limits + g, limits - g]))
    return out


def stance_problem(
    robot: Any,
    base_pose: Any,
    q: Any,
    footholds: Mapping[str, Foothold],
    settings: PlannerSettings | None = None,
    payload: Any = None,
    torque_limits: bool = True,
    tethers: Sequence[Any] = (),
) -> Any:
    """The :class:`forcedist.ContactProblem` of a stance (legs in ``footholds`` in contact).

    Frame: world-aligned axes with origin at the base frame origin o, i.e. contact positions
    ``r_i = p_i - o`` and the wrench ``(F_O, M_O) = robots.body_wrench(robot, q, payload)``
    (gravity m g at the whole-body CoM plus the payload, moment about o, world coordinates), so
    that equilibrium is ``sum F_i + F_O = 0``, ``sum r_i x F_i + M_O = 0``. Normals and mu are
    the surfaces'; priorities come from ``settings``; each contact's ``max_force`` is
    ``settings.max_normal_force`` (optional) and, with ``torque_limits``, its force limits are
    the leg's actuator limits (:func:`torque_limit_rows`). Each of ``tethers``
    (:class:`scenarios.tether.Tether`) adds a cable after the feet: at its attachment point a,
    ``normal = (anchor - a) / |anchor - a|``, ``mu = 0``, ``max_force = max_tension``.
    """
    import robots
    from forcedist import Contact, ContactProblem

    settings = settings or PlannerSettings()
    origin = np.asarray(base_pose.position, dtype=float)
    wrench = robots.body_wrench(robot, q, payload)
    rows = torque_limit_rows(robot, base_pose, q, footholds) if torque_limits else {}
    contacts = []
    for leg in robot.leg_names:
        if leg not in footholds:
            continue
        foothold = footholds[leg]
        matrix, bound = rows.get(leg, (None, None))
        contacts.append(
            Contact(
                position=foothold.position - origin,
                normal=foothold.normal,
                mu=foothold.mu,
                priority=settings.priorities.get(leg, 1.0),
                max_force=settings.max_normal_force,
                name=leg,
                limit_matrix=matrix,
                limit_bounds=bound,
            )
        )
    for tether in tethers:
        cable = tether.cable(base_pose)
        contacts.append(
            Contact(
                position=cable.attachment_in_world - origin,
                normal=cable.direction_in_world,
                mu=0.0,
                max_force=tether.max_tension,
                name=tether.name,
            )
        )
    return ContactProblem(
        tuple(contacts),
        np.asarray(wrench.force_in_world, dtype=float),
        np.asarray(wrench.moment_about_base_in_world, dtype=float),
    )


def start_stance_problem(scenario: Scenario, torque_limits: bool = True) -> Any:
    """:func:`stance_problem` of the scenario's start stance, all legs in contact, with the
    scenario's tethers."""
    start = scenario.start
    return stance_problem(
        scenario.robot,
        start.base_pose,
        start.q,
        start.footholds,
        scenario.settings,
        scenario.payload,
        torque_limits,
        scenario.tethers,
    )


def solve_margin(problem: Any, opening: str = "angle") -> Any:
    """The exact optimal force distribution (forcedist's exact solver, Eqs. 15 and 24)."""
    from forcedist.exact import solve_exact

    return solve_exact(problem, opening=opening)


def min_margin(distribution: Any, mu: Any = None) -> float | None:
    """``min_i N_i`` (Eq. 24) of a ``forcedist.ForceDistribution``; ``None`` when infeasible.

    With the contacts' friction coefficients ``mu`` (k,), the min is over the contacts with
    mu_i > 0: a cable or tether (mu = 0) has no cone to slip out of (forcedist gives it the
    margin 0 and leaves it out of the min).
    """
    if not distribution.feasible or distribution.margins is None:
        return None
    margins = np.asarray(distribution.margins, dtype=float)
    if mu is not None:
        margins = margins[np.asarray(mu, dtype=float) > 0.0]
    return float(np.min(margins)) if margins.size else None


def start_force_distribution(scenario: Scenario) -> Any:
    """Exact optimal force distribution of the start stance (a ``forcedist.ForceDistribution``)."""
    return solve_margin(start_stance_problem(scenario), scenario.settings.opening)


def start_min_margin(scenario: Scenario) -> float | None:
    """Exact optimal margin of the start stance, min over its feet (Eq. 24; the tethers'
    cables have none); ``None`` if the stance has no force solution."""
    problem = start_stance_problem(scenario)
    return min_margin(solve_margin(problem, scenario.settings.opening), problem.mu)
