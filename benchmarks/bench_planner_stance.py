"""Benchmark: stance evaluations per second and foothold-map throughput (planner.stance/map).

Usage: ``python benchmarks/bench_planner_stance.py [--repeats N] [--quick]``

Rows (median over repeats, spread = min..max):

- full stance evaluations (IK of every contact leg + Pinocchio wrench + exact forces + joint
  torques, no collision check) of three-leg stances on ``incline`` (the base jittered by up to
  2 cm around the start, each leg lifted in turn): one by one (``evaluate``) and batched
  (``evaluate_many``: forces of all three-contact stances in one forcedist batch call);
- the same with the collision check, and four-leg stances one by one;
- foothold maps (one swing leg, default candidate limits) on ``flat`` and ``incline``: stances
  per second over the whole map (candidate sampling and IK included) and over the shared-IK part
  (wrench assembly + batch forces + torques).

Targets (issue 6): >= 2,000 full stance evaluations per second; >= 20,000 stances per second for
a foothold map whose IK is shared.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

import robots
from planner.foothold_map import _RobotStatics, _swing_map, build_foothold_map
from planner.stance import Stance, StanceEvaluator
from scenarios import load_scenario


def _stances(scenario, evaluator, n, contacts_per_stance, rng):
    start = scenario.start.base_pose
    legs = scenario.robot.leg_names
    out = []
    for i in range(n):
        pose = robots.BasePose(
            np.asarray(start.position) + rng.uniform(-0.02, 0.02, size=3), start.quaternion
        )
        if contacts_per_stance == 4:
            out.append(Stance(pose, scenario.start.footholds))
        else:
            swing = legs[i % len(legs)]
            contacts = {leg: f for leg, f in scenario.start.footholds.items() if leg != swing}
            out.append(Stance(pose, contacts, {swing: evaluator.lifted_joints(swing, start)}))
    return out


def _rate(fn, count, repeats):
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        rates.append(count / (time.perf_counter() - t0))
    return statistics.median(rates), min(rates), max(rates)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="fewer stances (smoke run)")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    n = 200 if args.quick else 1000
    rows = []

    incline = load_scenario("incline")
    fast = StanceEvaluator.from_scenario(incline, check_collisions=False)
    checked = StanceEvaluator.from_scenario(incline, check_collisions=True)
    three = _stances(incline, fast, n, 3, rng)
    four = _stances(incline, fast, max(n // 5, 20), 4, rng)
    fast.evaluate_many(three[:10])  # warm up (imports, caches)
    checked.evaluate(three[0])
    feasible = sum(e.feasible for e in fast.evaluate_many(three)) / len(three)

    med, lo, hi = _rate(lambda: [fast.evaluate(s) for s in three], len(three), args.repeats)
    rows.append(("3-leg stances, evaluate() one by one", len(three), med, lo, hi, 2000))
    med, lo, hi = _rate(lambda: fast.evaluate_many(three), len(three), args.repeats)
    rows.append(("3-leg stances, evaluate_many() batched", len(three), med, lo, hi, 2000))
    sub = three[: max(n // 5, 20)]
    med, lo, hi = _rate(lambda: checked.evaluate_many(sub), len(sub), args.repeats)
    rows.append(("3-leg stances + collision check, batched", len(sub), med, lo, hi, None))
    med, lo, hi = _rate(lambda: [fast.evaluate(s) for s in four], len(four), args.repeats)
    rows.append(("4-leg stances, evaluate() one by one", len(four), med, lo, hi, None))

    for name in ("flat", "incline"):
        scenario = load_scenario(name)
        evaluator = StanceEvaluator.from_scenario(scenario, check_collisions=False)
        base = scenario.start.base_pose
        spacing = float(scenario.settings.foothold_spacing)
        fmap = build_foothold_map(evaluator, base, ["RH"], spacing=spacing, verify_best=False)
        count = fmap.evaluated

        def whole(evaluator=evaluator, base=base, spacing=spacing):
            build_foothold_map(evaluator, base, ["RH"], spacing=spacing, verify_best=False)

        med, lo, hi = _rate(whole, count, args.repeats)
        rows.append((f"foothold map {name}, whole (incl. sampling + IK)", count, med, lo, hi, None))
        statics = _RobotStatics(evaluator.robot)
        q_swing = evaluator.lifted_joints("RH", base)

        def shared(evaluator=evaluator, statics=statics, base=base, fmap=fmap, q_swing=q_swing):
            _swing_map(evaluator, statics, base, "RH", fmap.candidates, q_swing)

        med, lo, hi = _rate(shared, count, args.repeats)
        rows.append((f"foothold map {name}, shared IK (batch)", count, med, lo, hi, 20000))

    print(f"robot solo12; 3-leg stances feasible: {100 * feasible:.0f}%; repeats {args.repeats}")
    header = f"{'case':<52} {'N':>7} {'median/s':>10} {'min/s':>10} {'max/s':>10} {'target':>8}"
    print(header)
    print("-" * len(header))
    for case, count, med, lo, hi, target in rows:
        mark = "" if target is None else (" ok" if med >= target else " MISS")
        tgt = "" if target is None else f"{target:,}"
        print(f"{case:<52} {count:>7} {med:>10,.0f} {lo:>10,.0f} {hi:>10,.0f} {tgt:>8}{mark}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
