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
The driver (switching, interleaving, the table): benchmarks/kernel_on_off.py.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from kernel_on_off import run

import forcedist.dual_scalar as kernel

#: (family, k, stances, cvxpy stances) per row; --quick halves the stances.
PLAN = (
    ("hard", 4, 60, 8),
    ("hard", 5, 40, 6),
    ("hard", 6, 40, 6),
    ("hard", 8, 12, 2),
    ("standard", 4, 30, 6),
    ("standard", 6, 20, 4),
)


def main(argv) -> int:
    return run(PLAN, kernel, "dual", "--quick" in argv, cvxpy_means=True)


if __name__ == "__main__":
    import warnings

    warnings.filterwarnings("ignore", message="Solution may be inaccurate")
    raise SystemExit(main(sys.argv[1:]))
