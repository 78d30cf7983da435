"""The simulator's controllers and filter, one step at a time, for the user's own loop.

Each class wraps the C++ object the simulator itself uses (the controller comes from the same
factory, with the scenario's horizon, weights, bounds and solver settings). A loop written in
Python with them flies as ``simulate`` does when the scenario has ``guidance: {type: none}``:
with the default route guidance the simulator hands the NMPC one reference per stage along
the planned route, and ``Nmpc.step`` gets what the caller passes as ``target`` (a (3,)
target, or per-stage references of the caller's own).

A controller or filter object may be shared between threads: its calls take turns.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, Union

import numpy as np

from . import _core
from ._scenario import ScenarioSource, load_scenario

__all__ = ["ControlStep", "Nmpc", "LinearMpc", "Ekf", "EkfStep", "ObstaclesLike"]

#: Spheres for a controller step: an (M, 4) array of rows [cx, cy, cz, r], an (M, 7) array of
#: rows [cx, cy, cz, r, wx, wy, wz] (centre at t = 0, radius, velocity), or a list of
#: mappings ``{"center": [..], "radius": r, "velocity": [..]}`` as in a scenario file.
ObstaclesLike = Union[None, np.ndarray, Iterable[Mapping[str, Any]], Iterable[Iterable[float]]]


@dataclass(frozen=True, eq=False)
class ControlStep:
    """What one controller step returned."""

    u: np.ndarray  #: (3,) float64, the input to apply from t to t + ts
    status: str  #: the solver's status word: converged, max_iterations, max_rounds, stalled, time_limit, fallback, ...
    iterations: int  #: solver iterations of this step
    constraint_violation: float  #: largest obstacle-constraint violation of the plan (m^2)
    predicted_positions: np.ndarray  #: (N + 1, 3) float64, p_0 .. p_N of the plan (m)

    @property
    def converged(self) -> bool:
        return self.status == "converged"


_SPHERE_KEYS = ("center", "radius", "velocity")


def _sphere_row(sphere: Mapping[str, Any], index: int) -> list[float]:
    where = f"obstacles[{index}]"
    unknown = sorted(str(key) for key in sphere if key not in _SPHERE_KEYS)
    if unknown:
        raise ValueError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(_SPHERE_KEYS)})")
    for key in ("center", "radius"):
        if key not in sphere:
            raise ValueError(f"{where}: {key} is missing")
    radius = sphere["radius"]
    if isinstance(radius, (bool, str, bytes)) or np.ndim(radius) != 0:
        raise ValueError(f"{where}.radius must be a number, got {radius!r}")
    center = _vector(sphere["center"], 3, f"{where}.center")
    velocity = _vector(sphere.get("velocity", (0.0, 0.0, 0.0)), 3, f"{where}.velocity")
    return [*center, float(radius), *velocity]


def _obstacle_rows(obstacles: ObstaclesLike) -> np.ndarray:
    if obstacles is None:
        return np.zeros((0, 7))
    if not isinstance(obstacles, np.ndarray):
        if isinstance(obstacles, Mapping) or not isinstance(obstacles, Iterable):
            raise ValueError("obstacles must be an (M, 4) or (M, 7) array or a list of sphere mappings")
        obstacles = list(obstacles)  # a generator is read once
        if obstacles and any(isinstance(sphere, Mapping) for sphere in obstacles):
            for index, sphere in enumerate(obstacles):
                if not isinstance(sphere, Mapping):
                    raise ValueError(f"obstacles[{index}] must be a mapping with center, radius, velocity")
            rows = [_sphere_row(sphere, index) for index, sphere in enumerate(obstacles)]
            return np.asarray(rows, dtype=np.float64).reshape(-1, 7)
    try:
        rows = np.asarray(obstacles, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"obstacles must be an (M, 4) or (M, 7) array of numbers: {error}") from None
    if rows.ndim == 1 and rows.size == 0:
        return np.zeros((0, 7))
    if rows.ndim != 2 or rows.shape[1] not in (4, 7):
        raise ValueError(f"obstacles must be (M, 4) or (M, 7), got shape {rows.shape}")
    if rows.shape[1] == 4:
        rows = np.hstack([rows, np.zeros((rows.shape[0], 3))])
    return np.ascontiguousarray(rows)


def _vector(value: Any, size: int, what: str) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be {size} numbers, got {value!r}") from None
    if array.shape != (size,):
        raise ValueError(f"{what} must have shape ({size},), got {array.shape}")
    return array


def _count(value: Any, what: str, low: int, high: int) -> int:
    """An integer in [low, high] (an int or numpy integer; not a bool, float or string)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not low <= value <= high:
        raise ValueError(f"{what} must be an integer in [{low}, {high}], got {value!r}")
    return int(value)


