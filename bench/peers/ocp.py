"""The NMPC's optimal control problem (SPEC 1), written once for every solver of the peer
benchmark (bench/peers/run).

A *case* is one entry of cases.json (written by peer_cases record): the thrust-attitude
model's parameters, the horizon N, the sample time ts, the weights, the input box, the
spheres (centre at t = 0, velocity, radius), the safety margin r_s, the target p* and the
recorded states x0 and times t0 of every step.

The same functions serve two purposes:
  * evaluation (numpy, float64): `cost` and `violation` score the plan of every solver,
    sidestep's included, by rolling out the explicit-Euler model from the step's x0 with that
    solver's inputs. This is the one shared scoring function of the benchmark.
  * the peers' problem (CasADi SX): `euler_step` and `stage_cost` are generic over numpy
    and CasADi, so the problem IPOPT and OpEn solve is built from the very code that scores.

SPEC 1, with p_k, v_k the first six states of x_k and x_{k+1} = f_d(x_k, u_k) (Euler):

    f(u) = sum_{k=0}^{N-1} [ qp ||p_k - p*||^2 + qv ||v_k||^2 + r ||u_k - u_ref||^2 ]
           + qN ||p_N - p*||^2 + qvN ||v_N||^2
    u_min <= u_k <= u_max
    c_kj = (r_j + r_s)^2 - ||p_k - c_j(t0 + k ts)||^2 <= 0,   k = 1..N, every sphere j

c is in m^2, k-major (the spheres of stage 1, then stage 2, ...), as sidestep's NmpcProblem.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

NX, NU = 8, 3


class Case:
    """One benchmark case of cases.json, with the arrays the functions below need."""

    def __init__(self, data: dict):
        self.data = data
        self.name: str = data["name"]
        self.N: int = int(data["N"])
        self.ts: float = float(data["dt"])
        if data.get("integrator") != "euler" or data["model"]["name"] != "thrust_attitude":
            raise ValueError(f"{self.name}: only thrust_attitude with euler is benchmarked")
        m = data["model"]
        self.drag = [float(a) for a in m["drag"]]
        self.gain = [float(a) for a in m["gain"]]
        self.tau = [float(a) for a in m["tau"]]
        self.gravity = float(m["gravity"])
        w = data["weights"]
        self.qp, self.qv, self.r = float(w["position"]), float(w["velocity"]), float(w["input"])
        self.qN, self.qvN = float(w["terminal_position"]), float(w["terminal_velocity"])
        self.u_min = np.array(data["input_min"], dtype=float)
        self.u_max = np.array(data["input_max"], dtype=float)
        self.u_ref = np.array(data["input_reference"], dtype=float)
        self.target = np.array(data["target"], dtype=float)
        self.margin = float(data["safety_margin"])
        spheres = data["spheres"]
        self.M = len(spheres)
        self.centers0 = np.array([s["center"] for s in spheres], dtype=float).reshape(self.M, 3)
        self.velocities = np.array([s["velocity"] for s in spheres], dtype=float).reshape(self.M, 3)
        self.keep_out_sq = np.array([(s["radius"] + self.margin) ** 2 for s in spheres], dtype=float)
        self.times = np.array(data["times"], dtype=float)
        self.states = np.array(data["states"], dtype=float).reshape(-1, NX)
        s = data["solver"]
        self.tolerance = float(s["tolerance"])
        self.constraint_tolerance = float(s["constraint_tolerance"])
        self.max_iterations = int(s["max_iterations"])
        self.time_limit = float(s["time_limit"])

    @property
    def steps(self) -> int:
        return len(self.times)

    @property
    def num_constraints(self) -> int:
        return self.N * self.M

    def input_box(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) of the stacked inputs u (3 N): the input box repeated per stage."""
        return np.tile(self.u_min, self.N), np.tile(self.u_max, self.N)

    def hover(self) -> np.ndarray:
        """The cold-start plan (every stage at hover, clipped to the box), as sidestep's."""
        u = np.clip(np.array([self.gravity, 0.0, 0.0]), self.u_min, self.u_max)
        return np.tile(u, self.N)

    def stage_centers(self, t0: float) -> np.ndarray:
        """(N, M, 3): c_j(t0 + k ts) for k = 1..N, as sidestep's Sphere::center_at."""
        k = np.arange(1, self.N + 1, dtype=float)
        t = t0 + k * self.ts  # same expression, same rounding as the C++
        return self.centers0[None, :, :] + t[:, None, None] * self.velocities[None, :, :]

    # ---- parameters of the peers' problem: p = [x0 (8), p* (3), (r_j + r_s)^2 (M),
    #      c_j(t0 + k ts) for k = 1..N, j = 0..M-1 (3 N M, k-major)] ----

    @property
    def num_parameters(self) -> int:
        return NX + 3 + self.M + 3 * self.N * self.M

    def parameters(self, step: int) -> np.ndarray:
        return np.concatenate([self.states[step], self.target, self.keep_out_sq,
                               self.stage_centers(self.times[step]).reshape(-1)])

    def split_parameters(self, p):
        """(x0, p*, keep_out_sq (M), centres[k][j] (3-vectors)) from p (numpy or CasADi)."""
        x0 = p[0:NX]
        target = p[NX:NX + 3]
        keep = p[NX + 3:NX + 3 + self.M]
        base = NX + 3 + self.M
        centers = [[p[base + 3 * (k * self.M + j):base + 3 * (k * self.M + j) + 3]
                    for j in range(self.M)] for k in range(self.N)]
        return x0, target, keep, centers


