"""monte_carlo: randomisation from (seed, run) alone, the same results on every executor."""

from __future__ import annotations

import csv
import io
import json
import math

import numpy as np
import pytest

import sidestep
from sidestep._campaign import campaign_stats, deterministic, draw_scenario

RANDOMIZE = {
    "noise_seed": True,
    "obstacle_position": 0.5,
    "obstacle_velocity": [0.2, 0.2, 0.0],
    "start_position": [[-0.3, -2.3, 0.8], [0.3, -1.7, 1.2]],
    "target_position": 0.3,
    "spheres": {"count": (1, 3), "radius": (0.5, 1.5), "offset": 1.0, "speed": 0.3},
}


def binomial_cdf(k, n, p):
    return sum(math.comb(n, i) * p**i * (1 - p) ** (n - i) for i in range(k + 1))


@pytest.mark.parametrize(("events", "trials"), [(1, 10), (3, 50), (5, 20), (17, 1000), (999, 1000), (40, 100)])
def test_clopper_pearson_upper_bound_solves_the_binomial_tail(events, trials):
    bound = sidestep.clopper_pearson_upper(events, trials)
    assert events / trials < bound < 1
    assert binomial_cdf(events, trials, bound) == pytest.approx(0.05, abs=1e-9)


def test_clopper_pearson_edge_cases_and_a_table_value():
    assert sidestep.clopper_pearson_upper(0, 1000) == pytest.approx(1 - 0.05 ** (1 / 1000), rel=1e-12)
    assert sidestep.clopper_pearson_upper(0, 1000) == pytest.approx(3 / 1000, rel=0.01)  # the rule of three
    assert sidestep.clopper_pearson_upper(10, 10) == 1.0
    assert sidestep.clopper_pearson_upper(1, 10) == pytest.approx(0.3942, abs=1e-4)  # one-sided 95 % table
    assert sidestep.clopper_pearson_upper(1, 10, confidence=0.99) > sidestep.clopper_pearson_upper(1, 10)
    with pytest.raises(ValueError):
        sidestep.clopper_pearson_upper(3, 2)


def test_each_runs_draw_depends_on_seed_and_run_alone_and_stays_in_its_ranges(static_scenario):
    base = static_scenario.to_dict()
    spec = sidestep.Randomize.coerce(RANDOMIZE)
    draws = [draw_scenario(base, 11, run, spec) for run in range(60)]
    assert draw_scenario(base, 11, 7, spec) == draws[7]
    assert draw_scenario(base, 12, 7, spec) != draws[7]
    counts = set()
    for d in draws:
        sidestep.load_scenario(d)  # every draw is a valid scenario
        start, target = np.array(d["start"]["position"]), np.array(d["target"]["position"])
        assert np.all(start >= [-0.3, -2.3, 0.8]) and np.all(start <= [0.3, -1.7, 1.2])
        assert np.all(np.abs(target - base["target"]["position"]) <= 0.3)
        counts.add(len(d["obstacles"]))
        for sphere in d["obstacles"]:
            assert 0.5 <= sphere["radius"] <= 1.5
            # drawn within 1 m of the line, then moved by at most 0.5 m per axis
            centre = np.array(sphere["center"])
            assert np.linalg.norm(centre - start) >= sphere["radius"] - 1e-12
            assert np.all(np.abs(sphere["velocity"][:2]) <= 0.3 + 0.2)
        assert d["simulation"]["seed"] != base["simulation"]["seed"]
    assert counts == {1, 2, 3}
    assert len({d["simulation"]["seed"] for d in draws}) == len(draws)


def test_a_field_of_spheres_stays_around_the_path_and_clear_of_start_and_target(static_scenario):
    base = static_scenario.to_dict()
    spec = sidestep.Randomize(noise_seed=False, spheres=sidestep.SphereField(count=(1, 5), clearance=1.0))
    start, target = np.array(base["start"]["position"]), np.array(base["target"]["position"])
    axis = (target - start) / np.linalg.norm(target - start)
    counts = set()
    for run in range(200):
        d = draw_scenario(base, 3, run, spec)
        assert d["simulation"]["seed"] == base["simulation"]["seed"]
        counts.add(len(d["obstacles"]))
        for sphere in d["obstacles"]:
            c = np.array(sphere["center"])
            along = (c - start) @ axis / np.linalg.norm(target - start)
            off_line = np.linalg.norm((c - start) - ((c - start) @ axis) * axis)
            assert 0.2 <= along <= 0.8 and off_line <= 1.5 + 1e-12
            assert np.linalg.norm(c - start) >= sphere["radius"] + 1.0
            assert np.linalg.norm(c - target) >= sphere["radius"] + 1.0
    assert counts == {1, 2, 3, 4, 5}


