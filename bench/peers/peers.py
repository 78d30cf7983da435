"""The peers of the benchmark (bench/peers/run): OpEn (PANOC + ALM, generated Rust, by
opengen) and CasADi + IPOPT, on the problems sidestep solved (cases.json), and the scoring
of all three with the one shared function of ocp.py.

    python peers.py build-open CASES.json BUILD_DIR
    python peers.py solve CASES.json BUILD_DIR SIDESTEP.json RESULTS.json [--ipopt-form F]

build-open generates and builds (cargo, release) one OpEn solver per (N, spheres) of the
cases, with its TCP server. solve replays every case through OpEn and IPOPT, scores the
three solvers' plans, prints the table and writes RESULTS.json:

    {"cases": [{"name", "N", "spheres", "steps",
                "solvers": {"sidestep" | "open" | "ipopt":
                            {"median_ms", "p99_ms", "max_ms", "mean_cost",
                             "max_violation", "converged_fraction"}}}],
     "settings": {...how each solver was configured...}}

Times are per solve, measured inside each solver's own process: sidestep's steady clock
around Nmpc::step (peer_cases replay), OpEn's own solve_time of its AlmOptimizer (the TCP
server reports it; the request's transport and JSON are outside it), IPOPT's t_wall_total
from CasADi's solver stats (CasADi's compiled evaluation of the functions included, no
Python). p99 is nearest-rank, as sidestep's summary.

The same policy for all: step 0 starts from hover (clipped to the box); every later step
from the solver's own previous plan shifted by one stage (last input repeated), with its
multipliers shifted the same way where the solver has them (sidestep: ALM y and rho; OpEn:
ALM y and rho; IPOPT: the bound and constraint multipliers). All see the same x0, target
and sphere centres per stage (ocp.Case.parameters).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import ocp

HERE = Path(__file__).resolve().parent

# ---- tolerances: how each tool's stopping test maps onto sidestep's ----------------------
#
# sidestep stops when (a) the inner residual ||z - P_box(z - grad psi)||_inf, sidestep's
# PANOC criterion ||z - zbar||_inf / gamma and Newton's projected gradient, is <= tolerance
# (1e-5) with the ALM's final multipliers, i.e. the KKT stationarity residual of the
# box-constrained Lagrangian, and (b) the ALM's ||max(c, -y/rho)||_inf <= constraint_tolerance
# (1e-3 m^2).
#
# OpEn stops on the same two tests: tolerance = epsilon (its PANOC fixed-point residual
# ||u - T(u)||_inf / gamma, the criterion sidestep's PANOC copies) and delta_tolerance =
# delta on ||F1(u) - Pi_C(F1(u) + y/c)||, the same ALM residual (OpEn takes its Euclidean
# norm, over N M constraints: stricter than sidestep's max norm).
#
# IPOPT: dual_inf_tol = tolerance is the unscaled stationarity ||grad L||_inf (bounds'
# multipliers included), the same quantity as (a); constr_viol_tol = constraint_tolerance is
# the unscaled max violation of c (and of the dynamics' defects with multiple shooting);
# compl_inf_tol = tolerance the complementarity, which the other two satisfy exactly by
# their projections and multiplier updates; tol = tolerance the scaled overall error
# (IPOPT's default is 1e-8; the matched tolerance is the fair one: every solver stops at
# the same accuracy). mean_cost compares what each solver returns at that accuracy.


def open_settings(case: ocp.Case) -> dict:
    """OpEn's settings (the best found, see the README of bench/peers)."""
    return {
        "tolerance": case.tolerance,
        "initial_tolerance": float(os.environ.get("OPEN_INITIAL_TOLERANCE", 1e-4)),
        "delta_tolerance": case.constraint_tolerance,
        "lbfgs_memory": int(os.environ.get("OPEN_LBFGS_MEMORY", 20)),
        "max_inner_iterations": int(os.environ.get("OPEN_MAX_INNER", 5000)),
        "max_outer_iterations": int(os.environ.get("OPEN_MAX_OUTER", 10)),
        "max_duration_micros": int(round(case.time_limit * 1e6)),
        "penalty_update_factor": float(os.environ.get("OPEN_PENALTY_FACTOR", 5.0)),
        "initial_penalty": float(os.environ.get("OPEN_INITIAL_PENALTY", 10.0)),
        "sufficient_decrease": float(os.environ.get("OPEN_SUFFICIENT_DECREASE", 0.1)),
        "preconditioning": os.environ.get("OPEN_PRECONDITIONING", "0") == "1",
        "warm_penalty": os.environ.get("OPEN_WARM_PENALTY", "1") == "1",
        # alm: c(u) in C = {c <= 0} with multipliers; penalty: F2(u) = max(0, c(u)) = 0
        "method": os.environ.get("OPEN_METHOD", "alm"),
    }