# ---- the model and the cost, generic over numpy and CasADi ----

def euler_step(case: Case, x, u, lib=np, vertcat=None):
    """x_{k+1} = x_k + ts f(x_k, u_k), SPEC 1's thrust_attitude (no external acceleration)."""
    ts = case.ts
    phi, theta, thrust = x[6], x[7], u[0]
    cphi, sphi, cth, sth = lib.cos(phi), lib.sin(phi), lib.cos(theta), lib.sin(theta)
    ax, ay, az = case.drag
    parts = [
        x[0] + ts * x[3],
        x[1] + ts * x[4],
        x[2] + ts * x[5],
        x[3] + ts * (cphi * sth * thrust - ax * x[3]),
        x[4] + ts * (-sphi * thrust - ay * x[4]),
        x[5] + ts * (cphi * cth * thrust - az * x[5] - case.gravity),
        phi + ts * (case.gain[0] * u[1] - phi) / case.tau[0],
        theta + ts * (case.gain[1] * u[2] - theta) / case.tau[1],
    ]
    if vertcat is not None:
        return vertcat(*parts)
    return np.array(parts)


def _sq(e):
    return e[0] * e[0] + e[1] * e[1] + e[2] * e[2]


def stage_cost(case: Case, x, u, target):
    """qp ||p - p*||^2 + qv ||v||^2 + r ||u - u_ref||^2."""
    dp = [x[i] - target[i] for i in range(3)]
    du = [u[i] - case.u_ref[i] for i in range(3)]
    return case.qp * _sq(dp) + case.qv * _sq([x[3], x[4], x[5]]) + case.r * _sq(du)


def terminal_cost(case: Case, x, target):
    """qN ||p_N - p*||^2 + qvN ||v_N||^2."""
    dp = [x[i] - target[i] for i in range(3)]
    return case.qN * _sq(dp) + case.qvN * _sq([x[3], x[4], x[5]])


def obstacle_constraint(keep_out_sq, p, center):
    """(r + r_s)^2 - ||p - c||^2 (m^2); <= 0 is outside the keep-out shell."""
    return keep_out_sq - _sq([p[i] - center[i] for i in range(3)])


# ---- evaluation (numpy): the shared scoring of every solver's plan ----

