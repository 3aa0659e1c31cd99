"""Run every benchmark of stanceplan and print their tables.

Usage: ``python benchmarks/run_all.py [NAME ...]`` (names without ``bench_`` and ``.py``;
default: all).
Each ``benchmarks/bench_*.py`` is a script that prints its own table (median, spread, what was
compared, on which input). They run one after another in fresh interpreters, single-threaded BLAS.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(argv: list[str]) -> int:
    scripts = sorted(HERE.glob("bench_*.py"))
    if argv:
        wanted = {f"bench_{name.removeprefix('bench_').removesuffix('.py')}.py" for name in argv}
        scripts = [s for s in scripts if s.name in wanted]
        missing = wanted - {s.name for s in scripts}
        if missing:
            print(f"unknown benchmark(s): {sorted(missing)}", file=sys.stderr)
            return 2
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    status = 0
    for script in scripts:
        print(f"\n=== {script.name} ===", flush=True)
        start = time.perf_counter()
        result = subprocess.run([sys.executable, str(script)], env=env, check=False)
        print(f"--- {script.name}: {time.perf_counter() - start:.1f} s, exit {result.returncode}")
        status = status or result.returncode
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
