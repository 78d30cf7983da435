"""python -m sidestep mc / sidestep-mc: one row per run, a stats JSON, the CLI's exit codes."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import sidestep
from conftest import write_yaml
from sidestep._campaign import deterministic

OPTIONS = ["--seed", "5", "--obstacle-position", "0.4", "--target-position", "0.2,0.2,0"]


def mc(*args, executable=(sys.executable, "-m", "sidestep", "mc")):
    return subprocess.run([*executable, *map(str, args)], capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory, short_static_scenario):
    return write_yaml(tmp_path_factory.mktemp("mc") / "short.yaml", short_static_scenario)


@pytest.fixture(scope="module")
def local_run(tmp_path_factory, scenario_file):
    out = tmp_path_factory.mktemp("mc") / "out"
    done = mc(scenario_file, "--runs", 4, "--workers", 2, "--out", out, *OPTIONS)
    assert done.returncode == 0, done.stderr
    return out, done


def read_rows(path: Path):
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def test_mc_writes_one_row_per_run_and_the_stats(local_run, scenario_file):
    out, done = local_run
    rows = read_rows(out / "runs.csv")
    stats = json.loads((out / "stats.json").read_text())
    assert len(rows) == 4 and stats["runs"] == 4
    assert stats["collisions"] == sum(r["collision"] == "true" for r in rows)
    assert stats["reached"] == sum(r["reached"] == "true" for r in rows)
    assert stats["collision_rate_upper"] == sidestep.clopper_pearson_upper(stats["collisions"], 4)
    assert stats["executor"] == "processes:2" and stats["seed"] == 5
    assert stats["randomize"]["obstacle_position"] == [0.4, 0.4, 0.4]
    assert "4 runs in" in done.stdout and "stats.json" in done.stdout
    assert sorted(p.name for p in out.iterdir()) == ["runs.csv", "stats.json"]
    # The rows are the API's campaign with the same options.
    campaign = sidestep.monte_carlo(
        scenario_file,
        runs=4,
        seed=5,
        randomize={"obstacle_position": 0.4, "target_position": [0.2, 0.2, 0.0]},
        workers=1,
        progress=False,
    )
    for row, summary, scenario in zip(rows, campaign.results, campaign.scenarios):
        assert json.loads(row["scenario_json"]) == scenario
        replay = sidestep.simulate(json.loads(row["scenario_json"]), trajectory=False)
        assert deterministic(replay.summary) == deterministic(summary)
        assert float(row["final_position_error"]) == summary["final_position_error"]


def test_mc_on_a_dask_scheduler_writes_the_same_rows(local_run, scenario_file, tmp_path):
    distributed = pytest.importorskip("distributed")
    out, _ = local_run
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        done = mc(scenario_file, "--runs", 4, "--dask", cluster.scheduler_address, "--out", tmp_path / "d", *OPTIONS,
                  "--quiet")
    assert done.returncode == 0, done.stderr
    assert done.stdout == ""
    timing = ("solve_time_ms.median", "solve_time_ms.p99", "solve_time_ms.max", "deadline_misses")
    strip = lambda rows: [{k: v for k, v in r.items() if k not in timing} for r in rows]  # noqa: E731
    assert strip(read_rows(tmp_path / "d" / "runs.csv")) == strip(read_rows(out / "runs.csv"))
    assert json.loads((tmp_path / "d" / "stats.json").read_text())["executor"].startswith("dask:tcp://")


def test_mc_parquet_and_the_console_script(scenario_file, tmp_path):
    pyarrow_parquet = pytest.importorskip("pyarrow.parquet")
    script = shutil.which("sidestep-mc", path=str(Path(sys.executable).parent))
    assert script, "pip install . installs the sidestep-mc console script"
    done = mc(scenario_file, "--runs", 2, "--workers", 1, "--format", "parquet", "--out", tmp_path / "p", "--quiet",
              executable=(script,))
    assert done.returncode == 0, done.stderr
    table = pyarrow_parquet.read_table(tmp_path / "p" / "runs.parquet")
    assert table.num_rows == 2 and "min_clearance" in table.column_names
    assert table.column("run").to_pylist() == [0, 1]


def test_a_bad_scenario_exits_2_with_the_clis_messages_and_writes_nothing(tmp_path, cli):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nmodel: thrust_attitude\ndt: 0\nduration: 1\nstart: {position: [0, 0, 0]}\n"
                   "target: {position: [1, 1, 1]}\ncontroller: {type: nmpc, horizon: 5000}\n")
    done = mc(bad, "--runs", 3, "--out", tmp_path / "out")
    assert done.returncode == 2
    assert not (tmp_path / "out").exists()
    validated = subprocess.run([str(cli), "validate", str(bad)], capture_output=True, text=True)
    assert done.stderr.splitlines() == validated.stderr.splitlines()
    assert any("controller.horizon" in line for line in done.stderr.splitlines())


def test_usage_errors_exit_2(scenario_file, tmp_path):
    assert mc(scenario_file, "--out", tmp_path / "o").returncode == 2  # --runs missing
    assert mc(scenario_file, "--runs", 0, "--out", tmp_path / "o").returncode == 2
    assert mc(scenario_file, "--runs", 1, "--workers", 2, "--dask", "tcp://127.0.0.1:1", "--out", tmp_path / "o"
              ).returncode == 2
    done = mc(scenario_file, "--runs", 1, "--obstacle-position", "-1", "--out", tmp_path / "o")
    assert done.returncode == 2 and "obstacle_position" in done.stderr
    assert not (tmp_path / "o").exists()
    # A sphere-field option without --spheres used to be ignored (exit 0, nothing randomised).
    done = mc(scenario_file, "--runs", 1, "--sphere-speed", "1", "--out", tmp_path / "o")
    assert done.returncode == 2 and "--sphere-speed needs --spheres" in done.stderr
    assert not (tmp_path / "o").exists()


def test_strict_exits_1_when_a_run_misses_its_target(tmp_path, short_static_scenario):
    # 4 s is too short to reach the target: every run misses.
    path = write_yaml(tmp_path / "short.yaml", short_static_scenario)
    done = mc(path, "--runs", 1, "--workers", 1, "--out", tmp_path / "s", "--strict", "--quiet")
    assert done.returncode == 1
    assert json.loads((tmp_path / "s" / "stats.json").read_text())["missed"] == 1
