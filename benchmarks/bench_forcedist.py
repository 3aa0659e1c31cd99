"""Benchmark of the exact force distribution solvers beside cvxpy + Clarabel, one run.

Input: the stance families of ``benchmarks/stance_families.py`` (``standard``: the earlier
tables' family; ``hard``: normals tilted up to 1.2 rad, mu 0.15-0.9, priorities {1, 2, 3}, loads
near the support polygon, about half infeasible) for k = 3, 4, 6 and 20 contacts, the same
stances for every solver.

Rows, per family and k:

* single stance: ``forcedist.exact.solve_exact`` one stance per call over the stances (two
  passes; never the same stance twice in a row): median, mean and 99th percentile in us;
* batch: ``forcedist.batch.solve_batch`` on a larger draw of the same family: stances/s
  (median of the runs);
* the baseline: a cvxpy + Clarabel bisection on s to 1e-6 per stance (the problem compiled
  once per k with cvxpy Parameters; its median over a sample of the same stances), and the
  ratios baseline / ours (single: medians; batch: the baseline's median per stance over the
  batch's time per stance);
* what was decided: feasible fraction, certified fraction (``extras["certified"]``), the
  solver that answered (fast kernels vs the general conic path).

The machine's speed (a fixed loop of 10^6 Python float additions) is printed before and after:
the machine is shared, so compare rows of the same run. Single-threaded BLAS (run via
``benchmarks/run_all.py``).

Usage: ``python benchmarks/bench_forcedist.py [--quick]`` (--quick: smaller samples).
"""

from __future__ import annotations

import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from stance_families import FAMILIES, problems

from forcedist.batch import solve_batch
from forcedist.exact import solve_exact


def machine_speed() -> float:
    """ms for 10^6 Python float additions (the machine's speed right now)."""
    start = time.perf_counter()
    x = 0.0
    for _ in range(1_000_000):
        x += 1.0
    return (time.perf_counter() - start) * 1e3


def cvxpy_bisection(k: int):
    """A cvxpy + Clarabel bisection on s (to 1e-6) for k-contact stances, compiled once."""
    import cvxpy as cp

    G = cp.Parameter((6, 3 * k))
    w = cp.Parameter(6)
    c = cp.Parameter(k, nonneg=True)
    g = cp.Variable(3 * k)
    cons = [G @ g + w == 0] + [cp.SOC(c[i] * g[3 * i + 2], g[3 * i : 3 * i + 2]) for i in range(k)]
    program = cp.Problem(cp.Minimize(0), cons)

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
        G.value, w.value = Gv, problem.wrench
        mu, P = problem.mu, problem.priorities

        def feasible(s: float) -> bool:
            c.value = np.tan(np.arctan(mu) * np.clip(s / P, 0, 1))
            try:
                program.solve(solver=cp.CLARABEL)
            except cp.SolverError:
                return False
            return program.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)

        lo, hi = 0.0, float(P.max())
        if not feasible(hi):
            return float("nan")
        while hi - lo > 1e-6:
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if feasible(mid) else (mid, hi)
        return hi

    return solve


def single_stance(probs, passes: int = 2):
    """Per-call latencies (us) of solve_exact over ``probs`` for ``passes`` passes, and the
    results of the last pass."""
    times = []
    results = []
    for p in range(passes):
        results = []
        for problem in probs:
            start = time.perf_counter()
            results.append(solve_exact(problem))
            times.append(time.perf_counter() - start)
        del p
    return np.array(times) * 1e6, results


def batch_rate(stances, runs: int):
    """(stances/s median, the last result) of solve_batch on ``stances``."""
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
    return float(np.median(rates)), res


def main(argv) -> int:
    quick = "--quick" in argv
    # (k, single-stance stances, batch stances, batch runs, cvxpy sample)
    plan = [
        (3, 200 if quick else 400, 5000 if quick else 20000, 3, 10 if quick else 20),
        (4, 20 if quick else 40, 500 if quick else 2000, 2, 8 if quick else 15),
        (6, 10 if quick else 20, 200 if quick else 500, 1, 5 if quick else 10),
        (20, 3 if quick else 5, 20 if quick else 50, 1, 3 if quick else 4),
    ]
    print(f"machine speed: 10^6 float additions took {machine_speed():.0f} ms (before)")
    print()
    print(
        "| family | k | single median us | mean us | p99 us | cvxpy ms/stance | single ratio |"
        " batch stances/s | batch ratio | feasible | certified (single / batch) |"
        " general path (single / batch) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for family_name, family in FAMILIES.items():
        for k, n_single, n_batch, runs, n_cvx in plan:
            stances = family(n_batch, k, seed=100 + k)
            probs = problems(stances, range(n_single))
            times, results = single_stance(probs)
            solve_cvx = cvxpy_bisection(k)
            cvx = []
            for problem in probs[:n_cvx]:
                start = time.perf_counter()
                solve_cvx(problem)
                cvx.append(time.perf_counter() - start)
            cvx_ms = float(np.median(cvx)) * 1e3
            rate, res = batch_rate(stances, runs)
            median = float(np.median(times))
            feasible = np.mean([r.feasible for r in results])
            certified = np.mean([bool(r.extras.get("certified")) for r in results])
            solvers = Counter(str(r.extras.get("solver")) for r in results)
            general = sum(n for name, n in solvers.items() if name.startswith("general"))
            print(
                f"| {family_name} | {k} | {median:,.0f} | {np.mean(times):,.0f} |"
                f" {np.percentile(times, 99):,.0f} | {cvx_ms:,.1f} |"
                f" {cvx_ms * 1e3 / median:,.0f}x | {rate:,.0f} |"
                f" {cvx_ms * 1e-3 * rate:,.0f}x | {feasible:.2f} |"
                f" {certified:.2f} / {np.mean(res.certified):.2f} |"
                f" {general} of {len(results)} / {res.fallbacks} of {len(stances)} |",
                flush=True,
            )
    print()
    print(f"machine speed: 10^6 float additions took {machine_speed():.0f} ms (after)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
