"""load_scenario: the CLI's loader and messages, for files and dicts alike."""

from __future__ import annotations

import copy
import math
import pickle
import subprocess

import numpy as np
import pytest

import sidestep
from conftest import SCENARIOS

BAD_YAML = """\
name: bad scenario
model: thrust_attitude
dt: 0.05
duration: 25.0
start: {position: [0, -2, 1]}
target: {position: [2, 10]}
controller:
  type: nmpc
  horizon: 0
  input_bounds: {min: [5, -0.35, -0.35], max: [4, 0.35, 0.35]}
  solvr: {tolerance: 1.0e-5}
"""


def test_every_shipped_scenario_round_trips_through_its_dict_exactly():
    names = sidestep.shipped_scenarios()
    assert {"linear-free", "nonlinear-free", "static-obstacle", "dynamic-obstacle"} <= set(names)
    for name in names:
        scenario = sidestep.load_scenario(sidestep.scenario_path(name))
        assert scenario.name == name
        assert scenario.source_file.endswith(f"{name}.yaml")
        as_dict = scenario.to_dict()
        again = sidestep.load_scenario(as_dict)
        assert again.to_dict() == as_dict  # floats compare exactly
        assert again.steps == scenario.steps == round(scenario.duration / scenario.dt)


def test_static_obstacle_reads_as_the_seed_describes_it():
    d = sidestep.load_scenario(SCENARIOS / "static-obstacle.yaml").to_dict()
    assert d["model"] == "thrust_attitude"
    assert d["obstacles"] == [{"center": [0.0, 8.0, 2.0], "radius": 2.0, "velocity": [0.0, 0.0, 0.0]}]
    assert d["safety_margin"] == 0.5
    assert d["controller"]["horizon"] == 14
    assert d["controller"]["input_bounds"] == {"min": [5.0, -0.35, -0.35], "max": [13.5, 0.35, 0.35]}
    assert d["estimator"]["type"] == "ekf"
    assert d["start"]["attitude"] == [1.0, 0.5]


def test_a_bad_file_raises_scenario_error_with_the_clis_exact_messages(tmp_path, cli):
    path = tmp_path / "bad.yaml"
    path.write_text(BAD_YAML)
    with pytest.raises(sidestep.ScenarioError) as caught:
        sidestep.load_scenario(path)
    error = caught.value
    assert set(error.key_paths) >= {
        "name",
        "target.position",
        "controller.horizon",
        "controller.input_bounds.min",
        "controller.solvr",
    }
    assert error.key_path == error.issues[0].key_path != ""
    horizon = next(i for i in error.issues if i.key_path == "controller.horizon")
    assert horizon.line == 9 and "[1, 1000]" in horizon.message and horizon.file == str(path)
    solvr = next(i for i in error.issues if i.key_path == "controller.solvr")
    assert "did you mean 'solver'" in solvr.message

    validated = subprocess.run([str(cli), "validate", str(path)], capture_output=True, text=True)
    assert validated.returncode == 2
    assert validated.stderr.splitlines() == [f"error: {issue}" for issue in error.issues]
    assert str(error).splitlines() == [line.removeprefix("error: ") for line in validated.stderr.splitlines()]


