"""Why does a stance score as it does? The forcedist figures of a three-contact stance.

For a stance with three contacts (one leg lifted on a quadruped), :func:`explain_problem` solves
the exact optimal distribution (:func:`forcedist.exact.solve_exact`) and draws

- the **force space graph** (Figs. 2-3, 7-10): the conics E*_C1, E*_C2, E*_C3 of the cones opened
  to the optimum mu* (the real cones E_Ci dashed) in the planes of the free squeeze parameters
  p = (F_C1a, F_C2b, F_C3g), with the sweep interval of Eq. (20) and the optimal solution's points;
- the **solution volume** (Fig. 6): every p whose forces lie inside the real cones, with the
  optimum marked. A large volume means much freedom to redistribute forces; an empty one means no
  force solution.

The problem frame is the one of :mod:`planner.stance`: contact positions relative to the base
origin o, world axes, the external wrench (F_O, M_O) about o. A map entry of ``footholds.json``
gives the moment about the world origin, converted back with ``M_O = M_W - o x F_O``.

Stance JSON (``stanceplan explain SCENARIO --stance FILE``)::

    {"base": {"position": [x, y, z], "quaternion": [qx, qy, qz, qw]},   # or "base": [x, y, z, yaw]
     "contacts": [{"leg": "LF", "position": [x, y, z], "normal": [...], "mu": 0.8}, ...]}

``normal`` and ``mu`` are optional (taken from the terrain's closest point); an entry of a map's
``best`` list with the map's ``base`` is such a stance.
"""

from __future__ import annotations

import io
import json
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from forcedist.errors import ForcedistError
from forcedist.exact import solve_exact
from forcedist.problem import ContactProblem
from forcedist.progress import track
from forcedist.result import ForceDistribution
from planner.errors import PlannerError, StanceFormatError
from planner.output_files import atomic_write_bytes

__all__ = [
    "ExplainResult",
    "explain_map_entry",
    "explain_problem",
    "explain_stance_file",
    "problem_from_entry",
    "stance_from_dict",
]

logger = logging.getLogger(__name__)

FORMATS = ("png", "svg")


@dataclass(frozen=True)
class ExplainResult:
    """The figures written for a stance.

    Attributes:
        problem: the three-contact problem (base origin, world axes).
        distribution: its exact optimal distribution.
        legs: contact legs (contact order).
        files: the figure files written (force space graph, solution volume; per format).
        com_margin: the stance's CoM margin (m, :mod:`planner.com_margin`; the evaluation's
            for a stance file, the entry's ``com_margin`` for a map entry), ``None`` when
            unknown.
    """

    problem: ContactProblem
    distribution: ForceDistribution
    legs: tuple[str, ...]
    files: tuple[Path, ...]
    com_margin: float | None = None


def _vector(value: Any, name: str) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as e:
        raise StanceFormatError(f"{name} must be 3 numbers, got {value!r}") from e
    if array.shape != (3,) or not np.all(np.isfinite(array)):
        raise StanceFormatError(f"{name} must be 3 finite numbers, got {value!r}")
    return array


def problem_from_entry(entry: Mapping[str, Any], base_position: Any) -> ContactProblem:
    """The forcedist problem of a map entry (``footholds.json`` ``best[i]``).

    Positions ``r_i = p_i - o`` and the moment ``M_O = M_W - o x F_O`` (the entry's moment is
    about the world origin).
    """
    if not isinstance(entry, Mapping) or "contacts" not in entry or "wrench" not in entry:
        raise StanceFormatError("a map entry needs 'contacts' and 'wrench'")
    o = _vector(base_position, "base position")
    wrench = entry["wrench"]
    if not isinstance(wrench, Mapping) or "force" not in wrench or "moment" not in wrench:
        raise StanceFormatError("'wrench' must have 'force' and 'moment'")
    force = _vector(wrench["force"], "wrench force")
    moment = _vector(wrench["moment"], "wrench moment") - np.cross(o, force)
    contacts = entry["contacts"]
    try:
        positions = [
            _vector(c["position"], f"contacts[{i}].position") - o for i, c in enumerate(contacts)
        ]
        normals = [_vector(c["normal"], f"contacts[{i}].normal") for i, c in enumerate(contacts)]
        mu = [float(c["mu"]) for c in contacts]
        priorities = [float(c.get("priority", 1.0)) for c in contacts]
        names = [str(c.get("leg", f"C{i + 1}")) for i, c in enumerate(contacts)]
    except (KeyError, TypeError, ValueError) as e:
        raise StanceFormatError(f"malformed contact in map entry: {e}") from e
    try:
        return ContactProblem.from_arrays(
            positions, normals, mu, force, moment, priorities=priorities, names=names
        )
    except ForcedistError as e:
        raise StanceFormatError(f"map entry is not a valid contact problem: {e}") from e


