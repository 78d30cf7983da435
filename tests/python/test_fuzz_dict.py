"""The Python API's dict input under random data (issue 9, item 4): whatever nested dicts,
lists and values a caller passes, ``sidestep.load_scenario``, ``Scenario.replace`` and
``sidestep.simulate`` either work or raise ``sidestep.ScenarioError`` with readable issues:
never another exception, never a crash of the C++ core. A scenario they accept is one the
rest of the API handles: it round-trips through ``to_dict`` and, when small, flies."""

from __future__ import annotations

import copy
import math
import pickle
from decimal import Decimal
from typing import Any

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import sidestep  # noqa: E402

#: A valid scenario that flies in a few milliseconds (10 steps of the linear MPC).
BASE: dict[str, Any] = {
    "name": "fuzz-dict",
    "model": "double_integrator",
    "dt": 0.2,
    "duration": 2.0,
    "start": {"position": [6, 3, 5], "velocity": [0.6, 0.7, 0.4]},
    "target": {"position": [0, 0, 0], "tolerance": 0.05},
    "obstacles": [{"center": [3, 1.5, 2.5], "radius": 0.5, "velocity": [0, 0, 0]}],
    "safety_margin": 0.2,
    "controller": {
        "type": "linear_mpc",
        "horizon": 8,
        "integrator": "euler",
        "weights": {"position": 1, "velocity": 1, "input": 1, "terminal_position": 1, "terminal_velocity": 1},
        "input_bounds": {"min": [-0.7, -0.7, -0.7], "max": [0.7, 0.7, 0.7]},
        "solver": {"tolerance": 1e-5, "max_iterations": 500, "time_limit": 10.0},
    },
    "estimator": {"type": "ekf", "gnss": {"rate": 5.0, "sigma": 0.1, "outages": [[0.4, 0.8]]}},
    "simulation": {"substeps": 4, "seed": 3},
}

#: Keys of the schema, so that random mappings often hit real keys at the wrong place.
SCHEMA_KEYS = sorted(
    {
        "name", "description", "model", "dt", "duration", "start", "target", "obstacles", "safety_margin",
        "controller", "estimator", "disturbance", "sensing", "guidance", "simulation", "position", "velocity",
        "attitude", "tolerance", "center", "radius", "type", "horizon", "integrator", "weights", "input_bounds",
        "solver", "min", "max", "method", "time_limit", "max_iterations", "process_noise", "initial_std", "gnss",
        "rate", "sigma", "outages", "glitches", "start", "end", "offset", "wind", "range", "speed", "substeps",
        "seed", "deceleration", "max_search_work", "no_path_retry",
    }
)

#: Text that has broken parsers before: lone surrogates, NUL, escapes, YAML syntax, long runs.
NASTY_TEXT = [
    "", " ", "\x00", "\ud800", "\udfff", "a\ud800b", "\x1b[31m", "\u2028", "\ufeff", "\U0010ffff", "é" * 30 + "ü",
    "~", "null", "true", "1e999", "-0", "0x10", ".nan", ".inf", "*alias", "&anchor", "!!str", "[", "{", "- ",
    "? ", ": ", "#", "'", '"', "\\", "\n", "\t", "---", "...", "%YAML 1.2", "linear_mpc", "thrust_attitude",
    "k" * 2000,
]

NASTY_NUMBERS = [
    0, -1, 1, 2**63, 2**64, -(2**63) - 1, 10**30, 10**400, 1e308, 5e-324, -0.0, math.inf, -math.inf, math.nan,
    0.1, 1e-300, 1e6, 1e9,
]


class NoToList:
    def __str__(self) -> str:
        return "an object"


class BadStr:
    """An object whose text cannot be made: the API may refuse it, but only as ScenarioError."""

    def __str__(self) -> str:
        return "\ud800 bad"


text = st.one_of(st.text(max_size=20), st.sampled_from(NASTY_TEXT), st.sampled_from(SCHEMA_KEYS))
number = st.one_of(
    st.integers(),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(NASTY_NUMBERS),
    st.builds(np.float64, st.floats()),
    st.builds(np.int64, st.integers(-(2**63), 2**63 - 1)),
)
odd = st.one_of(
    st.none(),
    st.booleans(),
    st.builds(complex, st.floats(allow_nan=False), st.floats(allow_nan=False)),
    st.builds(Decimal, st.sampled_from(["1.5", "NaN", "-Infinity", "1e-9999"])),
    st.binary(max_size=10),
    st.just(NoToList()),
    st.just(BadStr()),
    st.builds(lambda values: np.array(values), st.lists(st.floats(allow_nan=True), max_size=4)),
    st.builds(lambda values: np.array(values, dtype=object), st.lists(st.integers(), max_size=3)),
)
scalar = st.one_of(text, number, odd)
key = st.one_of(st.sampled_from(SCHEMA_KEYS), text, st.integers(), st.none(), st.booleans(), st.floats())
values = st.recursive(
    scalar,
    lambda children: st.one_of(
        st.lists(children, max_size=5),
        st.tuples(children, children, children),
        st.frozensets(st.integers(), max_size=3),
        st.dictionaries(key, children, max_size=6),
    ),
    max_leaves=40,
)
random_dicts = st.dictionaries(key, values, max_size=10)