def test_a_dict_is_held_to_the_same_schema_and_messages_as_a_file(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(BAD_YAML)
    with pytest.raises(sidestep.ScenarioError) as from_file:
        sidestep.load_scenario(path)
    as_dict = {
        "name": "bad scenario",
        "model": "thrust_attitude",
        "dt": 0.05,
        "duration": 25.0,
        "start": {"position": [0, -2, 1]},
        "target": {"position": [2, 10]},
        "controller": {
            "type": "nmpc",
            "horizon": 0,
            "input_bounds": {"min": [5, -0.35, -0.35], "max": [4, 0.35, 0.35]},
            "solvr": {"tolerance": 1e-5},
        },
    }
    with pytest.raises(sidestep.ScenarioError) as from_dict:
        sidestep.load_scenario(as_dict)
    assert [(i.key_path, i.message) for i in from_dict.value.issues] == [
        (i.key_path, i.message) for i in from_file.value.issues
    ]
    assert all(i.file == "<dict>" and i.line == 0 for i in from_dict.value.issues)
    assert str(from_dict.value).splitlines()[0].startswith("<dict>: name: ")


@pytest.mark.parametrize(
    ("change", "key_path", "words"),
    [
        ({"dt": math.nan}, "dt", "finite"),
        ({"dt": math.inf}, "dt", "finite"),
        ({"dt": "0.05"}, "dt", "quoted text"),
        ({"dt": None}, "dt", "nothing"),
        ({"dt": True}, "dt", "expected a number"),
        ({"controller": {"horizon": 1001}}, "controller.horizon", "[1, 1000]"),
        ({"controller": {"horizon": 2.5}}, "controller.horizon", "integer"),
        ({"controller": {"input_bounds": {"min": [1, 2]}}}, "controller.input_bounds.min", "3 numbers"),
        ({"start": {"position": [0, 8, 2]}}, "start.position", "inside obstacles[0]"),
        ({"simulation": {"seed": -1}}, "simulation.seed", "integer"),
        ({"estimator": {"gnss": {"rate": 0}}}, "estimator.gnss.rate", "(0,"),
        ({"obstacles": [{"center": [0, 8, 2], "radius": -1}]}, "obstacles[0].radius", "(0, 1000000]"),
        ({"controler": {}}, "controler", "did you mean 'controller'"),
        ({"safety_margin": {1, 2}}, "safety_margin", "quoted text"),  # a set: not a number
    ],
)
def test_each_bad_value_in_a_dict_names_its_key_path(static_scenario, change, key_path, words):
    bad = copy.deepcopy(static_scenario.to_dict())
    for key, value in change.items():
        if isinstance(value, dict) and isinstance(bad.get(key), dict):
            bad[key].update(value)
        else:
            bad[key] = value
    with pytest.raises(sidestep.ScenarioError) as caught:
        sidestep.load_scenario(bad)
    assert caught.value.key_path == key_path, str(caught.value)
    assert words in str(caught.value)
    assert isinstance(caught.value, ValueError)


def test_numpy_values_in_a_dict_load_as_their_numbers(static_scenario):
    d = static_scenario.to_dict()
    d["start"]["position"] = np.array([0.25, -2.0, 1.0])
    d["dt"] = np.float64(0.05)
    d["controller"]["horizon"] = np.int64(12)
    loaded = sidestep.load_scenario(d).to_dict()
    assert loaded["start"]["position"] == [0.25, -2.0, 1.0]
    assert loaded["controller"]["horizon"] == 12


def test_replace_merges_nested_keys_and_validates(static_scenario):
    changed = static_scenario.replace({"controller": {"horizon": 20}, "simulation": {"seed": 9}})
    d = changed.to_dict()
    assert d["controller"]["horizon"] == 20 and changed.horizon == 20
    assert d["controller"]["weights"] == static_scenario.to_dict()["controller"]["weights"]
    assert changed.seed == 9
    with pytest.raises(sidestep.ScenarioError) as caught:
        static_scenario.replace({"controller": {"horizon": 0}})
    assert caught.value.key_path == "controller.horizon"
    # None removes a key (its default applies); a change that is not a mapping is refused.
    assert "estimator" in static_scenario.to_dict()
    without = static_scenario.replace({"estimator": None}).to_dict()
    assert without["estimator"]["type"] == "none"
    with pytest.raises(TypeError, match="changes must be a mapping"):
        static_scenario.replace(None)


def test_scenario_and_scenario_error_pickle(static_scenario):
    again = pickle.loads(pickle.dumps(static_scenario))
    assert again.to_dict() == static_scenario.to_dict()
    with pytest.raises(sidestep.ScenarioError) as caught:
        static_scenario.replace({"dt": -1})
    restored = pickle.loads(pickle.dumps(caught.value))
    assert restored.issues == caught.value.issues and str(restored) == str(caught.value)


def test_unreadable_paths_and_wrong_types(tmp_path):
    with pytest.raises(sidestep.ScenarioError) as caught:
        sidestep.load_scenario(tmp_path / "missing.yaml")
    assert "cannot open the file" in str(caught.value)
    with pytest.raises(TypeError):
        sidestep.load_scenario(42)  # type: ignore[arg-type]
    with pytest.raises(sidestep.ScenarioError) as caught:
        sidestep.parse_scenario("name: [unclosed", "text.yaml")
    assert str(caught.value).startswith("text.yaml:")
