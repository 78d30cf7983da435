"""plot: the figures draw the run's own numbers."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.collections import PolyCollection
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

import sidestep
from conftest import SCENARIOS


@pytest.fixture(scope="module")
def result(short_static_scenario):
    return sidestep.simulate(short_static_scenario, seed=2)


def test_positions_show_truth_estimate_and_its_three_sigma_band(result, tmp_path):
    figures = sidestep.plot(result)
    assert set(figures) == {"positions", "inputs", "path"}
    tr = result.trajectory
    axes = figures["positions"].axes
    assert len(axes) == 3
    for ax, axis in zip(axes, "xyz"):
        lines = {line.get_label(): line for line in ax.get_lines()}
        np.testing.assert_array_equal(lines["true"].get_ydata(), tr[f"p{axis}"])
        np.testing.assert_array_equal(lines["estimate"].get_ydata(), tr[f"est_p{axis}"])
        band = next(c for c in ax.collections if isinstance(c, PolyCollection))
        y = band.get_paths()[0].vertices[:, 1]
        upper = tr[f"est_p{axis}"] + 3 * tr[f"est_std_p{axis}"]
        lower = tr[f"est_p{axis}"] - 3 * tr[f"est_std_p{axis}"]
        assert y.max() == pytest.approx(upper.max()) and y.min() == pytest.approx(lower.min())
    for name, figure in figures.items():
        figure.savefig(tmp_path / f"{name}.png")
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
    plt.close("all")


def test_inputs_show_their_bounds_and_the_path_its_spheres(result):
    figures = sidestep.plot(result)
    bounds = result.scenario.to_dict()["controller"]["input_bounds"]
    for i, ax in enumerate(figures["inputs"].axes):
        applied, low, high = ax.get_lines()
        assert list(low.get_ydata()) == [bounds["min"][i]] * 2 and list(high.get_ydata()) == [bounds["max"][i]] * 2
        np.testing.assert_array_equal(applied.get_ydata(), result.trajectory[f"u{i + 1}"])
    (ax3,) = figures["path"].axes
    spheres = [c for c in ax3.collections if isinstance(c, Poly3DCollection)]
    assert len(spheres) == result.scenario.obstacle_count == 1
    np.testing.assert_array_equal(ax3.get_lines()[0].get_data_3d()[1], result.trajectory["py"])
    plt.close("all")


def test_a_run_without_estimator_or_obstacles_plots_too():
    figures = sidestep.plot(sidestep.simulate(SCENARIOS / "linear-free.yaml"))
    (ax3,) = figures["path"].axes
    assert not [c for c in ax3.collections if isinstance(c, Poly3DCollection)]
    assert not [c for c in figures["positions"].axes[0].collections if isinstance(c, PolyCollection)]
    plt.close("all")
    with pytest.raises(ValueError, match="no trajectory"):
        sidestep.plot(sidestep.simulate(SCENARIOS / "linear-free.yaml", trajectory=False))