def open_name(case: ocp.Case) -> str:
    return f"open_n{case.N}_m{case.M}"


def build_open(cases_path: Path, build_dir: Path) -> None:
    import casadi as ca
    import opengen as og

    build_dir.mkdir(parents=True, exist_ok=True)
    cases = [ocp.Case(c) for c in json.loads(cases_path.read_text())["cases"]]
    seen = {}
    for case in cases:
        name = open_name(case)
        settings = open_settings(case)
        # What the generated code depends on: the settings and the case's constants (the
        # states, target, radii and centres are run-time parameters).
        constants = {k: case.data[k] for k in ("N", "dt", "integrator", "model", "weights",
                                               "input_min", "input_max", "input_reference")}
        key = json.dumps({"settings": settings, "case": constants, "spheres": case.M,
                          "open": OPEN_VERSION, "opengen": importlib.metadata.version("opengen"),
                          "rustflags": os.environ.get("RUSTFLAGS", ""),
                          "cflags": os.environ.get("CFLAGS", "")}, sort_keys=True)
        if name in seen:
            if seen[name] != key:
                raise SystemExit(f"build-open: cases with {name} need different settings")
            continue
        seen[name] = key
        stamp = build_dir / name / "settings.json"
        server = build_dir / "target" / "release" / f"tcp_iface_{name}"
        if stamp.exists() and stamp.read_text() == key and server.exists():
            print(f"build-open: {name} is up to date", flush=True)
            continue
        started = time.monotonic()
        u, p, f, c = ocp.casadi_single_shooting(case)
        problem = og.builder.Problem(u, p, f).with_constraints(
            og.constraints.Rectangle(*(list(bound) for bound in case.input_box())))
        if case.M > 0 and settings["method"] == "penalty":
            problem = problem.with_penalty_constraints(ca.fmax(0.0, c))
        elif case.M > 0:
            m = case.num_constraints
            problem = problem.with_aug_lagrangian_constraints(
                c, og.constraints.Rectangle([-math.inf] * m, [0.0] * m))
        meta = og.config.OptimizerMeta().with_optimizer_name(name)
        build = (og.config.BuildConfiguration()
                 .with_build_directory(str(build_dir))
                 .with_build_mode("release")
                 .with_open_version(OPEN_VERSION)
                 .with_tcp_interface_config(og.config.TcpServerConfiguration("127.0.0.1", 0)))
        solver = (og.config.SolverConfiguration()
                  .with_tolerance(settings["tolerance"])
                  .with_initial_tolerance(max(settings["initial_tolerance"], settings["tolerance"]))
                  .with_delta_tolerance(settings["delta_tolerance"])
                  .with_lbfgs_memory(settings["lbfgs_memory"])
                  .with_max_inner_iterations(settings["max_inner_iterations"])
                  .with_max_outer_iterations(settings["max_outer_iterations"])
                  .with_max_duration_micros(settings["max_duration_micros"])
                  .with_penalty_weight_update_factor(settings["penalty_update_factor"])
                  .with_initial_penalty(settings["initial_penalty"])
                  .with_sufficient_decrease_coefficient(settings["sufficient_decrease"])
                  .with_preconditioning(settings["preconditioning"]))
        og.builder.OpEnOptimizerBuilder(problem, meta, build, solver).with_verbosity_level(1).build()
        stamp.write_text(key)
        print(f"build-open: {name} built in {time.monotonic() - started:.0f} s", flush=True)