def explain_problem(
    problem: ContactProblem,
    out_dir: str | Path,
    formats: Sequence[str] = FORMATS,
    opening: str = "angle",
    title: str | None = None,
) -> ExplainResult:
    """Solve ``problem`` exactly and write its force space graph and solution volume.

    Files ``force_space_graph.<fmt>`` and ``solution_volume.<fmt>`` in ``out_dir``.
    """
    from forcedist.figures import force_space_graph, solution_volume
    from forcedist.solution_space import SolutionSpace

    formats = tuple(formats)
    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise StanceFormatError(
            f"figure formats must be among {list(FORMATS)}, got {list(formats)}"
        )
    if problem.num_contacts != 3:
        raise PlannerError(
            f"explain needs a stance with exactly 3 contacts, got {problem.num_contacts}: the "
            "force space graph and solution volume are three-contact figures (Section 3.2)"
        )
    legs = tuple(c.name or f"C{i + 1}" for i, c in enumerate(problem.contacts))
    distribution = solve_exact(problem, opening=opening)
    real = SolutionSpace(problem)
    label = (title or "stance") + " (" + ", ".join(legs) + ")"
    if distribution.feasible:
        space = SolutionSpace(problem, mu_star=np.asarray(distribution.mu_star, dtype=float))
        p = real.frame.parameters_from_forces(distribution.forces)
        margins = ", ".join(
            f"{leg} {m:.3f}" for leg, m in zip(legs, distribution.margins, strict=True)
        )
        forces = ", ".join(
            f"{leg} {np.linalg.norm(f):.1f} N"
            for leg, f in zip(legs, distribution.forces, strict=True)
        )
        graph = force_space_graph(
            space,
            solution=p,
            show_interval=True,
            title=f"{label}: cones opened to the optimum mu* (margins {margins}; forces "
            f"{forces}); real cones dashed",
            reference=real,
            names=legs,
            unit="N",
        )
    else:
        p = None
        graph = force_space_graph(
            real,
            show_interval=True,
            title=f"{label}: real cones, no force solution",
            names=legs,
            unit="N",
        )
    volume = solution_volume(
        real,
        solution=p,
        title=f"{label}: solution volume at the real cones" + ("" if p is not None else " (empty)"),
        names=legs,
        unit="N",
    )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    figures = [(name, fig, fmt) for name, fig in (("force_space_graph", graph),
               ("solution_volume", volume)) for fmt in formats]  # fmt: skip
    for name, fig, fmt in track(figures, "drawing the explain figures", unit="files"):
        path = out / f"{name}.{fmt}"
        buffer = io.BytesIO()
        fig.savefig(buffer, dpi=110, format=fmt)
        atomic_write_bytes(path, buffer.getvalue())
        files.append(path)
    logger.info("explain: wrote %s", ", ".join(str(f) for f in files))
    return ExplainResult(problem, distribution, legs, tuple(files))


