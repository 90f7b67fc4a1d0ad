"""The peers we measure against, on identical problems: CasADi + IPOPT, CasADi + fatrop
(one NLP builder for both), Crocoddyl, and mim_solvers' SQP on Crocoddyl's models for the
recursive MPC.

All are optional (`pip install -e .[bench]`); each builder returns None when its package
is missing, and the case says how to install it.
"""

from __future__ import annotations

import time

import numpy as np

INSTALL = ("pip install -e '.[bench]'   (casadi, crocoddyl and mim-solvers from the package "
           "registry)")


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


def _nlp(problem, warm=None, state_constraints=()):
    """A `benchmarks.problems.Problem` as a multiple-shooting NLP, from the same definitions
    and the same discrete steps: the dynamics (and a defined cost) evaluated on CasADi
    symbols through core_ddp.define.sym. Laid out stage by stage, as fatrop's structure
    detection needs (IPOPT does not mind): the variables w = (x_0, u_0, x_1, u_1, ..., x_N),
    the constraints per stage k the gap x_{k+1} - F(x_k, u_k) = 0, then the stage's own
    rows (x_0 - x0 = 0 at k = 0, h(x_k) >= 0 after), and h(x_N) >= 0 last.

    warm: (X [N+1, n], U [N, m]) to start from (default: the rollout of problem.guess());
    state_constraints: `core_ddp.QuadraticSafety` functions h with h(x_k) >= 0 imposed at
    every state after the first (part 3's spheres as plain constraints, no barrier).
    Returns a dict: nlp (x, f, g), the start and bounds (w0, lbw, ubw, lbg, ubg), equality
    (per row of g) and unpack(w) -> (X, U).
    """
    import casadi as ca
    import sympy

    from core_ddp.rollout import rollout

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
            raise ValueError(f"no NLP step for scheme {problem.scheme!r}")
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
    gap = X[:, 1:] - step(X[:, :N], U)                           # [n, N]
    H = []                                         # per h_i a row [1, N]: h_i(x_1 ... x_N)
    for s_ in state_constraints:            # h = x^T A x + b^T x + c >= 0 at x_1 ... x_N
        Xs = X[: s_.n, 1:]
        H.append(ca.sum1(Xs * ca.mtimes(ca.DM(s_.A), Xs)) + ca.mtimes(ca.DM(s_.b).T, Xs) + s_.c)
    nh = len(H)
    H = ca.vertcat(*H) if H else ca.SX(0, N)                     # [nh, N]
    rows, equality = [], []
    for k in range(N):
        rows.append(gap[:, k])
        equality += [True] * n
        if k == 0:
            rows.append(X[:, 0] - ca.DM(problem.x0))
            equality += [True] * n
        elif nh:
            rows.append(H[:, k - 1])
            equality += [False] * nh
    if nh:
        rows.append(H[:, N - 1])
        equality += [False] * nh
    g = ca.vertcat(*rows)
    equality = np.array(equality)
    w = ca.vertcat(*[e for k in range(N) for e in (X[:, k], U[:, k])], X[:, N])
    if warm is None:
        Xw, Uw, _ = rollout(problem.dynamics(), problem.x0, problem.guess(), compiled=False)
    else:
        Xw, Uw = warm
    stages = np.hstack([Xw[:N], Uw])                             # [N, n + m]

    def pack(stage, last):
        return np.concatenate([stage.reshape(-1), last])

    w0 = pack(stages, Xw[N])
    lbw, ubw = np.full(w0.size, -np.inf), np.full(w0.size, np.inf)
    if problem.bounds is not None:
        lo, hi = np.full((N, n + m), -np.inf), np.full((N, n + m), np.inf)
        lo[:, n:], hi[:, n:] = problem.bounds
        lbw, ubw = pack(lo, np.full(n, -np.inf)), pack(hi, np.full(n, np.inf))

    def unpack(wv):
        wv = np.asarray(wv, dtype=float).ravel()
        st = wv[: N * (n + m)].reshape(N, n + m)
        return np.vstack([st[:, :n], wv[N * (n + m):][None]]), st[:, n:]

    return {"nlp": {"x": w, "f": J, "g": g}, "w0": w0, "lbw": lbw, "ubw": ubw,
            "lbg": np.zeros(g.shape[0]), "ubg": np.where(equality, 0.0, np.inf),
            "equality": equality, "unpack": unpack}


