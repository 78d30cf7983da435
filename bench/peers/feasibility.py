"""Does a recorded problem have a plan at all? The least obstacle violation of a case's OCP
at chosen replay steps, by IPOPT.

When a solver leaves a replay step unconverged with its plan inside a keep-out shell, the
question is whether any plan would do better. For each step k (x0 and t0 recorded) this
solves the feasibility problem

    minimise s  over u, x_1..x_N, s
    s.t.  x_{j+1} = f_d(x_j, u_j) (ocp.euler_step),  u_min <= u_j <= u_max,
          c_i(u) <= s  for every obstacle constraint i (stages 1..N, every sphere),

with IPOPT (CasADi, ocp.casadi_multiple_shooting's constraints) from several starts: hover,
the box's midpoint, a braking plan (tilted against the velocity) and random plans in the
box (fixed seed). Each start is solved twice: with IPOPT's defaults, whose barrier may carry
the iterate far from the start, and from the start as a warm start with a small barrier
(mu_init 1e-6), which stays near it. The start itself also counts. Every result is scored
again by ocp.constraints (the single-shooting rollout that scores every solver), and s* is
the least max_i c_i found (m^2). IPOPT is a local method, so s* is an upper bound of the
true minimum: s* <= the case's constraint tolerance proves that a plan exists; s* above it
from every start is strong evidence, not a proof, that none does.

    bench/.venv/bin/python bench/peers/feasibility.py CASES.json [--case NAME]
        [--steps A-B] [--random R] [--sidestep SIDESTEP.json] [--out FILE.json]

CASES.json is what `peer_cases record` writes; SIDESTEP.json, what `peer_cases replay`
writes for it: with it, each row also shows the violation of sidestep's plan (ocp.violation).
bench/peers/run makes bench/.venv. E.g. the unconverged steps of bench_nmpc's
BM_Replay/N:20/spheres:16, from a build in build/:

    build/bench/peers/peer_cases record /tmp/n20s16.json --case field-16-n20
    build/bench/peers/peer_cases replay /tmp/n20s16.json /tmp/n20s16-sidestep.json
    bench/.venv/bin/python bench/peers/feasibility.py /tmp/n20s16.json --steps 5-18 \\
        --sidestep /tmp/n20s16-sidestep.json

Exit: 0 done; 2 bad input (a message on stderr).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import NoReturn

import numpy as np

import ocp
from ocp import NU


def feasibility_solvers(case: ocp.Case):
    """The two IPOPT solvers of the feasibility problem ("default", "local") and its bounds
    (nlpsol keyword arguments). The variables are casadi_multiple_shooting's w and s."""
    import casadi as ca

    w, p, _cost, g, lbg, ubg = ocp.casadi_multiple_shooting(case)
    s = ca.SX.sym("s")
    defects = ocp.NX * case.N
    nlp = {"x": ca.vertcat(w, s), "p": p, "f": s,
           "g": ca.vertcat(g[:defects], g[defects:] - s)}  # c_i - s <= 0
    lbx, ubx = ocp.multiple_shooting_bounds(case)
    bounds = {"lbx": np.append(lbx, -np.inf), "ubx": np.append(ubx, np.inf),
              "lbg": lbg, "ubg": ubg}
    opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-10,
            "ipopt.constr_viol_tol": 1e-10, "ipopt.max_iter": 3000}
    local = dict(opts, **{"ipopt.mu_init": 1e-6, "ipopt.warm_start_init_point": "yes",
                          "ipopt.warm_start_bound_push": 1e-8,
                          "ipopt.warm_start_bound_frac": 1e-8,
                          "ipopt.warm_start_slack_bound_push": 1e-8,
                          "ipopt.warm_start_slack_bound_frac": 1e-8})
    solvers = {"default": ca.nlpsol("feasibility", "ipopt", nlp, opts),
               "local": ca.nlpsol("feasibility_local", "ipopt", nlp, local)}
    return solvers, bounds


def starts(case: ocp.Case, step: int, random_plans: int) -> dict[str, np.ndarray]:
    """The starting plans (3 N stacked inputs) by name: hover, midpoint, braking, random<i>."""
    lo, hi = case.u_min, case.u_max
    out = {"hover": case.hover(), "midpoint": np.tile(0.5 * (lo + hi), case.N)}
    vx, vy, vz = case.states[step][3:6]  # braking: a_x ~ theta T, a_y ~ -phi T
    roll = np.clip(0.5 * vy, lo[1], hi[1])
    pitch = np.clip(-0.5 * vx, lo[2], hi[2])
    thrust = np.clip((case.gravity - vz) / (np.cos(roll) * np.cos(pitch)), lo[0], hi[0])
    out["braking"] = np.tile([thrust, roll, pitch], case.N)
    rng = np.random.default_rng(12345 + step)
    for r in range(random_plans):
        out[f"random{r}"] = rng.uniform(*case.input_box())
    return out


