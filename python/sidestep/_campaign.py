"""Monte Carlo campaigns: many randomised flights of one scenario, on the local cores or Dask.

Each run's randomisation is drawn from a generator seeded with (campaign seed, run index)
only, and each run is one call of the C++ simulator on a scenario validated by the loader, so
a run's result does not depend on where it ran or in what order (only the wall-clock
measurements differ, see ``TIMING_KEYS``; and a solve cut short by the scenario's wall-clock
``controller.solver.time_limit`` depends on the machine's load: give it room when runs must
be reproducible to the bit).
"""

from __future__ import annotations

import copy
import csv
import io
import json
import math
import os
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Union

import numpy as np

from ._scenario import ScenarioError, ScenarioSource, load_scenario
from ._simulate import TIMING_KEYS, simulate

__all__ = [
    "Campaign",
    "Randomize",
    "SphereField",
    "monte_carlo",
    "run_one",
    "clopper_pearson_upper",
    "campaign_stats",
    "deterministic",
    "draw_scenario",
]

#: A randomised 3-vector: a half-width (a number, or one per axis) around the scenario's
#: nominal value, drawn uniformly in [nominal - h, nominal + h]; or an absolute box
#: ``[[x_lo, y_lo, z_lo], [x_hi, y_hi, z_hi]]`` drawn uniformly, whatever the nominal.
Spread = Union[float, Sequence[float], Sequence[Sequence[float]]]


#: The loader's largest coordinate (io/scenario_loader.hpp kMaxCoordinate, m).
_MAX_SPREAD = 1.0e6


def _spread(value: Spread | None, name: str) -> np.ndarray | None:
    if value is None:
        return None
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"randomize.{name} must be numbers, got {value!r}") from None
    if not np.all(np.isfinite(array)):
        raise ValueError(f"randomize.{name} must be finite, got {value!r}")
    if np.any(np.abs(array) > _MAX_SPREAD):
        # The loader's limit on coordinates; beyond it the draw itself overflows.
        raise ValueError(f"randomize.{name} must lie within +-{_MAX_SPREAD:g}, got {value!r}")
    if array.shape in ((), (3,)):
        if np.any(array < 0):
            raise ValueError(f"randomize.{name}: a half-width must be >= 0, got {value!r}")
        return np.broadcast_to(array, (3,)).copy()
    if array.shape == (2, 3):
        if np.any(array[0] > array[1]):
            raise ValueError(f"randomize.{name}: box low {array[0].tolist()} is above high {array[1].tolist()}")
        return array
    raise ValueError(
        f"randomize.{name} must be a half-width (a number or 3 numbers) or a box [[lo x3], [hi x3]], got {value!r}"
    )


def _pair(value: Sequence[float], name: str, low: float, integer: bool = False) -> tuple:
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)) or len(value) != 2:
        raise ValueError(f"{name} must be (min, max), got {value!r}")
    if integer and any(isinstance(v, bool) or not isinstance(v, (int, np.integer)) for v in value):
        raise ValueError(f"{name} must be two integers (min, max), got {value!r}")
    a, b = (int(v) for v in value) if integer else (float(v) for v in value)
    if not (math.isfinite(a) and math.isfinite(b)) or a < low or a > b:
        raise ValueError(f"{name} must be (min, max) with {low} <= min <= max, got {value!r}")
    return (a, b)


@dataclass(frozen=True)
class SphereField:
    """Replaces the scenario's obstacles by ``count`` spheres drawn around the start-target line.

    Each centre is at a uniform fraction ``along`` of the way from start to target, moved off
    the line by a uniform distance in [0, ``offset``] (m) in a uniformly drawn direction
    perpendicular to it; the radius is uniform in ``radius`` (m); the velocity has a uniform
    direction and a speed uniform in [0, ``speed``] (m/s), except that a fraction
    ``static_fraction`` of them (each with that probability) stand still. A sphere is drawn again when its
    surface comes within ``clearance`` (m) of the start at t = 0, or of the target at any time
    of the flight (0 to the scenario's ``duration``, the centre moving in a straight line): a
    sphere that ends the run on the target would make the target unreachable, which says
    nothing about the controller. Spheres still cross the path and sweep past the hover point.
    """

    count: tuple[int, int] = (1, 5)  #: number of spheres, min and max inclusive
    radius: tuple[float, float] = (0.5, 2.0)
    along: tuple[float, float] = (0.2, 0.8)
    offset: float = 1.5
    speed: float = 0.0
    clearance: float = 1.0
    static_fraction: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "count", _pair(self.count, "SphereField.count", 0, integer=True))
        object.__setattr__(self, "radius", _pair(self.radius, "SphereField.radius", 0.0))
        object.__setattr__(self, "along", _pair(self.along, "SphereField.along", 0.0))
        if self.radius[0] <= 0:
            raise ValueError("SphereField.radius must be > 0")
        if self.along[1] > 1:
            raise ValueError("SphereField.along must lie in [0, 1]")
        for name in ("offset", "speed", "clearance"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"SphereField.{name} must be finite and >= 0")
            object.__setattr__(self, name, value)
        if not 0.0 <= self.static_fraction <= 1.0:
            raise ValueError("SphereField.static_fraction must lie in [0, 1]")