def rollout(case: Case, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(N + 1, 8) states from x0 under the stacked inputs u (3 N)."""
    xs = np.empty((case.N + 1, NX))
    xs[0] = x0
    for k in range(case.N):
        xs[k + 1] = euler_step(case, xs[k], u[NU * k:NU * k + NU])
    return xs


def cost(case: Case, step: int, u: np.ndarray) -> float:
    """SPEC 1's objective of the plan u at recorded step `step`."""
    xs = rollout(case, case.states[step], u)
    total = 0.0
    for k in range(case.N):
        total += stage_cost(case, xs[k], u[NU * k:NU * k + NU], case.target)
    return float(total + terminal_cost(case, xs[case.N], case.target))


def constraints(case: Case, step: int, u: np.ndarray) -> np.ndarray:
    """c (N M, k-major, m^2) of the plan u at recorded step `step`."""
    xs = rollout(case, case.states[step], u)
    centers = case.stage_centers(case.times[step])
    d = xs[1:, None, 0:3] - centers  # (N, M, 3)
    return (case.keep_out_sq[None, :] - np.sum(d * d, axis=2)).reshape(-1)


def violation(case: Case, step: int, u: np.ndarray) -> float:
    """max(0, max_i c_i) (m^2) and the input-box excess, whichever is larger.

    The box excess is in the inputs' own units; every solver here keeps its iterates in the
    box, so it is ~0 and the figure is the obstacle violation in m^2 (sidestep's
    constraint_violation)."""
    c = constraints(case, step, u)
    obstacle = float(max(0.0, c.max())) if c.size else 0.0
    lo, hi = case.input_box()
    box = float(max(0.0, np.max(lo - u), np.max(u - hi)))
    return max(obstacle, box)


def shift(case: Case, u: np.ndarray) -> np.ndarray:
    """The warm start of the next step: [u_1; ...; u_{N-1}; u_{N-1}] (sidestep's shift)."""
    return np.concatenate([u[NU:], u[-NU:]])


def shift_stages(values: np.ndarray, per_stage: int) -> np.ndarray:
    """Advances per-stage values (multipliers, states) by one stage; the last is repeated."""
    if values.size == 0:
        return values.copy()
    return np.concatenate([values[per_stage:], values[-per_stage:]])


# ---- the peers' problem (CasADi SX) ----

def casadi_single_shooting(case: Case):
    """(u, p, f, c): SX symbols u (3 N), p (num_parameters) and the expressions f(u; p) and
    c(u; p) (N M, k-major) of the single-shooting problem, the one sidestep and OpEn solve."""
    import casadi as ca

    u = ca.SX.sym("u", NU * case.N)
    p = ca.SX.sym("p", case.num_parameters)
    x0, target, keep, centers = case.split_parameters(p)
    x = x0
    f = 0
    c = []
    for k in range(case.N):
        uk = u[NU * k:NU * k + NU]
        f += stage_cost(case, x, uk, target)
        x = euler_step(case, x, uk, lib=ca, vertcat=ca.vertcat)
        for j in range(case.M):
            c.append(obstacle_constraint(keep[j], x[0:3], centers[k][j]))
    f += terminal_cost(case, x, target)
    return u, p, f, (ca.vertcat(*c) if c else ca.SX(0, 1))


def casadi_multiple_shooting(case: Case):
    """(w, p, f, g, lbg, ubg): the multiple-shooting form of the same problem for IPOPT.

    w = [u_0 .. u_{N-1}, x_1 .. x_N] (3 N + 8 N), g = [x_{k+1} - f_d(x_k, u_k) (8 N, = 0);
    c (N M, <= 0)], x_0 the parameter. Same optimum as the single-shooting problem."""
    import casadi as ca

    u = ca.SX.sym("u", NU * case.N)
    xs = ca.SX.sym("x", NX * case.N)
    p = ca.SX.sym("p", case.num_parameters)
    x0, target, keep, centers = case.split_parameters(p)
    f = 0
    defects, obstacles = [], []
    x = x0
    for k in range(case.N):
        uk = u[NU * k:NU * k + NU]
        f += stage_cost(case, x, uk, target)
        x_next = xs[NX * k:NX * k + NX]
        defects.append(x_next - euler_step(case, x, uk, lib=ca, vertcat=ca.vertcat))
        for j in range(case.M):
            obstacles.append(obstacle_constraint(keep[j], x_next[0:3], centers[k][j]))
        x = x_next
    f += terminal_cost(case, x, target)
    g = ca.vertcat(*defects, *obstacles)
    nd, no = NX * case.N, len(obstacles)
    lbg = np.concatenate([np.zeros(nd), np.full(no, -np.inf)])
    ubg = np.zeros(nd + no)
    return ca.vertcat(u, xs), p, f, g, lbg, ubg


def multiple_shooting_bounds(case: Case) -> tuple[np.ndarray, np.ndarray]:
    """(lbx, ubx) of casadi_multiple_shooting's w: the input box on u, the states free."""
    lo, hi = case.input_box()
    return (np.concatenate([lo, np.full(NX * case.N, -np.inf)]),
            np.concatenate([hi, np.full(NX * case.N, np.inf)]))


class CaseFileError(Exception):
    """A cases file that cannot be used; the message names the file and what is wrong."""


def load_case(path: str, name: str | None = None) -> Case:
    """The case named `name` (the first if None) of a `peer_cases record` file."""
    try:
        cases = json.loads(Path(path).read_text())["cases"]
        if not cases:
            raise CaseFileError(f"{path}: no cases")
        data = next((c for c in cases if name in (None, c.get("name"))), None)
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        raise CaseFileError(f"{path}: not a peer_cases file ({type(e).__name__}: {e})") from e
    if data is None:
        raise CaseFileError(f"{path}: no case named {name}")
    try:
        return Case(data)
    except (ValueError, KeyError, TypeError, AttributeError) as e:
        raise CaseFileError(f"{path}: case {data.get('name')}: {type(e).__name__}: {e}") from e
