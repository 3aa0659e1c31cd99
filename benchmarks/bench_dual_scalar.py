"""Single-stance solve_exact with and without the sub-stance / dual max-min kernel
(forcedist.dual_scalar).

Run:  python benchmarks/bench_dual_scalar.py [--quick]

Input: the benchmark stance families (benchmarks/stance_families.py, ``hard`` and ``standard``,
seed 100 + k) for k = 4, 5, 6 contacts (the kernel's range) and k = 8 (outside it: a control row,
both columns the same path). Compared, interleaved in the same run on the same stances:
``before`` = forcedist.exact.solve_exact with the kernel switched off
(``dual_scalar.MAX_CONTACTS = 0``: the plain-float interior point kernel forcedist.interior_scalar
first, the path of main before this kernel) and ``after`` = solve_exact as shipped (this kernel
first, the interior point kernels where it declines). Each stance is solved by both in every
pass, in alternating order; two passes. Beside them the cvxpy + Clarabel bisection of
benchmarks/bench_forcedist.py on the first stances of each row (to 1e-6). Columns: per-call
latency median / mean / p99 (us) of both, their ratios, cvxpy's median (ms) and the after /
cvxpy ratio of medians and of means (cvxpy's mean over its stances), how many stances the
kernel answered, the fraction of feasible stances. The load average before and after is
printed (2 cores: a load above 2 inflates every time; the ratios of interleaved columns are
the measure).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_forcedist import cvxpy_bisection, machine_speed
from stance_families import FAMILIES, problems

import forcedist.dual_scalar as kernel
from forcedist.exact import solve_exact

#: (family, k, stances, cvxpy stances) per row; --quick halves the stances.
PLAN = (
    ("hard", 4, 60, 8),
    ("hard", 5, 40, 6),
    ("hard", 6, 40, 6),
    ("hard", 8, 12, 2),
    ("standard", 4, 30, 6),
    ("standard", 6, 20, 4),
)


def interleaved(probs, passes: int = 2):
    """(before us, after us, answered by the kernel, feasible) over ``passes`` passes."""
    kmax = kernel.MAX_CONTACTS
    before, after = [], []
    answered = feasible = 0
    try:
        for n in range(passes):
            for i, problem in enumerate(probs):
                for on in (False, True) if (i + n) % 2 == 0 else (True, False):
                    kernel.MAX_CONTACTS = kmax if on else 0
                    start = time.perf_counter()
                    result = solve_exact(problem)
                    (after if on else before).append((time.perf_counter() - start) * 1e6)
                    if on and n == 0:
                        answered += result.extras.get("kernel") == "dual"
                        feasible += bool(result.feasible)
    finally:
        kernel.MAX_CONTACTS = kmax
    return np.array(before), np.array(after), answered, feasible


def _stats(v) -> str:
    return f"{np.median(v):,.0f} / {np.mean(v):,.0f} / {np.percentile(v, 99):,.0f}"


def main(argv) -> int:
    quick = "--quick" in argv
    print(
        f"machine speed: 10^6 float additions took {machine_speed():.0f} ms; "
        f"load average {os.getloadavg()[0]:.2f} (before)\n"
    )
    print(
        "| family | k | stances | before median / mean / p99 us | after median / mean / p99 us"
        " | median ratio | mean ratio | cvxpy+Clarabel median ms | after vs cvxpy (medians)"
        " | after vs cvxpy (means) | answered by the kernel | feasible |"
    )
    print("|---|---:|---:|---|---|---:|---:|---:|---:|---:|---:|---:|")
    start = time.perf_counter()
    for family, k, n, nc in PLAN:
        n = max(2, n // 2) if quick else n
        nc = max(1, nc // 2) if quick else nc
        probs = problems(FAMILIES[family](n, k, 100 + k))
        before, after, answered, feasible = interleaved(probs)
        solve = cvxpy_bisection(k)
        cvx = []
        for problem in probs[:nc]:
            t0 = time.perf_counter()
            solve(problem)
            cvx.append((time.perf_counter() - t0) * 1e3)
        cm, cmean = float(np.median(cvx)), float(np.mean(cvx))
        print(
            f"| {family} | {k} | {n} | {_stats(before)} | {_stats(after)}"
            f" | {np.median(before) / np.median(after):.1f}x"
            f" | {np.mean(before) / np.mean(after):.1f}x | {cm:.1f}"
            f" | {cm * 1e3 / np.median(after):.1f}x | {cmean * 1e3 / np.mean(after):.1f}x"
            f" | {answered} of {n} | {feasible / n:.2f} |",
            flush=True,
        )
    print(
        f"\nTotal {time.perf_counter() - start:.0f} s. machine speed: 10^6 float additions took "
        f"{machine_speed():.0f} ms; load average {os.getloadavg()[0]:.2f} (after)"
    )
    return 0


if __name__ == "__main__":
    import warnings

    warnings.filterwarnings("ignore", message="Solution may be inaccurate")
    raise SystemExit(main(sys.argv[1:]))
