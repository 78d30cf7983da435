"""bench/seed_sweep.py: its clearance is the C++ summary's, its margin the closed-loop test's."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest

import sidestep
from conftest import REPO


@pytest.fixture(scope="module")
def sweep():
    spec = importlib.util.spec_from_file_location("seed_sweep", REPO / "bench" / "seed_sweep.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_run_row_agrees_with_the_summary_and_the_trajectory(sweep):
    scenario = sidestep.load_scenario(sidestep.scenario_path("static-obstacle"))
    row = sweep.fly(scenario, seed=2)
    result = sidestep.simulate(scenario, seed=2)
    # min_clearance: summary.json's (C++, at every step) against the script's own, from the
    # trajectory's positions and obstacle centres.
    assert row["min_clearance"] == pytest.approx(result.summary["min_clearance"], abs=1e-6)
    traj = result.trajectory
    error = np.hypot.reduce([traj["est_px"] - traj["px"], traj["est_py"] - traj["py"],
                             traj["est_pz"] - traj["pz"]])
    assert row["max_estimation_error"] == pytest.approx(float(error.max()), abs=1e-9)
    assert 0.0 < row["max_estimation_error"] < 0.5
    assert row["margin"] == pytest.approx(
        row["min_clearance"] - (scenario.to_dict()["safety_margin"] - row["max_estimation_error"]))
    assert row["reached"] and not row["collision"]
    assert row["not_converged"] == result.summary["steps_not_converged"]
    assert row["qps"] == int(traj["iterations"].sum()) > len(traj["iterations"])


def test_main_flies_every_seed_and_writes_the_rows(sweep, tmp_path, capsys):
    out = tmp_path / "rows.json"
    assert sweep.main(["--seeds", "2", "--json", str(out), "nonlinear-free"]) == 0
    rows = json.loads(out.read_text())
    assert [r["seed"] for r in rows] == [1, 2]
    assert all(r["reached"] for r in rows)
    assert rows[0]["min_clearance"] == float("inf")  # no spheres
    printed = capsys.readouterr().out
    assert "2 seeds: reached 2, collisions 0" in printed
    # Repeatable: the same seed gives the same run.
    again = tmp_path / "again.json"
    sweep.main(["--seeds", "1", "--json", str(again), "nonlinear-free"])
    assert json.loads(again.read_text())[0] == rows[0]