# The OpEn crate the generated solvers link (crates.io), pinned for a reproducible build.
OPEN_VERSION = "0.12.0"


# ---- OpEn's TCP server ----------------------------------------------------------------

class OpenServer:
    """One generated TCP server, started on a free loopback port and stopped by close()."""

    def __init__(self, build_dir: Path, name: str):
        binary = build_dir / "target" / "release" / f"tcp_iface_{name}"
        if not binary.exists():
            raise SystemExit(f"solve: {binary} is missing: run build-open first")
        with socket.socket() as probe:
            probe.bind(("127.0.0.1", 0))
            self.port = probe.getsockname()[1]
        self.process = subprocess.Popen([str(binary), "--ip=127.0.0.1", f"--port={self.port}"],
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        for _ in range(200):
            try:
                if "Pong" in self.request({"Ping": 1}):
                    return
            except OSError:
                time.sleep(0.05)
        self.close()
        raise SystemExit(f"solve: the OpEn server {name} did not start")

    def request(self, message: dict) -> dict:
        with socket.create_connection(("127.0.0.1", self.port)) as conn:
            conn.sendall(json.dumps(message).encode())
            conn.shutdown(socket.SHUT_WR)
            chunks = []
            while True:
                chunk = conn.recv(1 << 16)
                if not chunk:
                    break
                chunks.append(chunk)
        return json.loads(b"".join(chunks))

    def close(self) -> None:
        if self.process.poll() is None:
            try:
                self.request({"Kill": 1})  # the server answers with nothing and exits
            except (OSError, ValueError):
                pass
            try:
                self.process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()


def run_open(case: ocp.Case, build_dir: Path, steps: int) -> dict:
    settings = open_settings(case)
    server = OpenServer(build_dir, open_name(case))
    try:
        u = case.hover()
        y = np.zeros(case.num_constraints)
        penalty = None
        out = {"solve_ms": [], "converged": [], "inputs": [], "iterations": [], "status": [],
               "outer": []}
        for k in range(steps):
            message = {"parameter": case.parameters(k).tolist(), "initial_guess": u.tolist()}
            if case.M > 0:
                if settings["method"] == "alm":
                    message["initial_lagrange_multipliers"] = y.tolist()
                if penalty is not None and settings["warm_penalty"]:
                    message["initial_penalty"] = penalty
            reply = server.request({"Run": message})
            if "solution" not in reply:  # a SolverError (e.g. non-finite): keep the guess
                out["solve_ms"].append(math.nan)
                out["converged"].append(False)
                out["inputs"].append(u.copy())
                out["iterations"].append(0)
                out["status"].append(reply.get("message", "error"))
                out["outer"].append(0)
                y = np.zeros(case.num_constraints)
                penalty = None
            else:
                solution = np.array(reply["solution"], dtype=float)
                out["solve_ms"].append(float(reply["solve_time_ms"]))
                out["converged"].append(reply["exit_status"] == "Converged")
                out["inputs"].append(solution)
                out["iterations"].append(int(reply["num_inner_iterations"]))
                out["status"].append(reply["exit_status"])
                out["outer"].append(int(reply["num_outer_iterations"]))
                u = solution
                if case.M > 0:
                    if settings["method"] == "alm":
                        y = np.array(reply["lagrange_multipliers"], dtype=float)
                    penalty = float(reply["penalty"])
            u = ocp.shift(case, u)
            y = ocp.shift_stages(y, case.M)
        out["settings"] = settings
        return out
    finally:
        server.close()


# ---- CasADi + IPOPT ----------------------------------------------------------------------

def ipopt_options(case: ocp.Case, warm_duals: bool) -> dict:
    tol = case.tolerance
    opts = {
        "ipopt.tol": tol,
        "ipopt.dual_inf_tol": tol,
        "ipopt.constr_viol_tol": case.constraint_tolerance,
        "ipopt.compl_inf_tol": tol,
        "ipopt.max_iter": 3000,
        "ipopt.linear_solver": "mumps",
        "ipopt.hessian_approximation": "exact",
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "print_time": False,
        "record_time": True,
    }
    if warm_duals:
        opts.update({
            "ipopt.warm_start_init_point": "yes",
            "ipopt.mu_init": float(os.environ.get("IPOPT_WARM_MU", 1e-4)),
            "ipopt.warm_start_bound_push": 1e-6,
            "ipopt.warm_start_bound_frac": 1e-6,
            "ipopt.warm_start_slack_bound_push": 1e-6,
            "ipopt.warm_start_slack_bound_frac": 1e-6,
            "ipopt.warm_start_mult_bound_push": 1e-6,
        })
    return opts


def run_ipopt(case: ocp.Case, steps: int, form: str, warm_duals: bool) -> dict:
    import casadi as ca

    nu = ocp.NU * case.N
    if form == "single":
        w, p, f, g = ocp.casadi_single_shooting(case)
        lbg = np.full(case.num_constraints, -np.inf)
        ubg = np.zeros(case.num_constraints)
        lbx, ubx = case.input_box()
    else:
        w, p, f, g, lbg, ubg = ocp.casadi_multiple_shooting(case)
        lbx, ubx = ocp.multiple_shooting_bounds(case)
    solver = ca.nlpsol("ipopt", "ipopt", {"x": w, "p": p, "f": f, "g": g},
                       ipopt_options(case, warm_duals))
    u = case.hover()
    lam_x = np.zeros(w.numel())
    lam_g = np.zeros(g.numel())
    out = {"solve_ms": [], "proc_ms": [], "converged": [], "inputs": [], "iterations": [],
           "return_status": []}
    for k in range(steps):
        x0 = case.states[k]
        if form == "single":
            guess = u
        else:  # the states of the same initial guess: the rollout of u from this x0
            guess = np.concatenate([u, ocp.rollout(case, x0, u)[1:].reshape(-1)])
        args = {"x0": guess, "p": case.parameters(k), "lbx": lbx, "ubx": ubx,
                "lbg": lbg, "ubg": ubg}
        if warm_duals and k > 0:
            args["lam_x0"] = lam_x
            args["lam_g0"] = lam_g
        sol = solver(**args)
        stats = solver.stats()
        z = np.array(sol["x"]).reshape(-1)
        out["solve_ms"].append(1e3 * float(stats["t_wall_total"]))
        out["proc_ms"].append(1e3 * float(stats["t_proc_total"]))
        out["converged"].append(bool(stats["success"]) and stats["return_status"] == "Solve_Succeeded")
        out["return_status"].append(stats["return_status"])
        out["iterations"].append(int(stats["iter_count"]))
        if not np.all(np.isfinite(z)):
            z = guess
        out["inputs"].append(z[:nu].copy())
        u = ocp.shift(case, z[:nu])
        lx = np.array(sol["lam_x"]).reshape(-1)
        lg = np.array(sol["lam_g"]).reshape(-1)
        if form == "single":
            lam_x = ocp.shift_stages(lx, ocp.NU)
            lam_g = ocp.shift_stages(lg, case.M)
        else:
            nd = ocp.NX * case.N
            lam_x = np.concatenate([ocp.shift_stages(lx[:nu], ocp.NU),
                                    ocp.shift_stages(lx[nu:], ocp.NX)])
            lam_g = np.concatenate([ocp.shift_stages(lg[:nd], ocp.NX),
                                    ocp.shift_stages(lg[nd:], case.M)])
    out["settings"] = {"form": form, "warm_duals": warm_duals,
                       "options": {k: v for k, v in ipopt_options(case, warm_duals).items()}}
    return out


def repeated(run, repeats: int) -> dict:
    """run() `repeats` times: each step's time is the fastest of the repeats (the solves are
    deterministic, the shared machine's load is not); the rest is the first run's."""
    first = run()
    for _ in range(repeats - 1):
        again = run()
        for key in ("solve_ms", "proc_ms"):
            if key in first:
                first[key] = [min(a, b) if math.isfinite(a) and math.isfinite(b) else a
                              for a, b in zip(first[key], again[key])]
    return first


# ---- scoring ---------------------------------------------------------------------------

def score_sidestep(case: ocp.Case, side: dict) -> dict:
    """score() of sidestep's replay of `case` (one case of `peer_cases replay`'s output), after
    checking that the shared scoring agrees with sidestep's own cost of every plan (to 1e-9)."""
    inputs = [np.array(u) for u in side["inputs"]]
    own = np.array(side["cost"])
    shared = np.array([ocp.cost(case, k, inputs[k]) for k in range(case.steps)])
    gap = float(np.max(np.abs(own - shared) / np.maximum(1.0, np.abs(own))))
    if gap > 1e-9:
        raise SystemExit(f"{case.name}: ocp.py's cost differs from sidestep's by {gap:.2e}")
    return score(case, side["solve_ms"], [s == "converged" for s in side["status"]], inputs)


def percentile(values, q: float) -> float:
    """Nearest rank, as sidestep's summary (src/sim/summary.cpp)."""
    v = sorted(values)
    rank = max(math.ceil(q * len(v)), 1)
    return float(v[min(rank, len(v)) - 1])


def score(case: ocp.Case, times_ms, converged, inputs) -> dict:
    steps = len(inputs)
    finite = [t for t in times_ms if math.isfinite(t)]
    costs = [ocp.cost(case, k, np.asarray(inputs[k])) for k in range(steps)]
    violations = [ocp.violation(case, k, np.asarray(inputs[k])) for k in range(steps)]
    return {
        "median_ms": percentile(finite, 0.5) if finite else math.nan,
        "p99_ms": percentile(finite, 0.99) if finite else math.nan,
        "max_ms": max(finite) if finite else math.nan,
        "mean_cost": float(np.mean(costs)),
        "max_violation": float(max(violations)),
        "converged_fraction": float(np.mean(converged)),
    }


def solve(args) -> None:
    cases = [ocp.Case(c) for c in json.loads(Path(args.cases).read_text())["cases"]]
    sidestep = {c["name"]: c for c in json.loads(Path(args.sidestep).read_text())["cases"]}
    results = []
    settings = {}
    for case in cases:
        steps = case.steps
        row = {"name": case.name, "N": case.N, "spheres": case.M, "steps": steps, "solvers": {}}
        row["solvers"]["sidestep"] = score_sidestep(case, sidestep[case.name])
        print(f"[{case.name}] sidestep done", file=sys.stderr, flush=True)

        started = time.monotonic()
        op = repeated(lambda: run_open(case, Path(args.build_dir), steps), args.repeats)
        row["solvers"]["open"] = score(case, op["solve_ms"], op["converged"], op["inputs"])
        settings.setdefault("open", {})[case.name] = op["settings"]
        print(f"[{case.name}] OpEn done in {time.monotonic() - started:.0f} s", file=sys.stderr,
              flush=True)

        # IPOPT's best: every form x warm-start variant on the first steps, then the one
        # with the lowest median time on all of them.
        forms = ["single", "multiple"] if args.ipopt_form == "auto" else [args.ipopt_form]
        variants = [(f, w) for f in forms for w in (False, True)]
        probe_steps = min(steps, args.ipopt_probe_steps)
        probes = {}
        if len(variants) > 1 and probe_steps < steps:
            for form, warm in variants:
                started = time.monotonic()
                ip = run_ipopt(case, probe_steps, form, warm)
                probes[f"{form}{'+duals' if warm else ''}"] = percentile(ip["solve_ms"], 0.5)
                print(f"[{case.name}] IPOPT probe {form} shooting, warm duals {warm}: median "
                      f"{probes[list(probes)[-1]]:.2f} ms over {probe_steps} steps "
                      f"({time.monotonic() - started:.0f} s)", file=sys.stderr, flush=True)
            best_key = min(probes, key=probes.get)
            variants = [v for v in variants if f"{v[0]}{'+duals' if v[1] else ''}" == best_key]
        best = None
        for form, warm in variants:
            started = time.monotonic()
            ip = repeated(lambda: run_ipopt(case, steps, form, warm), args.repeats)
            s = score(case, ip["solve_ms"], ip["converged"], ip["inputs"])
            print(f"[{case.name}] IPOPT {form} shooting, warm duals {warm}: median "
                  f"{s['median_ms']:.2f} ms, converged {s['converged_fraction']:.3f} "
                  f"({time.monotonic() - started:.0f} s)", file=sys.stderr, flush=True)
            if best is None or s["median_ms"] < best[0]["median_ms"]:
                best = (s, ip)
        row["solvers"]["ipopt"] = best[0]
        settings.setdefault("ipopt", {})[case.name] = dict(best[1]["settings"],
                                                          probe_median_ms=probes)
        results.append(row)

    settings["repeats"] = args.repeats
    doc = {"cases": results, "settings": settings}
    tmp = Path(args.out + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n")
    tmp.replace(args.out)
    print_table(results)


def print_table(results) -> None:
    head = (f"{'case':<17} {'N':>3} {'sph':>3} {'steps':>5}  {'solver':<8} {'median ms':>10} "
            f"{'p99 ms':>9} {'max ms':>9} {'mean cost':>11} {'max viol':>9} {'conv':>6}")
    print(head)
    print("-" * len(head))
    for row in results:
        for name in ("sidestep", "open", "ipopt"):
            s = row["solvers"][name]
            print(f"{row['name']:<17} {row['N']:>3} {row['spheres']:>3} {row['steps']:>5}  "
                  f"{name:<8} {s['median_ms']:>10.3f} {s['p99_ms']:>9.3f} {s['max_ms']:>9.3f} "
                  f"{s['mean_cost']:>11.4f} {s['max_violation']:>9.2e} "
                  f"{s['converged_fraction']:>6.3f}")
        side, op, ip = (row["solvers"][n] for n in ("sidestep", "open", "ipopt"))
        print(f"{'':<17} speed-up vs OpEn {op['median_ms'] / side['median_ms']:.1f}x, "
              f"vs IPOPT {ip['median_ms'] / side['median_ms']:.1f}x; cost vs IPOPT "
              f"{100.0 * (side['mean_cost'] / ip['mean_cost'] - 1.0):+.3f}%")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build-open")
    b.add_argument("cases")
    b.add_argument("build_dir")
    s = sub.add_parser("solve")
    s.add_argument("cases")
    s.add_argument("build_dir")
    s.add_argument("sidestep")
    s.add_argument("out")
    s.add_argument("--ipopt-form", choices=["auto", "single", "multiple"], default="auto")
    s.add_argument("--repeats", type=int, default=1,
                   help="replays per solver; each step's time is the fastest (default 1)")
    s.add_argument("--ipopt-probe-steps", type=int, default=40,
                   help="steps on which IPOPT's variants are compared (default 40)")
    args = parser.parse_args()
    if args.command == "build-open":
        build_open(Path(args.cases), Path(args.build_dir))
    else:
        solve(args)


if __name__ == "__main__":
    main()