def test_moving_spheres_never_come_onto_the_target_during_the_flight(static_scenario):
    # A sphere that ends the run on the target makes it unreachable whatever the controller
    # does; the field keeps the target clear over [0, duration], sampled here every 10 ms.
    base = static_scenario.to_dict()
    spec = sidestep.Randomize(noise_seed=False, spheres=sidestep.SphereField(count=(3, 5), speed=1.0, clearance=1.0))
    start, target = np.array(base["start"]["position"]), np.array(base["target"]["position"])
    times = np.arange(0.0, base["duration"] + 1e-9, 0.01)
    moving = 0
    for run in range(100):
        for sphere in draw_scenario(base, 5, run, spec)["obstacles"]:
            c, w = np.array(sphere["center"]), np.array(sphere["velocity"])
            moving += np.linalg.norm(w) > 0.1
            path = c + np.outer(times, w)
            assert np.linalg.norm(c - start) >= sphere["radius"] + 1.0
            assert np.min(np.linalg.norm(path - target, axis=1)) >= sphere["radius"] + 1.0 - 1e-9
    assert moving > 200  # the condition did not just drop the moving ones


def test_a_static_fraction_of_the_field_stands_still(static_scenario):
    base = static_scenario.to_dict()
    spec = sidestep.Randomize(noise_seed=False,
                              spheres=sidestep.SphereField(count=(5, 5), speed=0.5, static_fraction=0.3))
    speeds = [np.linalg.norm(sphere["velocity"]) for run in range(200)
              for sphere in draw_scenario(base, 2, run, spec)["obstacles"]]
    still = sum(speed == 0.0 for speed in speeds) / len(speeds)
    assert 0.25 < still < 0.35  # 1000 spheres: 0.3 +- 3.3 sigma
    assert max(speeds) <= 0.5
    with pytest.raises(ValueError, match="static_fraction"):
        sidestep.SphereField(static_fraction=1.5)


def test_bad_randomize_options_are_refused():
    with pytest.raises(ValueError, match="obstacle_position"):
        sidestep.Randomize(obstacle_position=-1.0)
    with pytest.raises(ValueError, match="unknown randomize"):
        sidestep.Randomize.coerce({"obstacle_positon": 1.0})
    with pytest.raises(ValueError, match="box low"):
        sidestep.Randomize(start_position=[[1, 1, 1], [0, 0, 0]])
    with pytest.raises(ValueError, match="randomize.obstacle_position must be numbers"):
        sidestep.Randomize(obstacle_position="abc")
    with pytest.raises(ValueError, match=r"randomize.start_position must lie within \+-1e\+06"):
        sidestep.Randomize(start_position=1e308)  # numpy's draw used to overflow
    with pytest.raises(ValueError):
        sidestep.SphereField(count=(3, 1))
    # Used to become (1, 3), to fail inside the workers, or to mean True.
    with pytest.raises(ValueError, match="SphereField.count must be two integers"):
        sidestep.SphereField(count=(1.5, 3.7))
    with pytest.raises(ValueError, match="SphereField.count must be"):
        sidestep.SphereField(count=3)
    with pytest.raises(ValueError, match="max_attempts must be an integer"):
        sidestep.Randomize(max_attempts="3")
    with pytest.raises(ValueError, match="max_attempts must be an integer"):
        sidestep.Randomize(max_attempts=2.5)
    with pytest.raises(ValueError, match="noise_seed must be True or False"):
        sidestep.Randomize(noise_seed="no")
    assert sidestep.SphereField(count=np.array([1, 3])).count == (1, 3)


