"""Run every benchmark of stanceplan and print their tables.

Each ``benchmarks/bench_*.py`` is a script that prints its own tables (median, spread, what was
compared, on which input). They run one after another in fresh interpreters, single-threaded
BLAS. With ``--save`` each script's output is also written to ``benchmarks/results/<name>.txt``
and the machine to ``benchmarks/results/machine.json``, with one record per benchmark: when it
ran (UTC), on which commit, for how long, and the machine's load average (1 min) before and
after it (the machine may be shared: a run at load 3 on 2 cores is not a quiet run). Saving a
subset keeps the other benchmarks' stored outputs and records. ``benchmarks/readme_tables.py``
then copies the tables into the README and names the machine and the loads.

Usage: ``python benchmarks/run_all.py [NAME ...] [--save] [--args NAME=ARGUMENTS] [--list]``
(names without ``bench_`` and ``.py``; default: all; ``--args 'plan=--shipped'`` passes
arguments to one benchmark, recorded with its output). Needs the ``bench`` extra
(``pip install -e ".[bench]"``).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"


def benchmark_names() -> list[str]:
    """Names of the benchmark scripts (``bench_<name>.py``), sorted."""
    return sorted(p.stem.removeprefix("bench_") for p in HERE.glob("bench_*.py"))


def machine() -> dict[str, object]:
    """What the numbers were measured on: CPU model, cores, memory, OS, Python."""
    model = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    memory = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                memory = round(int(line.split()[1]) / 1024**2, 1)
                break
    except OSError:
        pass
    return {
        "cpu": model,
        "cores": os.cpu_count(),
        "memory_gb": memory,
        "os": f"{platform.system()} {platform.release()}",
        "python": platform.python_version(),
    }


def commit() -> str:
    """The checkout's commit (short hash, ``+dirty`` with uncommitted changes), or "unknown"."""
    try:
        head = subprocess.run(
            ["git", "-C", str(HERE.parent), "rev-parse", "--short", "HEAD"],
            capture_output=True, text=True, check=True,
        ).stdout.strip()  # fmt: skip
        dirty = subprocess.run(
            ["git", "-C", str(HERE.parent), "status", "--porcelain", "--untracked-files=no",
             "--", ".", ":!benchmarks/results"],
            capture_output=True, text=True, check=True,
        ).stdout.strip()  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def _load() -> float:
    return round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else float("nan")


def _save_record(name: str, record: dict[str, object]) -> None:
    """Store the machine (fields of ``machine()``) and ``record`` as ``runs[name]``, keeping
    the records of the benchmarks not run this time."""
    path = RESULTS / "machine.json"
    try:
        stored = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        stored = {}
    runs = stored.get("runs", {}) if isinstance(stored.get("runs"), dict) else {}
    runs[name] = record
    data = {**machine(), "runs": dict(sorted(runs.items()))}
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    os.replace(tmp, path)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="run_all.py",
        description="Run the stanceplan benchmarks (benchmarks/bench_*.py) one after another "
        "in fresh interpreters with single-threaded BLAS, and print their tables.",
        epilog=f"benchmarks: {', '.join(benchmark_names())}",
    )
    parser.add_argument(
        "names",
        nargs="*",
        metavar="NAME",
        help="benchmarks to run (without bench_ and .py; default: all)",
    )
    parser.add_argument(
        "--save",
        action="store_true",
        help=f"also write each output to {RESULTS.relative_to(HERE.parent)}/<name>.txt and the "
        "machine to machine.json (for benchmarks/readme_tables.py)",
    )
    parser.add_argument(
        "--args",
        action="append",
        default=[],
        metavar="NAME=ARGUMENTS",
        help="arguments for one benchmark, e.g. --args 'plan=--shipped' (repeatable; stored "
        "with its record and named in the README's machine line)",
    )
    parser.add_argument("--list", action="store_true", help="list the benchmarks and stop")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    names = benchmark_names()
    if args.list:
        print("\n".join(names))
        return 0
    wanted = [n.removeprefix("bench_").removesuffix(".py") for n in args.names] or names
    unknown = [n for n in wanted if n not in names]
    if unknown:
        parser.error(f"unknown benchmark(s): {', '.join(unknown)}; known: {', '.join(names)}")
    extra: dict[str, list[str]] = {}
    for item in args.args:
        name, sep, arguments = item.partition("=")
        name = name.removeprefix("bench_").removesuffix(".py")
        if not sep or name not in names:
            parser.error(f"--args takes NAME=ARGUMENTS with NAME one of {', '.join(names)}; "
                         f"got {item!r}")  # fmt: skip
        extra[name] = shlex.split(arguments)
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    env["PYTHONPATH"] = os.pathsep.join(
        p for p in (str(HERE.parent), os.environ.get("PYTHONPATH", "")) if p
    )
    env.setdefault("STANCEPLAN_PROGRESS", "off")
    if args.save:
        RESULTS.mkdir(exist_ok=True)
    status = 0
    for name in wanted:
        script = HERE / f"bench_{name}.py"
        load_before = _load()
        revision = commit()  # per benchmark: the checkout may move between them
        started = datetime.datetime.now(datetime.UTC)
        shown = shlex.join([script.name, *extra.get(name, [])])
        print(f"\n=== {shown} (load average {load_before}) ===", flush=True)
        start = time.perf_counter()
        lines = []
        with subprocess.Popen(
            [sys.executable, str(script), *extra.get(name, [])],
            env=env,
            stdout=subprocess.PIPE,
            text=True,
        ) as proc:
            try:
                for line in proc.stdout:  # shown as it comes, kept for --save
                    sys.stdout.write(line)
                    sys.stdout.flush()
                    lines.append(line)
            except KeyboardInterrupt:  # Ctrl-C: the benchmark gets it too; nothing is saved
                proc.wait()
                print(f"run_all.py: interrupted during {script.name}; its output not saved",
                      file=sys.stderr)  # fmt: skip
                return 130
        seconds = time.perf_counter() - start
        load_after = _load()
        print(
            f"--- {script.name}: {seconds:.1f} s, exit {proc.returncode}, load average "
            f"{load_before} -> {load_after}",
            flush=True,
        )
        if args.save and proc.returncode == 0:
            (RESULTS / f"{name}.txt").write_text("".join(lines))
            _save_record(
                name,
                {
                    "started_utc": started.strftime("%Y-%m-%d %H:%M"),
                    "commit": revision,
                    "seconds": round(seconds, 1),
                    "arguments": shlex.join(extra.get(name, [])),
                    "load_before": load_before,
                    "load_after": load_after,
                },
            )
        status = status or proc.returncode
    return status


if __name__ == "__main__":
    sys.exit(main())
