"""The ``mc`` command: ``python -m sidestep mc SCENARIO --runs N [--workers K | --dask ADDRESS] --out DIR``
(also installed as ``sidestep-mc``).

Writes DIR/runs.csv (or runs.parquet), one row per run, and DIR/stats.json. Exit codes as the
C++ CLI's: 0 the campaign completed (whatever the drones did), 1 with ``--strict`` when a run
collided or missed its target, 2 bad input or usage (nothing is written), 3 the output could
not be written, 4 the campaign failed while running (e.g. a worker died).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ._campaign import Campaign, Randomize, SphereField, monte_carlo
from ._scenario import ScenarioError, load_scenario

EXIT_OK, EXIT_RUN_FAILED, EXIT_BAD_INPUT, EXIT_OUTPUT_ERROR, EXIT_CAMPAIGN_FAILED = 0, 1, 2, 3, 4


class _UsageError(Exception):
    pass


def _spread(text: str) -> Any:
    """'0.5' (every axis), '0.5,0.5,0' (per axis) or 'xl,yl,zl:xh,yh,zh' (a box)."""
    try:
        if ":" in text:
            low, high = text.split(":")
            box = [[float(v) for v in low.split(",")], [float(v) for v in high.split(",")]]
            if len(box[0]) != 3 or len(box[1]) != 3:
                raise ValueError
            return box
        values = [float(v) for v in text.split(",")]
        if len(values) == 1:
            return values[0]
        if len(values) == 3:
            return values
    except ValueError:
        pass
    raise argparse.ArgumentTypeError(f"expected H, HX,HY,HZ or XL,YL,ZL:XH,YH,ZH, got {text!r}")


def _range(kind):
    def parse(text: str):
        try:
            low, high = text.split(":")
            return (kind(low), kind(high))
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected MIN:MAX, got {text!r}") from None

    return parse


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def _add_mc_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario file (YAML)")
    parser.add_argument("--runs", type=_positive_int, required=True, help="number of runs")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_positive_int, help="local worker processes (default: every core)")
    where.add_argument("--dask", metavar="ADDRESS", help="run on the Dask scheduler at ADDRESS (tcp://host:port)")
    parser.add_argument("--out", required=True, help="output folder: runs.csv (or .parquet) and stats.json")
    parser.add_argument("--seed", type=_non_negative_int, default=0, help="campaign seed (default 0)")
    parser.add_argument("--format", choices=("csv", "parquet"), default="csv", help="per-run table format")
    parser.add_argument("--confidence", type=float, default=0.95, help="of the collision-rate upper bound")
    group = parser.add_argument_group(
        "randomisation (H: half-width around the scenario's value, one or per axis; or a box XL,YL,ZL:XH,YH,ZH)"
    )
    group.add_argument("--fixed-noise", action="store_true", help="keep the scenario's noise seed in every run")
    group.add_argument("--obstacle-position", type=_spread, metavar="H", help="obstacle centres (m)")
    group.add_argument("--obstacle-velocity", type=_spread, metavar="H", help="obstacle velocities (m/s)")
    group.add_argument("--start-position", type=_spread, metavar="H", help="start position (m)")
    group.add_argument("--start-velocity", type=_spread, metavar="H", help="start velocity (m/s)")
    group.add_argument("--target-position", type=_spread, metavar="H", help="target position (m)")
    group.add_argument("--spheres", type=_range(int), metavar="MIN:MAX", help="replace the obstacles by MIN..MAX spheres around the path")
    group.add_argument("--sphere-radius", type=_range(float), metavar="LO:HI",
                       help="their radius (m; default 0.5:2; needs --spheres)")
    group.add_argument("--sphere-offset", type=float, metavar="M",
                       help="their largest distance from the line (m; default 1.5; needs --spheres)")
    group.add_argument("--sphere-speed", type=float, metavar="V", help="their largest speed (m/s; default 0; needs --spheres)")
    group.add_argument("--static-fraction", type=float, metavar="P",
                       help="the share of them that stand still (each with probability P; default 0; needs --spheres)")
    parser.add_argument("--strict", action="store_true", help="exit 1 if any run collided or missed its target")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, print nothing but errors")


_SPHERE_OPTIONS = {"sphere_radius": "radius", "sphere_offset": "offset", "sphere_speed": "speed",
                   "static_fraction": "static_fraction"}


def _randomize(args: argparse.Namespace) -> Randomize:
    spheres = None
    given = {field: getattr(args, option) for option, field in _SPHERE_OPTIONS.items()
             if getattr(args, option) is not None}
    if args.spheres is not None:
        spheres = SphereField(count=args.spheres, **given)
    elif given:
        option = next(option for option, field in _SPHERE_OPTIONS.items() if field in given)
        raise _UsageError(f"--{option.replace('_', '-')} needs --spheres MIN:MAX (it shapes the random sphere field)")
    return Randomize(
        noise_seed=not args.fixed_noise,
        obstacle_position=args.obstacle_position,
        obstacle_velocity=args.obstacle_velocity,
        start_position=args.start_position,
        start_velocity=args.start_velocity,
        target_position=args.target_position,
        spheres=spheres,
    )


def _write_atomically(out_dir: Path, files: dict[str, Any]) -> None:
    """Each file is written beside its final name and renamed once every one is complete."""
    out_dir.mkdir(parents=True, exist_ok=True)
    temporaries: dict[str, Path] = {}
    try:
        for name, write in files.items():
            handle, temp = tempfile.mkstemp(prefix=f".{name}.", suffix=".partial", dir=out_dir)
            os.close(handle)
            temporaries[name] = Path(temp)
            write(temporaries[name])
        for name, temp in temporaries.items():
            os.replace(temp, out_dir / name)
    except BaseException:
        for temp in temporaries.values():
            temp.unlink(missing_ok=True)
        raise


def _report(campaign: Campaign, written: list[Path]) -> None:
    s = campaign.stats
    clearance = s["min_clearance_m"]
    clearance_text = "-" if clearance is None else f"{clearance['p1']:.3f} m (p1), {clearance['min']:.3f} m (min)"
    print(
        f"{s['scenario']}: {s['runs']} runs in {s['elapsed_s']:.1f} s ({s['runs_per_s']:.2f} runs/s, {s['executor']})\n"
        f"  collisions {s['collisions']} (rate {100 * s['collision_rate']:.2f} %, "
        f"<= {100 * s['collision_rate_upper']:.2f} % at {100 * s['confidence']:g} %), "
        f"reached {s['reached']}/{s['runs']}, min clearance {clearance_text}\n"
        f"  solve time per run: median {s['solve_time_ms']['median']['p50']:.3f} ms, "
        f"p99 {s['solve_time_ms']['p99']['p50']:.3f} ms (medians over runs), max {s['solve_time_ms']['max']:.3f} ms"
    )
    print("wrote " + ", ".join(str(p) for p in written))


def run_mc(args: argparse.Namespace) -> int:
    # Everything is checked before the first run: the scenario, the options, the executor.
    try:
        scenario = load_scenario(args.scenario)
        randomize = _randomize(args)
        if not 0 < args.confidence < 1:
            raise _UsageError("--confidence must be in (0, 1)")
        if args.format == "parquet":
            if importlib.util.find_spec("pyarrow") is None:
                raise _UsageError("--format parquet needs pyarrow: pip install pyarrow")
    except ScenarioError as error:
        for issue in error.issues:
            print(f"error: {issue}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (ValueError, TypeError, _UsageError) as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT

    client = None
    if args.dask:
        try:
            from distributed import Client
        except ImportError:
            print("error: --dask needs dask.distributed: pip install 'sidestep[dask]'", file=sys.stderr)
            return EXIT_BAD_INPUT
        try:
            client = Client(args.dask, timeout=30)
        except Exception as error:  # noqa: BLE001 - any failure to connect is the user's address
            print(f"error: cannot connect to the Dask scheduler at {args.dask}: {error}", file=sys.stderr)
            return EXIT_BAD_INPUT

    try:
        campaign = monte_carlo(
            scenario,
            args.runs,
            seed=args.seed,
            randomize=randomize,
            client=client,
            workers=args.workers,
            progress=not args.quiet,
            confidence=args.confidence,
        )
    except ScenarioError as error:
        for issue in error.issues:
            print(f"error: {issue}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("error: interrupted; nothing written", file=sys.stderr)
        return EXIT_CAMPAIGN_FAILED
    except Exception as error:  # noqa: BLE001
        print(f"error: the campaign failed: {type(error).__name__}: {error}", file=sys.stderr)
        return EXIT_CAMPAIGN_FAILED
    finally:
        if client is not None:
            client.close()

    out_dir = Path(args.out)
    table = f"runs.{args.format}"
    writer = campaign.write_csv if args.format == "csv" else campaign.write_parquet
    try:
        _write_atomically(
            out_dir,
            {table: writer, "stats.json": lambda path: Path(path).write_text(campaign.stats_json())},
        )
    except OSError as error:
        print(f"error: cannot write {out_dir}: {error}", file=sys.stderr)
        return EXIT_OUTPUT_ERROR
    if not args.quiet:
        _report(campaign, [out_dir / table, out_dir / "stats.json"])
    stats = campaign.stats
    if args.strict and (stats["collisions"] > 0 or stats["missed"] > 0):
        return EXIT_RUN_FAILED
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sidestep mc ...``"""
    parser = argparse.ArgumentParser(prog="python -m sidestep", description="sidestep's Python commands")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    mc = commands.add_parser(
        "mc", help="Monte Carlo campaign of one scenario", description="Fly N randomised runs of a scenario."
    )
    _add_mc_arguments(mc)
    args = parser.parse_args(argv)
    return run_mc(args)


def mc_main(argv: Sequence[str] | None = None) -> int:
    """The ``sidestep-mc`` console script: ``sidestep-mc SCENARIO --runs N ...``"""
    parser = argparse.ArgumentParser(prog="sidestep-mc", description="Fly N randomised runs of a scenario.")
    _add_mc_arguments(parser)
    return run_mc(parser.parse_args(argv))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
