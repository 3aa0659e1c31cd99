"""Benchmark of the force distribution solvers on the same random stances, one run.

Prints markdown tables: per-stance latency (median and interquartile range; the 3-contact single
stance rows over 7 passes through their stances, with the median of the pass medians and their
range) of the exact solver (single stance, fast path), the general conic path, the paper's
incremental method, and a
cvxpy + Clarabel bisection baseline; batch throughput of the exact solver for 3 and 4 contacts
(``solve_batch`` end to end, median of repeated runs), and of the vectorised and batch dual
kernels on their own.
Single-threaded (run via ``benchmarks/run_all.py``, which sets the BLAS thread counts to 1).

Usage: ``python benchmarks/bench_forcedist.py [--quick]``
"""

from __future__ import annotations

import sys
import time

import numpy as np

from forcedist.batch import margin_at_least, solve_batch
from forcedist.exact import solve_exact
from forcedist.general import solve_general
from forcedist.problem import ContactProblem


def random_stances(N, k, seed):
    rng = np.random.default_rng(seed)
    base = np.linspace(0, 2 * np.pi, k, endpoint=False)
    ang = base + rng.uniform(-0.3, 0.3, (N, k)) + rng.uniform(0, 2 * np.pi, (N, 1))
    rad = rng.uniform(0.6, 1.2, (N, k))
    pos = np.stack(
        [rad * np.cos(ang), rad * np.sin(ang), -0.6 + 0.15 * rng.standard_normal((N, k))], -1
    )
    tilt = rng.uniform(0, 0.4, (N, k))
    az = rng.uniform(0, 2 * np.pi, (N, k))
    nrm = np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)], -1)
    mu = rng.uniform(0.4, 1.0, (N, k))
    P = rng.choice([0.5, 1.0, 1.0, 2.0, 3.0], (N, k)).astype(float)
    W = rng.uniform(5, 20, N)
    force = np.concatenate([0.15 * W[:, None] * rng.standard_normal((N, 2)), -W[:, None]], 1)
    com = np.concatenate([0.25 * rng.standard_normal((N, 2)), np.zeros((N, 1))], 1)
    moment = np.cross(com, force) + 0.05 * W[:, None] * rng.standard_normal((N, 3))
    return pos, nrm, mu, force, moment, P


def problems_of(arrays, indices):
    pos, nrm, mu, force, moment, P = arrays
    return [
        ContactProblem.from_arrays(pos[i], nrm[i], mu[i], force[i], moment[i], P[i])
        for i in indices
    ]


def latency(fn, problems, passes=1):
    """Per-stance latency in us over ``passes`` passes through ``problems`` (one call per stance
    and pass, never the same stance twice in a row): (median of the pass medians, 25th and 75th
    percentiles of all calls, (min, max) of the pass medians)."""
    times = []
    medians = []
    for _ in range(passes):
        one = []
        for problem in problems:
            start = time.perf_counter()
            fn(problem)
            one.append(time.perf_counter() - start)
        medians.append(np.median(one) * 1e6)
        times.extend(one)
    t = np.array(times) * 1e6
    return (
        float(np.median(medians)),
        np.percentile(t, 25),
        np.percentile(t, 75),
        (min(medians), max(medians)),
    )


def cvxpy_bisection(k):
    import cvxpy as cp

    G = cp.Parameter((6, 3 * k))
    w = cp.Parameter(6)
    c = cp.Parameter(k, nonneg=True)
    g = cp.Variable(3 * k)
    cons = [G @ g + w == 0] + [cp.SOC(c[i] * g[3 * i + 2], g[3 * i : 3 * i + 2]) for i in range(k)]
    prob = cp.Problem(cp.Minimize(0), cons)

    def solve(problem: ContactProblem) -> float:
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

        def feasible(s):
            c.value = np.tan(np.arctan(mu) * np.clip(s / P, 0, 1))
            try:
                prob.solve(solver=cp.CLARABEL)
            except cp.SolverError:
                return False
            return prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)

        lo, hi = 0.0, float(P.max())
        if not feasible(hi):
            return float("nan")
        while hi - lo > 1e-6:
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if feasible(mid) else (mid, hi)
        return hi

    return solve


def machine_speed():
    """Milliseconds (min of 5) of a fixed pure-Python loop of 10^6 float additions: this
    machine's speed drifts by up to ~25% within minutes, and the single-stance rows scale with
    it (plain Python floats)."""
    times = []
    for _ in range(5):
        start = time.perf_counter()
        x = 0.0
        for i in range(1_000_000):
            x += i * 0.5
        times.append(time.perf_counter() - start)
    return min(times) * 1e3


