"""Does a recorded problem have a plan at all? The least obstacle violation of a case's OCP
at chosen replay steps, by IPOPT.

When a solver leaves a replay step unconverged with its plan inside a keep-out shell, the
question is whether any plan would do better. For each step k (x0 and t0 recorded) this
solves the feasibility problem

    minimise s  over u, x_1..x_N, s
    s.t.  x_{j+1} = f_d(x_j, u_j) (ocp.euler_step),  u_min <= u_j <= u_max,
          c_i(u) <= s  for every obstacle constraint i (stages 1..N, every sphere),

with IPOPT (CasADi, multiple shooting), from several starts: hover, the box's midpoint, a
braking plan (tilted against the velocity) and random plans in the box (fixed seed). Each
start is solved twice, with IPOPT's defaults and with a small barrier that stays near the
start; the start itself also counts. Every result is scored again by ocp.constraints (the
single-shooting rollout that scores every solver), and s* is the least max_i c_i found
(m^2). IPOPT is a local method, so s* is an upper bound of the true minimum; s* above the
case's constraint tolerance from every start is strong evidence that no plan exists, and
s* <= the tolerance proves that one does.

    bench/.venv/bin/python bench/peers/feasibility.py CASES.json [--case NAME]
        [--steps A-B] [--random R] [--out FILE.json]

CASES.json is what `peer_cases record` writes (bench/peers/run makes bench/.venv). E.g. the
ten unconverged steps of bench_nmpc's BM_Replay/N:20/spheres:16:

    peer_cases record /tmp/n20s16.json --case field-16-n20
    bench/.venv/bin/python bench/peers/feasibility.py /tmp/n20s16.json --steps 5-18
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import ocp  # noqa: E402
from ocp import NU, NX  # noqa: E402


def feasibility_solvers(case: ocp.Case):
    """Two IPOPT solvers of the feasibility problem (default and local) and the bounds."""
    import casadi as ca

    u = ca.SX.sym("u", NU * case.N)
    xs = ca.SX.sym("x", NX * case.N)
    s = ca.SX.sym("s")
    p = ca.SX.sym("p", case.num_parameters)
    x0, _target, keep, centers = case.split_parameters(p)
    defects, obstacles = [], []
    x = x0
    for k in range(case.N):
        x_next = xs[NX * k:NX * k + NX]
        defects.append(x_next - ocp.euler_step(case, x, u[NU * k:NU * k + NU], lib=ca,
                                               vertcat=ca.vertcat))
        for j in range(case.M):
            obstacles.append(ocp.obstacle_constraint(keep[j], x_next[0:3], centers[k][j]) - s)
        x = x_next
    nlp = {"x": ca.vertcat(u, xs, s), "p": p, "f": s, "g": ca.vertcat(*defects, *obstacles)}
    n_defects = NX * case.N
    bounds = {
        "lbx": np.concatenate([np.tile(case.u_min, case.N), np.full(NX * case.N, -np.inf),
                               [-np.inf]]),
        "ubx": np.concatenate([np.tile(case.u_max, case.N), np.full(NX * case.N, np.inf),
                               [np.inf]]),
        "lbg": np.concatenate([np.zeros(n_defects), np.full(len(obstacles), -np.inf)]),
        "ubg": np.zeros(n_defects + len(obstacles)),
    }
    opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-10,
            "ipopt.constr_viol_tol": 1e-10, "ipopt.max_iter": 3000}
    local = dict(opts, **{"ipopt.mu_init": 1e-6, "ipopt.warm_start_init_point": "yes",
                          "ipopt.bound_push": 1e-8, "ipopt.bound_frac": 1e-8,
                          "ipopt.slack_bound_push": 1e-8, "ipopt.slack_bound_frac": 1e-8})
    solvers = {"default": ca.nlpsol("feasibility", "ipopt", nlp, opts),
               "local": ca.nlpsol("feasibility_local", "ipopt", nlp, local)}
    return solvers, bounds


def starts(case: ocp.Case, step: int, random_plans: int) -> dict[str, np.ndarray]:
    lo, hi = case.u_min, case.u_max
    out = {"hover": case.hover(), "midpoint": np.tile(0.5 * (lo + hi), case.N)}
    vx, vy, vz = case.states[step][3:6]  # braking: a_x ~ theta T, a_y ~ -phi T
    roll = np.clip(0.5 * vy, lo[1], hi[1])
    pitch = np.clip(-0.5 * vx, lo[2], hi[2])
    thrust = np.clip((case.gravity - vz) / (np.cos(roll) * np.cos(pitch)), lo[0], hi[0])
    out["braking"] = np.tile([thrust, roll, pitch], case.N)
    rng = np.random.default_rng(12345 + step)
    for r in range(random_plans):
        out[f"random{r}"] = rng.uniform(np.tile(lo, case.N), np.tile(hi, case.N))
    return out


def least_violation(case: ocp.Case, step: int, solvers, bounds, random_plans: int) -> dict:
    """s* (m^2), the start and setting that found it, and the plan."""
    lo_u, hi_u = bounds["lbx"][:NU * case.N], bounds["ubx"][:NU * case.N]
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
            if s < best["s"]:
                best = {"s": s, "start": f"{name}/{setting}", "u": u}
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("cases", help="cases.json from peer_cases record")
    parser.add_argument("--case", help="the case's name (default: the first)")
    parser.add_argument("--steps", default="0-9", help="replay steps A-B (inclusive)")
    parser.add_argument("--random", type=int, default=4, help="random starts per step")
    parser.add_argument("--out", help="also write the results (and plans) as JSON here")
    args = parser.parse_args()

    def fail(message: str) -> None:  # bad input: a message and exit 2, as peer_cases
        print(f"feasibility.py: {message}", file=sys.stderr)
        sys.exit(2)

    try:
        cases = json.loads(Path(args.cases).read_text())["cases"]
        data = next((c for c in cases if args.case in (None, c.get("name"))), None)
        if data is None:
            fail(f"{args.cases}: no case named {args.case}")
        case = ocp.Case(data)
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        fail(f"{args.cases}: not a peer_cases file ({type(e).__name__}: {e})")
    try:
        first, last = (int(v) for v in args.steps.split("-"))
    except ValueError:
        fail(f"--steps must be A-B (got {args.steps})")
    if not 0 <= first <= last < case.steps:
        fail(f"--steps {args.steps} outside the case's steps 0-{case.steps - 1}")
    if args.random < 0:
        fail(f"--random must be >= 0 (got {args.random})")

    solvers, bounds = feasibility_solvers(case)
    tolerance = case.constraint_tolerance
    print(f"{case.name}: N = {case.N}, {case.M} spheres; feasible means s* <= {tolerance:g} m^2")
    print(f"{'step':>4} {'t (s)':>6} {'s* (m^2)':>10} {'feasible':>8}  found from")
    results = []
    for step in range(first, last + 1):
        best = least_violation(case, step, solvers, bounds, args.random)
        feasible = best["s"] <= tolerance
        print(f"{step:>4} {case.times[step]:>6.2f} {best['s']:>10.4f} {'yes' if feasible else 'NO':>8}"
              f"  {best['start']}", flush=True)
        results.append({"step": step, "t": float(case.times[step]), "least_violation": best["s"],
                        "feasible": bool(feasible), "found_from": best["start"],
                        "inputs": best["u"].tolist()})
    if args.out:
        Path(args.out).write_text(json.dumps({"case": case.name, "tolerance": tolerance,
                                              "steps": results}) + "\n")


if __name__ == "__main__":
    main()
