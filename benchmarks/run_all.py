"""Run every benchmark of stanceplan and print their tables.

Each ``benchmarks/bench_*.py`` is a script that prints its own tables (median, spread, what was
compared, on which input). They run one after another in fresh interpreters, single-threaded
BLAS. With ``--save`` each script's output is also written to ``benchmarks/results/<name>.txt``
and the machine to ``benchmarks/results/machine.json``; ``benchmarks/readme_tables.py`` then
copies the tables into the README (the README's numbers all come from one such run).

Usage: ``python benchmarks/run_all.py [NAME ...] [--save] [--list]`` (names without ``bench_``
and ``.py``; default: all). Needs the ``bench`` extra (``pip install -e ".[bench]"``).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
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
    """What the numbers were measured on: CPU model, cores, memory, OS, Python, date, load."""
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
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {
        "cpu": model,
        "cores": os.cpu_count(),
        "memory_gb": memory,
        "os": f"{platform.system()} {platform.release()}",
        "python": platform.python_version(),
        "date": datetime.date.today().isoformat(),
        "load_average_at_start": round(load[0], 2),
    }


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
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    env["PYTHONPATH"] = os.pathsep.join(
        p for p in (str(HERE.parent), os.environ.get("PYTHONPATH", "")) if p
    )
    env.setdefault("STANCEPLAN_PROGRESS", "off")
    if args.save:
        RESULTS.mkdir(exist_ok=True)
        (RESULTS / "machine.json").write_text(json.dumps(machine(), indent=1) + "\n")
    status = 0
    for name in wanted:
        script = HERE / f"bench_{name}.py"
        print(f"\n=== {script.name} ===", flush=True)
        start = time.perf_counter()
        lines = []
        with subprocess.Popen(
            [sys.executable, str(script)], env=env, stdout=subprocess.PIPE, text=True
        ) as proc:
            for line in proc.stdout:  # shown as it comes, kept for --save
                sys.stdout.write(line)
                sys.stdout.flush()
                lines.append(line)
        seconds = time.perf_counter() - start
        print(f"--- {script.name}: {seconds:.1f} s, exit {proc.returncode}", flush=True)
        if args.save and proc.returncode == 0:
            (RESULTS / f"{name}.txt").write_text("".join(lines))
        status = status or proc.returncode
    return status


if __name__ == "__main__":
    sys.exit(main())
