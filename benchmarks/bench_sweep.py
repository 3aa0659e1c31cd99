"""Sweeps and terrain-wide maps on Dask: wall time on 1 and 2 local workers, speed-up.

Run:  python benchmarks/bench_sweep.py [--spec FILE] [--all-seeds] [--html]
          [--region X0,Y0,X1,Y1] [--step D] [--max-candidates N] [--skip-sweep] [--skip-map]
          [--keep DIR]

1. The shipped example sweep (every shipped scenario x 2 robots x 3 seeds; ``--spec`` another
   sweep file) with its first seed only (``--all-seeds``: all three; a sweep point is a whole
   plan, seconds to minutes), on a fresh ``distributed.LocalCluster`` of 1 worker, then of 2
   workers (each cluster's start-up timed apart from the sweep). Reported: grid points, wall
   time of the sweep, speed-up T1 / T2, the busy fraction (sum of the tasks' wall times /
   (workers x wall)), and whether the two runs' rows agree (everything but timings: the plans
   are deterministic when no plan hits its wall-clock backstop).
   plan.html is not drawn unless ``--html`` (drawing is the viewer's cost, not the engine's).
2. The terrain-wide foothold map of the flat scenario over ``--region`` (default 0..0.3 m x
   -0.1..0.1 m, step 0.1 m: 12 base positions; every leg swung in turn, at most
   ``--max-candidates`` candidates per leg), one base per Dask task, on 1 then 2 workers:
   stances solved per second across the workers.

Every number is one run (a sweep is minutes); the machine's load average (1 min) before and
after each measurement is printed beside it, since the 2 cores may be shared: a speed-up
measured on a loaded machine is depressed.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import sys
import tempfile
import time
from pathlib import Path

from planner.sweep import run_sweep, sweep_cluster
from planner.sweep_spec import example_sweep_path, load_sweep_spec
from planner.terrain_map import MapOptions, build_terrain_map, region_grid


def _load() -> float:
    return os.getloadavg()[0]


def _sweep(spec, workers: int, html: bool, folder: Path) -> dict:
    load_before = _load()
    t0 = time.perf_counter()
    with sweep_cluster(workers=workers, dashboard_address=None) as cluster:
        started = time.perf_counter() - t0
        run = run_sweep(spec, folder / f"w{workers}", cluster.client, html=html)
    busy = sum(r.task_seconds or 0.0 for r in run.rows) / (workers * run.seconds)
    return {
        "workers": workers,
        "start": started,
        "wall": run.seconds,
        "busy": busy,
        "rows": run.rows,
        "ok": sum(r.success for r in run.rows),
        "load": (load_before, _load()),
    }


def _map(xy, shape, options, workers: int) -> dict:
    load_before = _load()
    t0 = time.perf_counter()
    with sweep_cluster(workers=workers, dashboard_address=None) as cluster:
        started = time.perf_counter() - t0
        tmap = build_terrain_map(
            "flat", xy, options=options, grid_shape=shape, client=cluster.client, chunk_size=1
        )
    return {
        "workers": workers,
        "start": started,
        "wall": tmap.seconds,
        "stances": tmap.evaluated,
        "rate": tmap.stances_per_second,
        "bases": len(tmap.bases),
        "load": (load_before, _load()),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spec", help="sweep file (default: the shipped example)")
    parser.add_argument("--html", action="store_true", help="draw each point's plan.html")
    parser.add_argument("--region", default="0,-0.1,0.3,0.1", help="terrain map X0,Y0,X1,Y1")
    parser.add_argument(
        "--all-seeds", action="store_true", help="every seed of the sweep (default: the first)"
    )
    parser.add_argument("--step", type=float, default=0.1, help="terrain map grid pitch (m)")
    parser.add_argument("--max-candidates", type=int, default=20, help="per leg, terrain map")
    parser.add_argument("--skip-sweep", action="store_true")
    parser.add_argument("--skip-map", action="store_true")
    parser.add_argument(
        "--keep", metavar="DIR", help="write the sweeps' folders (results, report) here"
    )
    args = parser.parse_args(argv)
    import logging

    import distributed  # noqa: F401

    logging.getLogger("distributed").setLevel(logging.ERROR)
    print(f"machine: {os.cpu_count()} cores, load average (1 min) now {_load():.2f}")
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        folder = Path(args.keep) if args.keep else Path(tmp)
        if not args.skip_sweep:
            spec = load_sweep_spec(args.spec or example_sweep_path())
            if not args.all_seeds:
                spec = dataclasses.replace(spec, seeds=spec.seeds[:1])
            n = len(spec.points())
            pairs = sum(len(spec.robots_of(s)) for s, _ in spec.scenarios)
            print(
                f"\nsweep {spec.name!r}: {n} grid points ({len(spec.scenarios)} scenarios, "
                f"{pairs} scenario-robot pairs x {len(spec.seeds)} seeds x "
                f"{len(spec.settings)} settings), html {'on' if args.html else 'off'}"
            )
            header = (
                f"{'workers':>7} {'cluster start s':>15} {'sweep wall s':>12} {'speed-up':>8} "
                f"{'busy':>5} {'succeeded':>9}  load before -> after"
            )
            print(header)
            print("-" * len(header))
            runs = []
            for workers in (1, 2):
                r = _sweep(spec, workers, args.html, folder)
                runs.append(r)
                speedup = runs[0]["wall"] / r["wall"]
                print(
                    f"{workers:>7} {r['start']:>15.1f} {r['wall']:>12.1f} {speedup:>8.2f} "
                    f"{r['busy']:>5.2f} {r['ok']:>5}/{n:<3}  "
                    f"{r['load'][0]:.2f} -> {r['load'][1]:.2f}",
                    flush=True,
                )
            same = [
                a.key
                for a, b in zip(runs[0]["rows"], runs[1]["rows"], strict=True)
                if {k: v for k, v in a.comparable().items() if k != "plan_html"}
                != {k: v for k, v in b.comparable().items() if k != "plan_html"}
            ]
            agree = "yes" if not same else f"no, {len(same)} differ (wall-clock backstop?): {same}"
            print(f"rows of the 1- and 2-worker runs agree: {agree}")
        if not args.skip_map:
            bounds = [float(v) for v in args.region.split(",")]
            xy, shape = region_grid(*bounds, args.step)
            options = MapOptions(max_candidates=args.max_candidates, check_collisions=True)
            print(
                f"\nterrain map flat: {len(xy)} base positions ({shape[0]} x {shape[1]}, step "
                f"{args.step} m), every leg swung, <= {args.max_candidates} candidates per leg, "
                "one base per task"
            )
            header = (
                f"{'workers':>7} {'cluster start s':>15} {'map wall s':>10} {'stances':>9} "
                f"{'stances/s':>10} {'speed-up':>8}  load before -> after"
            )
            print(header)
            print("-" * len(header))
            maps = []
            for workers in (1, 2):
                m = _map(xy, shape, options, workers)
                maps.append(m)
                print(
                    f"{workers:>7} {m['start']:>15.1f} {m['wall']:>10.1f} {m['stances']:>9} "
                    f"{m['rate']:>10,.0f} {maps[0]['wall'] / m['wall']:>8.2f}  "
                    f"{m['load'][0]:.2f} -> {m['load'][1]:.2f}",
                    flush=True,
                )
    with contextlib.suppress(Exception):
        print(f"\nload average (1 min) at the end {_load():.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
