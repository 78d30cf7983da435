"""Scenarios: loaded and validated by the C++ loader, the same one the CLI uses."""

from __future__ import annotations

import copy
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple, Union

from . import _core

__all__ = [
    "Scenario",
    "ScenarioError",
    "ScenarioIssue",
    "ScenarioSource",
    "load_scenario",
    "parse_scenario",
    "scenario_path",
    "shipped_scenarios",
]

#: What :func:`load_scenario` accepts: a path to a YAML file, a dict in the file's schema,
#: or an already loaded :class:`Scenario`.
ScenarioSource = Union[str, "os.PathLike[str]", Mapping[str, Any], "Scenario"]

#: Name the messages give a scenario built from a dict.
DICT_SOURCE = "<dict>"


class ScenarioIssue(NamedTuple):
    """One problem found in a scenario, as the CLI reports it."""

    file: str  #: path as given, ``<dict>`` or ``<string>`` for in-memory scenarios
    line: int  #: 1-based line in the file, 0 when unknown (always 0 for a dict)
    key_path: str  #: e.g. ``controller.input_bounds.min``; ``""`` for the whole file
    message: str  #: what is wrong

    def __str__(self) -> str:
        out = self.file
        if self.line > 0:
            out += f":{self.line}"
        out += ": "
        if self.key_path:
            out += f"{self.key_path}: "
        return out + self.message


class ScenarioError(ValueError):
    """A scenario that cannot be used: every problem found, each with its key path.

    ``str(error)`` is one line per problem, exactly the CLI's (without its ``error:`` prefix):
    ``file:line: key.path: what is wrong``.
    """

    def __init__(self, issues: list[ScenarioIssue] | tuple[ScenarioIssue, ...]):
        self.issues: tuple[ScenarioIssue, ...] = tuple(issues)
        super().__init__("\n".join(str(issue) for issue in self.issues))

    @property
    def key_path(self) -> str:
        """The key path of the first problem that has one (``""`` if none has)."""
        return next((issue.key_path for issue in self.issues if issue.key_path), "")

    @property
    def key_paths(self) -> list[str]:
        """The key paths of all problems, in the order reported."""
        return [issue.key_path for issue in self.issues]

    def __reduce__(self):  # picklable, e.g. raised in a campaign worker
        return (ScenarioError, (self.issues,))


class Scenario:
    """A validated scenario (SPEC 2), immutable. Build one with :func:`load_scenario`."""

    __slots__ = ("_core",)

    def __init__(self, core: _core.Scenario):
        if not isinstance(core, _core.Scenario):
            raise TypeError("use sidestep.load_scenario() to make a Scenario")
        self._core = core

    @property
    def name(self) -> str:
        """The scenario's name (names its output folder)."""
        return self._core.name

    @property
    def description(self) -> str:
        return self._core.description

    @property
    def source_file(self) -> str:
        """The file it was read from; ``""`` when built from a dict or text."""
        return self._core.source_file

    @property
    def model(self) -> str:
        """``thrust_attitude`` or ``double_integrator``."""
        return self._core.model

    @property
    def controller_type(self) -> str:
        """``nmpc`` or ``linear_mpc``."""
        return self._core.controller_type

    @property
    def dt(self) -> float:
        """Controller sample time ts (s)."""
        return self._core.dt

    @property
    def duration(self) -> float:
        """Simulated time (s)."""
        return self._core.duration

    @property
    def steps(self) -> int:
        """K = duration / dt rounded: the rows of trajectory.csv."""
        return self._core.steps

    @property
    def horizon(self) -> int:
        """The controller's horizon N."""
        return self._core.horizon

    @property
    def seed(self) -> int:
        """The noise seed (``simulation.seed``)."""
        return self._core.seed

    @property
    def obstacle_count(self) -> int:
        return self._core.obstacle_count

    def to_dict(self) -> dict[str, Any]:
        """The scenario in the file's schema with every default filled in.

        ``load_scenario(s.to_dict())`` gives the same scenario back, exactly (floats included).
        """
        return self._core.to_dict()

    def replace(self, changes: Mapping[str, Any]) -> Scenario:
        """A new scenario with ``changes`` merged in (nested mappings merge key by key, None
        removes the key, so that its default applies, e.g. ``{"sensing": None}``; any other value
        replaces), validated like a file, e.g.
        ``s.replace({"controller": {"solver": {"time_limit": 1.0}}})``."""
        if not isinstance(changes, Mapping):
            raise TypeError(f"changes must be a mapping of keys to new values, got {type(changes).__name__}")
        return load_scenario(_merged(self.to_dict(), changes))

    def __reduce__(self):  # picklable (multiprocessing, Dask) through its dict
        return (_from_dict, (self.to_dict(),))

    def __repr__(self) -> str:
        return (
            f"Scenario(name={self.name!r}, model={self.model!r}, controller={self.controller_type!r}, "
            f"steps={self.steps}, obstacles={self.obstacle_count})"
        )