def _nlpsol(name, plugin, opts, status, problem, warm, state_constraints):
    """(setup_s, solve) of the NLP of `_nlp` by CasADi's nlpsol plugin `plugin`; opts(nlp)
    its options, status(stats) its return status in words."""
    import casadi as ca
    t0 = time.perf_counter()
    p = _nlp(problem, warm, state_constraints)
    solver = ca.nlpsol(name, plugin, p["nlp"], opts(p))
    setup = time.perf_counter() - t0

    def solve():
        sol = solver(x0=p["w0"], lbx=p["lbw"], ubx=p["ubw"], lbg=p["lbg"], ubg=p["ubg"])
        st = solver.stats()
        X, U = p["unpack"](sol["x"])
        return {"iterations": int(st["iter_count"]), "cost": float(sol["f"]),
                "success": bool(st["success"]), "status": status(st), "X": X, "U": U}

    return setup, solve


def ipopt(problem, tol=1e-9, max_iter=3000, warm=None, state_constraints=()):
    """The NLP of `_nlp` (a `benchmarks.problems.Problem`, multiple shooting, `warm` start,
    `state_constraints` h(x_k) >= 0) solved by IPOPT with the exact Hessian.
    Returns (setup_s, solve() -> dict(iterations, cost, success, status, X, U)) or None
    without casadi."""
    if not have("casadi"):
        return None
    return _nlpsol("ipopt", "ipopt", lambda p: {
        "ipopt.tol": tol, "ipopt.max_iter": max_iter, "ipopt.print_level": 0,
        "print_time": False, "ipopt.sb": "yes"}, lambda st: st["return_status"],
        problem, warm, state_constraints)


def fatrop(problem, tol=1e-9, warm=None, state_constraints=(), max_iter=3000):
    """The same NLP (one builder, `_nlp`) solved by fatrop (CasADi's plugin: an interior
    point method after IPOPT's whose linear algebra is a Riccati recursion over the stages,
    found by structure_detection "auto"), exact Hessian, IPOPT-like stopping test with
    tolerance `tol` (and IPOPT's acceptable-point defaults, 1e-6 for 15 iterations).
    Returns what `ipopt` returns (status: fatrop's return flag in words), or None without
    casadi or without the plugin. Its iteration limit does not bound every solve: from a
    poor start it can stay inside one iteration for good (`benchmarks.cases` runs that one
    in a child process with a time limit, `in_child`)."""
    if not have_fatrop():
        return None
    return _nlpsol("fatrop", "fatrop", lambda p: {
        "structure_detection": "auto", "equality": [bool(e) for e in p["equality"]],
        "print_time": False, "fatrop": {"tol": tol, "max_iter": max_iter, "print_level": 0}},
        lambda st: FATROP_FLAGS.get(st["return_status"], f"flag {st['return_status']}"),
        problem, warm, state_constraints)


# fatrop's IpSolverReturnFlag (fatrop/ip_algorithm/ip_algorithm.hpp), in words
FATROP_FLAGS = {0: "Success", 1: "MaxIterExceeded", 2: "StopAtAcceptablePoint",
                3: "LocalInfeasibility", 4: "LineSearchFailed", 5: "ErrorInStepComputation",
                6: "Unknown"}


def have_fatrop() -> bool:
    if not have("casadi"):
        return False
    import casadi as ca
    return bool(ca.has_nlpsol("fatrop"))


def euler_to_multibody(x, pin):
    """Our state [12] (position, inertial velocity, ZYX Euler angles phi theta psi, body
    rates p q r; quadrotor/model.py, rotation "transposed") as a pinocchio free-flyer state
    [13]: position, quaternion (x, y, z, w), body-frame linear velocity, body rates."""
    R = pin.rpy.rpyToMatrix(x[6], x[7], x[8])           # Rz(psi) Ry(theta) Rx(phi) = C^T
    q = pin.Quaternion(R).coeffs()
    return np.concatenate([x[:3], q, R.T @ x[3:6], x[9:12]])


def _check_multibody(dam, prob, pin):
    """Raise when Crocoddyl's acceleration of our quadrotor differs from ours (x' of our
    explicit Euler step: the body rates' and, turned into the body frame, the velocity's)."""
    data = dam.createData()
    rng = np.random.default_rng(0)
    for _ in range(5):
        x = np.concatenate([rng.normal(size=6), rng.uniform(-0.6, 0.6, 3), rng.normal(size=3)])
        u = rng.uniform(0.5, 2.0, 4)
        f = (prob.dynamics.step(x, u) - x) / prob.dt
        dam.calc(data, euler_to_multibody(x, pin), u)
        R = pin.rpy.rpyToMatrix(x[6], x[7], x[8])
        ours = np.concatenate([R.T @ f[3:6] - np.cross(x[9:12], R.T @ x[3:6]), f[9:12]])
        if not np.allclose(data.xout, ours, atol=1e-6):
            raise RuntimeError(f"the Crocoddyl quadrotor's acceleration {data.xout} is not "
                               f"ours {ours}")


