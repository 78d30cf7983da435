"""sidestep: fly a UAV to its target around (moving) spheres, from Python.

The C++ core (loader, closed-loop simulator, NMPC, linear MPC, EKF) bound with pybind11,
numpy in and out, matplotlib figures, and Monte Carlo campaigns on the local cores or Dask::

    import sidestep
    scenario = sidestep.load_scenario(sidestep.scenario_path("static-obstacle"))
    result = sidestep.simulate(scenario, seed=3)
    result.summary["min_clearance"], result.trajectory["px"]
    sidestep.plot(result)
    campaign = sidestep.monte_carlo(scenario, runs=100, seed=1,
                                    randomize={"obstacle_position": 0.5})
    campaign.stats["collision_rate_upper"]
"""

from ._campaign import Campaign, Randomize, SphereField, clopper_pearson_upper, monte_carlo
from ._controllers import ControlStep, Ekf, EkfStep, LinearMpc, Nmpc
from ._plot import plot
from ._scenario import (
    Scenario,
    ScenarioError,
    ScenarioIssue,
    load_scenario,
    parse_scenario,
    scenario_path,
    shipped_scenarios,
)
from ._simulate import TIMING_COLUMNS, TIMING_KEYS, Result, simulate

try:
    from importlib.metadata import version as _version

    __version__ = _version("sidestep")
except Exception:  # pragma: no cover - not installed as a distribution
    __version__ = "0+unknown"

__all__ = [
    "Campaign",
    "ControlStep",
    "Ekf",
    "EkfStep",
    "LinearMpc",
    "Nmpc",
    "Randomize",
    "Result",
    "Scenario",
    "ScenarioError",
    "ScenarioIssue",
    "SphereField",
    "TIMING_COLUMNS",
    "TIMING_KEYS",
    "clopper_pearson_upper",
    "load_scenario",
    "monte_carlo",
    "parse_scenario",
    "plot",
    "scenario_path",
    "shipped_scenarios",
    "simulate",
]