def _paths(value: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path (keys and list indices) into a nested dict/list, the root included."""
    out = [prefix]
    if isinstance(value, dict):
        for k, v in value.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            out += _paths(v, prefix + (i,))
    return out


@st.composite
def mutated_base(draw) -> dict[str, Any]:
    """BASE with one to four random edits: a value replaced, a key added or a key removed."""
    scenario = copy.deepcopy(BASE)
    for _ in range(draw(st.integers(1, 4))):
        paths = _paths(scenario)
        path = draw(st.sampled_from(paths))
        parent: Any = scenario
        for step in path[:-1]:
            parent = parent[step]
        action = draw(st.sampled_from(["replace", "replace", "add", "remove"]))
        if not path:
            scenario[draw(key)] = draw(values)
        elif action == "replace":
            parent[path[-1]] = draw(values)
        elif action == "add" and isinstance(parent, dict):
            parent[draw(key)] = draw(values)
        elif action == "remove" and isinstance(parent, dict):
            parent.pop(path[-1], None)
        else:
            parent[path[-1]] = draw(values)
    return scenario


def _check_error(error: sidestep.ScenarioError) -> None:
    assert error.issues, "a ScenarioError names at least one problem"
    for issue in error.issues:
        assert isinstance(issue.message, str) and issue.message
        assert isinstance(issue.key_path, str)
        assert issue.file == "<dict>"
        assert issue.line == 0, "a dict has no lines"
        issue.message.encode("utf-8")  # printable text, no lone surrogates
    str(error)
    pickle.loads(pickle.dumps(error))


def _load(data: Any) -> sidestep.Scenario | None:
    """load_scenario(data): the scenario, or None after checking the ScenarioError."""
    try:
        scenario = sidestep.load_scenario(data)
    except sidestep.ScenarioError as error:
        _check_error(error)
        return None
    # What the API does with a valid scenario: round trip, replace, pickle.
    again = sidestep.load_scenario(scenario.to_dict())
    assert again.to_dict() == scenario.to_dict()
    assert pickle.loads(pickle.dumps(scenario)).to_dict() == scenario.to_dict()
    return scenario


FUZZ = settings(
    max_examples=300,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
    database=None,
    derandomize=True,
)


@FUZZ
@given(random_dicts)
def test_random_dicts_are_loaded_or_refused_with_a_scenario_error(data):
    _load(data)


@FUZZ
@given(mutated_base())
def test_edited_valid_scenarios_load_fly_or_are_refused_with_a_scenario_error(data):
    scenario = _load(data)
    if scenario is None:
        return
    # Fly it when it is small (the edits may make a run of 10^6 steps: those are only loaded).
    if scenario.steps <= 50 and scenario.horizon <= 30 and scenario.obstacle_count <= 10:
        result = sidestep.simulate(data)
        assert result.summary["steps"] == scenario.steps
        assert len(result.trajectory["t"]) == scenario.steps


@FUZZ
@given(mutated_base(), st.dictionaries(key, values, max_size=4))
def test_replace_with_random_changes_gives_a_scenario_or_a_scenario_error(data, changes):
    scenario = _load(data)
    if scenario is None:
        return
    try:
        scenario.replace(changes)
    except sidestep.ScenarioError as error:
        _check_error(error)


@pytest.mark.parametrize(
    "data",
    [
        pytest.param({"name": "\ud800"}, id="lone-surrogate-value"),
        pytest.param({"\udfff": 1, **BASE}, id="lone-surrogate-key"),
        pytest.param({**BASE, "description": "bad \ud800 text"}, id="surrogate-in-description"),
        pytest.param({**BASE, "model": "thrust\x1b[31m_attitude"}, id="escape-in-choice"),
        pytest.param({**BASE, "dt": BadStr()}, id="object-with-unencodable-str"),
        pytest.param({**BASE, "dt": 10**5000}, id="integer-of-5000-digits"),
        pytest.param({**BASE, "dt": Decimal("1e-9999")}, id="decimal"),
        pytest.param({**BASE, "obstacles": [[[[[]]]]] * 3}, id="lists-for-spheres"),
        pytest.param({**BASE, "controller": {"horizon": {"deep": {"er": {}}}}}, id="mapping-for-integer"),
    ],
)
def test_known_hard_dicts_are_refused_with_a_scenario_error(data):
    with pytest.raises(sidestep.ScenarioError) as raised:
        sidestep.load_scenario(data)
    _check_error(raised.value)


def test_dicts_nested_deeper_than_python_recursion_are_refused_with_a_scenario_error():
    deep: Any = 1
    for _ in range(5000):
        deep = {"x": deep}
    with pytest.raises(sidestep.ScenarioError) as raised:
        sidestep.load_scenario({**BASE, "description": deep})
    _check_error(raised.value)


def test_a_dict_that_contains_itself_is_refused_with_a_scenario_error():
    looped: dict[str, Any] = copy.deepcopy(BASE)
    looped["start"]["velocity"] = looped
    with pytest.raises(sidestep.ScenarioError) as raised:
        sidestep.load_scenario(looped)
    _check_error(raised.value)