def repeated(fn, repeat):
    """(last result, median seconds, (min, max) seconds) of ``repeat`` calls."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return out, float(np.median(times)), (min(times), max(times))


def main(argv) -> int:
    quick = "--quick" in argv
    n_batch = 1000 if quick else 5000
    n_single = 50 if quick else 200
    n_slow = 10 if quick else 30
    s3 = random_stances(n_batch, 3, seed=1)
    s4 = random_stances(n_batch // 5, 4, seed=2)
    s6 = random_stances(n_slow, 6, seed=3)
    rows = []
    speed_before = machine_speed()

    solve_batch(*(a[:20] for a in s3[:5]), priorities=s3[5][:20])  # imports, first calls
    b3, t3, spread3 = repeated(lambda: solve_batch(*s3[:5], priorities=s3[5]), 5)
    b4, t4, spread4 = repeated(lambda: solve_batch(*s4[:5], priorities=s4[5]), 1)
    big = random_stances(4 * n_batch, 3, seed=4)
    b3_big, t3_big, spread3_big = repeated(lambda: solve_batch(*big[:5], priorities=big[5]), 3)
    fast3 = np.isin(b3.method, ["zero", "newton"])
    feasible_fast = np.nonzero(fast3 & b3.feasible)[0]

    single = problems_of(s3, feasible_fast[:n_single])
    solve_exact(single[0])
    passes = 3 if quick else 7
    rows.append(
        (
            "exact, 3 contacts, single stance (solve_exact, fast path)",
            *latency(solve_exact, single, passes),
            passes,
            len(single),
        )
    )
    from forcedist.exact_scalar import solve_exact_scalar

    scalar = [p for p in single if solve_exact_scalar(p) is not None]
    if scalar:
        rows.append(
            (
                f"exact, 3 contacts, single stance answered by the scalar kernel "
                f"(forcedist.exact_scalar; {len(scalar)} of {len(single)})",
                *latency(solve_exact, scalar, passes),
                passes,
                len(scalar),
            )
        )
    infeasible = problems_of(s3, np.nonzero(fast3 & ~b3.feasible)[0][:n_single])
    rows.append(
        (
            "exact, 3 contacts, single infeasible stance (phase one, separating wrench)",
            *latency(solve_exact, infeasible, passes),
            passes,
            len(infeasible),
        )
    )
    four = problems_of(s4, range(n_slow))
    rows.append(
        (
            "exact, 4 contacts, single stance (solve_exact, incl. fallbacks)",
            *latency(solve_exact, four),
            1,
            n_slow,
        )
    )
    rows.append(
        (
            "general conic path (Clarabel bisection), 3 contacts",
            *latency(solve_general, single[:n_slow]),
            1,
            n_slow,
        )
    )
    rows.append(
        (
            "general conic path, 6 contacts",
            *latency(solve_general, problems_of(s6, range(n_slow))),
            1,
            n_slow,
        )
    )
    try:
        from forcedist.incremental import solve_incremental

        rows.append(
            (
                "paper's incremental method (step 0.01)",
                *latency(lambda p: solve_incremental(p, step=0.01), single[:n_slow]),
                1,
                n_slow,
            )
        )
    except ImportError:
        pass
    baseline = cvxpy_bisection(3)
    cvx_row = ("cvxpy + Clarabel bisection baseline (to 1e-6)", *latency(baseline, single[:n_slow]))
    rows.append((*cvx_row, 1, n_slow))
    m_cvx = cvx_row[1]

    print(
        "| solver | median us/stance | IQR us | passes | min - max of the pass medians us | "
        "stances |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    for name, m, q1, q3, (lo, hi), n_passes, count in rows:
        spread = f"{lo:,.0f} - {hi:,.0f}" if n_passes > 1 else "-"
        print(f"| {name} | {m:,.0f} | {q1:,.0f} - {q3:,.0f} | {n_passes} | {spread} | {count} |")
    print()
    print(
        "| batch (solve_batch, end to end) | stances | runs | median s | min - max s | "
        "stances/s (median) | fast path | fallbacks | feasible |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, b, t, spread, runs in (
        ("exact, 3 contacts", b3, t3, spread3, 5),
        ("exact, 3 contacts", b3_big, t3_big, spread3_big, 3),
        ("exact, 4 contacts", b4, t4, spread4, 1),
    ):
        fast = int(np.sum(np.isin(b.method, ["zero", "newton"])))
        print(
            f"| {name} | {len(b)} | {runs} | {t:.3f} | {spread[0]:.3f} - {spread[1]:.3f} | "
            f"{len(b) / t:,.0f} | {fast} | {b.fallbacks} | {int(np.sum(b.feasible))} |"
        )
    print()
    print("| margin_at_least (T = 0.2), same stances | stances | seconds | stances/s | agrees |")
    print("|---|---:|---:|---:|---:|")
    for name, s, b, t_full in (("3 contacts", s3, b3, t3), ("4 contacts", s4, b4, t4)):
        start = time.perf_counter()
        verdict = margin_at_least(*s[:5], 0.2, priorities=s[5])
        t = time.perf_counter() - start
        mins = np.where(b.feasible, np.min(b.margins, axis=-1), -np.inf)
        agree = int(np.sum((verdict == (mins >= 0.2)) | (np.abs(mins - 0.2) <= 1e-7)))
        print(
            f"| {name} (solve_batch: {len(b) / t_full:,.0f}/s) | {len(b)} | {t:.2f} | "
            f"{len(b) / t:,.0f} | {agree}/{len(b)} |"
        )
    from forcedist.exact_dual import solve_dual
    from forcedist.exact_vector import INFEASIBLE, OPTIMAL, ZERO, solve_vector

    n3 = s3[1] / np.linalg.norm(s3[1], axis=-1, keepdims=True)
    vec, t_vec, spread_vec = repeated(
        lambda: solve_vector(s3[0], n3, s3[2], s3[5], s3[3], s3[4]), 5
    )
    n_opt = int(np.sum((vec.status == OPTIMAL) | (vec.status == ZERO)))
    n_vinf = int(np.sum(vec.status == INFEASIBLE))
    sol, t_dual, _spread = repeated(lambda: solve_dual(s3[0], s3[1], s3[2], s3[5], s3[3], s3[4]), 1)
    n_cert = int(np.sum(sol.certified))
    n_inf = int(np.sum(sol.infeasible))
    n_feas = int(np.sum(b3.feasible & (b3.method != "zero")))
    n_no = int(np.sum(~b3.feasible))
    n_feas_all = int(np.sum(b3.feasible))
    print()
    print(
        "| dual kernels, 3 contacts, whole batch | stances | certified optimal "
        "(of feasible) | certified infeasible (of infeasible) | median s | "
        "stances/s (all tried) | median Newton iterations (certified) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    newton = vec.status == OPTIMAL
    print(
        f"| forcedist.exact_vector.solve_vector (5 runs; min - max "
        f"{spread_vec[0]:.3f} - {spread_vec[1]:.3f} s) | {len(vec.status)} | {n_opt} of "
        f"{n_feas_all} ({100 * n_opt / max(n_feas_all, 1):.1f}%) | {n_vinf} of {n_no} "
        f"({100 * n_vinf / max(n_no, 1):.1f}%) | {t_vec:.3f} | {len(vec.status) / t_vec:,.0f} | "
        f"{np.median(vec.iterations[newton & (vec.inactive < 0)]):.0f} |"
    )
    print(
        f"| forcedist.exact_dual.solve_dual (1 run; s* = 0 not tried) | {len(sol.s)} | "
        f"{n_cert} of {n_feas} ({100 * n_cert / max(n_feas, 1):.1f}%) | {n_inf} of {n_no} "
        f"({100 * n_inf / max(n_no, 1):.1f}%) | {t_dual:.3f} | {len(sol.s) / t_dual:,.0f} | "
        f"{np.median(sol.iterations[sol.certified]):.0f} |"
    )
    no_idx = np.nonzero(~b3.feasible)[0][:n_single]
    lat = {}
    for use_dual in (True, False):
        times = []
        for i in no_idx:
            one = [a[i : i + 1] for a in s3]
            start = time.perf_counter()
            solve_batch(*one[:5], priorities=one[5], use_dual=use_dual)
            times.append(time.perf_counter() - start)
        lat[use_dual] = np.median(times) * 1e6 if times else float("nan")
    print(
        f"single infeasible stance through solve_batch ({len(no_idx)} stances, median): "
        f"{lat[True]:,.0f} us with the dual path, {lat[False]:,.0f} us with use_dual=False"
    )
    vd = b3.via_dual
    n_inactive = int(np.sum(vd & np.any(b3.cone_multipliers == 0, axis=-1)))
    n_sat = int(np.sum(vd & np.any(b3.opening_scale[:, None] >= s3[5], axis=-1)))
    print(
        f"solve_batch: {int(np.sum(vd))} of {len(b3)} stances answered by the dual path "
        f"({n_inactive} with an inactive contact, {n_sat} with a saturated cone); "
        f"{int(np.sum(b3.feasible & ~vd))} feasible stances left to the other paths"
    )
    per_stance_batch = t3 / len(b3) * 1e6
    print(
        f"machine speed: a fixed loop of 10^6 Python float additions took "
        f"{speed_before:.0f} ms before these tables and {machine_speed():.0f} ms after"
    )
    print()
    print(
        f"batch 3-contact: {per_stance_batch:.0f} us/stance; cvxpy baseline / batch = "
        f"{m_cvx / per_stance_batch:,.0f}x"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
