"""The README's commands, run as a new user runs them: exit status, wall and CPU time, output.

Each command is started once as a fresh process (``python -m planner ...``, what the
``stanceplan`` console script runs) in an empty folder, so outputs go to the default
``./stanceplan-out/`` and print as the README shows them; the robot mesh cache
(``$STANCEPLAN_CACHE_DIR``) starts empty, so the first ``plan`` pays for the mesh simplification
and the second shows the cached case (also for go1, whose URDF meshes have 678,000 faces).
Progress goes to stderr as lines (``STANCEPLAN_PROGRESS=lines``), read for the time of the
"writing plan.html" step and shown only for a failed command.

Printed: one table (command, exit status, wall-clock s, CPU s = user + system of the process
from ``os.wait4``, the seconds of its "writing plan.html" step, files written with their sizes,
the machine's 1-minute load average when the command started), then each command's standard
output verbatim in a ``console`` fence headed by the command line (the long table of
``example`` abbreviated, with the count of the lines left out). ``benchmarks/readme_tables.py``
copies the table and the fences into the README (``<!-- bench:commands:1 -->``,
``<!-- bench:commands:code:K -->``), so every output and timing the README shows for these
commands comes from one run on the machine it names.

Usage: ``python benchmarks/bench_commands.py [--list]``
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Command:
    """One README command: what the user types and the ``python -m planner`` arguments."""

    shown: str
    args: tuple[str, ...]
    note: str = ""
    #: show only the first and the last lines of its output (head, tail), saying how many
    #: lines were left out; None = all of it
    abbreviate: tuple[int, int] | None = None
    #: exit status the README promises for it (a failed plan is exit 1)
    expect: int = 0


COMMANDS = (
    Command("stanceplan plan", ("plan",)),
    Command("stanceplan plan", ("plan",), "again: the robot's meshes cached"),
    Command("stanceplan plan rough --out rough/", ("plan", "rough", "--out", "rough")),
    Command("stanceplan scenarios", ("scenarios",)),
    Command("stanceplan robots", ("robots",)),
    Command("stanceplan example --out figures/", ("example", "--out", "figures"), "", (7, 6)),
    Command(
        "stanceplan score incline --swing LF --out score-incline/",
        ("score", "incline", "--swing", "LF", "--out", "score-incline"),
    ),
    Command(
        "stanceplan plan strict-incline.toml --out strict/",
        ("plan", "strict-incline.toml", "--out", "strict"),
        "the incline with margin_threshold = 0.5",
        expect=1,
    ),
    Command(
        "stanceplan plan --goal-displacement 0.3,0,0.4 --max-expansions 12 --out budget/",
        ("plan", "--goal-displacement", "0.3,0,0.4", "--max-expansions", "12", "--out", "budget"),
        "flat, a goal 0.4 m up in the air",
        expect=1,
    ),
    Command(
        "stanceplan plan --robot go1 --out go1/",
        ("plan", "--robot", "go1", "--out", "go1"),
        "go1's 678,000 faces of meshes, cache empty",
    ),
    Command(
        "stanceplan plan --robot go1 --out go1/",
        ("plan", "--robot", "go1", "--out", "go1"),
        "again: go1's meshes cached",
    ),
)

#: the progress line of a completed step (``STANCEPLAN_PROGRESS=lines``)
_DONE = re.compile(r"^stanceplan: (?P<step>[^:]+): .*done in (?P<seconds>[\d.]+) s$", re.MULTILINE)


@dataclass(frozen=True)
class Outcome:
    """One command's run: exit status, wall-clock s, CPU s, stdout, stderr, load at start."""

    status: int
    wall: float
    cpu: float
    stdout: str
    stderr: str
    load: float


def run(command: Command, folder: Path, env: dict[str, str]) -> Outcome:
    """Run ``command`` in ``folder`` and measure it (the child's CPU time via ``os.wait4``)."""
    load = os.getloadavg()[0]
    start = time.perf_counter()
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "planner", *command.args],
            cwd=folder, env=env, stdout=out, stderr=err, stdin=subprocess.DEVNULL,
        )  # fmt: skip
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - start
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read().decode(), err.read().decode()
    return Outcome(proc.returncode, wall, usage.ru_utime + usage.ru_stime, stdout, stderr, load)