def quadrotor_mpc_mim(config, steps=None, plan=None, threads=None):
    """Part 2's recursive MPC by mim_solvers' SQP on Crocoddyl's C++ models, on our plant.

    The model: a pinocchio free-flyer body with our mass, inertia and g; four Crocoddyl
    thrusters at our arm length on the diagonals (rotor i at (+-l/sqrt2, +-l/sqrt2, 0),
    the signs of eqs. 7-8) with our torque coefficient kt (rotors 1, 4 one way, 2, 3 the
    other: eq. 9), DifferentialActionModelFreeFwdDynamics, IntegratedActionModelEuler(dt)
    (semi-implicit on the free flyer's manifold; ours is explicit Euler on Euler angles).
    The cost of a window, ours: R on u - m g / 4 (nominal hover; divided by dt, since
    Crocoddyl's Euler step multiplies a running cost by dt and ours does not) and a
    terminal state residual weighted by Qf (ours' position, velocity, angle and rate
    weights on the free flyer's position, rotation, body-frame velocity, body rates), our
    running Q likewise when it is not zero. The residual's reference is ours: the part-1
    plan's state at the window's end (`plan` = (X [N+1, 12], U [N, 4]), converted; our own
    part 1 solved when None), the goal at rest once the window reaches tf. (Asked for the
    goal alone from hover, one SQP iteration per step flips the quadrotor within 0.25 s.)

    Each step: the measured state of our disturbed plant (quadrotor.mpc.make_plant, same
    seed; no disturbance estimate, unlike ours) converted, one SQP iteration (SolverSQP,
    maxiter 1) warm started from the previous solution shifted by one step (the plan's
    first window at first), windows of part2.horizon steps shrinking onto tf as ours (a
    solver per length, built beforehand), the first control applied. threads: the shooting
    problem's threads (None: Crocoddyl's default).

    steps: closed-loop steps (default part1.N, as quadrotor.mpc.run_mpc). Returns None
    without crocoddyl, mim_solvers or pinocchio, else a dict: steps, horizon, step_ms and
    solve_ms (p50, p99, max of the whole controller call and of solver.solve alone, ms),
    wall_s (the closed loop), final_position_error_m, diverged_at, threads, setup_s.
    """
    if not (have("crocoddyl") and have("pinocchio")):
        return None
    # crocoddyl before mim_solvers, or mim_solvers' boost libraries do not load
    import crocoddyl
    try:
        import mim_solvers
    except ImportError:
        return None
    import pinocchio as pin

    from quadrotor import mpc as qmpc
    from quadrotor import part1

    t0 = time.perf_counter()
    prob = part1.build(config)
    p, c1, dt = prob.params, config.part1, config.model.dt
    N = prob.U0.shape[0]
    H = config.part2.horizon
    steps = N if steps is None else steps

    body = pin.Model()
    root = body.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "root_joint")
    body.appendBodyToJoint(root, pin.Inertia(p.m, np.zeros(3), np.diag([p.Ixx, p.Iyy, p.Izz])),
                           pin.SE3.Identity())
    body.gravity.linear = np.array([0.0, 0.0, -p.g])
    state = crocoddyl.StateMultibody(body)
    a = p.l / np.sqrt(2.0)
    CW, CCW = crocoddyl.ThrusterType.CW, crocoddyl.ThrusterType.CCW
    thrusters = [crocoddyl.Thruster(pin.SE3(np.eye(3), np.array([sx * a, sy * a, 0.0])), p.kt,
                                    kind)
                 for sx, sy, kind in ((1, 1, CW), (1, -1, CCW), (-1, 1, CCW), (-1, -1, CW))]
    actuation = crocoddyl.ActuationModelFloatingBaseThrusters(state, thrusters)
    nu = actuation.nu
    tangent = [0, 1, 2, 6, 7, 8, 3, 4, 5, 9, 10, 11]   # ours (pos, vel, angles, rates) ->
    xg = euler_to_multibody(prob.goal, pin)            # the free flyer's (pos, rot, v, w)
    uh = np.full(nu, p.hover_thrust)

    references = []                                    # the state residuals' x_ref

    def state_cost(weights):
        residual = crocoddyl.ResidualModelState(state, xg, nu)
        references.append(residual)
        return crocoddyl.CostModelResidual(
            state, crocoddyl.ActivationModelWeightedQuad(np.asarray(weights, float)[tangent]),
            residual)

    running_costs = crocoddyl.CostModelSum(state, nu)
    running_costs.addCost("control", crocoddyl.CostModelResidual(
        state, crocoddyl.ActivationModelWeightedQuad(np.asarray(c1.R, float) / dt),
        crocoddyl.ResidualModelControl(state, uh)), 1.0)
    if np.any(np.asarray(c1.Q) > 0):
        running_costs.addCost("state", state_cost(np.asarray(c1.Q, float) / dt), 1.0)
    terminal_costs = crocoddyl.CostModelSum(state, nu)
    terminal_costs.addCost("goal", state_cost(c1.Qf), 1.0)
    differential = []
    for costs in (running_costs, terminal_costs):
        dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs)
        # A zero armature takes pinocchio's ABA, which with crocoddyl 3.2.1 on pinocchio
        # 4.1.0 drops gravity (and reads unset memory); any armature takes the Cholesky
        # path, which agrees with our model (checked below).
        dam.armature = np.full(state.nv, 1e-12)
        differential.append(dam)
    _check_multibody(differential[0], prob, pin)
    running = crocoddyl.IntegratedActionModelEuler(differential[0], dt)
    terminal = crocoddyl.IntegratedActionModelEuler(differential[1], 0.0)

    def sqp(T, x0):
        problem = crocoddyl.ShootingProblem(x0, [running] * T, terminal)
        if threads is not None:
            problem.nthreads = threads
        s = mim_solvers.SolverSQP(problem)
        s.with_callbacks = False
        return s

    # The reference of ours: part 1's plan (X_plan [N+1, 12], U_plan [N, 4]) converted, its
    # state at each window's end asked for by the terminal cost, the goal after tf; the
    # first warm start is the plan's first window, as ours.
    if plan is None:
        from core_ddp import solve
        res = solve(prob.dynamics, prob.cost, prob.x0, prob.U0, method=c1.method,
                    max_iter=c1.max_iter)
        plan = (res.X, res.U)
    X_plan, U_plan = plan
    x0 = euler_to_multibody(prob.x0, pin)
    X_ref = [euler_to_multibody(x, pin) for x in X_plan[:, :12]] + [xg] * H
    shrink = config.part2.shrink
    solvers = {T: sqp(T, x0) for T in sorted({min(H, N - t) if shrink else H
                                              for t in range(steps)})}
    plant = qmpc.make_plant(config)
    setup = time.perf_counter() - t0

    step_s, solve_s = [], []
    xs, us = X_ref[: H + 1], [np.array(u, dtype=float) for u in U_plan[:H]]

    def controller(t, x_meas):
        nonlocal xs, us
        t1 = time.perf_counter()
        T = min(H, N - t) if shrink else H
        x = euler_to_multibody(x_meas, pin)
        if t > 0:                                       # shifted by one, padded by the last
            xs, us = xs[1:], us[1:]
        xs = xs[: T + 1] + [xs[-1]] * (T + 1 - len(xs))
        us = us[:T] + [us[-1]] * (T - len(us))
        xs[0] = x
        for residual in references:
            residual.reference = X_ref[t + T]
        solver = solvers[T]
        solver.problem.x0 = x
        t2 = time.perf_counter()
        solver.solve(xs, us, 1, False)
        solve_s.append(time.perf_counter() - t2)
        xs, us = list(solver.xs), list(solver.us)
        step_s.append(time.perf_counter() - t1)
        return np.array(us[0])

    t0 = time.perf_counter()
    X, U, diverged_at = qmpc.simulate(controller, plant, prob.x0, steps)
    wall = time.perf_counter() - t0

    def pct(v):
        v = 1e3 * np.asarray(v)
        return {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)),
                "max": float(v.max())}

    return {"steps": len(step_s), "horizon": H, "iterations": 1, "step_ms": pct(step_s),
            "solve_ms": pct(solve_s), "wall_s": wall, "setup_s": setup,
            "diverged_at": diverged_at, "threads": int(solvers[max(solvers)].problem.nthreads),
            "final_position_error_m": float(np.linalg.norm(X[-1, :3] - prob.goal[:3]))}


