"""Benchmark of the exact force distribution solvers beside cvxpy + Clarabel, one run (< 5 min).

Input: the stance families of ``benchmarks/stance_families.py`` (``standard``: the earlier
tables' family; ``hard``: normals tilted up to 1.2 rad, mu 0.15-0.9, priorities {1, 2, 3}, loads
near the support polygon, about half infeasible) for k = 3, 4, 6, 20, 100 and 1000 contacts, the
same stances for every solver, seed 100 + k.

One table row per family and k:

* single stance: ``forcedist.exact.solve_exact``, one stance per call over the stances (two
  passes where there are several stances, never the same stance twice in a row): median with
  its interquartile range, mean and 99th percentile, in us;
* cvxpy + Clarabel: a bisection on s to 1e-6 per stance (the problem compiled once per k with
  cvxpy Parameters, the same stances' first ones): median ms per stance (IQR), and the ratio
  cvxpy / ours of the medians;
* batch: ``forcedist.batch.solve_batch`` on a larger draw of the same family: stances/s
  (median of the runs, min - max), and the ratio cvxpy per stance / ours per stance;
* what was decided: the feasible fraction, the certified fraction (``extras["certified"]`` of
  the single stances; ``certified`` of the batch) and how many stances the general conic path
  answered (single / batch);
* the issue's target for that row (issue 12, ratios against cvxpy + Clarabel on the hard
  family; absolute numbers for this machine) and whether this run met it.

The machine's speed (10^6 Python float additions) and its load average are printed before and
after: the machine is shared, compare rows of the same run. Single-threaded BLAS when run via
``benchmarks/run_all.py``.

Usage: ``python benchmarks/bench_forcedist.py [--quick] [--all]`` (--quick: smaller samples;
--all: also the rows of :data:`SLOW_ROWS`).
"""

from __future__ import annotations

import os
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from stance_families import FAMILIES, problems

from forcedist.batch import solve_batch
from forcedist.exact import solve_exact

#: (k, single-stance stances, batch stances, batch runs, cvxpy stances) per row; --quick halves
PLAN = [
    (3, 300, 10000, 3, 10),
    (4, 40, 2000, 2, 8),
    (6, 20, 500, 1, 6),
    (20, 6, 60, 1, 3),
    (100, 2, 4, 1, 1),
    (1000, 1, 1, 1, 1),
]
#: rows left out by default (--all runs them): the hard family's 1000-contact stances fall to
#: the general conic path (its phase one at the real cones has a huge squeeze slack that the
#: interior kernel does not converge on), ~3 min per stance on this machine
SLOW_ROWS = {("hard", 1000)}


def machine_speed() -> float:
    """ms for 10^6 Python float additions (the machine's speed right now)."""
    start = time.perf_counter()
    x = 0.0
    for _ in range(1_000_000):
        x += 1.0
    return (time.perf_counter() - start) * 1e3


#: Above this many contacts the cvxpy baseline is built with constants for every bisection step:
#: the parametrised (DPP) form of a 1000-contact problem needs tens of GB to compile.
CVXPY_PARAMETER_MAX_K = 100


def cvxpy_bisection(k: int):
    """A cvxpy + Clarabel bisection on s (to 1e-6) for k-contact stances, compiled once (with
    cvxpy Parameters; beyond :data:`CVXPY_PARAMETER_MAX_K` contacts one program per step)."""
    import cvxpy as cp

    params = k <= CVXPY_PARAMETER_MAX_K
    G = cp.Parameter((6, 3 * k)) if params else None
    w = cp.Parameter(6) if params else None
    c = cp.Parameter(k, nonneg=True) if params else None
    g = cp.Variable(3 * k)

    def program_of(G, w, c):
        cons = [G @ g + w == 0]
        cons += [cp.SOC(c[i] * g[3 * i + 2], g[3 * i : 3 * i + 2]) for i in range(k)]
        return cp.Problem(cp.Minimize(0), cons)

    program = program_of(G, w, c) if params else None

    def solve(problem) -> float:
        Gv = np.zeros((6, 3 * k))
        for i, contact in enumerate(problem.contacts):
            n = contact.normal
            e1 = np.cross(n, np.eye(3)[np.argmin(np.abs(n))])
            e1 /= np.linalg.norm(e1)
            R = np.column_stack([e1, np.cross(n, e1), n])
            r = contact.position
            cross = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
            Gv[:3, 3 * i : 3 * i + 3] = R
            Gv[3:, 3 * i : 3 * i + 3] = cross @ R
        if params:
            G.value, w.value = Gv, problem.wrench
        mu, P = problem.mu, problem.priorities

        def feasible(s: float) -> bool:
            opening = np.tan(np.arctan(mu) * np.clip(s / P, 0, 1))
            if params:
                c.value = opening
                prog = program
            else:
                prog = program_of(Gv, problem.wrench, opening)
            try:
                prog.solve(solver=cp.CLARABEL)
            except cp.SolverError:
                return False
            return prog.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)

        lo, hi = 0.0, float(P.max())
        if not feasible(hi):
            return float("nan")
        while hi - lo > 1e-6:
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if feasible(mid) else (mid, hi)
        return hi

    return solve


def single_stance(probs, passes: int):
    """Per-call latencies (us) of solve_exact over ``probs`` for ``passes`` passes, and the
    results of the last pass."""
    times = []
    results = []
    for _ in range(passes):
        results = []
        for problem in probs:
            start = time.perf_counter()
            results.append(solve_exact(problem))
            times.append(time.perf_counter() - start)
    return np.array(times) * 1e6, results


