"""Single-stance ``solve_exact`` with one kernel switched on and off, interleaved: the driver that
benchmarks/bench_interior_scalar.py and benchmarks/bench_dual_scalar.py share.

A kernel module of the single-stance dispatch (:mod:`forcedist.interior_scalar`,
:mod:`forcedist.dual_scalar`) is switched off by setting its ``MAX_CONTACTS`` to 0 (it then
declines every stance and ``solve_exact`` takes its next path) and on by restoring it. On the
same stances: ``before`` = off, ``after`` = on; each stance is solved in both states in every
pass, in alternating order, two passes. Beside them the cvxpy + Clarabel bisection of
benchmarks/bench_forcedist.py on the first stances of each row (to 1e-6). Times are per-call
wall-clock latencies in us (``time.perf_counter``); the load average is printed before and after
(2 cores: a load above 2 inflates every time; the ratios of interleaved columns are the measure).
"""

from __future__ import annotations

import os
import time

import numpy as np
from bench_forcedist import cvxpy_bisection, machine_speed
from stance_families import FAMILIES, problems

from forcedist.exact import solve_exact


def interleaved(probs, kernel, tag: str, off_in_both=(), passes: int = 2):
    """(before us, after us, answered by the kernel, feasible) over ``passes`` passes.

    ``kernel``: the module switched (its ``MAX_CONTACTS``); ``tag``: its ``extras["kernel"]``
    (an answer of the kernel, counted in the first pass); ``off_in_both``: kernel modules
    switched off in both columns (restored afterwards, as ``kernel`` is)."""
    kmax = kernel.MAX_CONTACTS
    saved = [(module, module.MAX_CONTACTS) for module in off_in_both]
    before, after = [], []
    answered = feasible = 0
    try:
        for module, _kmax in saved:
            module.MAX_CONTACTS = 0
        for n in range(passes):
            for i, problem in enumerate(probs):
                for on in (False, True) if (i + n) % 2 == 0 else (True, False):
                    kernel.MAX_CONTACTS = kmax if on else 0
                    start = time.perf_counter()
                    result = solve_exact(problem)
                    (after if on else before).append((time.perf_counter() - start) * 1e6)
                    if on and n == 0:
                        answered += result.extras.get("kernel") == tag
                        feasible += bool(result.feasible)
    finally:
        kernel.MAX_CONTACTS = kmax
        for module, value in saved:
            module.MAX_CONTACTS = value
    return np.array(before), np.array(after), answered, feasible


def _stats(v) -> str:
    return f"{np.median(v):,.0f} / {np.mean(v):,.0f} / {np.percentile(v, 99):,.0f}"


def run(plan, kernel, tag: str, quick: bool, off_in_both=(), cvxpy_means: bool = False) -> int:
    """Print the table of ``plan`` ((family, k, stances, cvxpy stances) per row; ``quick``
    halves the stances) for ``kernel`` (:func:`interleaved`). Columns: before / after median /
    mean / p99 (us), their ratios, cvxpy's median (ms) and the after / cvxpy ratio of medians
    (``cvxpy_means``: also of means, cvxpy's mean over its stances), how many stances the
    kernel answered, the fraction of feasible stances. Returns 0."""
    print(
        f"machine speed: 10^6 float additions took {machine_speed():.0f} ms; "
        f"load average {os.getloadavg()[0]:.2f} (before)\n"
    )
    means = " | after vs cvxpy (means)" if cvxpy_means else ""
    print(
        "| family | k | stances | before median / mean / p99 us | after median / mean / p99 us"
        " | median ratio | mean ratio | cvxpy+Clarabel median ms | after vs cvxpy (medians)"
        f"{means} | answered by the kernel | feasible |"
    )
    print("|---|---:|---:|---|---|---:|---:|---:|---:|" + "---:|" * (3 if cvxpy_means else 2))
    start = time.perf_counter()
    for family, k, n, nc in plan:
        n = max(2, n // 2) if quick else n
        nc = max(1, nc // 2) if quick else nc
        probs = problems(FAMILIES[family](n, k, 100 + k))
        before, after, answered, feasible = interleaved(probs, kernel, tag, off_in_both)
        solve = cvxpy_bisection(k)
        cvx = []
        for problem in probs[:nc]:
            t0 = time.perf_counter()
            solve(problem)
            cvx.append((time.perf_counter() - t0) * 1e3)
        cm, cmean = float(np.median(cvx)), float(np.mean(cvx))
        mean_ratio = f" | {cmean * 1e3 / np.mean(after):.1f}x" if cvxpy_means else ""
        print(
            f"| {family} | {k} | {n} | {_stats(before)} | {_stats(after)}"
            f" | {np.median(before) / np.median(after):.1f}x"
            f" | {np.mean(before) / np.mean(after):.1f}x | {cm:.1f}"
            f" | {cm * 1e3 / np.median(after):.1f}x{mean_ratio}"
            f" | {answered} of {n} | {feasible / n:.2f} |",
            flush=True,
        )
    print(
        f"\nTotal {time.perf_counter() - start:.0f} s. machine speed: 10^6 float additions took "
        f"{machine_speed():.0f} ms; load average {os.getloadavg()[0]:.2f} (after)"
    )
    return 0
