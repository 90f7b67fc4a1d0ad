"""The peers we measure against, on identical problems: CasADi + IPOPT and Crocoddyl.

Both are optional (`pip install -e .[bench]`); each builder returns None with
a line saying how to install it when its package is missing.
"""

from __future__ import annotations

import time

import numpy as np

INSTALL = "pip install -e '.[bench]'   (casadi and crocoddyl from the package registry)"


def have(module: str) -> bool:
    try:
        __import__(module)
        return True
    except ImportError:
        return False


def unicycle_crocoddyl(x0, N, dt):
    """Crocoddyl's own C++ unicycle with the running/terminal weights of the benchmark."""
    if not have("crocoddyl"):
        return None
    import crocoddyl
    t0 = time.perf_counter()
    running = crocoddyl.ActionModelUnicycle()
    running.dt = dt
    running.costWeights = np.array([1.0, 1.0])
    terminal = crocoddyl.ActionModelUnicycle()
    terminal.dt = dt
    terminal.costWeights = np.array([100.0, 0.0])
    problem = crocoddyl.ShootingProblem(np.asarray(x0, float), [running] * N, terminal)
    setup = time.perf_counter() - t0

    def solve():
        solver = crocoddyl.SolverDDP(problem)
        ok = solver.solve([], [], 100)
        return {"iterations": int(solver.iter), "cost": float(solver.cost), "success": bool(ok),
                "X": np.array(solver.xs), "U": np.array(solver.us)}

    return setup, solve


def ipopt(problem, tol=1e-9, max_iter=3000, warm=None, state_constraints=()):
    """A `benchmarks.problems.Problem` as a multiple-shooting NLP solved by IPOPT (exact
    Hessian), from the same definitions and the same discrete steps: the dynamics (and a
    defined cost) evaluated on CasADi symbols through core_ddp.define.sym.

    warm: (X [N+1, n], U [N, m]) to start from (default: the rollout of problem.guess());
    state_constraints: `core_ddp.QuadraticSafety` functions h with h(x_k) >= 0 imposed at
    every state after the first (part 3's spheres as plain constraints, no barrier).
    Returns (setup_s, solve() -> dict(iterations, cost, success, X, U)) or None without casadi.
    """
    if not have("casadi"):
        return None
    import casadi as ca
    import sympy

    from core_ddp.rollout import rollout

    t0 = time.perf_counter()
    d, N, dt = problem.definition, problem.N, problem.dt
    n, m = d.n, d.m
    casadi_math = {name: getattr(ca, name) for name in (
        "sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "exp",
        "log", "sqrt")}
    casadi_math["Abs"] = ca.fabs

    def call(defn, x, u, overrides=None):
        """The definition's traced expressions evaluated on CasADi symbols x, u."""
        outputs, _, s = defn.trace()
        values = {p.name: np.asarray(p.default, dtype=float) for p in defn.params}
        values.update({k: np.asarray(v, dtype=float) for k, v in (overrides or {}).items()})
        pv = np.concatenate([values[p.name].ravel() for p in defn.params]) if defn.params \
            else np.zeros(0)
        fn = sympy.lambdify([list(s.x), list(s.u), list(s.p), s.t], outputs,
                            modules=[casadi_math, "math"])
        out = fn([x[i] for i in range(defn.n)], [u[j] for j in range(defn.m)], list(pv), 0.0)
        return ca.vertcat(*[ca.SX(o) if isinstance(o, (int, float)) else o for o in out])

    x, u = ca.SX.sym("x", n), ca.SX.sym("u", m)
    if problem.scheme == "discrete":
        nxt = call(d, x, u, problem.params)
    else:
        def F(y):
            return call(d, y, u, problem.params)
        if problem.scheme == "euler":
            nxt = x + dt * F(x)
        elif problem.scheme == "rk4":
            k1 = F(x)
            k2 = F(x + dt / 2 * k1)
            k3 = F(x + dt / 2 * k2)
            k4 = F(x + dt * k3)
            nxt = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        else:
            raise ValueError(f"no IPOPT step for scheme {problem.scheme!r}")
    step = ca.Function("step", [x, u], [nxt]).map(N)
    X, U = ca.SX.sym("X", n, N + 1), ca.SX.sym("U", m, N)
    c = problem.cost
    if problem.cost_definitions:
        running, terminal = problem.cost_definitions
        lr = ca.Function("l", [x, u], [call(running, x, u)]).map(N)
        J = ca.sum2(lr(X[:, :N], U)) + call(terminal, X[:, N], ca.SX.zeros(0))
    else:
        dX = X[:, :N] - ca.repmat(ca.DM(c.x_ref), 1, N)
        du = U - ca.repmat(ca.DM(c.u_ref), 1, N)
        dxN = X[:, N] - ca.DM(c.x_ref)
        J = 0.5 * ca.sum2(ca.sum1(du * ca.mtimes(ca.DM(c.R), du))) \
            + 0.5 * ca.sum2(ca.sum1(dX * ca.mtimes(ca.DM(c.Q), dX))) \
            + 0.5 * ca.mtimes(dxN.T, ca.mtimes(ca.DM(c.Qf), dxN))
    g = ca.vertcat(ca.vec(X[:, 0] - ca.DM(problem.x0)), ca.vec(X[:, 1:] - step(X[:, :N], U)))
    n_eq = g.shape[0]
    for s_ in state_constraints:            # h = x^T A x + b^T x + c >= 0 at x_1 ... x_N
        Xs = X[: s_.n, 1:]
        h = ca.sum1(Xs * ca.mtimes(ca.DM(s_.A), Xs)) + ca.mtimes(ca.DM(s_.b).T, Xs) + s_.c
        g = ca.vertcat(g, ca.vec(h))
    lbg = np.zeros(g.shape[0])
    ubg = np.concatenate([np.zeros(n_eq), np.full(g.shape[0] - n_eq, np.inf)])
    w = ca.vertcat(ca.vec(X), ca.vec(U))
    solver = ca.nlpsol("ipopt", "ipopt", {"x": w, "f": J, "g": g},
                       {"ipopt.tol": tol, "ipopt.max_iter": max_iter, "ipopt.print_level": 0,
                        "print_time": False, "ipopt.sb": "yes"})
    if warm is None:
        Xw, Uw, _ = rollout(problem.dynamics(), problem.x0, problem.guess(), compiled=False)
    else:
        Xw, Uw = warm
    w0 = np.concatenate([Xw.reshape(-1), Uw.reshape(-1)])
    lbw, ubw = np.full(w0.size, -np.inf), np.full(w0.size, np.inf)
    if problem.bounds is not None:
        lbw[n * (N + 1):] = np.tile(problem.bounds[0], N)
        ubw[n * (N + 1):] = np.tile(problem.bounds[1], N)
    setup = time.perf_counter() - t0

    def solve():
        sol = solver(x0=w0, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg)
        st = solver.stats()
        wv = np.array(sol["x"]).ravel()
        return {"iterations": int(st["iter_count"]), "cost": float(sol["f"]),
                "success": bool(st["success"]), "status": st["return_status"],
                "X": wv[: n * (N + 1)].reshape(N + 1, n), "U": wv[n * (N + 1):].reshape(N, m)}

    return setup, solve