@pytest.fixture(scope="module")
def local_campaign(short_static_scenario):
    return sidestep.monte_carlo(short_static_scenario, runs=6, seed=21, randomize=RANDOMIZE, workers=2, progress=False)


def test_the_local_pool_gives_the_serial_results(short_static_scenario, local_campaign):
    serial = sidestep.monte_carlo(short_static_scenario, runs=6, seed=21, randomize=RANDOMIZE, workers=1, progress=False)
    assert local_campaign.executor == "processes:2" and serial.executor == "serial"
    assert serial.scenarios == local_campaign.scenarios
    assert [deterministic(r) for r in serial.results] == [deterministic(r) for r in local_campaign.results]
    # the runs really differ from one another
    assert len({r["final_position_error"] for r in serial.results}) == 6


def test_a_dask_local_cluster_gives_the_local_pools_results(short_static_scenario, local_campaign):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            on_dask = sidestep.monte_carlo(
                short_static_scenario, runs=6, seed=21, randomize=RANDOMIZE, client=client, progress=False
            )
    assert on_dask.executor.startswith("dask:")
    assert on_dask.scenarios == local_campaign.scenarios
    assert [deterministic(r) for r in on_dask.results] == [deterministic(r) for r in local_campaign.results]


def test_a_recorded_run_replays_to_its_result(local_campaign):
    for run in (0, 5):
        replay = sidestep.simulate(local_campaign.scenarios[run], trajectory=False)
        assert deterministic(replay.summary) == deterministic(local_campaign.results[run])


def test_stats_count_what_the_results_hold(local_campaign):
    results = local_campaign.results
    stats = local_campaign.stats
    n = len(results)
    collisions = sum(r["collision"] for r in results)
    assert stats["runs"] == n == 6
    assert stats["collisions"] == collisions
    assert stats["collision_rate_upper"] == sidestep.clopper_pearson_upper(collisions, n)
    assert stats["reached"] == sum(r["reached"] for r in results)
    clearances = [r["min_clearance"] for r in results]
    assert stats["min_clearance_m"]["min"] == min(clearances)
    assert stats["min_clearance_m"]["p50"] == pytest.approx(float(np.median(clearances)))
    medians = [r["solve_time_ms"]["median"] for r in results]
    assert stats["solve_time_ms"]["median"]["p50"] == pytest.approx(float(np.median(medians)))
    assert stats["solve_time_ms"]["max"] == max(r["solve_time_ms"]["max"] for r in results)
    assert stats["runs_per_s"] == pytest.approx(n / stats["elapsed_s"])
    assert campaign_stats(results) == {k: v for k, v in stats.items() if k in campaign_stats(results)}


def test_rows_flatten_each_summary_and_keep_the_flown_scenario(local_campaign):
    rows = list(csv.DictReader(io.StringIO(local_campaign.csv_text())))
    assert len(rows) == 6
    assert [int(r["run"]) for r in rows] == list(range(6))
    for row, summary, scenario in zip(rows, local_campaign.results, local_campaign.scenarios):
        assert float(row["min_clearance"]) == summary["min_clearance"]
        assert float(row["solve_time_ms.p99"]) == summary["solve_time_ms"]["p99"]
        assert row["collision"] == ("true" if summary["collision"] else "false")
        assert int(row["obstacles"]) == len(scenario["obstacles"])
        assert int(row["noise_seed"]) == scenario["simulation"]["seed"]
        assert json.loads(row["scenario_json"]) == scenario


def test_bad_arguments_are_refused(short_static_scenario):
    with pytest.raises(ValueError, match="runs"):
        sidestep.monte_carlo(short_static_scenario, runs=0)
    with pytest.raises(ValueError, match="seed"):
        sidestep.monte_carlo(short_static_scenario, runs=1, seed=-2)
    with pytest.raises(ValueError, match="workers"):
        sidestep.monte_carlo(short_static_scenario, runs=1, workers=0, progress=False)
    # Checked before the first run (it used to fail after the whole campaign, in its stats).
    for confidence in (1.5, np.nan, 0.0, "0.9"):
        with pytest.raises(ValueError, match="confidence must be in"):
            sidestep.monte_carlo(short_static_scenario, runs=10**6, confidence=confidence, progress=False)