def batch_rates(stances, runs: int):
    """(stances/s of each run, the last result) of solve_batch on ``stances``."""
    rates = []
    res = None
    for _ in range(runs):
        start = time.perf_counter()
        res = solve_batch(
            stances.positions,
            stances.normals,
            stances.mu,
            stances.force,
            stances.moment,
            stances.priorities,
        )
        rates.append(len(stances) / (time.perf_counter() - start))
    return np.array(rates), res


def target(family: str, k: int, median_us, mean_us, p99_us, single_ratio, rate, batch_ratio):
    """The issue's target for this row and whether it was met (hard family only)."""
    if family != "hard":
        return "-"
    goals = []
    if k == 3:
        goals.append(("mean <= 200 us", mean_us <= 200))
        goals.append(("p99 <= 2 ms", p99_us <= 2000))
    if k in (4, 6):
        goals.append(("single >= 100x", single_ratio >= 100))
        goals.append(("batch >= 300x", batch_ratio >= 300))
    if k == 4:
        goals.append(("batch >= 10,000/s", rate >= 10000))
    if k == 20:
        goals.append(("single < 50 ms", median_us < 50000))
    if not goals:
        return "-"
    return "; ".join(f"{name}: {'met' if ok else 'NOT met'}" for name, ok in goals)


def _iqr(values, scale: float = 1.0) -> str:
    if len(values) < 4:
        return f"{np.min(values) * scale:,.0f} - {np.max(values) * scale:,.0f} (min - max)"
    q1, q3 = np.percentile(values, [25, 75]) * scale
    return f"{q1:,.0f} - {q3:,.0f}"


def main(argv) -> int:
    quick = "--quick" in argv
    plan = [
        (k, max(1, n1 // 2), max(1, nb // 2), runs, max(1, nc // 2)) if quick else row
        for row in PLAN
        for k, n1, nb, runs, nc in [row]
    ]
    print(
        f"machine speed: 10^6 float additions took {machine_speed():.0f} ms; load average "
        f"{os.getloadavg()[0]:.2f} (before)"
    )
    print()
    print(
        "| family | k | single median us (IQR) | mean us | p99 us | cvxpy+Clarabel ms/stance "
        "(IQR) | single ratio | batch stances/s (min - max) | batch ratio | feasible |"
        " certified single / batch | general path single / batch | issue 12 target (hard) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    started = time.perf_counter()
    skipped = []
    for family_name, family in FAMILIES.items():
        for k, n_single, n_batch, runs, n_cvx in plan:
            if (family_name, k) in SLOW_ROWS and "--all" not in argv:
                skipped.append(f"{family_name} k={k}")
                continue
            stances = family(max(n_batch, n_single), k, seed=100 + k)
            probs = problems(stances, range(n_single))
            times, results = single_stance(probs, 2 if n_single > 1 else 1)
            solve_cvx = cvxpy_bisection(k)
            cvx = []
            for problem in probs[:n_cvx]:
                start = time.perf_counter()
                solve_cvx(problem)
                cvx.append(time.perf_counter() - start)
            cvx = np.array(cvx) * 1e3
            cvx_ms = float(np.median(cvx))
            rates, res = batch_rates(stances.take(np.arange(n_batch)), runs)
            rate = float(np.median(rates))
            median = float(np.median(times))
            feasible = np.mean([r.feasible for r in results])
            certified = np.mean([bool(r.extras.get("certified")) for r in results])
            solvers = Counter(str(r.extras.get("solver")) for r in results)
            general = sum(n for name, n in solvers.items() if name.startswith("general"))
            single_ratio = cvx_ms * 1e3 / median
            batch_ratio = cvx_ms * 1e-3 * rate
            goal = target(
                family_name,
                k,
                median,
                float(np.mean(times)),
                float(np.percentile(times, 99)),
                single_ratio,
                rate,
                batch_ratio,
            )
            print(
                f"| {family_name} | {k} | {median:,.0f} ({_iqr(times)}) | {np.mean(times):,.0f} |"
                f" {np.percentile(times, 99):,.0f} | {cvx_ms:,.1f} ({_iqr(cvx, 1.0)}) |"
                f" {single_ratio:,.0f}x | {rate:,.0f} ({rates.min():,.0f} - {rates.max():,.0f}) |"
                f" {batch_ratio:,.0f}x | {feasible:.2f} |"
                f" {certified:.2f} / {np.mean(res.certified):.2f} |"
                f" {general} of {len(results)} / {res.fallbacks} of {len(res)} | {goal} |",
                flush=True,
            )
    print()
    print(
        f"Rows: {len(plan)} contact counts x {len(FAMILIES)} families; single stances per row "
        f"{', '.join(f'k={k}: {n}' for k, n, *_ in plan)} (two passes where > 1); cvxpy stances "
        f"{', '.join(f'k={k}: {c}' for k, _n, _b, _r, c in plan)}; batch stances "
        f"{', '.join(f'k={k}: {b}' for k, _n, b, *_ in plan)}. "
        f"Total {time.perf_counter() - started:.0f} s."
    )
    if skipped:
        print(f"Not run (slow, --all runs them): {', '.join(skipped)}.")
    print(
        "The k = 3 `solve --batch` target (>= 1,000x, 100,000 lines < 30 s, < 300 MB) is measured "
        "by benchmarks/bench_cli_batch.py."
    )
    print()
    print(
        f"machine speed: 10^6 float additions took {machine_speed():.0f} ms; load average "
        f"{os.getloadavg()[0]:.2f} (after)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
