"""simulate: the same flight as the CLI's, summary and trajectory."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys

import numpy as np
import pytest

import sidestep
from conftest import SCENARIOS, write_yaml


def cli_run(cli, scenario_file, out_dir, seed):
    done = subprocess.run(
        [str(cli), "run", str(scenario_file), "--out", str(out_dir), "--seed", str(seed), "--quiet"],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    return out_dir


def read_cli_csv(path):
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    return rows[0], rows[1:]


def assert_same_as_cli(result: sidestep.Result, run_dir):
    cli_summary = json.loads((run_dir / "summary.json").read_text())
    timing = sidestep.TIMING_KEYS
    assert {k: v for k, v in result.summary.items() if k not in timing} == {
        k: v for k, v in cli_summary.items() if k not in timing
    }
    assert result.summary.keys() == cli_summary.keys()

    header, rows = read_cli_csv(run_dir / "trajectory.csv")
    assert result.columns == header
    assert len(rows) == result.scenario.steps == result.summary["steps"]
    for index, name in enumerate(header):
        if name in sidestep.TIMING_COLUMNS:
            continue
        cells = [row[index] for row in rows]
        column = result.trajectory[name]
        if name == "status":
            assert column.tolist() == cells
        elif column.dtype == np.int64:
            assert column.tolist() == [int(c) for c in cells], name
        else:
            expected = np.array([float(c) if c else math.nan for c in cells])
            np.testing.assert_array_equal(column, expected, err_msg=name)  # exact, NaN where empty


def test_static_obstacle_in_python_equals_the_cli_for_the_same_seed(tmp_path, cli, static_scenario):
    scenario_file = write_yaml(tmp_path / "static.yaml", static_scenario)
    seed = 7
    run_dir = cli_run(cli, scenario_file, tmp_path / "runs", seed) / static_scenario.name
    result = sidestep.simulate(scenario_file, seed=seed)
    assert result.seed == seed
    assert_same_as_cli(result, run_dir)
    # the seed matters: another one flies another trajectory
    other = sidestep.simulate(static_scenario, seed=seed + 1)
    assert not np.array_equal(other.trajectory["px"], result.trajectory["px"])


def test_linear_free_in_python_equals_the_cli(tmp_path, cli):
    path = SCENARIOS / "linear-free.yaml"
    run_dir = cli_run(cli, path, tmp_path / "runs", 1) / "linear-free"
    result = sidestep.simulate(path, seed=1)
    assert_same_as_cli(result, run_dir)
    assert "roll" not in result.trajectory  # double integrator: no attitude columns


def test_summary_text_and_dict_are_the_writers_and_the_seed_defaults_to_the_scenarios(static_scenario):
    result = sidestep.simulate(static_scenario)
    assert result.seed == static_scenario.seed
    assert json.loads(result.summary_json) == result.summary
    assert result.trajectory_csv.splitlines()[0].split(",") == result.columns
    again = sidestep.simulate(static_scenario.to_dict(), seed=static_scenario.seed)
    np.testing.assert_array_equal(again.trajectory["px"], result.trajectory["px"])
    without = sidestep.simulate(static_scenario, trajectory=False)
    assert without.trajectory == {} and without.predictions is None
    assert {k: v for k, v in without.summary.items() if k not in sidestep.TIMING_KEYS} == {
        k: v for k, v in result.summary.items() if k not in sidestep.TIMING_KEYS
    }


def test_trajectory_arrays_have_one_value_per_step_and_the_right_dtypes(static_scenario):
    result = sidestep.simulate(static_scenario, seed=3)
    steps = static_scenario.steps
    assert steps == 500
    for name, column in result.trajectory.items():
        assert column.shape == (steps,), name
        if name == "status":
            assert column.dtype.kind == "U"
        elif name in ("iterations", "known_obstacles"):
            assert column.dtype == np.int64
        else:
            assert column.dtype == np.float64, name
    tr = result.trajectory
    np.testing.assert_allclose(tr["t"], np.arange(steps) * static_scenario.dt, rtol=0, atol=1e-12)
    assert set(tr["status"]) <= {"converged", "max_iterations", "max_rounds", "stalled", "time_limit",
                                 "not_finite", "infeasible", "fallback"}
    # With an EKF every step has an estimate; with GNSS at 20 Hz = 1/dt every step has a fix.
    assert np.all(np.isfinite(tr["est_px"])) and np.all(np.isfinite(tr["gnss_px"]))
    assert np.all(tr["est_std_px"] > 0)
    # The static sphere's centre is logged unchanged.
    np.testing.assert_array_equal(tr["obs0_y"], np.full(steps, 8.0))
    # The summary's clearance is the trajectory's (SPEC 5: min over steps of ||p - c|| - r).
    clearance = np.hypot(np.hypot(tr["px"] - tr["obs0_x"], tr["py"] - tr["obs0_y"]), tr["pz"] - tr["obs0_z"]) - 2.0
    assert result.summary["min_clearance"] == pytest.approx(clearance.min(), abs=1e-12)
    predictions = result.predictions
    assert predictions.shape == (steps, static_scenario.horizon + 1, 3) and predictions.dtype == np.float64
    # Stage 0 of each plan is where the controller started: the filter's estimate.
    np.testing.assert_allclose(predictions[:, 0, 0], tr["est_px"], rtol=0, atol=1e-12)


def test_a_bad_seed_is_refused(static_scenario):
    with pytest.raises(ValueError):
        sidestep.simulate(static_scenario, seed=-1)
    with pytest.raises(ValueError):
        sidestep.simulate(static_scenario, seed=2**64)
    with pytest.raises(TypeError):
        sidestep.simulate(static_scenario, seed=1.5)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="trajectory must be True or False"):
        sidestep.simulate(static_scenario, trajectory="no")  # type: ignore[arg-type]


def test_ctrl_c_stops_a_run_between_two_steps():
    # A SIGINT 0.5 s into a run of 60000 steps (about 12 s here) used to take effect only when the
    # run returned. In a child process: the interrupt is this process's main thread's.
    script = f"""
import os, signal, threading, time, sidestep
s = sidestep.load_scenario({str(SCENARIOS / "static-obstacle.yaml")!r}).replace(
    {{"duration": 3000.0, "controller": {{"solver": {{"time_limit": 1.0e9}}}}}})
threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
started = time.perf_counter()
try:
    sidestep.simulate(s)
    print("finished", time.perf_counter() - started)
except KeyboardInterrupt:
    print("interrupted", time.perf_counter() - started)
started = time.perf_counter()
sidestep.simulate(s.replace({{"duration": 10.0}}))  # later runs are not cancelled
print("next", time.perf_counter() - started)
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
    lines = [line.split() for line in done.stdout.splitlines()]
    assert lines[0][0] == "interrupted" and lines[1][0] == "next"
    # The 10 s run (200 steps) took next_s; the 3000 s run would take 300 times as long. Stopped
    # within a few of its steps of the signal, it ends long before that.
    interrupted_s, next_s = float(lines[0][1]), float(lines[1][1])
    assert interrupted_s < 0.5 + max(2.0, 10 * next_s), (interrupted_s, next_s)