def _from_dict(data: Mapping[str, Any]) -> Scenario:
    return load_scenario(data)


def _merged(base: dict[str, Any], changes: Mapping[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, value in changes.items():
        if value is None:
            out.pop(key, None)
        elif isinstance(value, Mapping) and isinstance(out.get(key), dict):
            out[key] = _merged(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _plain(value: Any) -> Any:
    """A value JSON can carry to the loader. numpy arrays and scalars become lists and numbers;
    a value of any other type becomes its text, which the loader then rejects with its key path
    (e.g. "expected a number, got the quoted text ...")."""
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        return value
    if isinstance(value, Mapping):
        return {str(k) if not isinstance(k, str) else k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    tolist = getattr(value, "tolist", None)  # numpy arrays and scalars
    if callable(tolist):
        return _plain(tolist())
    return str(value)


def _dict_text(source: Mapping[str, Any]) -> str:
    """The JSON text the loader reads for a dict. A dict that JSON cannot carry is refused as
    the loader refuses a bad file: nested past Python's recursion limit or containing itself,
    or holding an integer of more digits than Python converts to text (4300 by default)."""
    try:
        return json.dumps(_plain(source), allow_nan=True, indent=1)
    except RecursionError:
        message = "nested too deeply, or a dict or list contains itself; a scenario needs 4 levels"
    except ValueError as error:  # int -> str digit limit, circular reference
        message = f"cannot be written as JSON text: {error}"
    raise ScenarioError([ScenarioIssue(DICT_SOURCE, 0, "", message)])


def _raise(issues: list[tuple[str, int, str, str]], keep_lines: bool = True) -> None:
    raise ScenarioError(
        [ScenarioIssue(file, line if keep_lines else 0, key_path, message) for file, line, key_path, message in issues]
    )


def parse_scenario(text: str, name: str = "<string>") -> Scenario:
    """Parse and validate YAML text (``name`` labels it in messages). Raises :class:`ScenarioError`."""
    core, issues = _core.parse_scenario_checked(text, name)
    if issues is not None:
        _raise(issues)
    return Scenario(core)


def load_scenario(source: ScenarioSource) -> Scenario:
    """Load and validate a scenario: a YAML file's path, a dict in the same schema, or a Scenario.

    Files go through the CLI's own loader, so the checks and messages are the CLI's; a dict is
    serialised to JSON text (a subset of YAML) and goes through the same loader, so it is held
    to the same schema (its messages name ``<dict>`` and no line).

    Raises :class:`ScenarioError`, whose ``issues`` each carry the key path, e.g.
    ``controller.input_bounds.min``.
    """
    if isinstance(source, Scenario):
        return source
    if isinstance(source, Mapping):
        core, issues = _core.parse_scenario_checked(_dict_text(source), DICT_SOURCE)
        if issues is not None:
            _raise(issues, keep_lines=False)
        return Scenario(core)
    if isinstance(source, (str, os.PathLike)):
        core, issues = _core.load_scenario_checked(os.fspath(source))
        if issues is not None:
            _raise(issues)
        return Scenario(core)
    raise TypeError(f"load_scenario takes a path, a dict or a Scenario, not {type(source).__name__}")


def _scenario_dirs() -> list[Path]:
    here = Path(__file__).resolve().parent
    dirs = [here / "scenarios"]  # installed with the package
    if env := os.environ.get("SIDESTEP_SCENARIOS"):
        dirs.insert(0, Path(env))
    return dirs


def shipped_scenarios() -> list[str]:
    """Names of the scenarios shipped with the package (the seed's four and more)."""
    names: set[str] = set()
    for folder in _scenario_dirs():
        if folder.is_dir():
            names.update(p.stem for p in folder.glob("*.yaml"))
    return sorted(names)


def scenario_path(name: str) -> Path:
    """Path of a shipped scenario file, e.g. ``scenario_path("static-obstacle")``."""
    for folder in _scenario_dirs():
        candidate = folder / f"{name}.yaml"
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f"no shipped scenario {name!r}; shipped: {', '.join(shipped_scenarios())}")

