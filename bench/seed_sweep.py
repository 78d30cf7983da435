"""Flies scenarios over noise seeds with no solver clock, to compare controllers repeatably.

    python bench/seed_sweep.py [--seeds 12] [--json OUT] SCENARIO...

A SCENARIO is a file or a shipped name (``dynamic-obstacle``). Each is flown once per noise
seed 1..SEEDS with ``controller.solver.time_limit`` raised to 1e9 s, so that a run depends on
the code and the seed only, not on how busy the machine is (the iteration budget still
holds). Per run it prints what the closed-loop tests assert and what a controller change
moves:

- ``margin``: the smallest true clearance to a sphere minus (safety_margin - the largest
  distance between the estimate and the truth); tests/sim/test_closed_loop.cpp requires it
  to be >= 0 on the shipped seed;
- ``not_conv``: steps whose solve did not converge; ``qps``: the solver's iterations summed
  over the run (QPs with the Newton method), a wall-clock-free measure of its work.

Then one line per scenario: the sums and the smallest margin. Needs the Python package
(``scripts/test`` or ``pip install ./python`` builds it). Why not ``python -m sidestep mc``:
a campaign reports summary.json's keys, which have no largest estimation error, and keeps
the scenario's clock.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys

import numpy as np

import sidestep


def fly(scenario: sidestep.Scenario, seed: int) -> dict:
    result = sidestep.simulate(scenario, seed=seed)
    traj = result.trajectory
    data = scenario.to_dict()
    true = np.column_stack([traj["px"], traj["py"], traj["pz"]])
    est = np.column_stack([traj["est_px"], traj["est_py"], traj["est_pz"]])
    estimation_error = 0.0  # no estimator: the controller knows the true state
    if np.isfinite(est).any():
        estimation_error = float(np.nanmax(np.linalg.norm(est - true, axis=1)))
    clearance = math.inf
    for j, sphere in enumerate(data["obstacles"]):
        centres = np.column_stack([traj[f"obs{j}_x"], traj[f"obs{j}_y"], traj[f"obs{j}_z"]])
        distance = float(np.min(np.linalg.norm(true - centres, axis=1)))
        clearance = min(clearance, distance - sphere["radius"])
    summary = result.summary
    return {
        "scenario": scenario.name,
        "seed": seed,
        "reached": bool(summary["reached"]),
        "collision": bool(summary["collision"]),
        "min_clearance": clearance,
        "max_estimation_error": estimation_error,
        "margin": clearance - (data["safety_margin"] - estimation_error),
        "not_converged": int(summary["steps_not_converged"]),
        "qps": int(np.sum(traj["iterations"])),
    }


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenarios", nargs="+")
    parser.add_argument("--seeds", type=int, default=12)
    parser.add_argument("--json", type=pathlib.Path, help="write every run's row here")
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error("--seeds must be >= 1")
    rows = []
    for name in args.scenarios:
        path = name if pathlib.Path(name).is_file() else sidestep.scenario_path(name)
        no_clock = {"controller": {"solver": {"time_limit": 1e9}}}
        scenario = sidestep.load_scenario(path).replace(no_clock)
        runs = [fly(scenario, seed) for seed in range(1, args.seeds + 1)]
        for r in runs:
            print(f"{r['scenario']:<24} seed {r['seed']:>3}  reached {int(r['reached'])}  "
                  f"collision {int(r['collision'])}  clearance {r['min_clearance']:.3f}  "
                  f"est_err {r['max_estimation_error']:.3f}  margin {r['margin']:+.3f}  "
                  f"not_conv {r['not_converged']:>3}  qps {r['qps']}")
        print(f"{scenario.name:<24} {len(runs)} seeds: reached {sum(r['reached'] for r in runs)}, "
              f"collisions {sum(r['collision'] for r in runs)}, smallest margin "
              f"{min(r['margin'] for r in runs):+.3f} m, not converged "
              f"{sum(r['not_converged'] for r in runs)}, qps {sum(r['qps'] for r in runs)}")
        rows += runs
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
