#!/usr/bin/env python3
"""Benchmark: a Monte Carlo campaign of the seed's static-obstacle scenario.

Every run draws a fresh noise seed and moves the sphere by up to +-0.5 m on each axis; the
campaign is timed on 1 worker (in this process) and on local process pools, and optionally on
a Dask LocalCluster:

    build/venv/bin/python bench/mc_campaign.py                      # 1000 runs, 1 and 2 workers
    build/venv/bin/python bench/mc_campaign.py --runs 200 --workers 1 2 --dask --json out.json

Prints runs/s and the speed-up over 1 worker, and the campaign's outcome (collisions with
their 95 % upper bound, reached, clearance) so that a faster run that flies worse shows.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import sidestep
from sidestep._campaign import deterministic

REPO = Path(__file__).resolve().parents[1]


def _cpu_seconds() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def load_static():
    path = REPO / "scenarios" / "static-obstacle.yaml"
    return sidestep.load_scenario(path if path.is_file() else sidestep.scenario_path("static-obstacle"))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="local pool sizes to time")
    parser.add_argument("--dask", action="store_true", help="also time a Dask LocalCluster(n_workers=2)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--spread", type=float, default=0.5, help="obstacle position half-width (m)")
    parser.add_argument("--json", type=Path, help="write the figures here")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args()

    scenario = load_static()
    randomize = sidestep.Randomize(noise_seed=True, obstacle_position=args.spread)
    print(f"sidestep {sidestep.__version__}: {args.runs} runs of {scenario.name} "
          f"({scenario.steps} steps, N = {scenario.horizon}), noise seed and sphere position +-{args.spread} m "
          f"randomised; {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}")

    rows = []
    reference = None
    configurations = [("processes" if w > 1 else "serial", w) for w in args.workers]
    if args.dask:
        configurations.append(("dask", 2))
    for kind, workers in configurations:
        load_before = os.getloadavg()[0]
        cpu_before = _cpu_seconds()
        if kind == "dask":
            from distributed import Client, LocalCluster

            with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                              dashboard_address=None) as cluster, Client(cluster) as client:
                started = time.perf_counter()
                campaign = sidestep.monte_carlo(scenario, args.runs, args.seed, randomize, client=client,
                                                progress=not args.no_progress)
                wall = time.perf_counter() - started
        else:
            started = time.perf_counter()
            campaign = sidestep.monte_carlo(scenario, args.runs, args.seed, randomize, workers=workers,
                                            progress=not args.no_progress)
            wall = time.perf_counter() - started
        # CPU time of this process and of its (reaped) workers: what the runs cost whatever
        # else the machine is doing; cores / cpu_per_run is the rate on idle cores.
        cpu_per_run = (_cpu_seconds() - cpu_before) / args.runs
        stats = campaign.stats
        same = None
        if reference is None:
            reference = [deterministic(r) for r in campaign.results]
        else:
            same = sum(a == deterministic(b) for a, b in zip(reference, campaign.results))
        rows.append({
            "executor": campaign.executor,
            "workers": workers,
            "runs": args.runs,
            "wall_s": wall,
            "runs_per_s": args.runs / wall,
            "load_average_before": load_before,
            "cpu_s_per_run": cpu_per_run,
            "idle_runs_per_s": workers / cpu_per_run if cpu_per_run > 0 else None,
            "collisions": stats["collisions"],
            "collision_rate_upper_95": stats["collision_rate_upper"],
            "reached": stats["reached"],
            "min_clearance_p1_m": (stats["min_clearance_m"] or {}).get("p1"),
            "solve_ms_median_p50": stats["solve_time_ms"]["median"]["p50"],
            "solve_ms_p99_p50": stats["solve_time_ms"]["p99"]["p50"],
            "runs_with_deadline_misses": stats["runs_with_deadline_misses"],
            "identical_to_first": same,
        })

    base = rows[0]["runs_per_s"]
    print(f"\n{'executor':<28} {'wall [s]':>9} {'runs/s':>8} {'speed-up':>9} {'cpu/run':>8} {'idle r/s':>8} "
          f"{'load':>5} {'collisions':>10} "
          f"{'rate<=95%':>10} {'reached':>8} {'clear p1':>9} {'solve med/p99 [ms]':>19} {'same':>6}")
    for row in rows:
        same = "-" if row["identical_to_first"] is None else f"{row['identical_to_first']}/{row['runs']}"
        clear = "-" if row["min_clearance_p1_m"] is None else f"{row['min_clearance_p1_m']:.3f}"
        idle = "-" if row["idle_runs_per_s"] is None else f"{row['idle_runs_per_s']:.2f}"
        print(f"{row['executor']:<28} {row['wall_s']:9.1f} {row['runs_per_s']:8.2f} {row['runs_per_s'] / base:8.2f}x "
              f"{row['cpu_s_per_run']:8.3f} {idle:>8} {row['load_average_before']:5.2f} "
              f"{row['collisions']:>10} {100 * row['collision_rate_upper_95']:9.2f}% {row['reached']:>8} {clear:>9} "
              f"{row['solve_ms_median_p50']:8.3f}/{row['solve_ms_p99_p50']:<9.3f} {same:>6}")
    print("cpu/run: CPU seconds per run (this process and its reaped workers); idle r/s: workers / cpu/run, the "
          "rate on otherwise idle cores; load: the load average before")
    print("same: runs whose summary (less wall-clock figures) equals the first executor's; a solve cut short by "
          "the 50 ms time limit depends on the load, so a few may differ")
    if args.json:
        args.json.write_text(json.dumps({"scenario": scenario.name, "seed": args.seed, "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
