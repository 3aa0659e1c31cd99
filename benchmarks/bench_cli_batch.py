"""Benchmark of ``stanceplan solve --batch`` end to end: the command line as a user runs it.

Input: JSON Lines files of the **hard** stance family (``stance_families.hard``: normals tilted
up to 1.2 rad, mu 0.15-0.9, priorities in {1, 2, 3}, loads near the support polygon, about half
with no solution): 100,000 three-contact lines (``--quick``: 10,000), the same stances' first
tenth as a second file (memory must not grow with the file), and a mixed file of 3-, 4- and
6-contact lines (80 / 15 / 5 %; 2,000 lines, ``--quick`` 500).

Each file goes through ``python -m planner -v solve --batch FILE`` in a child process (stdout to
a file; single-threaded BLAS). Measured: wall time (lines/s), the child's peak resident memory
(``os.wait4``'s ``ru_maxrss``), and where its CPU time went (parse / solve / serialise, from the
command's own ``-v`` summary line). The output is checked: one line per input line, in order;
on a sample of the same stances, beside the CLI, a cvxpy + Clarabel bisection per stance
(``bench_forcedist.cvxpy_bisection``: to 1e-6) gives the baseline time (mean and median per
stance) and the ratio (cvxpy mean per stance / CLI wall time per line); its verdicts and s*
are compared with the CLI's lines. The per-line path of the previous ``--batch`` (one
``solve_exact`` per line, everything in memory) is timed on a sample of the three-contact file
and of the mixed file for the two "before" rows (the mixed one shows what grouping the k >= 4
lines into vectorised interior calls, :func:`forcedist.jsonl.interior_rows`, gains).

Usage: ``python benchmarks/bench_cli_batch.py [--quick]`` (about 2 minutes; ``--quick`` ~30 s).
"""

from __future__ import annotations

import json
import os
import re
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np
from bench_forcedist import cvxpy_bisection, machine_speed
from stance_families import hard

from forcedist.exact import solve_exact
from forcedist.problem import ContactProblem

ROOT = Path(__file__).resolve().parent.parent


class CliRun(NamedTuple):
    lines: int
    wall: float
    peak_mb: float
    parse: float
    solve: float
    serialise: float
    vectorised: int
    errors: int


class JsonlInput(NamedTuple):
    """A JSON Lines file of stances: line j (0-based) holds stance ``order[j]`` of the
    concatenation of ``families`` (a list of stance_families.Stances)."""

    path: Path
    families: list
    order: np.ndarray

    def __len__(self) -> int:
        return len(self.order)

    def problem(self, line: int) -> dict:
        """The problem of line ``line`` (0-based) as the JSON object written."""
        index = int(self.order[line])
        for s in self.families:
            if index < len(s):
                return _problem(s, index)
            index -= len(s)
        raise IndexError(line)


def _problem(s, i: int) -> dict:
    contacts = [
        {
            "position": s.positions[i, j].tolist(),
            "normal": s.normals[i, j].tolist(),
            "mu": float(s.mu[i, j]),
            "priority": float(s.priorities[i, j]),
        }
        for j in range(s.mu.shape[1])
    ]
    return {
        "contacts": contacts,
        "wrench": {"force": s.force[i].tolist(), "moment": s.moment[i].tolist()},
    }


def write_jsonl(path: Path, families: list, order: np.ndarray | None = None) -> JsonlInput:
    """Write the stances as one problem per line (streamed: nothing is kept but the arrays)."""
    total = sum(len(s) for s in families)
    data = JsonlInput(path, families, np.arange(total) if order is None else np.asarray(order))
    with path.open("w") as f:
        for line in range(total):
            f.write(json.dumps(data.problem(line)))
            f.write("\n")
    return data


_SUMMARY = re.compile(
    r"solve --batch: (\d+) lines \((\d+) errors, (\d+) vectorised\) in ([\d.]+) s; CPU: parse "
    r"([\d.]+) s, solve ([\d.]+) s, serialise ([\d.]+) s"
)