@dataclass(frozen=True)
class Randomize:
    """What a campaign draws anew for every run (everything else is the scenario's).

    ``noise_seed``: a fresh ``simulation.seed`` per run (process noise, GNSS noise, filter
    start, obstacle detections); else every run uses the scenario's seed.
    ``obstacle_position`` / ``obstacle_velocity``: each obstacle's centre (at t = 0) and
    velocity. ``start_position``, ``start_velocity``, ``target_position``: the start and the
    target. Each is a :data:`Spread`: a half-width around the nominal value, or an absolute box.
    ``spheres``: replace the obstacles by a random field (:class:`SphereField`), drawn before
    ``obstacle_*`` are applied to it.
    A draw that the loader rejects (a start or target inside a sphere) is drawn again, up to
    ``max_attempts`` times.
    """

    noise_seed: bool = True
    obstacle_position: Spread | None = None
    obstacle_velocity: Spread | None = None
    start_position: Spread | None = None
    start_velocity: Spread | None = None
    target_position: Spread | None = None
    spheres: SphereField | Mapping[str, Any] | None = None
    max_attempts: int = 100

    def __post_init__(self) -> None:
        for name in ("obstacle_position", "obstacle_velocity", "start_position", "start_velocity", "target_position"):
            checked = _spread(getattr(self, name), name)
            object.__setattr__(self, name, None if checked is None else checked.tolist())
        if isinstance(self.spheres, Mapping):
            object.__setattr__(self, "spheres", SphereField(**self.spheres))
        elif self.spheres is not None and not isinstance(self.spheres, SphereField):
            raise TypeError("randomize.spheres must be a SphereField, a mapping of its fields, or None")
        attempts = self.max_attempts
        if isinstance(attempts, bool) or not isinstance(attempts, (int, np.integer)) or attempts < 1:
            raise ValueError(f"randomize.max_attempts must be an integer >= 1, got {attempts!r}")
        object.__setattr__(self, "max_attempts", int(attempts))
        if not isinstance(self.noise_seed, (bool, np.bool_)):
            raise ValueError(f"randomize.noise_seed must be True or False, got {self.noise_seed!r}")

    @classmethod
    def coerce(cls, value: Randomize | Mapping[str, Any] | None) -> Randomize:
        """A Randomize from itself, a mapping of its fields, or None (noise seeds only)."""
        if value is None:
            return cls()
        if isinstance(value, Randomize):
            return value
        if isinstance(value, Mapping):
            known = {f.name for f in fields(cls)}
            unknown = sorted(set(value) - known)
            if unknown:
                raise ValueError(f"unknown randomize option(s) {unknown}; known: {sorted(known)}")
            return cls(**value)
        raise TypeError("randomize must be a Randomize, a mapping of its fields, or None")

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        if self.spheres is not None:
            out["spheres"] = asdict(self.spheres)
        return out


# ---------------------------------------------------------------------------------------
# Drawing one run's scenario


def _draw(rng: np.random.Generator, nominal: Sequence[float], spread: list | None) -> list[float]:
    if spread is None:
        return [float(v) for v in nominal]
    s = np.asarray(spread, dtype=np.float64)
    if s.shape == (3,):
        value = np.asarray(nominal, dtype=np.float64) + rng.uniform(-s, s)
    else:
        value = rng.uniform(s[0], s[1])
    return [float(v) for v in value]


