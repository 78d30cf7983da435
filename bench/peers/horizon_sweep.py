"""How the solve time grows with the horizon, on the same problems: one recorded case's states
replayed at several N through sidestep and IPOPT.

    bench/.venv/bin/python bench/peers/horizon_sweep.py CASES.json PEER_CASES
        [--case static-obstacle] [--horizons 10,20,40] [--repeats 3] [--steps K] [--out OUT.json]

CASES.json is what `peer_cases record` wrote (bench/peers/run leaves it in
bench/peers/build/cases.json); PEER_CASES is that program. Why this and not bench_nmpc's
BM_Replay over N: BM_Replay replays at each N the run flown at that N, and those runs differ
(at N = 10 the drone reaches the target after 20 s, at N = 20 after 7.7 s), so its N = 10 row
holds mostly flight and its N = 20 row mostly hovering at the target. Here every horizon
solves the problems at exactly the same states and times, so what changes is N alone.

sidestep: `peer_cases replay` (per-solve time inside the process, the fastest of --repeats).
IPOPT: peers.run_ipopt in multiple shooting with the dual warm start, the variant the full
benchmark's probe picked for the seed's static and dynamic cases (bench/peers/results.json),
timed by CasADi's t_wall_total. Both plans are scored by ocp.py's one cost function.
It prints a table (median and p99 per N, the growth from the previous N, IPOPT's mean
iteration count, the ratio of medians) and writes OUT.json with the same numbers.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

import ocp
import peers


def fail(message: str) -> None:
    """Bad input: the message on stderr, exit 2 (as feasibility.py and argparse)."""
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("cases")
    ap.add_argument("peer_cases")
    ap.add_argument("--case", default="static-obstacle")
    ap.add_argument("--horizons", default="10,20,40")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    horizons = parse_horizons(args.horizons)
    if args.repeats < 1:
        fail(f"--repeats must be >= 1 (got {args.repeats})")
    if args.steps is not None and args.steps < 1:
        fail(f"--steps must be >= 1 (got {args.steps})")
    try:
        recorded = json.loads(Path(args.cases).read_text())["cases"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        fail(f"{args.cases}: not a peer_cases file ({e})")
    found = [c for c in recorded if c.get("name") == args.case]
    if not found:
        names = ", ".join(str(c.get("name")) for c in recorded)
        fail(f"{args.cases}: no case {args.case!r} (it has {names})")

    if not (os.path.isfile(args.peer_cases) and os.access(args.peer_cases, os.X_OK)):
        fail(f"{args.peer_cases}: not an executable (build peer_cases: bench/peers/run)")
    out = Path(args.out) if args.out else Path(args.cases).with_name(f"horizon-sweep-{args.case}.json")
    if not out.parent.is_dir():
        fail(f"--out {out}: no such folder")
    cases_path = out.with_name(out.stem + "-cases.json")
    sidestep_path = out.with_name(out.stem + "-sidestep.json")
    cases_path.write_text(json.dumps({"cases": sweep_cases(found[0], horizons, args.steps)}))
    replay = subprocess.run([args.peer_cases, "replay", str(cases_path), str(sidestep_path),
                             "--repeats", str(args.repeats)])
    if replay.returncode != 0:
        sys.exit(f"horizon_sweep: {args.peer_cases} replay failed (exit {replay.returncode})")
    sidestep = {c["name"]: c for c in json.loads(sidestep_path.read_text())["cases"]}

    rows = []
    for raw in json.loads(cases_path.read_text())["cases"]:
        case = ocp.Case(raw)
        side = sidestep[case.name]
        ours = peers.score(case, side["solve_ms"], [s == "converged" for s in side["status"]],
                           [np.array(u) for u in side["inputs"]])
        ip = peers.repeated(lambda: peers.run_ipopt(case, case.steps, "multiple", True), args.repeats)
        theirs = peers.score(case, ip["solve_ms"], ip["converged"], ip["inputs"])
        rows.append({"N": case.N, "steps": case.steps,
                     "sidestep": dict(ours, mean_iterations=float(np.mean(side["iterations"]))),
                     "ipopt": dict(theirs, mean_iterations=float(np.mean(ip["iterations"])))})
        print(f"[{case.name}] done", file=sys.stderr, flush=True)

    print(f"{args.case}: the same {rows[0]['steps']} states at every N "
          f"(medians and p99 in ms; growth: this median over the previous N's)")
    print(f"{'N':>4} {'sidestep':>9} {'p99':>8} {'growth':>7} {'QPs':>6} {'IPOPT':>8} {'growth':>7} "
          f"{'iter':>6} {'ratio':>7} {'cost vs IPOPT':>14}")
    previous = None
    for row in rows:
        s, i = row["sidestep"], row["ipopt"]
        grow_s = grow_i = math.nan
        if previous is not None:
            grow_s = s["median_ms"] / previous["sidestep"]["median_ms"]
            grow_i = i["median_ms"] / previous["ipopt"]["median_ms"]
        row["sidestep"]["growth"] = grow_s
        row["ipopt"]["growth"] = grow_i
        gap = 100.0 * (s["mean_cost"] - i["mean_cost"]) / abs(i["mean_cost"])
        row["cost_gap_percent"] = gap
        def growth(g):
            return f"{'-':>7}" if math.isnan(g) else f"{g:>6.2f}x"
        print(f"{row['N']:>4} {s['median_ms']:>9.3f} {s['p99_ms']:>8.3f} {growth(grow_s)} "
              f"{s['mean_iterations']:>6.2f} {i['median_ms']:>8.3f} {growth(grow_i)} "
              f"{i['mean_iterations']:>6.2f} {i['median_ms'] / s['median_ms']:>6.1f}x {gap:>+13.4f}%")
        previous = row
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps({"case": args.case, "repeats": args.repeats, "rows": rows},
                              indent=2, allow_nan=True) + "\n")
    tmp.replace(out)
    print(f"horizon_sweep: wrote {out}")


if __name__ == "__main__":
    main()