def run_cli(path: Path, out: Path) -> CliRun:
    """``python -m planner -v solve --batch path > out`` in a child; its wall time, peak RSS
    and the time split of its summary line.

    The child is started by ``os.posix_spawn`` (no fork of this process: a forked child's peak
    RSS would count this process's pages from before the exec)."""
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    err = out.parent / (out.name + ".err")
    flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC
    start = time.perf_counter()
    pid = os.posix_spawn(
        sys.executable,
        [sys.executable, "-m", "planner", "-v", "solve", "--batch", str(path)],
        env,
        file_actions=[
            (os.POSIX_SPAWN_OPEN, 1, str(out), flags, 0o644),
            (os.POSIX_SPAWN_OPEN, 2, str(err), flags, 0o644),
        ],
    )
    _, status, usage = os.wait4(pid, 0)
    wall = time.perf_counter() - start
    code = os.waitstatus_to_exitcode(status)
    log = err.read_text(errors="replace")
    if code not in (0, 1):
        raise RuntimeError(f"solve --batch exited {code}: {log[-2000:]}")
    match = _SUMMARY.search(log)
    if match is None:
        raise RuntimeError(f"no summary line in the log: {log[-2000:]}")
    lines, errors, vectorised = (int(match.group(i)) for i in (1, 2, 3))
    parse, solve, serialise = (float(match.group(i)) for i in (5, 6, 7))
    return CliRun(lines, wall, usage.ru_maxrss / 1024, parse, solve, serialise, vectorised, errors)


def check_output(out: Path, n: int, sample: set[int]) -> tuple[int, dict[int, dict]]:
    """Read the output (strict JSON, n lines numbered 1..n in order, else an error); returns
    the number of feasible lines and the rows of the lines in ``sample`` (0-based)."""

    def refuse(token):
        raise ValueError(f"non-standard JSON token {token}")

    feasible, rows, count = 0, {}, 0
    with out.open() as f:
        for j, line in enumerate(f):
            row = json.loads(line, parse_constant=refuse)
            if row["line"] != j + 1:
                raise RuntimeError(f"{out}: line {j + 1} is numbered {row['line']}")
            feasible += bool(row.get("feasible"))
            if j in sample:
                rows[j] = row
            count += 1
    if count != n:
        raise RuntimeError(f"{out}: {count} output lines for {n} input lines")
    return feasible, rows


def baseline(data: JsonlInput, rows: dict[int, dict]):
    """cvxpy + Clarabel per stance on the sampled lines: times (s), and how many verdicts and
    s* (to 1e-5) agree with the CLI's rows."""
    by_k: dict[int, object] = {}
    times, agree = [], 0
    for line, row in rows.items():
        problem = ContactProblem.from_dict(data.problem(line))
        k = problem.num_contacts
        if k not in by_k:
            by_k[k] = cvxpy_bisection(k)
            by_k[k](problem)  # compile the cvxpy problem once, outside the timing
        start = time.perf_counter()
        s = by_k[k](problem)
        times.append(time.perf_counter() - start)
        if "error" in row:
            continue
        if np.isnan(s):
            agree += not row["feasible"]
        elif row["feasible"] and row["opening_scale"] is not None:
            agree += abs(row["opening_scale"] - s) <= 1e-5
    return np.array(times), agree


def per_line_before(data: JsonlInput, sample: np.ndarray) -> float:
    """Mean seconds per line of the previous --batch: json per line, from_dict, solve_exact,
    to_dict, json.dumps (sequential, one stance at a time)."""
    texts = [json.dumps(data.problem(int(i))) for i in sample]
    start = time.perf_counter()
    for text in texts:
        result = solve_exact(ContactProblem.from_dict(json.loads(text)))
        json.dumps(result.to_dict())
    return (time.perf_counter() - start) / len(texts)