def _unit(rng: np.random.Generator, perpendicular_to: np.ndarray | None = None) -> np.ndarray:
    while True:
        v = rng.standard_normal(3)
        if perpendicular_to is not None:
            v -= v.dot(perpendicular_to) * perpendicular_to
        norm = np.linalg.norm(v)
        if norm > 1e-9:
            return v / norm


def _closest_approach(centre: np.ndarray, velocity: np.ndarray, point: np.ndarray, duration: float) -> float:
    """The least distance from ``point`` of a centre moving as centre + velocity t, t in [0, duration]."""
    speed2 = float(velocity @ velocity)
    t = 0.0 if speed2 == 0.0 else min(max(float((point - centre) @ velocity) / speed2, 0.0), duration)
    return float(np.linalg.norm(centre + velocity * t - point))


def _sphere_field(rng: np.random.Generator, spec: SphereField, start: np.ndarray, target: np.ndarray,
                  duration: float, attempts: int) -> list[dict[str, Any]]:
    line = target - start
    length = float(np.linalg.norm(line))
    axis = line / length if length > 0 else np.array([1.0, 0.0, 0.0])
    count = int(rng.integers(spec.count[0], spec.count[1] + 1))
    spheres = []
    for index in range(count):
        for _ in range(attempts):
            centre = start + rng.uniform(*spec.along) * line
            centre = centre + rng.uniform(0.0, spec.offset) * _unit(rng, axis)
            radius = float(rng.uniform(*spec.radius))
            velocity = _unit(rng) * rng.uniform(0.0, spec.speed) if spec.speed > 0 else np.zeros(3)
            if spec.static_fraction > 0 and rng.uniform() < spec.static_fraction:
                velocity = np.zeros(3)
            gap = radius + spec.clearance
            if (np.linalg.norm(start - centre) >= gap
                    and _closest_approach(centre, velocity, target, duration) >= gap):
                spheres.append({"center": centre.tolist(), "radius": radius, "velocity": velocity.tolist()})
                break
        else:
            raise ValueError(
                f"sphere {index}: no draw in {attempts} attempts keeps {spec.clearance} m clear of the start and "
                "the target; make SphereField.radius, along, speed or clearance smaller"
            )
    return spheres


def run_generator(seed: int, run: int) -> np.random.Generator:
    """The generator of run ``run`` of a campaign seeded ``seed``: a function of the two only."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(run)]))


def draw_scenario(base: Mapping[str, Any], seed: int, run: int, randomize: Randomize) -> dict[str, Any]:
    """The scenario dict of one run: ``base`` with what ``randomize`` asks drawn anew, validated
    by the loader (redrawn when it is rejected). Deterministic in (base, seed, run, randomize)."""
    rng = run_generator(seed, run)
    noise_seed = int(rng.integers(0, 2**63)) if randomize.noise_seed else None
    last_error: ScenarioError | None = None
    for _ in range(randomize.max_attempts):
        s = copy.deepcopy(dict(base))
        if noise_seed is not None:
            s.setdefault("simulation", {})["seed"] = noise_seed
        s["start"]["position"] = _draw(rng, s["start"]["position"], randomize.start_position)
        s["start"]["velocity"] = _draw(rng, s["start"].get("velocity", [0, 0, 0]), randomize.start_velocity)
        s["target"]["position"] = _draw(rng, s["target"]["position"], randomize.target_position)
        if randomize.spheres is not None:
            s["obstacles"] = _sphere_field(
                rng,
                randomize.spheres,
                np.asarray(s["start"]["position"]),
                np.asarray(s["target"]["position"]),
                float(s.get("duration", 0.0)),
                randomize.max_attempts,
            )
        for obstacle in s.get("obstacles", []):
            obstacle["center"] = _draw(rng, obstacle["center"], randomize.obstacle_position)
            obstacle["velocity"] = _draw(rng, obstacle.get("velocity", [0, 0, 0]), randomize.obstacle_velocity)
        try:
            load_scenario(s)
        except ScenarioError as error:
            last_error = error
            continue
        return s
    assert last_error is not None
    raise ScenarioError(
        [issue._replace(message=f"run {run}: no valid draw in {randomize.max_attempts} attempts: {issue.message}")
         for issue in last_error.issues]
    )


def run_one(base: Mapping[str, Any], seed: int, run: int, randomize: Randomize) -> dict[str, Any]:
    """One run of a campaign: ``{"run", "scenario" (the drawn dict), "summary"}``. A plain
    module-level function, so that process pools and Dask workers can import it."""
    scenario = draw_scenario(base, seed, run, randomize)
    summary = simulate(scenario, trajectory=False).summary
    return {"run": run, "scenario": scenario, "summary": summary}


# ---------------------------------------------------------------------------------------
# Statistics


def _betacf(a: float, b: float, x: float) -> float:
    # Continued fraction of the regularised incomplete beta (modified Lentz).
    tiny = 1e-300
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 100000):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < 1e-15:
            break
    return h


def _betainc(a: float, b: float, x: float) -> float:
    """I_x(a, b), the regularised incomplete beta function."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    log_front = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    if x < (a + 1.0) / (a + b + 2.0):
        return math.exp(log_front) * _betacf(a, b, x) / a
    return 1.0 - math.exp(log_front) * _betacf(b, a, 1.0 - x) / b