def least_violation(case: ocp.Case, step: int, solvers, bounds, random_plans: int) -> dict:
    """{"s": s* (m^2), "start": the start (and IPOPT setting) that found it, "u": its plan}."""
    lo_u, hi_u = case.input_box()
    best = {"s": np.inf, "start": "", "u": None}
    for name, start in starts(case, step, random_plans).items():
        start = np.clip(start, lo_u, hi_u)
        s0 = float(ocp.constraints(case, step, start).max())
        if s0 < best["s"]:
            best = {"s": s0, "start": name, "u": start}
        w0 = np.concatenate([start, ocp.rollout(case, case.states[step], start)[1:].reshape(-1),
                             [s0]])
        for setting, solver in solvers.items():
            solution = solver(x0=w0, p=case.parameters(step), **bounds)
            u = np.clip(np.array(solution["x"]).reshape(-1)[:NU * case.N], lo_u, hi_u)
            s = float(ocp.constraints(case, step, u).max())  # scored by the shared rollout
            if s < best["s"]:  # False for NaN
                best = {"s": s, "start": f"{name}/{setting}", "u": u}
    return best


def fail(message: str) -> NoReturn:
    """Bad input: a message and exit 2, as peer_cases."""
    print(f"feasibility.py: {message}", file=sys.stderr)
    sys.exit(2)


def load_case(path: str, name: str | None) -> ocp.Case:
    try:
        return ocp.load_case(path, name)
    except ocp.CaseFileError as e:
        fail(str(e))


def sidestep_violations(path: str, case: ocp.Case) -> list[float]:
    """ocp.violation of each step's plan in a `peer_cases replay` file, for `case`."""
    try:
        replays = json.loads(Path(path).read_text())["cases"]
        replay = next((r for r in replays if r.get("name") == case.name), None)
        if replay is None:
            fail(f"{path}: no replay of case {case.name}")
        plans = [np.asarray(u, dtype=float) for u in replay["inputs"]]
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        fail(f"{path}: not a peer_cases replay file ({type(e).__name__}: {e})")
    if len(plans) != case.steps or any(u.shape != (NU * case.N,) for u in plans):
        fail(f"{path}: its plans do not match case {case.name} ({case.steps} steps, N = {case.N})")
    return [ocp.violation(case, k, u) for k, u in enumerate(plans)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("cases", help="cases.json from peer_cases record")
    parser.add_argument("--case", help="the case's name (default: the first)")
    parser.add_argument("--steps", help="replay steps A-B (inclusive), or K (default: the first 10)")
    parser.add_argument("--random", type=int, default=4, help="random starts per step")
    parser.add_argument("--sidestep", help="peer_cases replay output: show its plans' violation")
    parser.add_argument("--out", help="also write the results (and plans) as JSON here")
    args = parser.parse_args()

    case = load_case(args.cases, args.case)
    if case.M == 0:
        fail(f"case {case.name} has no spheres: every plan is feasible")
    if args.steps is None:
        args.steps = f"0-{min(9, case.steps - 1)}"
    try:
        first, _, last = args.steps.partition("-")
        first, last = int(first), int(last or first)
    except ValueError:
        fail(f"--steps must be A-B or K (got {args.steps})")
    if not 0 <= first <= last < case.steps:
        fail(f"--steps {args.steps}: need 0 <= A <= B <= {case.steps - 1}")
    if args.random < 0:
        fail(f"--random must be >= 0 (got {args.random})")
    if args.out and not Path(args.out).resolve().parent.is_dir():
        fail(f"--out {args.out}: no such folder")
    sidestep = sidestep_violations(args.sidestep, case) if args.sidestep else None

    solvers, bounds = feasibility_solvers(case)
    tolerance = case.constraint_tolerance
    print(f"{case.name}: N = {case.N}, {case.M} spheres; feasible means s* <= {tolerance:g} m^2")
    print(f"{'step':>4} {'t (s)':>6} {'s* (m^2)':>10} {'feasible':>8}"
          + (f" {'sidestep':>10}" if sidestep else "") + "  found from")
    results = []
    for step in range(first, last + 1):
        best = least_violation(case, step, solvers, bounds, args.random)
        feasible = best["s"] <= tolerance
        own = f" {sidestep[step]:>10.4f}" if sidestep else ""
        print(f"{step:>4} {case.times[step]:>6.2f} {best['s']:>10.4f} "
              f"{'yes' if feasible else 'NO':>8}{own}  {best['start']}", flush=True)
        results.append({"step": step, "t": float(case.times[step]), "least_violation": best["s"],
                        "feasible": bool(feasible), "found_from": best["start"],
                        "sidestep_violation": sidestep[step] if sidestep else None,
                        "inputs": best["u"].tolist()})
    if args.out:
        Path(args.out).write_text(json.dumps({"case": case.name, "tolerance": tolerance,
                                              "steps": results}) + "\n")


if __name__ == "__main__":
    main()
