"""Shared fixtures of the Python tests (pytest tests/python, after `pip install ".[dask,test]"`)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")  # no display in CI

import sidestep  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
SCENARIOS = REPO / "scenarios"

# A solve cut short by the wall clock (controller.solver.time_limit) depends on the machine's
# load; with room to spare a run is a function of its scenario and seed alone, which is what
# the equality tests below compare.
ROOMY_SOLVER = {"controller": {"solver": {"time_limit": 10.0}}}


@pytest.fixture(scope="session")
def cli() -> Path:
    """The C++ CLI (build/sidestep, or $SIDESTEP_CLI). scripts/test builds it and sets
    SIDESTEP_REQUIRE_CLI=1, so there a missing binary fails instead of skipping."""
    candidates = [os.environ.get("SIDESTEP_CLI"), str(REPO / "build" / "sidestep"), shutil.which("sidestep")]
    for candidate in candidates:
        if candidate and Path(candidate).is_file() and os.access(candidate, os.X_OK):
            return Path(candidate)
    if os.environ.get("SIDESTEP_REQUIRE_CLI") == "1":
        pytest.fail("the sidestep CLI is required (SIDESTEP_REQUIRE_CLI=1) but was not found")
    pytest.skip("the sidestep CLI is not built (scripts/build makes build/sidestep)")


@pytest.fixture(scope="session")
def static_scenario() -> sidestep.Scenario:
    """The seed's static-obstacle scenario with a roomy solver time limit."""
    return sidestep.load_scenario(SCENARIOS / "static-obstacle.yaml").replace(ROOMY_SOLVER)


@pytest.fixture(scope="session")
def short_static_scenario(static_scenario) -> sidestep.Scenario:
    """As static_scenario, 4 s long: the first part of the flight, up to the sphere."""
    return static_scenario.replace({"name": "short-static", "duration": 4.0})


def write_yaml(path: Path, scenario: sidestep.Scenario) -> Path:
    """A scenario as a file the CLI can read (JSON is YAML)."""
    import json

    path.write_text(json.dumps(scenario.to_dict(), indent=2))
    return path