def clopper_pearson_upper(events: int, trials: int, confidence: float = 0.95) -> float:
    """One-sided Clopper-Pearson upper confidence bound on a binomial rate.

    The p with P(X <= events | trials, p) = 1 - confidence, i.e. the ``confidence`` quantile of
    Beta(events + 1, trials - events): with probability ``confidence`` the true rate is below
    it. 0 events in n trials give 1 - (1 - confidence)^(1/n) (about 3/n at 95 %).
    """
    if trials < 1 or not 0 <= events <= trials:
        raise ValueError(f"need 0 <= events <= trials and trials >= 1, got {events} of {trials}")
    if not 0 < confidence < 1:
        raise ValueError("confidence must be in (0, 1)")
    if events == trials:
        return 1.0
    alpha = 1.0 - confidence
    if events == 0:
        return -math.expm1(math.log(alpha) / trials)
    a, b = events + 1.0, float(trials - events)
    low, high = 0.0, 1.0
    for _ in range(200):  # bisection on the monotone I_p(a, b) = confidence
        mid = 0.5 * (low + high)
        if _betainc(a, b, mid) < confidence:
            low = mid
        else:
            high = mid
        if high - low < 1e-15:
            break
    return 0.5 * (low + high)


def _percentiles(values: Sequence[float], which: Sequence[float]) -> dict[str, float] | None:
    data = np.asarray([v for v in values if v is not None], dtype=np.float64)
    if data.size == 0:
        return None
    out = {"min": float(data.min())}
    for q in which:
        out[f"p{q:g}"] = float(np.percentile(data, q))
    out["max"] = float(data.max())
    out["mean"] = float(data.mean())
    return out


def campaign_stats(results: Sequence[Mapping[str, Any]], confidence: float = 0.95) -> dict[str, Any]:
    """Statistics of a campaign from its per-run summaries (summary.json dicts)."""
    n = len(results)
    if n == 0:
        raise ValueError("no runs")
    collisions = sum(1 for r in results if r["collision"])
    reached = sum(1 for r in results if r["reached"])
    return {
        "runs": n,
        "collisions": collisions,
        "collision_rate": collisions / n,
        "collision_rate_upper": clopper_pearson_upper(collisions, n, confidence),
        "confidence": confidence,
        "reached": reached,
        "reached_rate": reached / n,
        "missed": n - reached,
        "min_clearance_m": _percentiles([r["min_clearance"] for r in results], (1, 5, 50, 95)),
        "time_to_target_s": _percentiles([r["time_to_target"] for r in results], (5, 50, 95)),
        "final_position_error_m": _percentiles([r["final_position_error"] for r in results], (50, 95, 99)),
        "path_length_ratio": _percentiles(
            [r["path_length"] / r["straight_line_distance"] for r in results if r["straight_line_distance"] > 0],
            (50, 95),
        ),
        # Per run: its median and p99 solve time; across runs: their percentiles.
        "solve_time_ms": {
            "median": _percentiles([r["solve_time_ms"]["median"] for r in results], (50, 95, 99)),
            "p99": _percentiles([r["solve_time_ms"]["p99"] for r in results], (50, 95, 99)),
            "max": max(r["solve_time_ms"]["max"] for r in results),
        },
        "deadline_misses": sum(r["deadline_misses"] for r in results),
        "runs_with_deadline_misses": sum(1 for r in results if r["deadline_misses"] > 0),
        "input_bound_violations": sum(r["input_bound_violations"] for r in results),
        "steps_not_converged": sum(r.get("steps_not_converged", 0) for r in results),
    }


