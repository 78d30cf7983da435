"""One closed-loop run: the C++ simulator, its summary and its trajectory as numpy arrays."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import _core
from ._scenario import Scenario, ScenarioSource, load_scenario

__all__ = ["Result", "simulate", "parse_trajectory_csv", "TIMING_KEYS", "TIMING_COLUMNS"]

#: trajectory.csv columns holding integers (every other numeric column is float64, NaN where
#: the CLI leaves the cell empty); ``status`` holds the solver's status word.
INTEGER_COLUMNS = frozenset({"iterations", "known_obstacles"})
TEXT_COLUMNS = frozenset({"status"})

#: summary keys and trajectory columns that are wall-clock measurements: they differ from run
#: to run of the same scenario and seed (everything else is a function of scenario and seed
#: as long as no solve hits its wall-clock ``time_limit``).
TIMING_KEYS = frozenset({"solve_time_ms", "deadline_misses"})
TIMING_COLUMNS = frozenset({"solve_ms"})


def parse_trajectory_csv(text: str) -> dict[str, np.ndarray]:
    """trajectory.csv text -> one numpy array per column, in the file's column order.

    Numbers are parsed with Python's ``float``, which reads the CLI's shortest round-trip text
    back to the same double; empty cells become NaN; ``iterations`` and ``known_obstacles``
    are int64 and ``status`` is a str array.
    """
    lines = text.splitlines()
    if not lines:
        raise ValueError("empty trajectory.csv text")
    header = lines[0].split(",")
    rows = [line.split(",") for line in lines[1:]]
    for number, row in enumerate(rows, start=2):
        if len(row) != len(header):
            raise ValueError(f"trajectory.csv line {number}: {len(row)} cells, the header has {len(header)}")
    columns: list[tuple[str, ...]] = list(zip(*rows)) if rows else [()] * len(header)
    out: dict[str, np.ndarray] = {}
    for name, cells in zip(header, columns):
        if name in TEXT_COLUMNS:
            out[name] = np.array(cells, dtype=np.str_) if cells else np.array([], dtype=np.str_)
        elif name in INTEGER_COLUMNS:
            out[name] = np.array([int(c) for c in cells], dtype=np.int64)
        else:
            out[name] = np.array([float(c) if c else math.nan for c in cells], dtype=np.float64)
    return out


@dataclass(frozen=True, eq=False)
class Result:
    """One simulated run.

    ``summary`` is the summary.json dict exactly as the CLI writes it; ``trajectory`` maps each
    trajectory.csv column (``t``, ``px``, ..., ``status``, ``obs0_x``, ...) to a numpy array of
    ``scenario.steps`` values, the CLI's values; ``predictions`` holds each step's planned
    positions, shape (K, N + 1, 3) (m).
    """

    scenario: Scenario
    seed: int
    summary: dict[str, Any]
    trajectory: dict[str, np.ndarray]
    predictions: np.ndarray | None
    summary_json: str = field(repr=False)  #: summary.json text, byte for byte the CLI's
    trajectory_csv: str = field(repr=False)  #: trajectory.csv text, byte for byte the CLI's

    @property
    def columns(self) -> list[str]:
        """trajectory.csv's header, in order."""
        return list(self.trajectory)

    def __repr__(self) -> str:
        s = self.summary
        return (
            f"Result(scenario={self.scenario.name!r}, seed={self.seed}, steps={s['steps']}, "
            f"reached={s['reached']}, collision={s['collision']}, min_clearance={s['min_clearance']})"
        )


def _check_seed(seed: Any) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be an integer, not {type(seed).__name__}")
    seed = int(seed)
    if not 0 <= seed < 2**64:
        raise ValueError(f"seed must be in [0, 2^64), got {seed}")
    return seed


def simulate(scenario: ScenarioSource, seed: int | None = None, *, trajectory: bool = True) -> Result:
    """Fly a scenario once in the closed-loop simulator (the CLI's ``sidestep run``).

    ``scenario`` is anything :func:`load_scenario` takes; ``seed`` overrides its
    ``simulation.seed`` (as ``sidestep run --seed``). With ``trajectory=False`` only the
    summary is made (faster, for campaigns): ``trajectory`` is then empty.
    The GIL is released while the C++ simulator runs; Ctrl-C (KeyboardInterrupt) stops it
    between two steps, and nothing of the run is returned.
    """
    if not isinstance(trajectory, (bool, np.bool_)):
        raise ValueError(f"trajectory must be True or False, got {trajectory!r}")
    loaded = load_scenario(scenario)
    checked = None if seed is None else _check_seed(seed)
    summary_text, csv_text, predictions = _core.simulate(loaded._core, checked, trajectory)
    return Result(
        scenario=loaded,
        seed=loaded.seed if checked is None else checked,
        summary=json.loads(summary_text),
        trajectory=parse_trajectory_csv(csv_text) if trajectory else {},
        predictions=predictions,
        summary_json=summary_text,
        trajectory_csv=csv_text,
    )
