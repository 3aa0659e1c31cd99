"""The ``stanceplan`` command line.

Each package contributes its subcommands through a ``register(subparsers)`` function in its own
``cli`` module (``forcedist.cli``: ``example``, ``solve``; ``robots.cli``: ``robots``;
``scenarios.cli``: ``scenarios``); the planner's own commands (``plan``, ``score``, ``explain``,
``view``) are registered below by the ``_register_*`` functions of this module.
Every subcommand sets ``func(args) -> int``, the exit status. Bad input exits with status 2 and
one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from forcedist.errors import StanceplanError

__all__ = ["main"]

_SUBCOMMAND_MODULES = ("forcedist.cli", "robots.cli", "scenarios.cli")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse's own convention)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="stanceplan",
        description="Plan how a multi-limbed robot stands, climbs and walks quasistatically.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress at INFO level")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in _SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name == name:
                continue
            raise
        module.register(subparsers)
    for register in _PLANNER_COMMANDS:
        register(subparsers)
    return parser


# -- planner commands ---------------------------------------------------------------------------
# Each planner command adds a ``_register_<name>(subparsers)`` function here and appends it to
# _PLANNER_COMMANDS (stance evaluation: score, explain; search: plan, view).

_PLANNER_COMMANDS: list = []


# -- score and explain (stance evaluation) ------------------------------------------------------


def _parse_base(text: str | None, default):
    """``x,y,z[,yaw]`` (m, yaw in rad about world z; roll = pitch = 0) or the default pose."""
    from planner.errors import StanceFormatError
    from robots import BasePose

    if text is None:
        return default
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError as e:
        raise StanceFormatError(f"--base must be x,y,z[,yaw] numbers, got {text!r}") from e
    if len(values) not in (3, 4):
        raise StanceFormatError(f"--base must be x,y,z[,yaw] (3 or 4 numbers), got {text!r}")
    yaw = values[3] if len(values) == 4 else 0.0
    return BasePose.from_xyz_rpy(values[:3], (0.0, 0.0, yaw))


def _stderr_progress():
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(),
        console=Console(stderr=True),
        transient=True,
    )


def _run_score(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from planner.foothold_map import build_foothold_map
    from planner.heatmap import render_heatmap
    from planner.stance import StanceEvaluator
    from scenarios import load_scenario

    scenario = load_scenario(args.scenario)
    evaluator = StanceEvaluator.from_scenario(scenario, check_collisions=not args.no_collisions)
    base = _parse_base(args.base, scenario.start.base_pose)
    spacing = args.spacing or float(scenario.settings.foothold_spacing)
    with _stderr_progress() as progress:
        task = progress.add_task(f"score {scenario.name}", total=None)

        def update(description: str, completed: int, total: int) -> None:
            progress.update(task, description=description, completed=completed, total=total)

        fmap = build_foothold_map(
            evaluator,
            base,
            None if args.swing is None else [args.swing],
            spacing=spacing,
            radius=args.radius,
            max_candidates=args.max_candidates,
            n_best=args.best,
            progress=update,
        )
    data = fmap.to_dict()
    out = Path(args.out) if args.out else Path("stanceplan-out") / f"score-{scenario.name}"
    out.mkdir(parents=True, exist_ok=True)
    (out / "footholds.json").write_text(json.dumps(data, indent=1) + "\n")
    image = render_heatmap(
        fmap,
        scenario.terrain,
        out / "heatmap.png",
        title=f"{scenario.name}: {fmap.evaluated} stances",
    )
    if args.json:
        print(json.dumps(data))
        return 0
    n_candidates = sum(len(c) for c in fmap.candidates.values())
    print(
        f"{scenario.name}: {fmap.evaluated} stances of {n_candidates} candidate footholds "
        f"in {fmap.seconds:.2f} s"
    )
    if fmap.best:
        top = fmap.best[0]
        print(f"best stance: contacts {', '.join(top.legs)}, margin {top.min_margin:.3f}")
    else:
        print("no standable stance at this base pose")
    print(f"wrote {out / 'footholds.json'} and {image.path}")
    return 0


def _register_score(subparsers) -> None:
    p = subparsers.add_parser(
        "score",
        help="foothold map: score every candidate stance at a base pose, heat map PNG",
        description="Evaluate every combination of candidate footholds (one per support leg) "
        "at a base pose with the exact optimal margin, write heatmap.png and footholds.json.",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="shipped scenario name or TOML path")
    p.add_argument("--base", help="base pose x,y,z[,yaw] (m, rad; default: the scenario's start)")
    p.add_argument("--swing", metavar="LEG", help="the lifted leg (default: each leg in turn)")
    p.add_argument(
        "--out", metavar="DIR", help="output directory (default ./stanceplan-out/score-<scenario>/)"
    )
    p.add_argument("--json", action="store_true", help="print the foothold map JSON on stdout")
    p.add_argument(
        "--spacing",
        type=float,
        default=None,
        help="candidate grid spacing, m (default: the scenario's foothold_spacing)",
    )
    p.add_argument(
        "--radius",
        type=float,
        default=0.12,
        help="candidates within this distance of the nominal foothold, m (0.12)",
    )
    p.add_argument(
        "--max-candidates",
        type=int,
        default=30,
        help="at most this many candidates per leg, the nearest kept (30)",
    )
    p.add_argument("--best", type=int, default=5, help="number of best stances to keep (5)")
    p.add_argument(
        "--no-collisions", action="store_true", help="skip the collision check of the best stances"
    )
    p.set_defaults(func=_run_score)


def _run_explain(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from planner.errors import StanceFormatError
    from planner.explain import explain_map_entry, explain_stance_file
    from scenarios import load_scenario

    scenario = load_scenario(args.scenario)
    out = Path(args.out) if args.out else Path("stanceplan-out") / f"explain-{scenario.name}"
    formats = tuple(f.strip() for f in args.format.split(",") if f.strip())
    if args.map is not None:
        try:
            data = json.loads(Path(args.map).read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise StanceFormatError(f"cannot read foothold map {args.map}: {e}") from e
        result = explain_map_entry(data, args.entry, out, formats=formats, scenario=scenario)
    else:
        result = explain_stance_file(scenario, args.stance, out, formats=formats)
    d = result.distribution
    if d.feasible:
        margins = ", ".join(f"{leg} {m:.3f}" for leg, m in zip(result.legs, d.margins, strict=True))
        print(f"feasible: opening scale {d.opening_scale:.4g}, margins {margins}")
    else:
        print("no force solution: the solution space is empty at the real cones")
    for path in result.files:
        print(f"wrote {path}")
    return 0


def _register_explain(subparsers) -> None:
    p = subparsers.add_parser(
        "explain",
        help="force space graph and solution volume of a 3-contact stance",
        description="Draw the forcedist figures (force space graph, solution volume) of a "
        "three-contact stance: an entry of a foothold map (--map footholds.json --entry N) "
        'or a stance JSON file (--stance FILE: {"base": {"position", "quaternion"}, '
        '"contacts": [{"leg", "position", optional "normal", "mu"}]}).',
    )
    p.add_argument("scenario", metavar="SCENARIO", help="shipped scenario name or TOML path")
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--map", metavar="FOOTHOLDS_JSON", help="a map from stanceplan score")
    source.add_argument("--stance", metavar="STANCE_JSON", help="a stance JSON file")
    p.add_argument("--entry", type=int, default=0, help="index into the map's best list (0)")
    p.add_argument(
        "--out",
        metavar="DIR",
        help="output directory (default ./stanceplan-out/explain-<scenario>/)",
    )
    p.add_argument("--format", default="png,svg", help="comma-separated: png, svg (png,svg)")
    p.set_defaults(func=_run_explain)


_PLANNER_COMMANDS += [_register_score, _register_explain]


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except StanceplanError as e:
        print(f"stanceplan {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("stanceplan: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