#: The loader's limit on a scenario's spheres (io/scenario_loader.hpp kMaxObstacles).
MAX_OBSTACLES = 1000


class _Controller:
    _expected_type = ""

    def __init__(self, scenario: ScenarioSource, max_obstacles: int | None):
        self.scenario = load_scenario(scenario)
        if self.scenario.controller_type != self._expected_type:
            raise ValueError(
                f"scenario {self.scenario.name!r} has controller.type {self.scenario.controller_type}; "
                f"{type(self).__name__} needs {self._expected_type}"
            )
        capacity = (
            self.scenario.obstacle_count
            if max_obstacles is None
            else _count(max_obstacles, "max_obstacles", 0, MAX_OBSTACLES)
        )
        if self.scenario.model == "thrust_attitude":
            self._impl = _core.ControllerThrustAttitude(self.scenario._core, capacity)
            self.nx = 8
        else:
            self._impl = _core.ControllerDoubleIntegrator(self.scenario._core, capacity)
            self.nx = 6
        self.nu = 3

    @property
    def horizon(self) -> int:
        """N, the number of input stages."""
        return self._impl.horizon

    @property
    def max_obstacles(self) -> int:
        """How many spheres one step takes."""
        return self._impl.capacity

    def reset(self) -> None:
        """Forget the warm start."""
        self._impl.reset()

    def _step(self, x: Any, t: float, target: Any, obstacles: ObstaclesLike) -> ControlStep:
        state = _vector(x, self.nx, "x")
        try:
            references = np.ascontiguousarray(np.asarray(target, dtype=np.float64))
        except (TypeError, ValueError):
            raise ValueError(f"target must be a 3-vector or an (N+1, 3) array, got {target!r}") from None
        u, status, iterations, violation, predicted = self._impl.step(
            state, float(t), references, _obstacle_rows(obstacles)
        )
        return ControlStep(np.asarray(u, dtype=np.float64), status, int(iterations), float(violation), predicted)


class Nmpc(_Controller):
    """The nonlinear MPC (ALM + PANOC) of a scenario whose ``controller.type`` is ``nmpc``:
    horizon, integrator, weights, input bounds, safety margin and solver settings all come from
    the scenario, built by the simulator's own factory.

    ``max_obstacles`` sets how many spheres a step takes (default: the scenario's count).
    The state is [p(3), v(3), roll, pitch] for ``thrust_attitude`` (8), [p, v] for
    ``double_integrator`` (6); inputs are [T, roll_ref, pitch_ref] or [ax, ay, az].
    """

    _expected_type = "nmpc"

    def __init__(self, scenario: ScenarioSource, *, max_obstacles: int | None = None):
        super().__init__(scenario, max_obstacles)

    def step(self, x: Any, t: float, target: Any, obstacles: ObstaclesLike = None) -> ControlStep:
        """One control step at time ``t`` (s) from state ``x``.

        ``target``: the position to reach, shape (3,), or per-stage references p*_0..p*_N,
        shape (N + 1, 3). ``obstacles``: the spheres to keep out of (each inflated by the
        scenario's safety margin), centres given at t = 0 and moving at their velocity.
        Warm-starts from the previous step. Never raises for a bad solve: see ``status``.
        Raises ValueError for bad arguments: a wrong shape, a value that is not finite, a
        radius not > 0, an unknown key in a sphere mapping.
        """
        return self._step(x, t, target, obstacles)

    def set_external_acceleration(self, acceleration: Any) -> None:
        """A known acceleration (m/s^2, e.g. the filter's wind estimate) the prediction adds."""
        self._impl.set_external_acceleration(_vector(acceleration, 3, "acceleration"))


