"""``stanceplan scenarios``: list shipped scenarios or the user's own files, and show one.

- ``stanceplan scenarios [NAME|PATH ...] [--robot R] [--json]``: a table (or a JSON list) of the
  shipped scenarios, or of the ones named; each row has ``name``, ``robot``, ``status``
  (``"ok"``, or ``"error"`` with the reason in ``error``: e.g. a start foothold out of the
  robot's reach), ``surfaces`` (count) and ``start_min_margin``, the exact optimal margin (min
  over contacts, Eq. 24) of the start stance with all feet in contact, computed by forcedist's
  exact solver on load. Every row is listed even when some cannot run.
- ``stanceplan scenarios show NAME|PATH [--json]``: details of one scenario (surfaces, start stance
  with its forces and margins, goal, planner settings, payload).

Exit status: 0 every row can run; 1 the list is complete but some rows cannot run (their
status says why); 2 bad input (an unknown scenario name or robot, ``show`` of an invalid file).

Heavy modules (trimesh, Pinocchio) are imported when the command runs, not when the parser is
built (``stanceplan --help`` stays fast).
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

__all__ = ["register", "scenario_summary"]


def register(subparsers: Any) -> None:
    """Add ``scenarios`` to the ``stanceplan`` sub-command parsers."""
    parser = subparsers.add_parser(
        "scenarios",
        help="list the shipped scenarios (or your TOML files); 'scenarios show NAME' details one",
        description=(
            "List scenarios with their robot, surface count and the exact optimal margin of the "
            "start stance. 'stanceplan scenarios show NAME|PATH' shows one in detail. Every "
            "argument may be a shipped name or the path of your own scenario TOML file."
        ),
    )
    parser.add_argument(
        "items",
        nargs="*",
        metavar="[show] NAME|PATH",
        help="scenario names or TOML paths (default: all shipped); 'show X' details X",
    )
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument(
        "--robot", default=None, help="replace each scenario's robot by this catalog robot"
    )
    parser.add_argument(
        "--allow-paths",
        action="append",
        metavar="DIR",
        default=None,
        help="let scenario files name meshes/images in DIR too (default: only inside each "
        "file's own folder tree)",
    )
    parser.set_defaults(func=_run)


def scenario_summary(scenario: Any) -> dict[str, Any]:
    """The JSON object of one ``stanceplan scenarios --json`` row (keys are added, not renamed)."""
    import numpy as np

    from scenarios.scenario import min_margin, solve_margin, start_stance_problem

    problem = start_stance_problem(scenario)
    result = solve_margin(problem, scenario.settings.opening)
    margin = min_margin(result, problem.mu)  # the feet's (a tether's cable has none)
    start = np.asarray(scenario.start.base_pose.position, dtype=float)
    return {
        "name": scenario.name,
        "robot": scenario.robot_name,
        "status": "ok",
        "surfaces": len(scenario.terrain.surfaces),
        "start_min_margin": margin,
        "start_feasible": bool(result.feasible),
        "start_bounded": bool(result.bounded),
        "mu": sorted({s.mu for s in scenario.terrain.surfaces}),
        "goal_distance": float(np.linalg.norm(scenario.goal.position - start)),
        "margin_threshold": scenario.settings.margin_threshold,
        "time_limit": scenario.settings.time_limit,
        "description": scenario.description,
        "path": None if scenario.path is None else str(scenario.path),
    }


def _error_row(name: str, robot: str | None, path: Any, error: Exception) -> dict[str, Any]:
    """The row of a scenario that cannot run: ``status`` ``"error"`` and the reason."""
    return {
        "name": name,
        "robot": robot,
        "status": "error",
        "error": str(error),
        "path": None if path is None else str(path),
    }


def _run(args: argparse.Namespace) -> int:
    from forcedist.progress import track
    from scenarios.errors import ScenarioError, ScenarioFileError
    from scenarios.scenario import list_scenarios, load_scenario, scenario_path

    allow = tuple(args.allow_paths or ())
    items = list(args.items)
    if items and items[0] == "show":
        if len(items) != 2:
            raise ScenarioError("usage: stanceplan scenarios show NAME|PATH (exactly one scenario)")
        return _show(load_scenario(items[1], robot=args.robot, allow_paths=allow), args.json)
    if args.robot is not None:
        from robots import load_robot

        load_robot(args.robot)  # an unknown robot is bad input (exit 2), not a row status
    names = items or list(list_scenarios())
    paths = [scenario_path(name) for name in names]  # unknown names: exit 2 before any work
    rows = []
    for name, path in track(list(zip(names, paths, strict=True)), "loading scenarios", unit=""):
        try:
            rows.append(scenario_summary(load_scenario(name, robot=args.robot, allow_paths=allow)))
        except ScenarioFileError as e:  # this row cannot run: say why, list the others
            label = path.stem if path.suffix == ".toml" else str(name)
            rows.append(_error_row(label, args.robot, path, e))
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        _print_table(rows)
    return 0 if all(row["status"] == "ok" for row in rows) else 1


def _fmt_margin(value: float | None) -> str:
    return "none" if value is None else f"{value:.3f}"


def _print_table(rows: list[dict[str, Any]]) -> None:
    headers = (
        "name",
        "robot",
        "status",
        "surfaces",
        "mu",
        "start margin",
        "goal (m)",
        "description",
    )
    table = [
        (
            row["name"],
            row["robot"],
            "ok",
            str(row["surfaces"]),
            ", ".join(f"{m:g}" for m in row["mu"]),
            _fmt_margin(row["start_min_margin"]),
            f"{row['goal_distance']:.2f}",
            row["description"],
        )
        if row["status"] == "ok"
        else (
            row["name"],
            row["robot"] or "",
            "cannot run",
            "",
            "",
            "",
            "",
            _short_reason(row["error"], row["path"]),
        )
        for row in rows
    ]
    widths = [max([len(h), *(len(r[i]) for r in table)]) for i, h in enumerate(headers)]
    # the last column is not padded: the long reason of a row that cannot run does not widen it
    widths[-1] = max([len(headers[-1]), *(len(r[-1]) for r in table if r[2] == "ok")])
    print("  ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True)).rstrip())
    print("  ".join("-" * w for w in widths))
    for r in table:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip())


def _short_reason(error: str, path: str | None) -> str:
    """The error without the file name the row already shows (``<file>: key: detail``)."""
    if path and error.startswith(f"{path}: "):
        return error[len(path) + 2 :]
    return error


def _vec(v: Any, digits: int = 3) -> str:
    import numpy as np

    return "(" + ", ".join(f"{x:.{digits}f}" for x in np.asarray(v, dtype=float)) + ")"


def _show(scenario: Any, as_json: bool) -> int:
    import numpy as np

    from scenarios.scenario import min_margin, solve_margin, start_stance_problem

    problem = start_stance_problem(scenario)
    result = solve_margin(problem, scenario.settings.opening)
    legs = [leg for leg in scenario.robot.leg_names if leg in scenario.start.footholds]
    if as_json:
        out = scenario.to_dict()
        out["start_min_margin"] = min_margin(result, problem.mu)
        out["start_forces"] = result.to_dict()
        out["start_forces"]["legs"] = legs
        print(json.dumps(out, indent=2, default=_json_default))
        return 0
    s = scenario.settings
    print(f"scenario  {scenario.name}")
    if scenario.description:
        print(f"          {scenario.description}")
    print(f"file      {scenario.path}")
    print(f"robot     {scenario.robot_name} ({scenario.robot.mass:.2f} kg)")
    limits = [float(v) for leg in scenario.robot.legs for v in leg.effort_limits]
    chain = " / ".join(f"{v:g}" for v in scenario.robot.legs[0].effort_limits)
    same = all(
        np.array_equal(leg.effort_limits, scenario.robot.legs[0].effort_limits)
        for leg in scenario.robot.legs
    )
    print(
        f"          actuator limits {chain} N m (hip to knee"
        f"{', every leg' if same else ', first leg'}; {len(limits)} joints)"
    )
    print(f"surfaces  {len(scenario.terrain.surfaces)}")
    for surface in scenario.terrain.surfaces:
        lo, hi = np.asarray(surface.mesh.bounds)
        print(
            f"  {surface.name:<16} mu {surface.mu:<5g} {len(surface.mesh.faces):>6} triangles  "
            f"{surface.area:7.3f} m^2  bounds {_vec(lo, 2)} - {_vec(hi, 2)}"
        )
    base = scenario.start.base_pose
    print(
        f"start     ({scenario.start.mode}) base {_vec(base.position)} "
        f"quaternion {_vec(base.quaternion)}"
    )
    for i, leg in enumerate(legs):
        f = scenario.start.footholds[leg]
        force = (
            ""
            if not result.feasible
            else (f"  force {_vec(result.forces[i], 2)} N  margin {result.margins[i]:.3f}")
        )
        print(
            f"  {leg:<4} {f.surface:<14} {_vec(f.position)} n {_vec(f.normal, 2)} "
            f"mu {f.mu:g}{force}"
        )
    for j, tether in enumerate(scenario.tethers):
        i = len(legs) + j
        direction = problem.contacts[i].normal
        tension = "" if not result.feasible else f"  tension {result.forces[i] @ direction:.2f} N"
        print(
            f"  {tether.name:<4} tether to {_vec(tether.anchor_in_world)} from {tether.frame} "
            f"{_vec(tether.offset_in_frame)}, max {tether.max_tension:g} N{tension}"
        )
    if result.feasible:
        bounded = "" if result.bounded else " (optimum at infinite squeeze: infimum)"
        print(
            f"  start min margin {min_margin(result, problem.mu):.3f}, opening scale "
            f"{result.opening_scale:.4g}{bounded}"
        )
    else:
        print("  start stance: NO force solution")
    print(f"goal      {_vec(scenario.goal.position)} +- {scenario.goal.tolerance:g} m")
    prio = ", ".join(f"{k} {v:g}" for k, v in s.priorities.items())
    cap = "none" if s.max_normal_force is None else f"{s.max_normal_force:g} N"
    print(
        f"planner   margin >= {s.margin_threshold:g}, time limit {s.time_limit:g} s, "
        f"seed {s.seed}, "
        f"foothold spacing {s.foothold_spacing:g} m, step {s.step_length:g} m, "
        f"base step {s.base_step:g} m, max normal force {cap}, opening {s.opening}, "
        f"CoM margin >= {(s.min_com_margin or 0.0) * 1000:.1f} mm"
    )
    print(f"          priorities {prio}")
    if scenario.payload is not None:
        print(
            f"payload   force {_vec(scenario.payload.force_in_world, 2)} N, moment "
            f"{_vec(scenario.payload.moment_about_base_in_world, 2)} N m"
        )
    return 0


def _json_default(value: Any) -> Any:
    import numpy as np

    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return str(value)
