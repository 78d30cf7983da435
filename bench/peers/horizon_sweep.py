"""How the solve time grows with the horizon, on the same problems: one recorded case's states
replayed at several N through sidestep and IPOPT.

    bench/.venv/bin/python bench/peers/horizon_sweep.py CASES.json PEER_CASES
        [--case static-obstacle] [--horizons 10,20,40] [--repeats 3] [--steps K] [--out OUT.json]

CASES.json is what `peer_cases record` wrote (bench/peers/run leaves it in
bench/peers/build/cases.json); PEER_CASES is that program. Why this and not bench_nmpc's
BM_Replay over N: BM_Replay replays at each N the run flown at that N, and those runs differ
(at N = 10 the drone reaches the target after 20 s, at N = 20 after 7.7 s), so its N = 10 row
holds mostly flight and its N = 20 row mostly hovering at the target. Here every horizon
solves the problems at exactly the same states and times (the first K with --steps), so what
changes is N alone.

sidestep: `peer_cases replay` (per-solve time inside the process, the fastest of --repeats).
IPOPT: peers.run_ipopt in multiple shooting with the dual warm start, the variant the full
benchmark's probe picked for the seed's static and dynamic cases (bench/peers/results.json),
timed by CasADi's t_wall_total, the fastest of --repeats. Both are scored by peers.score
(ocp.py's one cost function; sidestep's own costs are checked against it to 1e-9).
It prints a table (median and p99 per N, the growth of the median from the previous N, the
mean QPs per step and IPOPT's mean iterations, the ratio of medians, the cost gap) and writes
OUT.json (default: horizon-sweep-<case>.json beside CASES.json) with the same numbers and the
IPOPT settings used.

Exit: 0 done; 1 the replay or a solver failed; 2 bad input (a message names it).
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import NoReturn

import numpy as np

import ocp
import peers

IPOPT_FORM, IPOPT_WARM_DUALS = "multiple", True


def fail(message: str) -> NoReturn:
    """Bad input: the message on stderr, exit 2 (as feasibility.py and peer_cases)."""
    print(f"horizon_sweep: {message}", file=sys.stderr)
    sys.exit(2)


def sweep_cases(case: dict, horizons: list[int], steps: int | None) -> list[dict]:
    """The recorded case once per horizon: the same states, times and OCP but for N, named
    <case>-n<N>; the first `steps` states only if given."""
    out = []
    for n in horizons:
        c = copy.deepcopy(case)
        c["name"] = f"{case['name']}-n{n}"
        c["N"] = n
        if steps is not None:
            c["states"] = c["states"][:steps]
            c["times"] = c["times"][:steps]
        out.append(c)
    return out


def parse_horizons(text: str) -> list[int]:
    try:
        horizons = [int(h) for h in text.split(",")]
    except ValueError:
        fail(f"--horizons must be integers separated by commas (got {text!r})")
    if not horizons or any(h < 1 for h in horizons) or len(set(horizons)) != len(horizons):
        fail(f"--horizons must be distinct integers >= 1 (got {text!r})")
    return horizons


def growth(now: float, before: float | None) -> float | None:
    """now / before, None for the first row."""
    return None if before is None else now / before


def format_growth(g: float | None) -> str:
    return f"{'-':>7}" if g is None else f"{g:>6.2f}x"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("cases", help="cases.json from peer_cases record")
    ap.add_argument("peer_cases", help="the peer_cases program")
    ap.add_argument("--case", default="static-obstacle", help="the case's name")
    ap.add_argument("--horizons", default="10,20,40", help="N values, comma-separated")
    ap.add_argument("--repeats", type=int, default=3, help="solves per step; the fastest counts")
    ap.add_argument("--steps", type=int, default=None, help="the first K states only")
    ap.add_argument("--out", default=None, help="the results (JSON)")
    args = ap.parse_args()
    horizons = parse_horizons(args.horizons)
    if args.repeats < 1:
        fail(f"--repeats must be >= 1 (got {args.repeats})")
    if args.steps is not None and args.steps < 1:
        fail(f"--steps must be >= 1 (got {args.steps})")
    try:
        case = ocp.load_case(args.cases, args.case)
    except ocp.CaseFileError as e:
        fail(str(e))
    if case.steps == 0 or len(case.states) != case.steps:
        fail(f"{args.cases}: case {args.case}: {len(case.states)} states for {case.steps} times "
             f"(need as many, at least one)")
    if args.steps is not None and args.steps > case.steps:
        fail(f"--steps {args.steps}: case {args.case} has {case.steps} states")
    if not (os.path.isfile(args.peer_cases) and os.access(args.peer_cases, os.X_OK)):
        fail(f"{args.peer_cases}: not an executable (build peer_cases: bench/peers/run)")
    out = Path(args.out) if args.out else Path(args.cases).with_name(f"horizon-sweep-{args.case}.json")
    if not out.parent.is_dir():
        fail(f"--out {out}: no such folder")

    swept = [ocp.Case(c) for c in sweep_cases(case.data, horizons, args.steps)]
    with tempfile.TemporaryDirectory(prefix="horizon-sweep-") as tmp:
        cases_path, sidestep_path = Path(tmp) / "cases.json", Path(tmp) / "sidestep.json"
        cases_path.write_text(json.dumps({"cases": [c.data for c in swept]}))
        replay = subprocess.run([args.peer_cases, "replay", str(cases_path), str(sidestep_path),
                                 "--repeats", str(args.repeats)])
        if replay.returncode != 0:
            sys.exit(f"horizon_sweep: {args.peer_cases} replay failed (exit {replay.returncode})")
        sidestep = {c["name"]: c for c in json.loads(sidestep_path.read_text())["cases"]}

    rows, settings = [], None
    for c in swept:
        side = sidestep[c.name]
        ours = peers.score_sidestep(c, side)
        ours["mean_iterations"] = float(np.mean(side["iterations"]))
        ip = peers.repeated(lambda: peers.run_ipopt(c, c.steps, IPOPT_FORM, IPOPT_WARM_DUALS),
                            args.repeats)
        theirs = peers.score(c, ip["solve_ms"], ip["converged"], ip["inputs"])
        theirs["mean_iterations"] = float(np.mean(ip["iterations"]))
        settings = ip["settings"]
        rows.append({"N": c.N, "steps": c.steps, "sidestep": ours, "ipopt": theirs})
        print(f"[{c.name}] done", file=sys.stderr, flush=True)

    previous = None
    for row in rows:
        for solver in ("sidestep", "ipopt"):
            row[solver]["growth"] = growth(row[solver]["median_ms"],
                                           previous[solver]["median_ms"] if previous else None)
        row["ipopt_over_sidestep"] = row["ipopt"]["median_ms"] / row["sidestep"]["median_ms"]
        gap = row["sidestep"]["mean_cost"] - row["ipopt"]["mean_cost"]
        reference = abs(row["ipopt"]["mean_cost"])
        row["cost_gap_percent"] = 100.0 * gap / reference if reference > 0.0 else 0.0 if gap == 0.0 else None
        previous = row

    print(f"{args.case}: the same {rows[0]['steps']} states at every N "
          f"(medians and p99 in ms; growth: this median over the previous N's)")
    print(f"{'N':>4} {'sidestep':>9} {'p99':>8} {'growth':>7} {'QPs':>6} {'IPOPT':>8} {'growth':>7} "
          f"{'iter':>6} {'ratio':>7} {'cost vs IPOPT':>14}")
    for row in rows:
        s, i = row["sidestep"], row["ipopt"]
        print(f"{row['N']:>4} {s['median_ms']:>9.3f} {s['p99_ms']:>8.3f} {format_growth(s['growth'])} "
              f"{s['mean_iterations']:>6.2f} {i['median_ms']:>8.3f} {format_growth(i['growth'])} "
              f"{i['mean_iterations']:>6.2f} {row['ipopt_over_sidestep']:>6.1f}x "
              + (f"{row['cost_gap_percent']:>+13.4f}%" if row["cost_gap_percent"] is not None
                 else f"{'-':>14}"))
    doc = {"case": args.case, "repeats": args.repeats, "ipopt_settings": settings, "rows": rows}
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n")
    tmp.replace(out)
    print(f"horizon_sweep: wrote {out}")


if __name__ == "__main__":
    main()