class LinearMpc(_Controller):
    """The linear MPC (exact box-constrained QP) of a ``double_integrator`` scenario whose
    ``controller.type`` is ``linear_mpc``. It knows no obstacles."""

    _expected_type = "linear_mpc"

    def __init__(self, scenario: ScenarioSource):
        super().__init__(scenario, 0)

    def step(self, x: Any, target: Any, t: float = 0.0) -> ControlStep:
        """One step from state ``x`` = [p, v] (6,) toward ``target`` (3,); ``iterations`` counts
        the QP's Newton steps, ``predicted_positions`` is the plan (N + 1, 3)."""
        return self._step(x, t, _vector(target, 3, "target"), None)


@dataclass(frozen=True, eq=False)
class EkfStep:
    """The filter after one step."""

    x: np.ndarray  #: (nx,) float64, the state estimate
    covariance: np.ndarray  #: (nx, nx) float64, its covariance
    position_std: np.ndarray  #: (3,) float64, 1-sigma of each position axis (m)
    wind: np.ndarray  #: (3,) float64, the estimated unknown acceleration (m/s^2)
    #: no_fix (no GNSS this step), accepted, rejected (NIS above the gate), reset (position
    #: reset to the fix after a long rejection) or invalid (a non-finite fix, or a
    #: covariance no longer positive definite: the fix is ignored)
    status: str
    nis: float  #: the fix's normalised innovation squared, NaN without one
    innovation: np.ndarray  #: (3,) z - p_predicted (m), zero without a fix


