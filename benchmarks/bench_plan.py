"""Planning time, budget counts and goal errors per scenario and goal distance.

Run:  python benchmarks/bench_plan.py [CASE ...] [--shipped | --distance] [--json FILE]

A case is a shipped scenario name, optionally with a goal displacement (``incline@0.6`` is the
incline with its goal 0.6 m up the ramp: displacement (0.6, 0, 0.6 tan 22 deg); ``chimney@0.48``
0.48 m up; ``flat@2.4`` 2.4 m ahead), optionally for another catalog robot (``flat:go1``).
Default: every shipped scenario, then the distance series (incline 0.3 / 0.6 / 1.2 m, chimney
0.12 / 0.24 / 0.48 m, flat 0.3 / 1.2 / 2.4 m; the shortest is the shipped goal), then go1, a1,
anymal_c and hyq on flat, incline and stairs, then the climbing cases (``--climbing``:
tethered-slope, wall-holds, the hexapod on flat and stairs). About 30 min on the 2-core machine at
a load of 5 (the chimney, whose every stance binds the knees' torque limits, takes most of it).

Columns: success, steps, states, node expansions and stance evaluations (the deterministic budget
counts: the same on any machine, the measure to compare), planning time (s, wall clock: depends on
the machine's load), the last base's distance to the goal (m), the last base pitch (deg), the
smallest margin against slip, the smallest CoM margin (m) and the largest torque ratio
|tau| / tau_max of the plan (when the plan's states carry them: ``com_margin``/``torque_ratio``),
the 1-minute load average when the case ended (a load above the 2 cores inflates the times),
and for each distance series the ratios (distance, expansions, time) to its shortest goal:
linear scaling means the time ratio is at most the distance ratio.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

# measure the checkout this file is in, not whatever `planner` the environment installed
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from planner.search import plan_scenario
from scenarios import load_scenario

SHIPPED = ("flat", "incline", "stepping-stones", "stairs", "chimney", "rough", "mixed-friction")
#: the distance series; the first of each is the shipped scenario (its goal is 0.3 m up the ramp,
#: 0.12 m up the chimney, 0.3 m ahead), the row the ratios are taken to
SERIES = {
    "incline": ("incline", "incline@0.6", "incline@1.2"),
    "chimney": ("chimney", "chimney@0.24", "chimney@0.48"),
    "flat": ("flat", "flat@1.2", "flat@2.4"),
}
#: other catalog robots on the shipped goals (relative to each robot's settled start)
ROBOTS = tuple(f"{name}:{robot}" for robot in ("go1", "a1", "anymal_c", "hyq")
               for name in ("flat", "incline", "stairs"))  # fmt: skip
#: climbing (issue 14): the hexapod's own scenarios (the tethered slab, the wall with holds) and
#: the hexapod on flat ground and the stairs
CLIMBING = ("tethered-slope", "wall-holds", "flat:hexapod", "stairs:hexapod")
RAMP = math.radians(22.0)


def displacement(name: str, distance: float) -> list[float]:
    """The goal displacement of a distance-series case (m, world axes)."""
    if name == "incline":
        return [distance, 0.0, distance * math.tan(RAMP)]
    if name == "chimney":
        return [0.0, 0.0, distance]
    return [distance, 0.0, 0.0]


def run_case(case: str) -> dict:
    """Plan one case and measure it (see the module docstring for the syntax)."""
    spec, _, robot = case.partition(":")
    name, _, distance = spec.partition("@")
    scenario = load_scenario(name, robot=robot or None)
    if distance:
        scenario = scenario.with_goal(displacement=displacement(name, float(distance)))
    travel = float(np.linalg.norm(scenario.goal.position - scenario.start.base_pose.position))
    t0 = time.perf_counter()
    result = plan_scenario(scenario)
    seconds = time.perf_counter() - t0
    plan = result.plan
    states = plan.states
    pitch = None
    if states:
        x, y, z, w = states[-1].base_quaternion
        pitch = math.degrees(math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x)))))
    com = [getattr(s, "com_margin", None) for s in states]
    torque = [getattr(s, "torque_ratio", None) for s in states]
    com = [c for c in com if c is not None]
    torque = [t for t in torque if t is not None]
    return {
        "case": case,
        "travel": travel,
        "success": result.success,
        "steps": int(plan.summary.get("steps", 0)),
        "states": len(states),
        "expansions": result.expansions,
        "evaluations": result.evaluations,
        "seconds": seconds,
        "distance_to_goal": result.distance_to_goal,
        "tolerance": scenario.goal.tolerance,
        "last_pitch_deg": pitch,
        "min_margin": plan.min_margin if states else None,
        "min_com_margin": min(com) if com else plan.summary.get("min_com_margin"),
        "max_torque_ratio": max(torque) if torque else plan.summary.get("max_torque_ratio"),
        "failure": None if result.failure is None else result.failure.message,
        "load": os.getloadavg()[0],
    }


def _fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cases", nargs="*", help="cases (default: shipped + distance series)")
    parser.add_argument("--shipped", action="store_true", help="only the shipped scenarios")
    parser.add_argument("--distance", action="store_true", help="only the distance series")
    parser.add_argument("--robots", action="store_true", help="only the other robots")
    parser.add_argument("--climbing", action="store_true", help="only the climbing cases")
    parser.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    args = parser.parse_args(argv)
    cases = list(args.cases)
    if not cases:
        every = not (args.shipped or args.distance or args.robots or args.climbing)
        if every or args.shipped:
            cases += list(SHIPPED)
        if every or args.distance:
            cases += [c for series in SERIES.values() for c in series if c not in cases]
        if every or args.robots:
            cases += list(ROBOTS)
        if every or args.climbing:
            cases += [c for c in CLIMBING if c not in cases]
    header = (
        f"{'case':22} {'ok':>3} {'travel m':>8} {'steps':>5} {'states':>6} {'expand':>6} "
        f"{'evals':>6} {'time s':>7} {'to goal m':>9} {'pitch':>6} {'margin':>6} "
        f"{'CoM m':>6} {'torque':>6} {'load':>5}"
    )
    print(header)
    print("-" * len(header))
    rows = []
    for case in cases:
        row = run_case(case)
        rows.append(row)
        print(
            f"{case:22} {'yes' if row['success'] else 'no':>3} {row['travel']:>8.3f} "
            f"{row['steps']:>5} {row['states']:>6} {row['expansions']:>6} "
            f"{row['evaluations']:>6} {row['seconds']:>7.1f} {row['distance_to_goal']:>9.4f} "
            f"{_fmt(row['last_pitch_deg'], '6.1f')} {_fmt(row['min_margin'], '6.3f')} "
            f"{_fmt(row['min_com_margin'], '6.3f')} {_fmt(row['max_torque_ratio'], '6.2f')} "
            f"{row['load']:>5.1f}",
            flush=True,
        )
        if not row["success"]:
            print(f"    {row['failure']}", flush=True)
    by_case = {r["case"]: r for r in rows}
    series_lines = []
    for name, series in SERIES.items():
        present = [by_case[c] for c in series if c in by_case]
        if len(present) < 2 or not present[0]["success"]:
            continue
        first = present[0]
        for row in present[1:]:
            series_lines.append(
                f"{name:10} {first['case']:>14} -> {row['case']:<14} distance x"
                f"{row['travel'] / first['travel']:.2f}  expansions x"
                f"{row['expansions'] / max(1, first['expansions']):.2f}  evaluations x"
                f"{row['evaluations'] / max(1, first['evaluations']):.2f}  time x"
                f"{row['seconds'] / first['seconds']:.2f}"
                + ("" if row["success"] else "  (no plan)")
            )
    if series_lines:
        print("\nscaling with distance (ratios to the shortest goal of each series):")
        print("\n".join(series_lines))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0 if all(r["success"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
