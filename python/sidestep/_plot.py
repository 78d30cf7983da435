"""Figures of one run, like the seed's: positions with 3-sigma bands, inputs with their bounds,
and the 3D path among the spheres."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # matplotlib is imported when plot() is called
    from matplotlib.figure import Figure

    from ._simulate import Result

__all__ = ["plot"]

_AXES = ("x", "y", "z")


def _input_labels(model: str) -> tuple[str, str, str]:
    if model == "thrust_attitude":
        return ("thrust T [m/s$^2$]", "roll ref [rad]", "pitch ref [rad]")
    return ("$a_x$ [m/s$^2$]", "$a_y$ [m/s$^2$]", "$a_z$ [m/s$^2$]")


def _sphere_mesh(center: np.ndarray, radius: float, resolution: int = 24):
    u = np.linspace(0.0, 2.0 * np.pi, resolution)
    v = np.linspace(0.0, np.pi, resolution // 2)
    x = center[0] + radius * np.outer(np.cos(u), np.sin(v))
    y = center[1] + radius * np.outer(np.sin(u), np.sin(v))
    z = center[2] + radius * np.outer(np.ones_like(u), np.cos(v))
    return x, y, z


def plot(result: Result, *, show: bool = False) -> dict[str, Figure]:
    """Three matplotlib figures of a run (``sidestep.simulate(...)``'s result):

    - ``"positions"``: x, y, z against time, true and estimated, the estimate's 3-sigma band,
      the GNSS fixes and the target;
    - ``"inputs"``: the three inputs against time with their bounds;
    - ``"path"``: the 3D path from start to target with every sphere (drawn where it was when
      the drone came closest to it; a moving sphere's centre track dashed).

    Returns ``{"positions": fig, "inputs": fig, "path": fig}``; ``show=True`` also calls
    ``matplotlib.pyplot.show()``.
    """
    import matplotlib.pyplot as plt

    tr = result.trajectory
    if not tr:
        raise ValueError("this result has no trajectory (simulate(..., trajectory=True) makes one)")
    scenario = result.scenario.to_dict()
    t = tr["t"]
    target = np.asarray(scenario["target"]["position"], dtype=float)
    has_estimate = "est_px" in tr and np.any(np.isfinite(tr["est_px"]))
    title = f"{result.scenario.name} (seed {result.seed})"

    positions, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7), constrained_layout=True)
    for i, (ax, axis) in enumerate(zip(axes, _AXES)):
        ax.plot(t, tr[f"p{axis}"], color="C0", label="true", linewidth=1.5)
        if has_estimate:
            est, std = tr[f"est_p{axis}"], tr[f"est_std_p{axis}"]
            ax.plot(t, est, color="C1", label="estimate", linewidth=1.0)
            ax.fill_between(t, est - 3.0 * std, est + 3.0 * std, color="C1", alpha=0.25, label="estimate $\\pm 3\\sigma$")
        if f"gnss_p{axis}" in tr:
            ax.plot(t, tr[f"gnss_p{axis}"], ".", color="0.5", markersize=2, label="GNSS")
        ax.axhline(target[i], color="C2", linestyle="--", linewidth=1.0, label="target")
        ax.set_ylabel(f"{axis} [m]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize="small", ncol=3)
    axes[-1].set_xlabel("t [s]")
    positions.suptitle(f"{title}: position")

    bounds = scenario["controller"]["input_bounds"]
    inputs, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7), constrained_layout=True)
    for i, (ax, label) in enumerate(zip(axes, _input_labels(result.scenario.model))):
        ax.step(t, tr[f"u{i + 1}"], where="post", color="C0", label="applied")
        ax.axhline(bounds["min"][i], color="C3", linestyle="--", linewidth=1.0, label="bounds")
        ax.axhline(bounds["max"][i], color="C3", linestyle="--", linewidth=1.0)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize="small")
    axes[-1].set_xlabel("t [s]")
    inputs.suptitle(f"{title}: inputs")

    path = plt.figure(figsize=(8, 7), constrained_layout=True)
    # mplot3d sorts artists, not pixels: with computed_zorder off the path stays drawn over
    # the translucent spheres, and the closest approach is marked to show which side it took.
    ax3 = path.add_subplot(projection="3d", computed_zorder=False)
    p = np.column_stack([tr["px"], tr["py"], tr["pz"]])
    ax3.plot(p[:, 0], p[:, 1], p[:, 2], color="C0", label="path", zorder=3)
    start = np.asarray(scenario["start"]["position"], dtype=float)
    ax3.scatter(*start, color="C0", marker="o", label="start", zorder=4)
    ax3.scatter(*target, color="C2", marker="*", s=80, label="target", zorder=4)
    for j, obstacle in enumerate(scenario["obstacles"]):
        centres = np.column_stack([tr[f"obs{j}_x"], tr[f"obs{j}_y"], tr[f"obs{j}_z"]])
        closest = int(np.argmin(np.linalg.norm(p - centres, axis=1))) if len(p) else 0
        radius = float(obstacle["radius"])
        x, y, z = _sphere_mesh(centres[closest] if len(p) else np.asarray(obstacle["center"]), radius)
        ax3.plot_surface(x, y, z, color="C3", alpha=0.2, linewidth=0, zorder=1)
        if np.any(np.asarray(obstacle["velocity"]) != 0):
            ax3.plot(centres[:, 0], centres[:, 1], centres[:, 2], color="C3", linestyle="--", linewidth=0.8, zorder=2)
    if result.summary.get("min_clearance") is not None and scenario["obstacles"]:
        gaps = np.min(
            [np.linalg.norm(p - np.column_stack([tr[f"obs{j}_x"], tr[f"obs{j}_y"], tr[f"obs{j}_z"]]), axis=1)
             - float(o["radius"]) for j, o in enumerate(scenario["obstacles"])],
            axis=0,
        )
        k = int(np.argmin(gaps))
        ax3.scatter(*p[k], color="k", marker="x", s=40, zorder=4,
                    label=f"closest: {gaps[k]:.2f} m at t = {t[k]:.2f} s")
    everything = np.vstack([p, start, target] + [np.asarray(o["center"], dtype=float)[None] for o in scenario["obstacles"]])
    low, high = everything.min(axis=0), everything.max(axis=0)
    half = 0.5 * float(np.max(high - low)) + 1.0
    middle = 0.5 * (low + high)
    ax3.set_xlim(middle[0] - half, middle[0] + half)
    ax3.set_ylim(middle[1] - half, middle[1] + half)
    ax3.set_zlim(middle[2] - half, middle[2] + half)
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("z [m]")
    ax3.legend(loc="upper left", fontsize="small")
    ax3.set_title(f"{title}: path")

    figures = {"positions": positions, "inputs": inputs, "path": path}
    if show:
        plt.show()
    return figures

