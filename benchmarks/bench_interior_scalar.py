"""Single-stance solve_exact with and without the plain-float kernel (forcedist.interior_scalar).

Run:  python benchmarks/bench_interior_scalar.py [--quick]

Input: the benchmark stance families (benchmarks/stance_families.py, ``hard`` and ``standard``,
seed 100 + k) for k = 4, 5, 6, 8 and 12 contacts. Compared, interleaved in the same run on the
same stances: ``before`` = forcedist.exact.solve_exact with the plain-float kernel switched off
(``interior_scalar.MAX_CONTACTS = 0``: the vectorised kernel forcedist.interior at N = 1, the
path of main before the kernel landed) and ``after`` = solve_exact as shipped (the plain-float
kernel first, the vectorised kernel where it declines); in both columns the sub-stance kernel
forcedist.dual_scalar, which solve_exact tries before these for 4 .. 6 friction contacts, is
switched off (benchmarks/bench_dual_scalar.py measures it). Each stance is solved by both in every
pass, in alternating order; two passes. Beside them the cvxpy + Clarabel bisection of
benchmarks/bench_forcedist.py on the first stances of each row (to 1e-6). Columns: per-call
latency median / mean / p99 (us) of both, their ratios, cvxpy's median (ms) and the after /
cvxpy ratio of medians, how many stances the plain-float kernel answered, and the fraction of
feasible stances. The load average before and after is printed (2 cores: a load above 2
inflates every time; the ratios of interleaved columns are the measure).
The driver (switching, interleaving, the table): benchmarks/kernel_on_off.py.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from kernel_on_off import run

import forcedist.dual_scalar as dual_scalar
import forcedist.interior_scalar as kernel

#: (family, k, stances, cvxpy stances) per row; --quick halves the stances.
PLAN = (
    ("hard", 4, 40, 8),
    ("hard", 5, 30, 6),
    ("hard", 6, 24, 6),
    ("hard", 8, 16, 4),
    ("hard", 12, 8, 2),
    ("standard", 4, 24, 6),
    ("standard", 6, 16, 4),
)


def main(argv) -> int:
    # dual_scalar off in both columns (bench_dual_scalar.py measures it)
    return run(PLAN, kernel, "scalar", "--quick" in argv, off_in_both=(dual_scalar,))


if __name__ == "__main__":
    import warnings

    warnings.filterwarnings("ignore", message="Solution may be inaccurate")
    raise SystemExit(main(sys.argv[1:]))
