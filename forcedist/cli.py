"""``stanceplan example`` and ``stanceplan solve``: the forcedist command line.

- ``stanceplan example [--out DIR]`` reproduces the paper's example (Eqs. 1-25): a table of every
  printed value beside ours, and the figures (Figs. 2, 6, 7, 8, 9, 10) written to DIR as PNG and
  SVG. If :mod:`forcedist.exact` provides ``solve_exact(problem, opening=...)``, its result and
  its margin improvement over the incremental one are shown too.
- ``stanceplan solve PROBLEM.json [--method M] [--opening angle|friction] [--step S]`` prints
  the JSON result (:meth:`ForceDistribution.to_dict`, strict JSON) on stdout; the problem is
  read by :func:`forcedist.problem_format.loads_problem` (strict checks, named errors).
- ``stanceplan solve --batch FILE.jsonl`` streams one problem per line to one result per line
  (:mod:`forcedist.jsonl`: chunks, the exact method vectorised per chunk and contact count).

Methods are dispatched through :data:`METHODS`, a registry ``name -> callable(problem, args) ->
ForceDistribution``; other solvers add themselves there (and may change
:data:`DEFAULT_METHOD`). Bad input raises a :class:`~forcedist.errors.StanceplanError`, which
``planner.cli.main`` turns into one line on stderr and exit status 2; a solver failure on a valid
problem is one line and exit status 1 (:data:`SOLVE_EPILOG` lists the exit codes).
"""

from __future__ import annotations

import argparse
import io
import json
import logging
import math
import os
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from forcedist.errors import ParameterError, ProblemFormatError, StanceplanError
from forcedist.incremental import solve_incremental
from forcedist.opening import OPENINGS
from forcedist.problem import ContactProblem
from forcedist.problem_format import loads_json
from forcedist.progress import progress_task, track
from forcedist.result import ForceDistribution

__all__ = ["DEFAULT_METHOD", "METHODS", "load_problem", "register"]

_log = logging.getLogger(__name__)

Method = Callable[[ContactProblem, argparse.Namespace], ForceDistribution]


def _incremental(problem: ContactProblem, args: argparse.Namespace) -> ForceDistribution:
    return solve_incremental(
        problem,
        opening=args.opening,
        step=args.step if args.step is not None else 0.01,
        sweep_step=getattr(args, "sweep_step", None),
        force_bound=getattr(args, "force_bound", None),
    )


def _exact(problem: ContactProblem, args: argparse.Namespace) -> ForceDistribution:
    from forcedist.exact import solve_exact

    return solve_exact(problem, opening=args.opening)


def _sphere(problem: ContactProblem, args: argparse.Namespace) -> ForceDistribution:
    """Section 5: centre of the largest inscribed sphere of the solution volume (3 contacts)."""
    from forcedist.criteria import solve_sphere

    if getattr(args, "box_ratio", None) is not None:
        raise ParameterError("--box-ratio applies to --method box only")
    return solve_sphere(problem, force_bound=getattr(args, "force_bound", None))


def _box(problem: ContactProblem, args: argparse.Namespace) -> ForceDistribution:
    """Section 5: centre of the bounding box, or of the largest box of ratio --box-ratio."""
    from forcedist.criteria import solve_box

    return solve_box(
        problem,
        ratio=getattr(args, "box_ratio", None),
        force_bound=getattr(args, "force_bound", None),
    )


SOLVE_EPILOG = """\
exit status:
  solve PROBLEM.json   0 the result is printed (feasible or not); 1 the solver failed on a
                       valid problem (one line on stderr: out of memory, internal error);
                       2 bad input or usage (one line on stderr naming the bad value).
  solve --batch FILE   0 every line has a result; 1 at least one line has an error object
                       (the other lines are answered all the same); 2 the batch could not
                       start (unreadable file, bad option). 130 on Ctrl-C in both.

input limits: 2 to 10000 contacts; numbers are JSON numbers (no strings, booleans or NaN)
with |x| <= 1e100 (normals: any length > 1e-12); no unknown keys; UTF-8; problem files of at
most 64 MiB, --batch lines of at most 16 MiB.
"""

#: Method registry of ``stanceplan solve``: name -> callable(problem, args).
METHODS: dict[str, Method] = {
    "box": _box,
    "exact": _exact,
    "incremental": _incremental,
    "sphere": _sphere,
}
DEFAULT_METHOD = "exact"


