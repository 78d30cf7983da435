#!/usr/bin/env python
"""The shortest path any controller can fly in the seed's static-obstacle scenario.

The geometric shortest path (the straight line, 12.806 m: it clears the sphere) cannot be
flown from that start: the drone is rolled 1.0 rad and pitched 0.5 rad, and its attitude
follows the bounded references (+-0.35 rad) with a 0.5 s lag, so it is pushed back and down
before it can turn. This solves the minimum-path optimal control problem on the
thrust-attitude model (SPEC 1; drag, gains, bounds, sphere + safety margin as the scenario)
with CasADi + IPOPT: multiple shooting, dt = 0.05 s zero-order hold, RK4 with NSUB substeps
per step, objective sum_k |p_{k+1} - p_k| (smoothed by a tiny eps, then refined).
Variant A: reach |p_N - target| <= 0.2 m (the scenario's tolerance) at step N, path counted
up to N. Variant B: the same and at rest there (|v_N| <= 0.1 m/s). The arrival step N is
scanned, with ten initial guesses per N (lines bent several ways, simulated flights, a warm
start from the neighbouring N); every guess converges to the same length.

    bench/.venv/bin/python bench/minimum_path.py [--quick] [--zfloor Z]

(bench/.venv, with casadi, is made by bench/peers/run.) Result (2026-12-13): 15.453 m for
both variants, 1.207 x the straight line, whatever the flight time beyond 4.25 s (A) or
5.5 s (B); 1.68 m of it in the first 1.5 s. tests/sim/test_closed_loop.cpp holds the NMPC's
flight against this number.
"""
import sys, time
import numpy as np
import casadi as ca

DT, NSUB = 0.05, 4
TMIN, TMAX, AMAX = 5.0, 13.5, 0.35
X0 = np.array([0, -2, 1, 0.2, 0.2, 0.1, 1.0, 0.5])
PT = np.array([2.0, 10.0, 5.0])
C, RS = np.array([0.0, 8.0, 2.0]), 2.5
L0 = np.linalg.norm(PT - X0[:3])          # 12.806
UDIR = (PT - X0[:3]) / L0
EPS = 1e-10
ZFLOOR = None   # optional z >= ZFLOOR (not part of the brief; set via --zfloor Z)


def f(x, u):
    T, pr, tr = u[0], u[1], u[2]
    ph, th = x[6], x[7]
    return ca.vertcat(x[3], x[4], x[5],
                      ca.cos(ph) * ca.sin(th) * T - 0.1 * x[3],
                      -ca.sin(ph) * T - 0.1 * x[4],
                      ca.cos(ph) * ca.cos(th) * T - 0.2 * x[5] - 9.81,
                      (pr - ph) / 0.5, (tr - th) / 0.5)


xs, us = ca.SX.sym('x', 8), ca.SX.sym('u', 3)
xk = xs
h = DT / NSUB
for _ in range(NSUB):
    k1 = f(xk, us); k2 = f(xk + h / 2 * k1, us)
    k3 = f(xk + h / 2 * k2, us); k4 = f(xk + h * k3, us)
    xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
F = ca.Function('F', [xs, us], [xk])
Fnp = lambda x, u: np.array(F(x, u)).ravel()


def simulate(U):
    X = [X0.copy()]
    for u in U:
        X.append(Fnp(X[-1], u))
    return np.array(X)


def metrics(X, N):
    P = X[:, :3]
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
    s = (P - X0[:3]) @ UDIR
    return dict(L=seg[:N].sum(), L15=seg[:30].sum(), smin=s[:N + 1].min(),
                ymin=P[:N + 1, 1].min(), zmin=P[:N + 1, 2].min(),
                dmin=np.linalg.norm(P[:N + 1] - C, axis=1).min(),
                derr=np.linalg.norm(P[N] - PT), vN=np.linalg.norm(X[N, 3:6]))


