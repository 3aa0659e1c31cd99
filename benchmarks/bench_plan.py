"""Planning time per shipped scenario (``stanceplan plan``'s search, no HTML).

Run:  python benchmarks/bench_plan.py [SCENARIO ...] [--repeat N]

Prints, per scenario: success, steps, states, min margin, planning time (s) and the time limit.
Target: the default scenario (flat) in under 60 s.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

from planner.search import plan_scenario
from scenarios import load_scenario

SHIPPED = ("flat", "incline", "stepping-stones", "stairs", "chimney")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", default=list(SHIPPED))
    parser.add_argument("--repeat", type=int, default=1, help="runs per scenario (median shown)")
    args = parser.parse_args(argv)
    header = f"{'scenario':16} {'ok':>3} {'steps':>5} {'states':>6} {'min margin':>10} " \
             f"{'time s':>8} {'limit s':>7}"  # fmt: skip
    print(header)
    print("-" * len(header))
    worst = 0
    for name in args.scenarios:
        scenario = load_scenario(name)
        times = []
        for _ in range(max(1, args.repeat)):
            t0 = time.perf_counter()
            result = plan_scenario(scenario)
            times.append(time.perf_counter() - t0)
        plan = result.plan
        print(
            f"{name:16} {'yes' if result.success else 'no':>3} {plan.summary.get('steps', 0):>5} "
            f"{len(plan.states):>6} {plan.min_margin:>10.3f} {statistics.median(times):>8.2f} "
            f"{scenario.settings.time_limit:>7.0f}",
            flush=True,
        )
        worst = max(worst, 0 if result.success else 1)
    return worst


if __name__ == "__main__":
    sys.exit(main())