# ---------------------------------------------------------------------------------------
# The campaign


def _flatten(prefix: str, value: Any, out: dict[str, Any]) -> None:
    if isinstance(value, Mapping):
        for key, item in value.items():
            _flatten(f"{prefix}.{key}" if prefix else key, item, out)
    else:
        out[prefix] = value


@dataclass(eq=False)
class Campaign:
    """A finished campaign: ``results[i]`` is run i's summary.json dict, ``scenarios[i]`` the
    scenario dict it flew (``sidestep.simulate(campaign.scenarios[i])`` replays it)."""

    base: dict[str, Any] = field(repr=False)  #: the scenario as given, every default filled in
    seed: int
    randomize: Randomize
    results: list[dict[str, Any]] = field(repr=False)
    scenarios: list[dict[str, Any]] = field(repr=False)
    elapsed_s: float
    executor: str  #: "serial", "processes:<K>" or "dask:<scheduler address>"
    confidence: float = 0.95
    _stats: dict[str, Any] | None = field(default=None, repr=False)

    @property
    def runs(self) -> int:
        return len(self.results)

    @property
    def stats(self) -> dict[str, Any]:
        """Collisions and their rate with a one-sided Clopper-Pearson upper bound at
        ``confidence`` (``collision_rate_upper``), reached runs, percentiles of the minimum
        clearance, time to target, final error and solve times, deadline misses, and the
        campaign's wall time and throughput."""
        if self._stats is None:
            stats = campaign_stats(self.results, self.confidence)
            stats.update(
                {
                    "scenario": self.base.get("name"),
                    "seed": self.seed,
                    "randomize": self.randomize.to_dict(),
                    "executor": self.executor,
                    "elapsed_s": self.elapsed_s,
                    "runs_per_s": self.runs / self.elapsed_s if self.elapsed_s > 0 else None,
                }
            )
            self._stats = stats
        return self._stats

    def rows(self) -> list[dict[str, Any]]:
        """One flat dict per run: ``run``, ``noise_seed``, ``obstacles``, the summary's keys
        (nested ones joined with dots: ``solve_time_ms.median``; ``scenario`` is its name) and
        ``scenario_json`` (the drawn scenario as JSON text: ``simulate(json.loads(...))``
        replays the run)."""
        rows = []
        for run, (summary, scenario) in enumerate(zip(self.results, self.scenarios)):
            row: dict[str, Any] = {
                "run": run,
                "noise_seed": scenario.get("simulation", {}).get("seed"),
                "obstacles": len(scenario.get("obstacles", [])),
            }
            _flatten("", summary, row)
            row["scenario_json"] = json.dumps(scenario, separators=(",", ":"))
            rows.append(row)
        return rows

    @staticmethod
    def _columns(rows: list[dict[str, Any]]) -> list[str]:
        columns: dict[str, None] = {}
        for row in rows:
            columns.update(dict.fromkeys(row))
        columns.pop("scenario_json", None)  # the long text last
        return [*columns, "scenario_json"]

    def csv_text(self) -> str:
        """The rows as CSV (numbers exact, empty for null, true/false for booleans)."""
        rows = self.rows()
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=self._columns(rows), lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if v is None else ("true" if v is True else "false" if v is False else v))
                             for k, v in row.items()})
        return buffer.getvalue()

    def write_csv(self, path: str | os.PathLike[str]) -> None:
        Path(path).write_text(self.csv_text())

    def write_parquet(self, path: str | os.PathLike[str]) -> None:
        """The rows as Parquet (needs pyarrow: ``pip install "sidestep[parquet]"``)."""
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError as error:  # pragma: no cover - depends on the environment
            raise RuntimeError("Parquet output needs pyarrow: pip install pyarrow") from error
        rows = self.rows()
        columns = self._columns(rows)
        table = pa.Table.from_pylist([{c: row.get(c) for c in columns} for row in rows])
        pq.write_table(table, path)

    def stats_json(self) -> str:
        return json.dumps(self.stats, indent=2) + "\n"


def _progress(total: int, enabled: bool, description: str):
    from tqdm.auto import tqdm

    return tqdm(total=total, disable=not enabled, desc=description, unit="run", smoothing=0.1)