def in_child(target, args=(), timeout_s=120.0):
    """target ("module:function", importable from the checkout) called with args in a fresh
    Python process, killed when it has not answered in timeout_s seconds: for a solver that
    can hang whatever its iteration limit. args and the result go as JSON. Returns
    (result, None), or (None, why) when it timed out or failed."""
    import json
    import subprocess
    import sys
    import tempfile
    from pathlib import Path
    module, function = target.split(":")
    code = ("import importlib, json, sys\n"
            f"fn = getattr(importlib.import_module({module!r}), {function!r})\n"
            "result = fn(*json.loads(sys.argv[1]))\n"
            "open(sys.argv[2], 'w').write(json.dumps(result))\n")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "result.json"
        try:
            proc = subprocess.run([sys.executable, "-c", code, json.dumps(list(args)), str(out)],
                                  cwd=Path(__file__).resolve().parents[1], capture_output=True,
                                  text=True, timeout=timeout_s)
        except subprocess.TimeoutExpired:         # subprocess.run has killed it
            return None, f"no answer in {timeout_s:g} s: stopped"
        if proc.returncode != 0 or not out.exists():
            last = (proc.stderr.strip().splitlines() or ["no message"])[-1]
            return None, f"the process failed (exit code {proc.returncode}): {last}"
        return json.loads(out.read_text()), None
