"""Start-up time of the ``stanceplan`` command line: how long a user waits for a light command.

Each command is started as a fresh process (``python -m planner ...``, which is what the
``stanceplan`` console script runs), ``--runs`` times, round-robin so that a busy spell of the
machine hits every command alike; the table gives the median, the interquartile range and the
extremes of the wall-clock time from ``Popen`` to exit, and the median CPU time (user +
system, ``os.wait4``) of the process, which a busy machine inflates much less. Compared: the
interpreter alone (``python -c pass``), numpy's import (the floor of every command: forcedist
is numpy), the heavy modules a command that loads a scenario needs (trimesh, Pinocchio, OMPL),
and the light commands ``stanceplan --help`` and ``stanceplan solve one.json`` (the paper's
problem), which must stay under 1 s.

``--code DIR`` measures another checkout instead of this one (e.g. an older commit, to compare
before and after on the same machine, interleaved: ``--code DIR --code .``).

Usage: ``python benchmarks/bench_startup.py [--runs N] [--code DIR ...]``
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _problem_file(folder: Path) -> Path:
    sys.path.insert(0, str(ROOT))
    from forcedist.paper_example import paper_problem

    data = paper_problem().to_dict()
    for contact in data["contacts"]:
        contact.pop("name", None)
    path = folder / "one.json"
    path.write_text(json.dumps(data))
    return path


def _cases(problem: Path) -> list[tuple[str, list[str], bool]]:
    """(label, arguments after the interpreter, uses the checkout)."""
    return [
        ("python -c pass (the interpreter alone)", ["-c", "pass"], False),
        ("python -c 'import numpy' (floor of every command)", ["-c", "import numpy"], False),
        (
            "import trimesh, pinocchio, ompl (what a scenario command loads)",
            ["-c", "import trimesh, pinocchio, ompl"],
            False,
        ),
        ("stanceplan --help", ["-m", "planner", "--help"], True),
        (
            "stanceplan solve one.json (paper's problem)",
            ["-m", "planner", "solve", str(problem)],
            True,
        ),
    ]


def _run_once(args: list[str], env: dict[str, str], cwd: Path) -> tuple[float, float]:
    """(wall-clock s, CPU s = user + system of the child) of one run."""
    start = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, *args], cwd=cwd, env=env, stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )  # fmt: skip
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    seconds = time.perf_counter() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    proc.stderr.close()
    if proc.returncode != 0:
        raise SystemExit(f"{args} failed ({proc.returncode}): {err.decode()[-500:]}")
    return seconds, usage.ru_utime + usage.ru_stime


def _quartiles(values: list[float]) -> tuple[float, float]:
    q = statistics.quantiles(values, n=4, method="inclusive")
    return q[0], q[2]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=15, help="runs per command (15)")
    parser.add_argument(
        "--code",
        action="append",
        metavar="DIR",
        help="checkout to measure (repeatable; default: this one)",
    )
    args = parser.parse_args(argv)
    if args.runs < 2:
        parser.error("--runs must be >= 2")
    codes = [Path(c).resolve() for c in (args.code or [str(ROOT)])]
    with tempfile.TemporaryDirectory(prefix="stanceplan-startup-") as tmp:
        folder = Path(tmp)
        problem = _problem_file(folder)
        jobs = []  # (label, args, env)
        for i, code in enumerate(codes):
            env = dict(os.environ, PYTHONPATH=str(code), STANCEPLAN_PROGRESS="off")
            for label, case_args, uses_code in _cases(problem):
                if not uses_code and i > 0:
                    continue
                name = f"{label} [{code.name}]" if uses_code and len(codes) > 1 else label
                jobs.append((name, case_args, env))
        for _, case_args, env in jobs:  # warm the file cache once
            _run_once(case_args, env, folder)
        load_before = os.getloadavg()[0]
        times: dict[str, list[float]] = {name: [] for name, _, _ in jobs}
        cpu: dict[str, list[float]] = {name: [] for name, _, _ in jobs}
        for _ in range(args.runs):
            for name, case_args, env in jobs:
                wall, used = _run_once(case_args, env, folder)
                times[name].append(wall)
                cpu[name].append(used)
        load_after = os.getloadavg()[0]
    print(
        f"Start-up of the command line: {args.runs} runs per command, round-robin; wall clock "
        "from process start to exit, and the CPU time (user + system) the process used, which "
        f"a busy machine inflates less; {os.cpu_count()} cores, load average "
        f"{load_before:.1f} before and {load_after:.1f} after."
    )
    print()
    print("| command | median wall s | IQR wall s | min - max wall s | median CPU s | runs |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, values in times.items():
        lo, hi = _quartiles(values)
        print(
            f"| {name} | {statistics.median(values):.2f} | {lo:.2f} - {hi:.2f} | "
            f"{min(values):.2f} - {max(values):.2f} | {statistics.median(cpu[name]):.2f} | "
            f"{len(values)} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
