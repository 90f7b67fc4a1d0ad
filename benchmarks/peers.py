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


def quadrotor_ipopt(prob, tol=1e-10):
    """Part 1 as a multiple-shooting NLP over the same Euler steps, exact Hessian.

    Returns (setup_s, solve() -> (iterations, cost, X, U)) or None without casadi.
    """
    if not have("casadi"):
        return None
    import casadi as ca
    t0 = time.perf_counter()
    p = prob.model.params
    dt, N = prob.dt, prob.U0.shape[0]
    x = ca.SX.sym("x", 12)
    u = ca.SX.sym("u", 4)
    phi, th, psi = x[6], x[7], x[8]
    P, Q, R = x[9], x[10], x[11]
    cf, sf, ct, st, cp, sp = ca.cos(phi), ca.sin(phi), ca.cos(th), ca.sin(th), ca.cos(psi), ca.sin(psi)
    if prob.model.rotation == "transposed":
        b = ca.vertcat(cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct)
    else:
        b = ca.vertcat(-st, sf * ct, cf * ct)
    T = ca.sum1(u)
    M = p.mixing()
    a = sf * Q + cf * R
    F = ca.vertcat(x[3], x[4], x[5],
                   T / p.m * b[0] + prob.model.force[0] / p.m,
                   T / p.m * b[1] + prob.model.force[1] / p.m,
                   T / p.m * b[2] + prob.model.force[2] / p.m - p.g,
                   P + st / ct * a, cf * Q - sf * R, a / ct,
                   ca.mtimes(ca.DM(M[0:1]), u) - (p.Izz - p.Iyy) / p.Ixx * Q * R,
                   ca.mtimes(ca.DM(M[1:2]), u) + (p.Izz - p.Ixx) / p.Iyy * P * R,
                   ca.mtimes(ca.DM(M[2:3]), u))
    step = ca.Function("step", [x, u], [x + dt * F]).map(N)
    X = ca.SX.sym("X", 12, N + 1)
    U = ca.SX.sym("U", 4, N)
    c = prob.cost
    du = U - ca.repmat(ca.DM(c.u_ref), 1, N)
    dxN = X[:, N] - ca.DM(c.x_ref)
    J = 0.5 * ca.sum2(ca.sum1(du * ca.mtimes(ca.DM(c.R), du))) \
        + 0.5 * ca.mtimes(dxN.T, ca.mtimes(ca.DM(c.Qf), dxN))
    if np.any(c.Q):
        dX = X[:, :N] - ca.repmat(ca.DM(c.x_ref), 1, N)
        J += 0.5 * ca.sum2(ca.sum1(dX * ca.mtimes(ca.DM(c.Q), dX)))
    g = ca.vertcat(ca.vec(X[:, 0] - ca.DM(prob.x0)), ca.vec(X[:, 1:] - step(X[:, :N], U)))
    w = ca.vertcat(ca.vec(X), ca.vec(U))
    solver = ca.nlpsol("ipopt", "ipopt", {"x": w, "f": J, "g": g},
                       {"ipopt.tol": tol, "ipopt.print_level": 0, "print_time": False,
                        "ipopt.sb": "yes"})
    X0 = np.repeat(prob.x0[None], N + 1, axis=0)
    w0 = np.concatenate([X0.T.reshape(-1, order="F"), prob.U0.T.reshape(-1, order="F")])
    setup = time.perf_counter() - t0

    def solve():
        sol = solver(x0=w0, lbg=0, ubg=0)
        st = solver.stats()
        wv = np.array(sol["x"]).ravel()
        Xs = wv[: 12 * (N + 1)].reshape(N + 1, 12)
        Us = wv[12 * (N + 1):].reshape(N, 4)
        return {"iterations": int(st["iter_count"]), "cost": float(sol["f"]),
                "success": bool(st["success"]), "X": Xs, "U": Us}

    return setup, solve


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


def ipopt(problem, tol=1e-9, max_iter=3000, warm=None):
    """A `benchmarks.problems.Problem` as a multiple-shooting NLP solved by IPOPT (exact
    Hessian), from the same definitions and the same discrete steps: the dynamics (and a
    defined cost) evaluated on CasADi symbols through core_ddp.define.sym.

    warm: (X [N+1, n], U [N, m]) to start from (default: the rollout of problem.guess()).
    Returns (setup_s, solve() -> dict(iterations, cost, success, X, U)) or None without casadi.
    """
    if not have("casadi"):
        return None
    import casadi as ca

    from core_ddp.define import Params, Vec
    from core_ddp.rollout import rollout

    t0 = time.perf_counter()
    d, N, dt = problem.definition, problem.N, problem.dt
    n, m = d.n, d.m

    def values(defn, overrides):
        v = {p.name: p.default for p in defn.params}
        v.update({k: np.asarray(val, dtype=float) for k, val in (overrides or {}).items()})
        return Params({k: (float(a) if np.ndim(a) == 0 else np.asarray(a)) for k, a in v.items()})

    def call(defn, x, u, overrides=None):
        xs = Vec([x[i] for i in range(defn.n)], defn.states)
        us = Vec([u[j] for j in range(defn.m)], defn.controls)
        args = (xs, us, values(defn, overrides)) + ((0.0,) if defn.timed else ())
        return ca.vertcat(*list(defn.fn(*args)))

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
        sol = solver(x0=w0, lbx=lbw, ubx=ubw, lbg=0, ubg=0)
        st = solver.stats()
        wv = np.array(sol["x"]).ravel()
        return {"iterations": int(st["iter_count"]), "cost": float(sol["f"]),
                "success": bool(st["success"]), "status": st["return_status"],
                "X": wv[: n * (N + 1)].reshape(N + 1, n), "U": wv[n * (N + 1):].reshape(N, m)}

    return setup, solve