def pd_guess(N):
    """Crude closed-loop flight (PD on position via attitude refs) as a guess."""
    x, X, U = X0.copy(), [X0.copy()], []
    for k in range(N):
        tk = min(1.0, (k + 1) / (0.8 * N))
        pref = X0[:3] + tk * (PT - X0[:3])
        a = 2.0 * (pref - x[:3]) - 2.5 * x[3:6] + 0.1 * x[3:6] * 0
        a[2] += 9.81 + 0.2 * x[5]
        T = np.clip(np.linalg.norm(a), TMIN, TMAX)
        th = np.clip(np.arctan2(a[0], a[2]), -AMAX, AMAX)
        ph = np.clip(np.arcsin(np.clip(-a[1] / max(T, 1e-3), -1, 1)), -AMAX, AMAX)
        u = np.array([T, ph, th]); U.append(u)
        x = Fnp(x, u); X.append(x)
    return np.array(X), np.array(U)


def line_guess(N, offset=np.zeros(3)):
    t = np.linspace(0, 1, N + 1)[:, None]
    bump = np.sin(np.pi * t) * offset
    P = X0[:3] + t * (PT - X0[:3]) + bump
    V = np.gradient(P, DT, axis=0)
    X = np.hstack([P, V, np.zeros((N + 1, 2))]); X[0] = X0
    U = np.tile([9.81, 0, 0], (N, 1))
    return X, U


def solve(N, rest, Xg, Ug, tol=1e-9, eps=EPS, status=None, max_iter=3000):
    opti = ca.Opti()
    X = opti.variable(8, N + 1); U = opti.variable(3, N)
    opti.subject_to(X[:, 0] == X0)
    J = 0
    for k in range(N):
        opti.subject_to(X[:, k + 1] == F(X[:, k], U[:, k]))
        dp = X[:3, k + 1] - X[:3, k]
        J += ca.sqrt(eps + ca.dot(dp, dp))
        opti.subject_to(ca.dot(X[:3, k + 1] - C, X[:3, k + 1] - C) >= RS ** 2)
        if ZFLOOR is not None:
            opti.subject_to(X[2, k + 1] >= ZFLOOR)
    opti.subject_to(opti.bounded(TMIN, U[0, :], TMAX))
    opti.subject_to(opti.bounded(-AMAX, U[1:, :], AMAX))
    e = X[:3, N] - PT
    opti.subject_to(ca.dot(e, e) <= 0.2 ** 2)
    if rest:
        opti.subject_to(ca.dot(X[3:6, N], X[3:6, N]) <= 0.1 ** 2)
    opti.minimize(J)
    opti.set_initial(X, Xg.T); opti.set_initial(U, Ug.T)
    opti.solver('ipopt', {'print_time': False},
                {'print_level': 0, 'max_iter': max_iter, 'tol': tol, 'sb': 'yes',
                 'constr_viol_tol': 1e-8})
    try:
        sol = opti.solve()
        ok = True
        Xs, Us = sol.value(X).T, sol.value(U).T
    except RuntimeError:
        ok = False
        Xs, Us = opti.debug.value(X).T, opti.debug.value(U).T
    if status is not None:
        status.append(opti.stats()['return_status'])
    return ok, Xs, Us


def solve_cont(N, rest, Xg, Ug, status=None):
    """eps continuation: smooth solve (eps=1e-6) then refine at EPS."""
    ok1, Xs, Us = solve(N, rest, Xg, Ug, tol=1e-8, eps=1e-6)
    ok, Xs2, Us2 = solve(N, rest, Xs, Us, eps=EPS, status=status, max_iter=300)
    if not ok and ok1:
        return ok1, Xs, Us
    return ok, Xs2, Us2


def bang_guess(N, T0, th0, t1=1.0):
    """Constant inputs (T0, -0.35, th0) for t1 s, then PD-like steering to target."""
    x, X, U = X0.copy(), [X0.copy()], []
    for k in range(N):
        if k * DT < t1:
            u = np.array([T0, -AMAX, th0])
        else:
            a = 1.5 * (PT - x[:3]) - 2.0 * x[3:6]
            a[2] += 9.81 + 0.2 * x[5]
            T = np.clip(np.linalg.norm(a), TMIN, TMAX)
            u = np.array([T, np.clip(np.arcsin(np.clip(-a[1] / T, -1, 1)), -AMAX, AMAX),
                          np.clip(np.arctan2(a[0], a[2]), -AMAX, AMAX)])
        U.append(u); x = Fnp(x, u); X.append(x)
    return np.array(X), np.array(U)


