"""The ``stanceplan`` command line.

Each package contributes its subcommands through a ``register(subparsers)`` function in its own
``cli`` module (``forcedist.cli``: ``example``, ``solve``; ``robots.cli``: ``robots``;
``scenarios.cli``: ``scenarios``); the planner's own commands (``plan``, ``score``, ``explain``,
``view``) are registered below by the ``_register_*`` functions of this module, and other planner
modules add theirs by appending a register function to :data:`PLANNER_COMMANDS`.
Every subcommand sets ``func(args) -> int``, the exit status.

Exit status, every command:

- 0 success; 1 the command ran but its result is negative (``plan``: no plan or a failed
  self-check; ``example``: a paper value off);
- 2 bad input: a bad option or file, an unwritable output folder (one line on stderr, never a
  traceback);
- 130 interrupted (Ctrl-C / SIGINT): one line on stderr saying what was left on disk, within a
  second, also while modules are still importing;
- 141 stdout closed early (``stanceplan solve x.json | head``): quietly.

Start-up: this module imports only the standard library at import time; a command imports what
it needs when it runs, so ``stanceplan --help`` and ``stanceplan solve`` never load trimesh,
Pinocchio, OMPL or meshcat (checked by ``tests/test_cli_startup.py``).

Numeric options are checked like their scenario-file twins (:func:`number_type`,
:func:`integer_type`): a bad value exits 2 naming the option and what is allowed.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["PLANNER_COMMANDS", "build_parser", "integer_type", "main", "number_type"]

_SUBCOMMAND_MODULES = ("forcedist.cli", "robots.cli", "scenarios.cli")

#: Exit statuses (module docstring).
EXIT_OK, EXIT_NEGATIVE, EXIT_USAGE, EXIT_INTERRUPTED, EXIT_BROKEN_PIPE = 0, 1, 2, 130, 141


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse's own convention)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


# -- option types -------------------------------------------------------------------------------


def number_type(
    minimum: float | None = None,
    maximum: float | None = None,
    *,
    strict_minimum: bool = False,
    what: str = "a number",
) -> Callable[[str], float]:
    """An argparse ``type=`` for a finite float in a range, like the scenario file's numbers.

    ``number_type(0, strict_minimum=True)`` accepts x > 0; NaN and infinities are refused. A bad
    value exits 2 with ``argument --name: must be ... got ...``.
    """

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
        low = minimum is not None and (value <= minimum if strict_minimum else value < minimum)
        if low or (maximum is not None and value > maximum):
            raise argparse.ArgumentTypeError(
                f"must be {_range(minimum, maximum, strict_minimum)}, got {text}"
            )
        return value

    parse.__name__ = "number"  # argparse names the type in its own messages
    return parse


def integer_type(minimum: int | None = None, maximum: int | None = None) -> Callable[[str], int]:
    """An argparse ``type=`` for an integer in ``[minimum, maximum]`` (like the file's integers)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
        if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
            raise argparse.ArgumentTypeError(
                f"must be an integer {_range(minimum, maximum, False)}, got {text}"
            )
        return value

    parse.__name__ = "integer"
    return parse


def _range(minimum: float | None, maximum: float | None, strict: bool) -> str:
    if minimum is not None and maximum is not None:
        return f"in {'(' if strict else '['}{minimum:g}, {maximum:g}]"
    if minimum is not None:
        return f"{'>' if strict else '>='} {minimum:g}"
    return f"<= {maximum:g}"


_POSITIVE = number_type(0.0, strict_minimum=True, what="a number > 0")
_SEED = integer_type(0)
_COUNT = integer_type(1)


# -- Ctrl-C -------------------------------------------------------------------------------------


class _Interrupts:
    """SIGINT handling of one command: the first Ctrl-C raises KeyboardInterrupt as usual (so
    ``finally`` blocks run and atomic writes are abandoned) and arms a watchdog: if the process
    has not ended ``grace`` seconds later (a library swallowed the interrupt, e.g. trimesh's
    optional imports catch BaseException, or the code is inside a slow call), the watchdog
    prints the line and ends the process with status 130."""

    def __init__(self, grace: float = 0.7) -> None:
        self.default_grace = grace
        self.grace = grace
        self.requested = False
        self.command = ""
        #: what an interrupt leaves on disk, said in the line (commands set it as they go)
        self.note = ""
        #: called by the watchdog before it ends the process (remove temporary files)
        self.cleanups: list[Callable[[], None]] = []
        self._lock = threading.Lock()
        self._reported = False
        self._previous: Any = None
        self._installed = False

    def reset(self) -> None:
        """Forget an earlier command's interrupt (``main`` may run several times in a process)."""
        self.requested = False
        self.command = ""
        self.note = ""
        self.cleanups = []
        self.grace = self.default_grace
        self._reported = False

    def install(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return  # signal handlers can only be set from the main thread
        self._previous = signal.signal(signal.SIGINT, self._handler)
        self._installed = True

    def uninstall(self) -> None:
        if self._installed:
            signal.signal(signal.SIGINT, self._previous)
            self._installed = False

    def _handler(self, signum: int, frame: Any) -> None:
        if not self.requested:
            self.requested = True
            threading.Thread(target=self._watchdog, name="stanceplan-sigint", daemon=True).start()
        raise KeyboardInterrupt

    def _watchdog(self) -> None:
        time.sleep(self.grace)
        if not self.requested:  # the command took the interrupt as its normal end (view)
            return
        for cleanup in list(self.cleanups):
            with contextlib.suppress(Exception):  # ending now matters more than a temp file
                cleanup()
        self.report()
        os._exit(EXIT_INTERRUPTED)

    def report(self) -> int:
        """Print the one line (once) and return 130."""
        with self._lock:
            if not self._reported:
                self._reported = True
                name = f"stanceplan {self.command}" if self.command else "stanceplan"
                note = f"; {self.note}" if self.note else ""
                line = f"{name}: interrupted{note}\n"
                try:
                    if os.isatty(2):
                        line = "\r\x1b[K\x1b[?25h" + line  # clear a bar line, show the cursor
                    os.write(2, line.encode())
                except OSError:
                    pass
        return EXIT_INTERRUPTED


_INTERRUPTS = _Interrupts()


def _set_interrupt_note(note: str) -> None:
    """What Ctrl-C would leave on disk now (said in the interrupt line)."""
    _INTERRUPTS.note = note


def _quiet_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so the interpreter's final flush is quiet."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


# -- parser -------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    """The ``stanceplan`` parser with every registered subcommand."""
    parser = _Parser(
        prog="stanceplan",
        description="Plan how a multi-limbed robot stands, climbs and walks quasistatically.",
        epilog="Exit status: 0 ok, 1 negative result (no plan, failed check), 2 bad input, "
        "130 interrupted, 141 stdout closed early. Progress goes to stderr: a bar in a "
        "terminal, a line every few seconds elsewhere (--progress, STANCEPLAN_PROGRESS).",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress at INFO level")
    parser.add_argument(
        "--progress",
        choices=("auto", "bar", "lines", "off"),
        default=None,
        help="progress on stderr: bar (terminal), lines (a line every few seconds), off; "
        "default auto (bar on a terminal, else lines), or $STANCEPLAN_PROGRESS",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in _SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name == name:
                continue
            raise
        module.register(subparsers)
    for register in PLANNER_COMMANDS:
        register(subparsers)
    return parser


# -- planner commands ---------------------------------------------------------------------------
# Each planner command adds a ``_register_<name>(subparsers)`` function and appends it to
# PLANNER_COMMANDS (stance evaluation: score, explain; search: plan, view; sweep: sweep).

PLANNER_COMMANDS: list[Callable[[Any], None]] = []
_PLANNER_COMMANDS = PLANNER_COMMANDS  # the name used before; both work


def _task(
    description: str, total: float | None = None, unit: str = "", show_rate: bool = True
) -> Any:
    from forcedist.progress import progress_task

    return progress_task(description, total=total, unit=unit, show_rate=show_rate)


class _StagedOutputs:
    """Output files written under temporary names in their folder, renamed together at the end.

    :meth:`path` gives the temporary path of an output (write it there, by any means);
    :meth:`commit` renames every one onto its final name with SIGINT blocked (so Ctrl-C never
    leaves a new plan.json beside an old plan.html); leaving the ``with`` block without a
    commit removes the temporary files and the previous outputs stay as they were.
    """

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.pending: dict[Path, Path] = {}

    def path(self, name: str) -> Path:
        final = Path(name)  # the suffix stays last: writers pick the format by it
        tmp = self.folder / f".{final.stem}.staged-{os.getpid()}{final.suffix}"
        self.pending[self.folder / name] = tmp
        return tmp

    def commit(self) -> list[Path]:
        from planner.errors import OutputError

        blocked = hasattr(signal, "pthread_sigmask")
        if blocked:
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            done = []
            for final, tmp in self.pending.items():
                if tmp.exists():
                    try:
                        os.replace(tmp, final)
                    except OSError as e:
                        raise OutputError(f"cannot write {final}: {e.strerror or e}") from e
                    done.append(final)
            self.pending = {}
            return done
        finally:
            if blocked:
                signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})

    def discard(self) -> None:
        for tmp in list(self.pending.values()):
            tmp.unlink(missing_ok=True)
        self.pending = {}

    def __enter__(self) -> _StagedOutputs:
        _INTERRUPTS.cleanups.append(self.discard)
        return self

    def __exit__(self, *exc: Any) -> None:
        self.discard()
        if self.discard in _INTERRUPTS.cleanups:
            _INTERRUPTS.cleanups.remove(self.discard)


def _output_folder(path: str | Path) -> Path:
    """Check (and create) an output folder before the work starts; say what Ctrl-C leaves."""
    from planner.output_files import check_output_dir

    folder = check_output_dir(path)
    _set_interrupt_note(f"nothing written, the previous outputs in {folder}/ are intact")
    return folder


def _committed(staged: _StagedOutputs) -> list[Path]:
    written = staged.commit()
    _set_interrupt_note(f"the outputs in {staged.folder}/ are complete")
    return written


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
    if not all(math.isfinite(v) for v in values):
        raise StanceFormatError(f"--base must be finite numbers, got {text!r}")
    yaw = values[3] if len(values) == 4 else 0.0
    return BasePose.from_xyz_rpy(values[:3], (0.0, 0.0, yaw))


def add_allow_paths_option(parser: argparse.ArgumentParser) -> None:
    """``--allow-paths DIR`` (repeatable): folders a scenario file's mesh, image and robot paths
    may name besides the file's own folder tree (``main`` puts them in
    ``$STANCEPLAN_ALLOW_PATHS`` for the command, so every scenario it loads, also in worker
    processes, sees them)."""
    parser.add_argument(
        "--allow-paths",
        action="append",
        metavar="DIR",
        default=None,
        help="let scenario files name meshes/images/URDFs in DIR too (repeatable; default: only "
        "inside the scenario file's own folder tree)",
    )


def _load_scenario(name: str, robot: str | None = None) -> Any:
    """The scenario, its loading (and the first import of trimesh and Pinocchio) reported."""
    with _task(f"loading scenario {name}" + (f" for {robot}" if robot else "")):
        from scenarios import load_scenario

        return load_scenario(name, robot=robot)


#: Default ``score --time-budget`` (s).
DEFAULT_SCORE_BUDGET = 120.0


def _run_score(args: argparse.Namespace) -> int:
    import json

    if args.region is not None or args.bases is not None:
        return _run_score_region(args)

    from planner.output_files import atomic_write_text

    scenario = _load_scenario(args.scenario)
    out = _output_folder(
        Path(args.out) if args.out else Path("stanceplan-out") / f"score-{scenario.name}"
    )
    with _task("importing the planner"):
        from planner.foothold_map import build_foothold_map
        from planner.heatmap import render_heatmap
        from planner.stance import StanceEvaluator

    evaluator = StanceEvaluator.from_scenario(scenario, check_collisions=not args.no_collisions)
    base = _parse_base(args.base, scenario.start.base_pose)
    spacing = (
        args.spacing if args.spacing is not None else float(scenario.settings.foothold_spacing)
    )
    fmap = build_foothold_map(
        evaluator,
        base,
        None if args.swing is None else [args.swing],
        spacing=spacing,
        radius=args.radius,
        max_candidates=args.max_candidates,
        n_best=args.best,
        time_budget=args.time_budget or None,
    )
    data = fmap.to_dict()
    sampled = fmap.stances_total > fmap.evaluated
    with _StagedOutputs(out) as staged:
        with _task("writing footholds.json"):
            atomic_write_text(staged.path("footholds.json"), json.dumps(data, indent=1) + "\n")
        with _task("drawing heatmap.png"):
            image = render_heatmap(
                fmap,
                scenario.terrain,
                staged.path("heatmap.png"),
                title=f"{scenario.name} ({scenario.robot_name}): {fmap.evaluated:,} stances",
                robot=scenario.robot,
            )
        _committed(staged)
    if args.json:
        print(json.dumps(data))
        return EXIT_OK
    n_candidates = sum(len(c) for c in fmap.candidates.values())
    print(
        f"{scenario.name}: {fmap.evaluated} stances of {n_candidates} candidate footholds "
        f"in {fmap.seconds:.2f} s"
    )
    if sampled:
        print(
            f"a uniform sample of {fmap.evaluated:,} of the {fmap.stances_total:,} stances "
            f"(--time-budget {args.time_budget:g} s; --time-budget 0 solves all, "
            "--max-candidates N fewer)"
        )
    if fmap.best:
        top = fmap.best[0]
        com = "" if top.com_margin is None else f", CoM margin {top.com_margin * 1000:.1f} mm"
        print(f"best stance: contacts {', '.join(top.legs)}, margin {top.min_margin:.3f}{com}")
    else:
        print("no standable stance at this base pose")
    print(f"heat map colour: {image.scale_text}")
    print(f"wrote {out / 'footholds.json'} and {out / 'heatmap.png'}")
    return EXIT_OK


def _register_score(subparsers) -> None:
    p = subparsers.add_parser(
        "score",
        help="foothold map: score every candidate stance at a base pose, heat map PNG",
        description="Evaluate every combination of candidate footholds (one per support leg) "
        "at a base pose with the exact optimal margin, write heatmap.png and footholds.json. "
        "Exit status: 0 map written, 2 bad input, 130 interrupted (previous outputs intact).",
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
        type=_POSITIVE,
        default=None,
        metavar="M",
        help="candidate grid spacing, m > 0 (default: the scenario's foothold_spacing)",
    )
    p.add_argument(
        "--radius",
        type=_POSITIVE,
        default=0.12,
        metavar="M",
        help="candidates within this distance of the nominal foothold, m > 0 (0.12)",
    )
    p.add_argument(
        "--max-candidates",
        type=_COUNT,
        default=30,
        metavar="N",
        help="at most this many candidates per leg, the nearest kept, >= 1 (30)",
    )
    p.add_argument(
        "--best", type=_COUNT, default=5, metavar="N", help="number of best stances to keep (5)"
    )
    p.add_argument(
        "--no-collisions", action="store_true", help="skip the collision check of the best stances"
    )
    p.add_argument(
        "--time-budget",
        type=number_type(0.0, what="a number >= 0"),
        default=DEFAULT_SCORE_BUDGET,
        metavar="S",
        help="seconds for solving the stances; when they do not fit, the map keeps a uniform "
        "sample of them and says so (stances under force caps need the general solver, a few "
        f"to ~50 per second); 0: no limit ({DEFAULT_SCORE_BUDGET:g}); with --region / --bases "
        "the budget of each base position's map",
    )
    add_allow_paths_option(p)
    region = p.add_argument_group(
        "terrain-wide map (a foothold map at every base position of a region, on Dask)"
    )
    where = region.add_mutually_exclusive_group()
    where.add_argument(
        "--region", metavar="XMIN,YMIN,XMAX,YMAX",
        help="base positions on a grid over this rectangle (m), each settled onto the terrain",
    )  # fmt: skip
    where.add_argument("--bases", metavar="FILE", help="base positions, JSON [[x, y], ...] (m)")
    region.add_argument(
        "--step", type=_POSITIVE, default=0.1, metavar="M", help="grid pitch of --region, m (0.1)"
    )
    region.add_argument(
        "--rpy-deg", metavar="R,P,Y",
        help="base roll, pitch, yaw of every position, degrees (default: the start's)",
    )  # fmt: skip
    region.add_argument(
        "--chunk", type=_COUNT, default=4, metavar="N", help="base positions per Dask task (4)"
    )
    region.add_argument(
        "--scheduler", metavar="ADDRESS", help="Dask scheduler (default: a local cluster)"
    )
    region.add_argument(
        "--workers", type=_COUNT, metavar="N",
        help="worker processes of the local cluster (default: cores)",
    )  # fmt: skip
    p.set_defaults(func=_run_score)


def _run_score_region(args: argparse.Namespace) -> int:
    import json

    from planner.errors import StanceFormatError
    from planner.output_files import atomic_write_text
    from planner.terrain_map import (
        MapOptions,
        build_terrain_map,
        read_bases,
        region_grid,
        render_terrain_heatmap,
    )

    if args.base is not None:
        raise StanceFormatError("--base is one base pose; --region / --bases map many")
    scenario = _load_scenario(args.scenario)
    grid_shape = None
    if args.region is not None:
        bounds = _numbers(args.region, 4, "--region", "XMIN,YMIN,XMAX,YMAX (m)")
        bases, grid_shape = region_grid(*bounds, args.step)
    else:
        bases = read_bases(args.bases)
    options = MapOptions(
        swing_legs=None if args.swing is None else (args.swing,),
        spacing=args.spacing,
        radius=args.radius,
        max_candidates=args.max_candidates,
        n_best=args.best,
        check_collisions=not args.no_collisions,
        rpy_deg=None if args.rpy_deg is None else _numbers(args.rpy_deg, 3, "--rpy-deg", "R,P,Y"),
        time_budget=args.time_budget or None,
    )
    out = _output_folder(
        Path(args.out) if args.out else Path("stanceplan-out") / f"score-{scenario.name}"
    )
    with contextlib.ExitStack() as stack:
        cluster = _enter_cluster(stack, args)
        tmap = build_terrain_map(
            args.scenario,
            bases,
            options=options,
            grid_shape=grid_shape,
            client=cluster.client,
            chunk_size=args.chunk,
        )
    data = tmap.to_dict()
    with _StagedOutputs(out) as staged:
        with _task("writing footholds.json"):
            atomic_write_text(staged.path("footholds.json"), json.dumps(data, indent=1) + "\n")
        with _task("drawing heatmap.png"):
            render_terrain_heatmap(tmap, scenario.terrain, staged.path("heatmap.png"))
        _committed(staged)
    if args.json:
        print(json.dumps(data))
        return EXIT_OK
    standing = [b for b in tmap.bases if b.best_margin is not None]
    print(
        f"{scenario.name}: {len(tmap.bases)} base positions, {tmap.evaluated} stances in "
        f"{tmap.seconds:.1f} s ({tmap.stances_per_second:,.0f} stances/s on {tmap.workers} "
        f"workers, {tmap.chunks} tasks)"
    )
    sampled = sum(b.stances_total > b.evaluated for b in tmap.bases)
    if sampled:
        print(
            f"{sampled} base positions kept a uniform sample of their stances (--time-budget "
            f"{args.time_budget:g} s per position; 0 solves all)"
        )
    if standing:
        top = max(standing, key=lambda b: b.best_margin)
        print(
            f"{len(standing)} positions have a standable stance; best margin "
            f"{top.best_margin:.3f} at x = {top.xy[0]:.3f}, y = {top.xy[1]:.3f}"
        )
    else:
        print("no base position of the region has a standable stance")
    print(f"wrote {out / 'footholds.json'} and {out / 'heatmap.png'}")
    return EXIT_OK


def _numbers(text: str, count: int, option: str, form: str) -> tuple[float, ...]:
    """``count`` comma-separated finite numbers, else a StanceFormatError naming the option."""
    from planner.errors import StanceFormatError

    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise StanceFormatError(f"{option} must be {form}, got {text!r}")
    return values


def _run_explain(args: argparse.Namespace) -> int:
    import json

    from planner.errors import StanceFormatError

    scenario = _load_scenario(args.scenario)
    out = _output_folder(
        Path(args.out) if args.out else Path("stanceplan-out") / f"explain-{scenario.name}"
    )
    formats = tuple(f.strip() for f in args.format.split(",") if f.strip())
    with _task("importing the figures"):
        from planner.explain import explain_map_entry, explain_stance_file
    if args.map is not None:
        try:
            data = json.loads(Path(args.map).read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise StanceFormatError(f"cannot read foothold map {args.map}: {e}") from e
        result = explain_map_entry(data, args.entry, out, formats=formats, scenario=scenario)
    else:
        result = explain_stance_file(scenario, args.stance, out, formats=formats)
    _set_interrupt_note(f"the figures in {out}/ are complete")
    d = result.distribution
    if d.feasible:
        margins = ", ".join(f"{leg} {m:.3f}" for leg, m in zip(result.legs, d.margins, strict=True))
        print(f"feasible: opening scale {d.opening_scale:.4g}, margins {margins}")
        if result.com_margin is not None:
            print(
                f"CoM margin {result.com_margin * 1000:.1f} mm (threshold "
                f"{scenario.settings.min_com_margin * 1000:.1f} mm)"
            )
    else:
        print("no force solution: the solution space is empty at the real cones")
    for path in result.files:
        print(f"wrote {path}")
    return EXIT_OK


def _register_explain(subparsers) -> None:
    p = subparsers.add_parser(
        "explain",
        help="force space graph and solution volume of a 3-contact stance",
        description="Draw the forcedist figures (force space graph, solution volume) of a "
        "three-contact stance: an entry of a foothold map (--map footholds.json --entry N) "
        'or a stance JSON file (--stance FILE: {"base": {"position", "quaternion"}, '
        '"contacts": [{"leg", "position", optional "normal", "mu"}]}). '
        "Exit status: 0 figures written, 2 bad input, 130 interrupted.",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="shipped scenario name or TOML path")
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--map", metavar="FOOTHOLDS_JSON", help="a map from stanceplan score")
    source.add_argument("--stance", metavar="STANCE_JSON", help="a stance JSON file")
    p.add_argument(
        "--entry", type=integer_type(0), default=0, metavar="N",
        help="index into the map's best list, >= 0 (0)",
    )  # fmt: skip
    p.add_argument(
        "--out",
        metavar="DIR",
        help="output directory (default ./stanceplan-out/explain-<scenario>/)",
    )
    p.add_argument("--format", default="png,svg", help="comma-separated: png, svg (png,svg)")
    add_allow_paths_option(p)
    p.set_defaults(func=_run_explain)


PLANNER_COMMANDS += [_register_score, _register_explain]


# -- plan and view (stance-sequence search, meshcat scene) --------------------------------------


def _failure_reason(result: Any) -> str:
    """Why the search failed, in one line: ``result.failure.message`` (the first failing check
    of the start, or of the last frontier, or the budget) when the search gives it, else the
    result's message (how far it got and why it stopped)."""
    failure = getattr(result, "failure", None)
    reason = str(getattr(failure, "message", "") or "").strip()
    message = str(getattr(result, "message", "") or "").strip()
    if reason and reason not in message:
        return f"{message} ({reason})" if message else reason
    return message or reason or "no plan found"


def _run_plan(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    t0 = time.perf_counter()
    out = _output_folder(args.out)
    scenario = _load_scenario(args.scenario, args.robot)
    with _task("importing the planner (OMPL, meshcat)"):
        from planner.plan import write_plan
        from planner.scene import write_plan_html
        from planner.search import plan_scenario
        from planner.verify import verify_plan
    if args.goal_displacement is not None or args.goal_tolerance is not None:
        scenario = scenario.with_goal(
            displacement=args.goal_displacement, tolerance=args.goal_tolerance
        )
    overrides = {}
    if args.seed is not None:
        overrides["seed"] = args.seed
    if args.time_limit is not None:
        overrides["time_limit"] = args.time_limit
    if args.max_expansions is not None:
        overrides["max_expansions"] = args.max_expansions
    if args.max_evaluations is not None:
        overrides["max_evaluations"] = args.max_evaluations
    with _task(f"planning {scenario.name}", unit="m", show_rate=False) as task:

        def update(p) -> None:
            task.update(
                max(p.start_distance - p.best_distance, 0.0),
                total=p.start_distance,
                detail=f"{p.expansions} expansions, {p.stances} stances, "
                f"{p.best_distance:.3f} m to go",
            )

        result = plan_scenario(scenario, progress=update, **overrides)
        task.finish(
            ok=bool(result.success),
            detail=f"{result.expansions} expansions, {result.stances} stances, "
            f"{result.distance_to_goal:.3f} m from the goal",
        )
    plan = result.plan
    with _StagedOutputs(out) as staged:
        with _task("writing plan.json"):
            staged_plan = write_plan(plan, staged.path("plan.json"))
        html = None
        if plan.states and not args.no_html:
            with _task("writing plan.html"):
                html = write_plan_html(
                    plan,
                    staged.path("plan.html"),
                    model=scenario.robot.model,
                    terrain_meshes=scenario.terrain.meshes(),
                    terrain_mu=[s.mu for s in scenario.terrain.surfaces],
                )
        check = None  # a plan without states (the start failed) has nothing to check
        if plan.states:
            with _task("checking the plan from plan.json"):
                check = verify_plan(
                    staged_plan,
                    model=scenario.robot.model,
                    require_goal=result.success,
                    terrain=scenario.terrain,
                )
        _committed(staged)
    plan_path = out / "plan.json"
    min_margin = plan.min_margin
    rows = [
        ("result", "plan found" if result.success else "no plan (partial)"),
        ("steps (foot moves)", str(plan.summary.get("steps", 0))),
        ("stances explored", str(result.stances)),
        ("states", str(len(plan.states))),
        ("min margin", f"{min_margin:.3f}" if plan.states else "-"),
        ("threshold", f"{plan.margin_threshold:.3f}"),
        ("distance to goal", f"{result.distance_to_goal:.3f} m"),
        (
            "self-check",
            "- (no states)"
            if check is None
            else "ok"
            if check.ok
            else f"FAILED ({len(check.failures)})",
        ),
        ("planning time", f"{result.seconds:.1f} s"),
        ("total time", f"{time.perf_counter() - t0:.1f} s"),
        ("plan.json", str(plan_path)),
    ]
    if html is not None:
        rows.append(("plan.html", f"{out / 'plan.html'} ({html.size_bytes / 1e6:.2f} MB)"))
    elif (out / "plan.html").exists():
        rows.append(("plan.html", "not written (the one in the folder is from an earlier run)"))
    if not args.quiet:
        table = Table(title=f"stanceplan plan {scenario.name} ({scenario.robot_name})")
        table.add_column("item")
        table.add_column("value", justify="right")
        for item, value in rows:
            table.add_row(item, value)
        Console().print(table)
    status = EXIT_OK
    if not result.success:
        print(f"stanceplan plan: {_failure_reason(result)}", file=sys.stderr)
        print(f"stanceplan plan: partial plan saved to {plan_path}", file=sys.stderr)
        status = EXIT_NEGATIVE
    if check is not None and not check.ok:
        print(f"stanceplan plan: self-check failed: {check.failures[0]}", file=sys.stderr)
        status = EXIT_NEGATIVE
    return status


def _vector3(text: str) -> list[float]:
    """argparse type: three finite numbers ``x,y,z`` (m)."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"must be three finite numbers DX,DY,DZ (m), got {text!r}")
    return values


def _positive_int(text: str) -> int:
    """argparse type: an integer >= 1 (the TOML twins' rule)."""
    try:
        value = int(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from e
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value}")
    return value


def _positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}") from e
    if not (value > 0.0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def _vector3(text: str) -> list[float]:
    """argparse type: three finite numbers ``x,y,z``."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 3 or not all(abs(v) < float("inf") for v in values):
        raise argparse.ArgumentTypeError(f"must be three finite numbers DX,DY,DZ (m), got {text!r}")
    return values


def _register_plan(subparsers) -> None:
    p = subparsers.add_parser(
        "plan",
        help="plan a quasistatic stance sequence from a scenario's start to its goal (OMPL)",
        description="Search a sequence of stances (one foot moved at a time, the body moved by "
        "OMPL in each support phase) whose every state keeps the exact optimal margin against "
        "slip above the scenario's threshold; write plan.json and plan.html (meshcat). "
        "Exit status: 0 plan found and self-checked; 1 no plan (the partial plan is saved, "
        "stderr says why) or the self-check failed; 2 bad input or an unwritable --out; "
        "130 interrupted (the previous outputs stay intact).",
    )
    p.add_argument(
        "scenario", metavar="SCENARIO", nargs="?", default="flat",
        help="shipped scenario name or TOML path (default: flat)",
    )  # fmt: skip
    p.add_argument("--robot", metavar="NAME", help="plan for this catalog robot instead")
    p.add_argument(
        "--seed",
        type=_SEED,
        metavar="N",
        help="random seed, integer >= 0 (default: the scenario's)",
    )
    p.add_argument(
        "--out", metavar="DIR", default="stanceplan-out",
        help="output directory (default ./stanceplan-out/)",
    )  # fmt: skip
    p.add_argument(
        "--time-limit", metavar="S", type=_POSITIVE,
        help="wall-clock backstop, s > 0 (default: the scenario's); the budget is counted",
    )  # fmt: skip
    p.add_argument(
        "--max-expansions", metavar="N", type=_COUNT,
        help="search budget: node expansions, >= 1 (default: the scenario's max_expansions)",
    )  # fmt: skip
    p.add_argument(
        "--max-evaluations", metavar="N", type=_COUNT,
        help="search budget: stance evaluations, >= 1 (default: the scenario's max_evaluations)",
    )  # fmt: skip
    p.add_argument(
        "--goal-displacement", metavar="DX,DY,DZ", type=_vector3,
        help="goal = the start base position + this (m, world axes), instead of the file's goal",
    )  # fmt: skip
    p.add_argument(
        "--goal-tolerance", metavar="M", type=_POSITIVE,
        help="goal tolerance, m > 0 (default: the scenario's)",
    )  # fmt: skip
    p.add_argument("--no-html", action="store_true", help="do not write plan.html")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary table")
    add_allow_paths_option(p)
    p.set_defaults(func=_run_plan)


def _run_view(args: argparse.Namespace) -> int:
    from planner.plan import read_plan
    from planner.scene import serve_plan, stop_server

    plan = read_plan(args.plan)
    vis, url = serve_plan(plan)
    try:
        print(f"meshcat scene of {args.plan}: {url}", flush=True)
        if args.no_block:
            return EXIT_OK
        if args.duration is None:
            print("press Ctrl-C to stop the server", flush=True)
        deadline = None if args.duration is None else time.monotonic() + args.duration
        while deadline is None or time.monotonic() < deadline:
            time.sleep(0.2)
    except KeyboardInterrupt:
        _INTERRUPTS.requested = False  # stopping the server is this command's normal end
        print("stanceplan view: stopping the server", file=sys.stderr, flush=True)
    finally:
        stop_server(vis)
    return EXIT_OK


def _register_view(subparsers) -> None:
    p = subparsers.add_parser(
        "view",
        help="serve a plan's meshcat scene live and print its URL",
        description="Start meshcat's server, draw the plan (terrain, robot, cones, forces, "
        "animation) and print the URL; blocks until Ctrl-C (exit status 0).",
    )
    p.add_argument("plan", metavar="PLAN_JSON", help="a plan.json written by stanceplan plan")
    p.add_argument(
        "--duration", type=_POSITIVE, metavar="S",
        help="serve for this many seconds (> 0), then stop",
    )  # fmt: skip
    p.add_argument(
        "--no-block", action="store_true", help="print the URL and stop the server at once"
    )
    add_allow_paths_option(p)
    p.set_defaults(func=_run_view)


PLANNER_COMMANDS += [_register_plan, _register_view]


# -- main ---------------------------------------------------------------------------------------


class _StderrHandler(logging.StreamHandler):
    """A logging handler on whatever ``sys.stderr`` is at the time of the record (so log lines
    go above a live progress bar, which redirects stderr while it runs)."""

    def __init__(self) -> None:
        super().__init__()

    @property
    def stream(self):  # type: ignore[override]
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass


def _configure_logging(verbose: bool) -> None:
    root = logging.getLogger()
    if not any(isinstance(h, _StderrHandler) for h in root.handlers):
        handler = _StderrHandler()
        handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
        root.addHandler(handler)
    root.setLevel(logging.INFO if verbose else logging.WARNING)


# -- sweep (many plans on Dask) -----------------------------------------------------------------


def _quiet_dask(verbose: bool) -> None:
    """Dask logs every worker start and stop at INFO (its logger level is set on import)."""
    if not verbose:
        import distributed  # noqa: F401

        logging.getLogger("distributed").setLevel(logging.WARNING)


#: Seconds the Ctrl-C watchdog waits once a Dask cluster is up (its shutdown takes a while).
CLUSTER_GRACE = 15.0


def _enter_cluster(stack: contextlib.ExitStack, args: argparse.Namespace) -> Any:
    """The Dask cluster of ``--scheduler`` / ``--workers`` (closed when ``stack`` closes), its
    address and dashboard said on stderr."""
    from planner.sweep import sweep_cluster

    _quiet_dask(args.verbose)
    # Ctrl-C: the cluster's workers are stopped on the way out, which takes a few seconds; the
    # watchdog waits for that rather than leaving worker processes behind
    _INTERRUPTS.grace = max(_INTERRUPTS.grace, CLUSTER_GRACE)
    what = "starting Dask" if args.scheduler is None else f"connecting to {args.scheduler}"
    with _task(what):
        cluster = stack.enter_context(sweep_cluster(args.scheduler, args.workers))
    where = "a local cluster" if cluster.local else "the cluster"
    workers = f"{cluster.workers} worker{'s' if cluster.workers != 1 else ''}"
    print(f"dask: {workers}, {where} at {cluster.scheduler}", file=sys.stderr)
    print(f"dask dashboard: {cluster.dashboard or cluster.dashboard_note}", file=sys.stderr)
    return cluster


def _run_sweep(args: argparse.Namespace) -> int:
    from rich.console import Console

    from planner.errors import SweepSpecError
    from planner.regression import compare_rows
    from planner.report import summarize, summary_table, write_report
    from planner.sweep import RESULTS_FILE, read_results, run_sweep, validate_overrides
    from planner.sweep_spec import example_sweep_path, load_sweep_spec

    if (args.spec is None) == (not args.example):
        raise SweepSpecError("give a sweep file SPEC.toml or --example (not both)")
    spec = load_sweep_spec(example_sweep_path() if args.example else args.spec)
    points = spec.points()
    if args.dry_run:
        print(f"sweep {spec.name}: {len(points)} grid points")
        for p in points:
            print(f"  {p.key}")
        return EXIT_OK
    with _task("checking the sweep's planner settings"):
        validate_overrides(spec)
    baseline = read_results(args.baseline) if args.baseline else None
    out = _output_folder(
        Path(args.out) if args.out else Path("stanceplan-out") / f"sweep-{spec.name}"
    )
    _set_interrupt_note(
        f"the rows done are in {out / RESULTS_FILE}: finish with --resume (same --out)"
    )
    with contextlib.ExitStack() as stack:
        cluster = _enter_cluster(stack, args)
        run = run_sweep(
            spec, out, cluster.client, resume=args.resume, html=spec.html and not args.no_html
        )
    comparison = None
    if baseline is not None:
        comparison = compare_rows(baseline, run.rows, spec.metrics, spec.tolerances)
    note = (
        f"{run.computed} points computed, {run.reused} kept from an earlier run, "
        f"{run.seconds:.1f} s on {cluster.workers} Dask worker{'s' if cluster.workers != 1 else ''}"
    )
    report = write_report(
        run.rows,
        out / "report.html",
        title=spec.name,
        description=spec.description,
        comparison=comparison,
        baseline_name=args.baseline,
        notes=[note + "."],
    )
    _set_interrupt_note(f"the sweep in {out}/ is complete")
    if not args.quiet:
        console = Console(width=None if sys.stdout.isatty() else 120)
        console.print(summary_table(summarize(run.rows), title=f"stanceplan sweep {spec.name}"))
    print(
        f"{len(run.rows)} points: {sum(r.success for r in run.rows)} succeeded, "
        f"{sum(r.status == 'failure' for r in run.rows)} failed, "
        f"{sum(r.status == 'error' for r in run.rows)} errors; {note}"
    )
    print(f"wrote {run.results_path} and {report}")
    if comparison is None:
        return EXIT_OK
    if comparison.ok:
        print(f"no regression against {args.baseline} ({comparison.compared} points compared)")
        return EXIT_OK
    print(
        f"stanceplan sweep: {len(comparison.regressions)} regressions against {args.baseline}:",
        file=sys.stderr,
    )
    for g in comparison.regressions:
        print(f"  {g.key}: {g.detail}", file=sys.stderr)
    return EXIT_NEGATIVE


def _register_sweep(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep",
        help="run a grid of plans (scenarios x robots x seeds x settings) on Dask, with a report",
        description="Plan every point of a sweep file's grid as one Dask task, verify each plan "
        "from its plan.json, write results.jsonl (one row per point, as they complete), "
        "report.html and a summary table. Exit status: 0 every point has its row, 1 a "
        "regression against --baseline, 2 bad input, 130 interrupted (finish with --resume).",
    )
    p.add_argument("spec", metavar="SPEC.toml", nargs="?", help="the sweep file")
    p.add_argument(
        "--example", action="store_true",
        help="run the shipped example sweep (every shipped scenario x 2 robots x 3 seeds)",
    )  # fmt: skip
    p.add_argument(
        "--out", metavar="DIR", help="output folder (default ./stanceplan-out/sweep-<name>/)"
    )
    p.add_argument(
        "--scheduler", metavar="ADDRESS",
        help="run on the Dask scheduler at ADDRESS (tcp://host:8786); default: a local cluster",
    )  # fmt: skip
    p.add_argument(
        "--workers", metavar="N", type=_COUNT,
        help="worker processes of the local cluster (default: the number of cores)",
    )  # fmt: skip
    p.add_argument(
        "--baseline", metavar="FILE",
        help="compare with an earlier results.jsonl (or its sweep folder); exit 1 on regressions",
    )  # fmt: skip
    p.add_argument(
        "--resume", action="store_true",
        help="keep the rows already in DIR/results.jsonl, compute only the missing points",
    )  # fmt: skip
    p.add_argument("--no-html", action="store_true", help="do not write each point's plan.html")
    p.add_argument("--dry-run", action="store_true", help="list the grid points and stop")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary table")
    p.set_defaults(func=_run_sweep)


PLANNER_COMMANDS += [_register_sweep]


def main(argv: list[str] | None = None) -> int:
    """Run ``stanceplan`` with ``argv`` (default ``sys.argv[1:]``); return the exit status."""
    interrupts = _INTERRUPTS
    interrupts.reset()
    interrupts.install()
    interrupts.command = _command_of(sys.argv[1:] if argv is None else argv)
    interrupts.note = "nothing written"
    try:
        status = _main(argv, interrupts)
        if interrupts.requested:  # the interrupt was swallowed somewhere below
            return interrupts.report()
        return status
    except KeyboardInterrupt:
        return interrupts.report()
    except BrokenPipeError:
        _quiet_stdout()
        return EXIT_BROKEN_PIPE
    except BaseException:
        if interrupts.requested:  # a library wrapped the KeyboardInterrupt in its own error
            return interrupts.report()
        raise
    finally:
        interrupts.uninstall()


def _command_of(argv: list[str]) -> str:
    """The subcommand named in ``argv`` before it is parsed (for an early interrupt line)."""
    skip = False
    for arg in argv:
        if skip:
            skip = False
        elif arg == "--progress":
            skip = True
        elif not arg.startswith("-"):
            return arg
    return ""


def _main(argv: list[str] | None, interrupts: _Interrupts) -> int:
    from forcedist.errors import StanceplanError

    parser = build_parser()
    args = parser.parse_args(argv)
    _configure_logging(args.verbose)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USAGE
    interrupts.command = args.command
    from planner.progress import progress_display

    interrupts.note = ""  # from here on each command says what an interrupt leaves

    mode = "off" if getattr(args, "quiet", False) else args.progress
    env_saved = os.environ.get(ALLOW_PATHS_ENV)
    try:
        _allow_paths_env(getattr(args, "allow_paths", None))
        with progress_display(mode):
            status = int(args.func(args) or 0)
        sys.stdout.flush()  # a broken pipe shows here, inside the handlers of main()
        return status
    except StanceplanError as e:
        print(f"stanceplan {args.command}: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    finally:
        _restore_env(ALLOW_PATHS_ENV, env_saved)


ALLOW_PATHS_ENV = "STANCEPLAN_ALLOW_PATHS"  # = scenarios.scenario.ALLOW_PATHS_ENV (test checks)


def _allow_paths_env(folders: list[str] | None) -> None:
    """Add the ``--allow-paths`` folders to the environment variable (main restores it)."""
    saved = os.environ.get(ALLOW_PATHS_ENV)
    if folders:
        from planner.errors import PlannerError

        for folder in folders:
            if not Path(folder).is_dir():
                raise PlannerError(f"--allow-paths {folder!r} is not a folder")
        joined = os.pathsep.join(str(Path(f).resolve()) for f in folders)
        os.environ[ALLOW_PATHS_ENV] = joined if not saved else f"{saved}{os.pathsep}{joined}"


def _restore_env(name: str, value: str | None) -> None:
    if value is None:
        os.environ.pop(name, None)
    else:
        os.environ[name] = value


if __name__ == "__main__":
    sys.exit(main())