def register(subparsers) -> None:
    """Add the ``example`` and ``solve`` subcommands."""
    example = subparsers.add_parser(
        "example",
        help="reproduce the paper's example (table of Eqs. 5-25 and figures)",
        description="Reproduce Hong & Cipra's example: every printed value of Eqs. (5)-(11) "
        "and (16)-(25) beside ours, and the force space graph figures.",
    )
    example.add_argument(
        "--out",
        type=Path,
        default=Path("stanceplan-example"),
        help="directory for the figures (default ./stanceplan-example/)",
    )
    example.set_defaults(func=run_example)

    solve = subparsers.add_parser(
        "solve",
        help="solve a contact force distribution problem given as JSON",
        description="Read a problem {contacts: [...], wrench: {force, moment}} and print the "
        "force distribution as JSON on stdout (strict JSON: null for non-finite numbers).",
        epilog=SOLVE_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    solve.add_argument("problem", nargs="?", help="problem JSON file ('-' reads stdin)")
    solve.add_argument(
        "--batch",
        metavar="FILE.jsonl",
        default=None,
        help="solve one problem per line ('-' reads stdin), streamed; print one result per "
        'line, in order, each with its "line" number (a blank, bad or failed line\'s result '
        'is {"error": "...", "line": n})',
    )
    solve.add_argument(
        "--method", choices=sorted(METHODS), default=DEFAULT_METHOD, help="force solver"
    )
    solve.add_argument(
        "--opening",
        choices=list(OPENINGS),
        default="angle",
        help="open the cones in angle (Eq. 15) or in friction coefficient (default angle)",
    )
    solve.add_argument(
        "--step", type=float, default=None, help="opening step of the incremental method (0.01)"
    )
    solve.add_argument(
        "--sweep-step", type=float, default=None, help="F_C1a sweep step (default width/40)"
    )
    solve.add_argument(
        "--force-bound",
        type=float,
        default=None,
        help="bound on the free force components where a conic is unbounded "
        "(default 1000 x the load scale)",
    )
    solve.add_argument(
        "--box-ratio",
        metavar="A,B,C",
        default=None,
        help="--method box: centre of the largest inscribed box with side ratio A:B:C "
        "(F_C1a:F_C2b:F_C3g) instead of the bounding box centre",
    )
    solve.set_defaults(func=run_solve)


# -- solve --------------------------------------------------------------------------------------


#: Largest problem file ``stanceplan solve`` reads (a 10,000-contact problem is about 2 MB).
MAX_PROBLEM_BYTES = 64 * 2**20


def load_problem(path: str) -> ContactProblem:
    """Read a problem JSON file ('-' for stdin; UTF-8, a byte order mark allowed, at most
    :data:`MAX_PROBLEM_BYTES`); every failure is a ForcedistError."""
    name = "stdin" if path == "-" else path
    try:
        if path == "-":
            raw = sys.stdin.buffer.read(MAX_PROBLEM_BYTES + 1)
        else:
            with open(path, "rb") as f:
                raw = f.read(MAX_PROBLEM_BYTES + 1)
    except OSError as e:
        raise ProblemFormatError(f"cannot read {name}: {e.strerror or e}") from e
    if len(raw) > MAX_PROBLEM_BYTES:
        raise ProblemFormatError(
            f"{name} is larger than {MAX_PROBLEM_BYTES // 2**20} MiB; a problem of "
            "10,000 contacts (the most allowed) is about 2 MB"
        )
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ProblemFormatError(f"{name} is not UTF-8 text: {e.reason} at byte {e.start}") from e
    try:
        data = loads_json(text)
    except ProblemFormatError as e:
        raise ProblemFormatError(f"{name}: {e}") from e
    return ContactProblem.from_dict(data)


def run_solve(args: argparse.Namespace) -> int:
    """``stanceplan solve``: print the JSON result on stdout (exit codes: :data:`SOLVE_EPILOG`)."""
    if args.step is not None and not (args.step > 0.0 and math.isfinite(args.step)):
        raise ParameterError(f"--step must be finite and > 0, got {args.step}")
    method = METHODS.get(args.method)
    if method is None:
        raise ParameterError(f"unknown method {args.method!r}; choose from {sorted(METHODS)}")
    if args.batch is not None:
        if args.problem is not None:
            raise ParameterError("give either PROBLEM.json or --batch FILE.jsonl, not both")
        return _run_batch(args, method)
    if args.problem is None:
        raise ParameterError("missing PROBLEM.json (or --batch FILE.jsonl)")
    problem = load_problem(args.problem)
    try:
        with _float_warnings(args):
            result = method(problem, args)
    except StanceplanError:
        raise
    except Exception as e:  # a failure on a valid problem: one line, exit 1 (traceback with -v)
        line = _failure(e, problem.num_contacts)
        print(f"stanceplan solve: error: {line}", file=sys.stderr)
        return 1
    print(json.dumps(result.to_dict(), indent=2, allow_nan=False))
    return 0


def _float_warnings(args: argparse.Namespace):
    """numpy's floating-point warnings (overflow in a rejected trial step, ...) are not printed
    on stderr, whose lines are the command's messages; with ``-v`` they are."""
    return np.errstate(all="warn" if getattr(args, "verbose", False) else "ignore")


def _failure(e: Exception, num_contacts: int) -> str:
    """The one-line message of an unexpected solver failure (the traceback is logged)."""
    _log.info("solver failure", exc_info=e)
    if isinstance(e, MemoryError):
        return f"out of memory while solving a problem of {num_contacts} contacts"
    return f"internal error: {type(e).__name__}: {e} (run with -v for the traceback)"


def _run_batch(args: argparse.Namespace, method: Method) -> int:
    """``--batch``: one JSON problem per line in, one JSON result per line out, in order
    (:mod:`forcedist.jsonl`: streamed, the exact method vectorised per chunk and contact count).

    Exit status 0 when every line got a result, 1 when some line got an error object.
    """
    from forcedist.jsonl import exact_rows, solve_stream

    def solve_one(record):
        return method(ContactProblem.from_record(record), args).to_dict()

    def solve_group(records):
        return exact_rows(records, args.opening)

    path = args.batch
    try:
        source = sys.stdin.buffer if path == "-" else open(path, "rb")  # noqa: SIM115
    except OSError as e:
        raise ProblemFormatError(f"cannot read {path}: {e.strerror or e}") from e
    try:
        size = os.fstat(source.fileno()).st_size if path != "-" else 0
    except (OSError, ValueError, io.UnsupportedOperation):  # e.g. a stream without a descriptor
        size = 0
    name = "stdin" if path == "-" else Path(path).name
    try:
        with progress_task(f"solving {name}", unit="lines") as task:

            def progress(lines: int, done: int) -> None:
                task.update(lines, detail=f"{100 * done / size:.0f}% of the input" if size else "")

            with _float_warnings(args):
                summary = solve_stream(
                    source,
                    sys.stdout,
                    solve_one,
                    solve_group if args.method == "exact" else None,
                    progress=progress,
                )
    except BrokenPipeError:  # the reader of stdout went away: planner.cli.main handles it
        raise
    except OSError as e:
        raise ProblemFormatError(f"cannot read {path}: {e.strerror or e}") from e
    finally:
        if source is not sys.stdin.buffer:
            source.close()
    _log.info(
        "solve --batch: %d lines (%d errors, %d vectorised) in %.2f s; CPU: parse %.2f s, "
        "solve %.2f s, serialise %.2f s",
        summary.lines,
        summary.errors,
        summary.grouped,
        summary.wall_seconds,
        summary.parse_seconds,
        summary.solve_seconds,
        summary.write_seconds,
    )
    return 1 if summary.errors else 0


# -- example ------------------------------------------------------------------------------------


def run_example(args: argparse.Namespace) -> int:
    """``stanceplan example``: the table of paper values and the figures."""
    from rich.console import Console
    from rich.table import Table

    from forcedist.paper_example import (
        FIG8_SWEEP_VALUE,
        PAPER_OPENING,
        PAPER_STEP,
        compare_with_paper,
        paper_problem,
        paper_solution,
    )

    console = Console(width=max(100, Console().width), highlight=False, soft_wrap=True)
    problem = paper_problem()
    solution = paper_solution(problem)
    rows = compare_with_paper(problem, solution)
    table = Table(
        title="Hong & Cipra (2006) example: paper vs stanceplan "
        f"(incremental, opening={PAPER_OPENING}, step={PAPER_STEP})"
    )
    for column, justify in (
        ("equation", "left"),
        ("quantity", "left"),
        ("paper", "right"),
        ("ours", "right"),
        ("difference", "right"),
        ("tolerance", "right"),
        ("", "center"),
    ):
        table.add_column(column, justify=justify)
    failures = 0
    for row in rows:
        failures += not row.ok
        table.add_row(
            row.equation,
            row.name,
            f"{row.paper:.3f}",
            f"{row.ours:.4f}",
            f"{row.difference:+.4f}",
            f"{row.tolerance:g}",
            "[green]ok[/green]" if row.ok else "[red]OFF[/red]",
        )
    console.print(table)
    _print_solution(console, "incremental", problem, solution)
    _example_exact_section(console, problem, solution)
    written = _example_figures(args.out, problem, solution, FIG8_SWEEP_VALUE)
    console.print(
        f"figures written to {args.out}/: " + ", ".join(sorted({p.stem for p in written}))
    )
    if failures:
        console.print(f"[red]{failures} value(s) outside their tolerance[/red]")
        return 1
    console.print(f"all {len(rows)} paper values reproduced within their tolerances")
    return 0


def _print_solution(console, label: str, problem: ContactProblem, solution) -> None:
    if not solution.feasible:
        console.print(f"{label}: no solution")
        return
    residual = float(np.abs(problem.residual(solution.forces)).max())
    mu_star = np.round(solution.mu_star, 4).tolist()
    console.print(
        f"{label}: s* = {solution.opening_scale:.4f}, mu* = {mu_star}, "
        f"margins = {np.round(solution.margins, 4).tolist()}, equilibrium residual = {residual:.1e}"
    )


def _example_exact_section(console, problem: ContactProblem, incremental) -> None:
    """The agreed hook: show forcedist.exact.solve_exact's result when it exists."""
    try:
        from forcedist.exact import solve_exact  # type: ignore[attr-defined]
    except ImportError:
        return
    from forcedist.paper_example import PAPER_OPENING

    exact = solve_exact(problem, opening=PAPER_OPENING)
    _print_solution(console, "exact", problem, exact)
    if exact.feasible and incremental.feasible:
        gain = np.asarray(exact.margins) - np.asarray(incremental.margins)
        console.print(
            "exact margin improvement over incremental: "
            f"{np.round(gain, 4).tolist()} (min margin {float(np.min(incremental.margins)):.4f} "
            f"-> {float(np.min(exact.margins)):.4f})"
        )


def _example_figures(out: Path, problem: ContactProblem, solution, fig8_value: float) -> list[Path]:
    from forcedist.figures import force_space_graph, save_figure, solution_volume
    from forcedist.solution_space import SolutionSpace

    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ParameterError(f"cannot create the output directory {out}: {e.strerror or e}") from e
    real = SolutionSpace(problem)
    written: list[Path] = []
    # builders, so that each figure is drawn and saved in turn with its progress reported
    figures = {
        "fig2_force_space_graph": lambda: force_space_graph(
            real, title="Fig. 2: force space graph (real cones, Eqs. 9-11)"
        ),
        "fig6_solution_volume": lambda: solution_volume(
            real, solution, title="Fig. 6: solution volume (real cones)"
        ),
    }
    if solution.feasible:
        star = SolutionSpace(problem, solution.mu_star)
        sweep_value = solution.extras["sweep_value"]
        figures.update(
            {
                "fig3_valid_solution": lambda: force_space_graph(
                    real, solution, title="Fig. 3(a): a valid solution on the force space graph"
                ),
                "fig7_sweep_interval": lambda: force_space_graph(
                    star,
                    show_interval=True,
                    reference=real,
                    title="Fig. 7: the interval of F_C1a (Eq. 20) from E*_C1 and E*_C2",
                ),
                "fig8_parallelogram": lambda: force_space_graph(
                    star,
                    sweep_value=fig8_value,
                    show_interval=True,
                    title=f"Fig. 8: the (F_C2b, F_C3g) range at F_C1a = {fig8_value}",
                ),
                "fig9_first_intersection": lambda: force_space_graph(
                    star,
                    sweep_value=sweep_value,
                    title=f"Fig. 9: first intersection at F_C1a = {sweep_value:.3f}",
                ),
                "fig10_optimal_solution": lambda: force_space_graph(
                    star,
                    solution,
                    reference=real,
                    title="Fig. 10: the optimal solution (margin against slip)",
                ),
            }
        )
    for name, build in track(figures.items(), "drawing the paper's figures", unit="figures"):
        written.extend(save_figure(build(), out / name))
    _log.info("wrote %d files to %s", len(written), out)
    return written