def main(argv: list[str]) -> int:
    quick = "--quick" in argv
    n3 = 10_000 if quick else 100_000
    n_mixed = 500 if quick else 2_000
    n_sample = 20 if quick else 60
    rng = np.random.default_rng(0)
    speed_before = machine_speed()
    table = []
    with tempfile.TemporaryDirectory(prefix="bench_cli_batch_") as tmp:
        tmp = Path(tmp)
        start = time.perf_counter()
        family3 = hard(n3, 3, seed=1)
        big = write_jsonl(tmp / "hard3.jsonl", [family3])
        small = write_jsonl(tmp / "hard3_tenth.jsonl", [family3.take(np.arange(n3 // 10))])
        counts = {3: int(0.8 * n_mixed), 4: int(0.15 * n_mixed)}
        counts[6] = n_mixed - counts[3] - counts[4]
        families = [hard(n, k, seed=10 + k) for k, n in counts.items()]
        mixed = write_jsonl(tmp / "hard_mixed.jsonl", families, rng.permutation(n_mixed))
        t_write = time.perf_counter() - start
        for label, data in (
            (f"hard, 3 contacts, {n3:,} lines", big),
            (f"hard, 3 contacts, {n3 // 10:,} lines (its first tenth)", small),
            (f"hard, mixed 3/4/6 contacts (80/15/5%), {n_mixed:,} lines", mixed),
        ):
            out = tmp / (data.path.stem + ".out")
            run = run_cli(data.path, out)
            sample = rng.choice(len(data), size=min(n_sample, len(data)), replace=False)
            feasible, rows = check_output(out, len(data), {int(i) for i in sample})
            times, agree = baseline(data, rows)
            table.append((label, run, feasible, times, agree, len(rows)))
        n_before = min(n_sample * 5, n3)
        before = per_line_before(big, rng.choice(n3, size=n_before, replace=False))
        n_before_mixed = min(n_sample * 5, n_mixed)
        before_mixed = per_line_before(
            mixed, rng.choice(n_mixed, size=n_before_mixed, replace=False)
        )
    speed_after = machine_speed()

    print(
        f"Input written in {t_write:.1f} s. Machine speed (ms for 1e6 float additions, lower is "
        f"faster): {speed_before:.0f} before, {speed_after:.0f} after."
    )
    print()
    print(
        "| input (solve --batch FILE, child process) | lines | wall s | lines/s | us/line | "
        "peak RSS MB | CPU parse / solve / serialise s | vectorised | feasible | "
        "cvxpy+Clarabel per stance, mean (median) ms, sample | ratio (cvxpy mean / CLI per line) "
        "| verdicts and s* agree |"
    )
    print("|---|---:|---:|---:|---:|---:|---|---:|---:|---|---:|---:|")
    for label, run, feasible, times, agree, n_rows in table:
        per_line = run.wall / run.lines
        print(
            f"| {label} | {run.lines:,} | {run.wall:.1f} | {run.lines / run.wall:,.0f} | "
            f"{per_line * 1e6:,.0f} | {run.peak_mb:.0f} | {run.parse:.1f} / {run.solve:.1f} / "
            f"{run.serialise:.1f} | {run.vectorised:,} | {feasible:,} | "
            f"{times.mean() * 1e3:.1f} ({np.median(times) * 1e3:.1f}), {n_rows} | "
            f"{times.mean() / per_line:,.0f}x | {agree}/{n_rows} |"
        )
    print(
        f"| before: one solve_exact per line (the previous --batch's path, in-process, "
        f"{n_before} lines of the first file) | - | - | {1 / before:,.0f} | "
        f"{before * 1e6:,.0f} | - | - | - | - | - | - | - |"
    )
    print(
        f"| before: one solve_exact per line, in-process, {n_before_mixed} lines of the mixed "
        f"file | - | - | {1 / before_mixed:,.0f} | {before_mixed * 1e6:,.0f} | - | - | - | - | - "
        "| - | - |"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