class Ekf:
    """The extended Kalman filter on GNSS position fixes, for ``thrust_attitude`` (8 states)
    or ``double_integrator`` (6 states), with optional wind states.

    The keywords but ``integrator`` and ``gnss_sigma`` are fields of the C++ ``EkfParams``
    (same defaults); ``gnss_sigma`` is the default per-axis std of a fix (:meth:`update`).
    ``integrator`` defaults to the simulator's choice: ``exact`` for the double integrator,
    ``rk4`` for thrust_attitude.
    :meth:`from_scenario` makes the filter the simulator runs for a scenario.
    The filter starts at x = 0 with its initial covariance: call :meth:`reset` first.
    """

    def __init__(
        self,
        model: str = "thrust_attitude",
        dt: float = 0.05,
        *,
        integrator: str | None = None,
        gnss_sigma: float = 0.1,
        process_noise: float = 0.1,
        attitude_process_noise: float = 0.01,
        initial_std_position: float = 0.5,
        initial_std_velocity: float = 0.5,
        initial_std_attitude: float = 0.1,
        nis_gate: float = math.inf,
        reset_after: float = math.inf,
        estimate_wind: bool = False,
        wind_process_noise: float = 0.01,
        initial_std_wind: float = 0.5,
    ):
        numbers = {
            "dt": dt, "gnss_sigma": gnss_sigma, "process_noise": process_noise,
            "attitude_process_noise": attitude_process_noise, "initial_std_position": initial_std_position,
            "initial_std_velocity": initial_std_velocity, "initial_std_attitude": initial_std_attitude,
            "nis_gate": nis_gate, "reset_after": reset_after, "wind_process_noise": wind_process_noise,
            "initial_std_wind": initial_std_wind,
        }
        for name, value in numbers.items():
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise ValueError(f"{name} must be a number, got {value!r}")
        if not isinstance(estimate_wind, (bool, np.bool_)):
            raise ValueError(f"estimate_wind must be True or False, got {estimate_wind!r}")
        params = _core.EkfParams()
        params.process_noise = process_noise
        params.attitude_process_noise = attitude_process_noise
        params.initial_std_position = initial_std_position
        params.initial_std_velocity = initial_std_velocity
        params.initial_std_attitude = initial_std_attitude
        params.nis_gate = nis_gate
        params.reset_after = reset_after
        params.estimate_wind = estimate_wind
        params.wind_process_noise = wind_process_noise
        params.initial_std_wind = initial_std_wind
        self._init(model, dt, integrator, params, gnss_sigma)

    def _init(self, model: str, dt: float, integrator: str | None, params: Any, gnss_sigma: float) -> None:
        if model == "thrust_attitude":
            cls, self.nx, default = _core.EkfThrustAttitude, 8, "rk4"
        elif model == "double_integrator":
            cls, self.nx, default = _core.EkfDoubleIntegrator, 6, "exact"
        else:
            raise ValueError(f"model must be thrust_attitude or double_integrator, got {model!r}")
        name = integrator or default
        try:
            kind = _core.Integrator.__members__[name]
        except KeyError:
            raise ValueError(f"integrator must be euler, exact or rk4, got {name!r}") from None
        if model == "thrust_attitude" and name == "exact":
            raise ValueError("thrust_attitude has no exact discretisation; use euler or rk4")
        if model == "double_integrator" and name == "rk4":
            raise ValueError("double_integrator takes euler or exact")
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be finite and > 0, got {dt}")
        if not (gnss_sigma > 0 and math.isfinite(gnss_sigma)):
            raise ValueError(f"gnss_sigma must be finite and > 0, got {gnss_sigma}")
        self.model = model
        self.dt = float(dt)
        self.integrator = name
        self.gnss_sigma = float(gnss_sigma)
        self._impl = cls(kind, self.dt, params)

    @classmethod
    def from_scenario(cls, scenario: ScenarioSource) -> Ekf:
        """The filter the simulator runs for ``scenario``: its ``estimator`` block (noise,
        initial std, GNSS sigma), the 99.9 % innovation gate (NIS 16.27), a position reset
        after 5 s of rejected fixes, wind estimation, and the simulator's integrator."""
        loaded = load_scenario(scenario)
        self = cls.__new__(cls)
        gnss_sigma = loaded.to_dict()["estimator"]["gnss"]["sigma"]
        self._init(loaded.model, loaded.dt, None, _core.simulator_ekf_params(loaded._core), gnss_sigma)
        return self

    def reset(self, x0: Any, time: float = 0.0, covariance: Any = None) -> None:
        """State x0 (nx,), covariance (nx, nx) or the initial one, wind zero, clock at ``time``."""
        p0 = None if covariance is None else np.asarray(covariance, dtype=np.float64)
        self._impl.reset(_vector(x0, self.nx, "x0"), float(time), p0)

    def predict(self, u: Any) -> None:
        """Propagate over one sample time with input ``u`` (3,)."""
        self._impl.predict(_vector(u, 3, "u"))

    def update(self, position: Any, sigma: float | None = None) -> EkfStep:
        """Fuse a GNSS position fix (3,) (m) taken now, with per-axis std ``sigma`` (default
        ``gnss_sigma``)."""
        fix = _vector(position, 3, "position")
        accepted, reset, nis, innovation = self._impl.update(
            fix, self.gnss_sigma if sigma is None else float(sigma), True
        )
        if accepted:
            status = "accepted"
        elif reset:
            status = "reset"
        elif math.isnan(nis):
            status = "invalid"
        else:
            status = "rejected"
        return self._snapshot(status, nis, innovation)

    def step(self, u: Any = None, gnss: Any = None, sigma: float | None = None) -> EkfStep:
        """One sample time as the simulator runs it: predict with the input applied over the
        last ts (``u``, skipped when None, i.e. at the first step), then fuse the fix that
        arrived (``gnss``, (3,) or None)."""
        if u is not None:
            self.predict(u)
        if gnss is None:
            return self._snapshot("no_fix", math.nan, np.zeros(3))
        return self.update(gnss, sigma)

    def _snapshot(self, status: str, nis: float, innovation: Any) -> EkfStep:
        return EkfStep(
            x=self.x,
            covariance=self.covariance,
            position_std=self.position_std,
            wind=self.wind,
            status=status,
            nis=float(nis),
            innovation=np.asarray(innovation, dtype=np.float64),
        )

    @property
    def x(self) -> np.ndarray:
        """The state estimate (nx,)."""
        return np.array(self._impl.state, dtype=np.float64)

    @property
    def covariance(self) -> np.ndarray:
        """P of the model states (nx, nx)."""
        return np.array(self._impl.covariance, dtype=np.float64)

    @property
    def position_std(self) -> np.ndarray:
        return np.array(self._impl.position_std, dtype=np.float64)

    @property
    def wind(self) -> np.ndarray:
        return np.array(self._impl.wind_estimate, dtype=np.float64)

    @property
    def time(self) -> float:
        return self._impl.time

    @property
    def reset_count(self) -> int:
        return self._impl.reset_count

    def nees(self, truth: Any) -> float:
        """Normalised estimation error squared of the true state (nx,)."""
        return self._impl.nees(_vector(truth, self.nx, "truth"))