def _shown(stdout: str, abbreviate: tuple[int, int] | None) -> str:
    """``stdout`` as shown: all of it, or its first and last lines with a count between."""
    lines = stdout.rstrip("\n").splitlines()
    if abbreviate is None or sum(abbreviate) >= len(lines):
        return "\n".join(lines)
    head, tail = abbreviate
    hidden = len(lines) - head - tail
    return "\n".join([*lines[:head], f"... ({hidden} more lines)", *lines[-tail:]])


def step_seconds(stderr: str, step: str) -> float | None:
    """How long the progress step ``step`` took (its "done in" line on ``stderr``), or None."""
    for match in _DONE.finditer(stderr):
        if match.group("step") == step:
            return float(match.group("seconds"))
    return None


def _size(path: Path) -> str:
    size = path.stat().st_size
    return f"{size / 1e6:.2f} MB" if size >= 1e5 else f"{size / 1e3:.0f} kB"


def _new_files(folder: Path, before: dict[Path, float]) -> list[str]:
    found = []
    for path in sorted(folder.rglob("*")):
        if path.is_file() and before.get(path) != path.stat().st_mtime_ns:
            found.append(path)
    if len(found) > 4:  # a folder of figures: one entry
        parents = sorted({p.parent.relative_to(folder).as_posix() for p in found})
        total = sum(p.stat().st_size for p in found) / 1e6
        return [f"{len(found)} files in {', '.join(parents)}/ ({total:.2f} MB)"]
    return [f"{p.relative_to(folder).as_posix()} ({_size(p)})" for p in found]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--list", action="store_true", help="list the commands and stop")
    args = parser.parse_args(argv)
    if args.list:
        print("\n".join(c.shown for c in COMMANDS))
        return 0
    rows, outputs = [], []
    failed = False
    with tempfile.TemporaryDirectory(prefix="stanceplan-commands-") as tmp:
        folder = Path(tmp) / "work"
        folder.mkdir()
        # a user's own scenario file: the shipped incline with a margin threshold above its
        # start stance's margin (0.334), so the plan fails at the start (exit 1)
        incline = (ROOT / "scenarios" / "data" / "incline.toml").read_text()
        (folder / "strict-incline.toml").write_text(
            re.sub(r"(?m)^margin_threshold = .*$", "margin_threshold = 0.5", incline)
        )
        env = dict(
            os.environ,
            PYTHONPATH=os.pathsep.join(
                p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p
            ),
            STANCEPLAN_PROGRESS="lines",  # on stderr: the steps' times, not shown
            STANCEPLAN_PROGRESS_DELAY="0",
            STANCEPLAN_PROGRESS_INTERVAL="3600",
            STANCEPLAN_CACHE_DIR=str(Path(tmp) / "cache"),
            COLUMNS="120",
        )
        for command in COMMANDS:
            before = {p: p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()}
            outcome = run(command, folder, env)
            files = _new_files(folder, before)
            note = f" ({command.note})" if command.note else ""
            html = step_seconds(outcome.stderr, "writing plan.html")
            rows.append(
                f"| `{command.shown}`{note} | {outcome.status} | {outcome.wall:.1f} | "
                f"{outcome.cpu:.1f} | {'-' if html is None else f'{html:.1f}'} | "
                f"{', '.join(files) or '-'} | {outcome.load:.1f} |"
            )
            outputs.append((command, outcome))
            if outcome.status != command.expect:
                failed = True
    load = os.getloadavg()[0]
    print(
        "The README's commands, each once in a fresh process in an empty folder (outputs in "
        f"./stanceplan-out/ unless --out), robot mesh cache empty at the start; {os.cpu_count()} "
        f"cores, load average (1 min) {load:.1f} at the end."
    )
    print()
    print("| command | exit | wall s | CPU s | plan.html written in s | wrote | load at start |")
    print("|---|---:|---:|---:|---:|---|---:|")
    print("\n".join(rows))
    for command, outcome in outputs:
        print()
        print("```console")
        print(f"$ {command.shown}" + (f"    # {command.note}" if command.note else ""))
        print(_shown(outcome.stdout, command.abbreviate))
        if outcome.status != 0:  # its messages, without the progress lines
            print(
                "\n".join(
                    line
                    for line in outcome.stderr.splitlines()
                    if not line.startswith("stanceplan: ")
                )
            )
            print(f"(exit {outcome.status})")
        print("```")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
