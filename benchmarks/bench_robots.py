"""Benchmark of robots: leg IK, body wrench, joint torques and leg statics per stance.

    python benchmarks/bench_robots.py [--robots go1,anymal_c] [--repeats 7] [--number 200]

Prints one row per (robot, operation): median and spread (min-max over repeats) of the time per
call in microseconds.  "stance" = four legs (IK: 4 leg solves; torques: 4 contact forces).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from robots import (
    body_wrench,
    contact_points_in_world,
    joint_torques,
    leg_statics,
    list_robots,
    load_robot,
    solve_leg_ik,
    solve_leg_ik_batch,
    solve_stance_ik,
)


def _time(fn, number: int, repeats: int) -> tuple[float, float, float]:
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        samples.append((time.perf_counter() - t0) / number * 1e6)
    return statistics.median(samples), min(samples), max(samples)


def bench(name: str, number: int, repeats: int) -> list[tuple[str, str, float, float, float]]:
    robot = load_robot(name)
    q = robot.q_standing
    pose = robot.standing_base_pose
    up = np.array([0.0, 0.0, 1.0])
    contacts = contact_points_in_world(robot, q)
    leg = robot.legs[0]
    footholds = {leg_.name: (contacts[i], up) for i, leg_ in enumerate(robot.legs)}
    rng = np.random.default_rng(0)
    batch_points = contacts[0] + rng.normal(scale=0.03, size=(1000, 3))
    batch_normals = np.tile(up, (1000, 1))
    forces = {leg_.name: np.array([0.0, 0.0, robot.mass * 9.81 / 4]) for leg_ in robot.legs}
    normals = dict.fromkeys(robot.leg_names, up)
    q_leg = q[leg.q_indices]
    far = contacts[0] + [0.0, 0.0, -2.0]
    cases = [
        ("leg IK (1 leg)", lambda: solve_leg_ik(robot, leg, pose, contacts[0], up), number),
        ("leg IK unreachable", lambda: solve_leg_ik(robot, leg, pose, far, up), number // 10 or 1),
        (
            "leg IK unreach. no refine",
            lambda: solve_leg_ik(robot, leg, pose, far, up, refine=False),
            number,
        ),
        (
            "leg IK batch / target",
            lambda: solve_leg_ik_batch(robot, leg, pose, batch_points, batch_normals),
            max(1, number // 100),
        ),
        ("stance IK (4 legs)", lambda: solve_stance_ik(robot, pose, footholds), number),
        ("body wrench", lambda: body_wrench(robot, q), number),
        ("joint torques (4 feet)", lambda: joint_torques(robot, q, forces, normals), number),
        ("leg statics (1 leg)", lambda: leg_statics(robot, leg, pose, q_leg), number),
    ]
    rows = []
    for label, fn, n in cases:
        med, lo, hi = _time(fn, n, repeats)
        if "batch" in label:
            med, lo, hi = med / 1000, lo / 1000, hi / 1000
        rows.append((name, label, med, lo, hi))
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", default=",".join(list_robots()))
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--number", type=int, default=200)
    args = parser.parse_args(argv)
    print(f"{'robot':<10} {'operation':<24} {'median (us)':>12} {'spread (us)':>18}")
    for name in args.robots.split(","):
        for robot, label, med, lo, hi in bench(name.strip(), args.number, args.repeats):
            print(f"{robot:<10} {label:<24} {med:>12.1f} {f'{lo:.1f}-{hi:.1f}':>18}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