def explain_map_entry(
    data: Mapping[str, Any],
    entry: int,
    out_dir: str | Path,
    formats: Sequence[str] = FORMATS,
    scenario: Any = None,
) -> ExplainResult:
    """Explain ``best[entry]`` of a foothold map JSON (``stanceplan score``)."""
    if not isinstance(data, Mapping) or "best" not in data or "base" not in data:
        raise StanceFormatError(
            "a foothold map JSON needs 'base' and 'best' (from stanceplan score)"
        )
    best = data["best"]
    if not best:
        raise StanceFormatError("the foothold map has no best stance to explain")
    if not (isinstance(entry, int) and -len(best) <= entry < len(best)):
        raise StanceFormatError(f"--entry must be in 0..{len(best) - 1}, got {entry}")
    base = data["base"]
    position = base["position"] if isinstance(base, Mapping) else base
    problem = problem_from_entry(best[entry], position)
    opening = "angle"
    if scenario is not None:
        opening = getattr(scenario.settings, "opening", "angle")
    result = explain_problem(problem, out_dir, formats, opening=opening, title=f"map entry {entry}")
    com = best[entry].get("com_margin") if isinstance(best[entry], Mapping) else None
    if isinstance(com, (int, float)) and not isinstance(com, bool):
        result = replace(result, com_margin=float(com))
    return result


def stance_from_dict(data: Mapping[str, Any], scenario: Any) -> Any:
    """A :class:`planner.stance.Stance` from the stance JSON of the module docstring."""
    import robots
    from planner.stance import Stance

    if not isinstance(data, Mapping) or "base" not in data or "contacts" not in data:
        raise StanceFormatError("a stance JSON needs 'base' and 'contacts'")
    base = data["base"]
    try:
        if isinstance(base, Mapping):
            pose = robots.BasePose(
                _vector(base["position"], "base position"),
                np.asarray(base.get("quaternion", (0.0, 0.0, 0.0, 1.0)), dtype=float),
            )
        else:
            values = [float(v) for v in base]
            if len(values) not in (3, 4):
                raise StanceFormatError(f"'base' must be [x, y, z] or [x, y, z, yaw], got {base}")
            yaw = values[3] if len(values) == 4 else 0.0
            pose = robots.BasePose.from_xyz_rpy(values[:3], (0.0, 0.0, yaw))
    except (KeyError, TypeError, ValueError) as e:
        raise StanceFormatError(f"malformed 'base': {base!r}") from e
    terrain = scenario.terrain
    contacts = {}
    from scenarios.scenario import Foothold

    for i, raw in enumerate(data["contacts"]):
        if not isinstance(raw, Mapping) or "leg" not in raw or "position" not in raw:
            raise StanceFormatError(f"contacts[{i}] needs 'leg' and 'position'")
        position = _vector(raw["position"], f"contacts[{i}].position")
        closest = terrain.closest_points(position[None, :])
        normal = raw.get("normal")
        normal = np.asarray(closest.normal[0]) if normal is None else _vector(normal, "normal")
        surface = terrain.names[int(closest.surface_index[0])]
        mu = raw.get("mu")
        if mu is None:
            mu = float(terrain.mu[int(closest.surface_index[0])])
        elif isinstance(mu, bool) or not isinstance(mu, (int, float)):
            raise StanceFormatError(f"contacts[{i}].mu must be a number, got {mu!r}")
        contacts[str(raw["leg"])] = Foothold(position, normal, float(mu), surface)
    return Stance(pose, contacts)


def explain_stance_file(
    scenario: Any, path: str | Path, out_dir: str | Path, formats: Sequence[str] = FORMATS
) -> ExplainResult:
    """Explain the stance of a stance JSON file on ``scenario`` (evaluated with its robot)."""
    from planner.stance import StanceEvaluator

    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise StanceFormatError(f"cannot read stance file {path}: {e}") from e
    stance = stance_from_dict(data, scenario)
    evaluator = StanceEvaluator.from_scenario(scenario, check_collisions=False)
    evaluation = evaluator.evaluate(stance)
    if not evaluation.reachable:
        raise StanceFormatError(f"the stance cannot be explained: {evaluation.reason}")
    result = explain_problem(
        evaluation.problem(), out_dir, formats, opening=evaluator.opening, title="stance"
    )
    return replace(result, com_margin=evaluation.com_margin)