def guesses(N, prev):
    g = {'bLo': bang_guess(N, TMIN, 0.0), 'bHi': bang_guess(N, TMAX, 0.0),
         'bHi+': bang_guess(N, TMAX, AMAX, 0.5), 'bMid-': bang_guess(N, 9.0, -AMAX, 0.7),
         'line': line_guess(N), 'pd': pd_guess(N),
         'line+x': line_guess(N, np.array([1.5, 0, 0])),
         'line-x': line_guess(N, np.array([-1.5, 0, 0])),
         'line+z': line_guess(N, np.array([0, 0, 1.5]))}
    if prev is not None:               # warm start from neighbouring N (resampled)
        Xp, Up = prev
        tp = np.linspace(0, 1, len(Xp)); tn = np.linspace(0, 1, N + 1)
        Xw = np.array([np.interp(tn, tp, Xp[:, i]) for i in range(8)]).T
        Uw = np.array([np.interp(tn[:-1], tp[:-1], Up[:, i]) for i in range(3)]).T
        g['warm'] = (Xw, Uw)
    return g


def main():
    global ZFLOOR
    quick = '--quick' in sys.argv
    if '--zfloor' in sys.argv:
        ZFLOOR = float(sys.argv[sys.argv.index('--zfloor') + 1])
        print(f"extra constraint z >= {ZFLOOR}")
    NsA = [90, 120] if quick else [76, 80, 85, 90, 100, 120, 160]
    NsB = [120] if quick else [95, 100, 105, 110, 120, 140, 180]
    print(f"straight line L0 = {L0:.4f} m, line-centre clearance = "
          f"{np.linalg.norm((C - X0[:3]) - ((C - X0[:3]) @ UDIR) * UDIR):.3f} m")
    for rest in (False, True):
        name = 'B (at rest |v|<=0.1)' if rest else 'A (reach within 0.2 m)'
        print(f"\n=== Variant {name} ===")
        print(" N   tf[s] guess   ok   L[m]   L/L0   L_1.5s  s_min   y_min  z_min  d_min  |e_N|  |v_N|")
        best, prev = None, None
        for N in (NsB if rest else NsA):
            rows = []
            for gname, (Xg, Ug) in guesses(N, prev).items():
                t0 = time.time()
                ok, Xs, Us = solve_cont(N, rest, Xg, Ug)
                Xr = simulate(Us)                       # re-simulate inputs
                m = metrics(Xr, N)
                feas = (ok and m['derr'] <= 0.2 + 1e-4 and m['dmin'] >= RS - 1e-4
                        and (not rest or m['vN'] <= 0.1 + 1e-4))
                rows.append((feas, m['L'], gname, m, Xs, Us, time.time() - t0))
            rows_f = [r for r in rows if r[0]] or rows
            r = min(rows_f, key=lambda r: r[1])
            feas, L, gname, m, Xs, Us, _ = r
            spread = sorted(round(q[1], 3) for q in rows if q[0])
            print(f"{N:3d} {N*DT:5.2f} {gname:6s} {str(feas):5s} {L:7.3f} {L/L0:6.3f} "
                  f"{m['L15']:6.3f} {m['smin']:6.3f} {m['ymin']:6.3f} {m['zmin']:6.3f} "
                  f"{m['dmin']:6.3f} {m['derr']:5.3f} {m['vN']:6.3f}   feasible L's: {spread}",
                  flush=True)
            prev = (Xs, Us)
            if feas and (best is None or L < best[1]):
                best = (N, L, m, Xs, Us)
        N, L, m, Xs, Us = best
        print(f"BEST {name}: N={N} tf={N*DT:.2f}s L={L:.3f} m  L/L0={L/L0:.3f}  "
              f"L(0-1.5s)={m['L15']:.3f} m  s_min={m['smin']:.3f} m  y_min={m['ymin']:.3f}  "
              f"z_min={m['zmin']:.3f}")


if __name__ == '__main__':
    main()