def _run_serial(base, seed, runs, randomize, make_bar) -> list[dict[str, Any]]:
    out = []
    with make_bar() as bar:
        for run in range(runs):
            out.append(run_one(base, seed, run, randomize))
            bar.update(1)
    return out


def _run_processes(base, seed, runs, randomize, workers, make_bar) -> list[dict[str, Any]]:
    out: list[dict[str, Any] | None] = [None] * runs
    with ProcessPoolExecutor(max_workers=workers) as pool:
        # Submitting starts the workers; the bar (and its monitor thread) comes after, so a
        # forking pool never forks a process with threads of ours in it.
        futures = {pool.submit(run_one, base, seed, run, randomize): run for run in range(runs)}
        pending = set(futures)
        with make_bar() as bar:
            try:
                while pending:
                    done, pending = wait(pending, return_when=FIRST_EXCEPTION)
                    for future in done:
                        out[futures[future]] = future.result()  # raises a worker's exception here
                        bar.update(1)
            except BaseException:
                for future in pending:
                    future.cancel()
                raise
    return out  # type: ignore[return-value]


def _run_dask(client, base, seed, runs, randomize, make_bar) -> list[dict[str, Any]]:
    from distributed import as_completed

    futures = client.map(run_one, [base] * runs, [seed] * runs, list(range(runs)), [randomize] * runs, pure=False)
    index = {future.key: run for run, future in enumerate(futures)}
    out: list[dict[str, Any] | None] = [None] * runs
    with make_bar() as bar:
        try:
            for future in as_completed(futures):
                out[index[future.key]] = future.result()
                bar.update(1)
        except BaseException:
            client.cancel(futures)
            raise
    return out  # type: ignore[return-value]


def monte_carlo(
    scenario: ScenarioSource,
    runs: int,
    seed: int = 0,
    randomize: Randomize | Mapping[str, Any] | None = None,
    client: Any = None,
    *,
    workers: int | None = None,
    progress: bool = True,
    confidence: float = 0.95,
) -> Campaign:
    """Fly ``runs`` randomised copies of ``scenario`` and collect their summaries.

    ``randomize`` says what each run draws anew (:class:`Randomize`, or a dict of its fields;
    default: the noise seed only). Run i's draw depends on (``seed``, i) alone, so the results
    are the same on any executor:

    - ``client=None``: a local process pool of ``workers`` processes (default: every core;
      ``workers=1`` runs in this process). Scripts using it need the usual
      ``if __name__ == "__main__":`` guard where the platform spawns processes.
    - ``client=dask.distributed.Client(...)``: the runs are mapped onto that cluster (its
      workers need ``sidestep`` installed).

    A tqdm progress bar shows runs done, rate and ETA (``progress=False`` hides it).
    """
    if isinstance(runs, bool) or not isinstance(runs, (int, np.integer)) or runs < 1:
        raise ValueError(f"runs must be an integer >= 1, got {runs!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    if isinstance(confidence, bool) or not isinstance(confidence, (int, float, np.floating)) or not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    runs, seed = int(runs), int(seed)
    base = load_scenario(scenario).to_dict()
    spec = Randomize.coerce(randomize)
    def make_bar():
        return _progress(runs, progress, base["name"])

    count = (os.cpu_count() or 1) if workers is None else int(workers)
    if count < 1:
        raise ValueError(f"workers must be >= 1, got {workers!r}")
    started = time.perf_counter()
    if client is not None:
        outputs = _run_dask(client, base, seed, runs, spec, make_bar)
        address = getattr(getattr(client, "scheduler", None), "address", None) or "client"
        executor = f"dask:{address}"
    elif count == 1:
        outputs = _run_serial(base, seed, runs, spec, make_bar)
        executor = "serial"
    else:
        outputs = _run_processes(base, seed, runs, spec, count, make_bar)
        executor = f"processes:{count}"
    elapsed = time.perf_counter() - started
    return Campaign(
        base=base,
        seed=seed,
        randomize=spec,
        results=[o["summary"] for o in outputs],
        scenarios=[o["scenario"] for o in outputs],
        elapsed_s=elapsed,
        executor=executor,
        confidence=confidence,
    )


def deterministic(summary: Mapping[str, Any]) -> dict[str, Any]:
    """A summary without its wall-clock measurements (``TIMING_KEYS``): what must agree between
    two runs of the same scenario and seed."""
    return {k: v for k, v in summary.items() if k not in TIMING_KEYS}
