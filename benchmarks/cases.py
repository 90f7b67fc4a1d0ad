"""The benchmark cases. Each returns a dict of measured numbers (seconds unless named)."""

from __future__ import annotations

import time

import numpy as np

from core_ddp import QuadraticCost, solve
from core_ddp.define import continuous, sym

from . import peers, problems


def _minor_faults():
    try:
        import resource
    except ImportError:        # not on this platform
        return 0
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt


def measure(fn, runs, warmup=1):
    """Run fn warmup + runs times; (median, min, max) of the timed runs, the mean number of
    minor page faults per timed run, and the last result."""
    return measure_in_turn({"fn": fn}, runs, warmup)["fn"]


def measure_in_turn(fns: dict, runs, warmup=1) -> dict:
    """`measure` of several functions {name: fn} taking turns, run by run, so that a slow
    spell of the machine falls on all of them alike: {name: (stats, last result)}."""
    out = {name: fn() for name, fn in fns.items() for _ in range(warmup)}
    times = {name: [] for name in fns}
    faults = dict.fromkeys(fns, 0)
    for _ in range(runs):
        for name, fn in fns.items():
            f0, t0 = _minor_faults(), time.perf_counter()
            out[name] = fn()
            times[name].append(time.perf_counter() - t0)
            faults[name] += _minor_faults() - f0
    return {name: ({"median": float(np.median(t)), "min": float(np.min(t)),
                    "max": float(np.max(t)), "runs": runs,
                    "page_faults_per_run": faults[name] / runs}, out[name])
            for name, t in times.items()}


def _split(res):
    it = max(res.iterations, 1)
    return {k: res.timings[k] / it for k in ("derivatives", "backward", "rollout")}


def quadrotor_part1(runs, quick):
    from quadrotor import config, part1
    t0 = time.perf_counter()
    prob = part1.build(config.load())
    setup = time.perf_counter() - t0
    out = {"setup_s": setup}
    methods = ("hybrid", "ddp") if quick else ("hybrid", "ddp", "ilqr")
    fns = {method: (lambda method=method: solve(prob.dynamics, prob.cost, prob.x0, prob.U0,
                                                method=method, max_iter=1000))
           for method in methods}
    setups = {}
    for name, builder, what in (("ipopt", peers.ipopt, "casadi is"),
                                ("fatrop", peers.fatrop, "casadi's fatrop plugin is")):
        peer = builder(problems.quadrotor_part1(), tol=1e-10)
        if peer is None:
            out[name] = {"skipped": f"{what} not installed: {peers.INSTALL}"}
        else:
            setups[name], fns[name] = peer
    timed = measure_in_turn(fns, runs)        # ours and the peers run by run, in turn
    for method in methods:
        t, res = timed[method]
        out[method] = {"time_s": t, "iterations": res.iterations, "cost": res.cost,
                       "converged": res.converged, "per_iteration_s": _split(res),
                       "time_per_iteration_s": t["median"] / max(res.iterations, 1)}
    ours = out["hybrid"]
    for name, setup in setups.items():
        t, r = timed[name]
        out[name] = {"setup_s": setup, "time_s": t, "iterations": r["iterations"],
                     "cost": r["cost"], "success": r["success"], "status": r["status"],
                     "our_cost_of_its_controls": _cost_of_controls(prob, r["U"]),
                     f"time_ratio_{name}_over_ours": t["median"] / ours["time_s"]["median"],
                     "cost_gap_rel": (ours["cost"] - r["cost"]) / abs(r["cost"])}
    return out


def _cost_of_controls(prob, U):
    """Our cost of controls U [N, m] rolled out through our model from prob.x0 (a peer's
    answer with its constraint residuals closed), None when the rollout fails."""
    from core_ddp.rollout import rollout
    X, U, ok = rollout(prob.dynamics, prob.x0, U, compiled=False)
    return float(prob.cost.total(X, U)) if ok else None


def scaling(runs, quick):
    """Time of one iteration's fixed work (derivatives, one backward pass, one rollout)
    against N, along each N's own solution (so every N does the same work per step)."""
    from core_ddp import Options
    from core_ddp.backward import backward_pass
    from core_ddp.rollout import rollout
    from core_ddp.solver import expand
    from quadrotor import config, part1
    Ns = (200, 400, 800) if quick else (200, 400, 800, 1600, 3200)
    rows = []
    opts = Options()
    for N in Ns:
        prob = part1.build(config.load(overrides={"part1": {"N": N}}))
        res = solve(prob.dynamics, prob.cost, prob.x0, prob.U0)
        k0 = np.zeros_like(res.U)

        def iteration():
            exp = expand(prob.dynamics, prob.cost, res.X, res.U, "hybrid")
            bp = backward_pass(exp, 0.0, opts, True, None, res.U, k0)
            rollout(prob.dynamics, prob.x0, res.policy, 1.0, None)
            return bp

        t, _ = measure(iteration, runs)
        rows.append({"N": N, "time_per_iteration_s": t["median"], "min": t["min"],
                     "max": t["max"]})
    x = np.log([r["N"] for r in rows])
    y = np.log([r["time_per_iteration_s"] for r in rows])
    return {"rows": rows, "fitted_exponent": float(np.polyfit(x, y, 1)[0])}


MPC_ROUNDS = 3   # closed loops of the default setting, ours and mim_solvers' alternating


def mpc(runs, quick):
    """Part 2's recursive MPC, per re-plan; the default setting against mim_solvers in
    MPC_ROUNDS alternating rounds (one in a quick run), so that a slow spell of the machine
    falls on both: each percentile is the median of the rounds' (the max the largest)."""
    from quadrotor import config, part1
    from quadrotor import mpc as mpc_mod
    out = {}
    settings = {"default": {"horizon": 100, "iterations": 1},
                "heavy": {"horizon": 200, "iterations": 3}}
    for name, p2 in settings.items():
        cfg = config.load(overrides={"part2": p2})
        p1 = part1.run(cfg)
        prob = p1.problem
        with_peer = name == "default"
        ours, plain, theirs, wall = [], [], [], 0.0
        for _ in range(MPC_ROUNDS if with_peer and not quick else 1):
            m = mpc_mod.run_mpc(cfg, prob, p1.plan, progress=False)
            ours.append(1e3 * np.array(m.controller.stats.step_time_s))
            wall += m.wall_s
            if with_peer:      # and like the peer: no disturbance estimate, the nominal model
                p = mpc_mod.run_mpc(cfg, prob, p1.plan, progress=False, estimate=False)
                plain.append(1e3 * np.array(p.controller.stats.step_time_s))
                theirs.append(_mpc_mim_round(cfg, p1, len(ours[-1]), quick))
        steps = len(ours[0])
        out[name] = {**p2, "steps": steps, "rounds": len(ours),
                     "step_ms": _median_percentiles([_percentiles(ms) for ms in ours]),
                     "realtime_factor": float(len(ours) * steps * cfg.model.dt / wall),
                     "final_position_error_m": float(np.linalg.norm(m.X[-1, :3]
                                                                    - prob.goal[:3]))}
        if with_peer:
            out[name]["no_estimate"] = {
                "step_ms": _median_percentiles([_percentiles(ms) for ms in plain]),
                "final_position_error_m": float(np.linalg.norm(p.X[-1, :3] - prob.goal[:3]))}
            out[name]["mim_solvers"] = _mpc_mim(cfg, theirs, ours, plain)
        if quick:
            break
    return out


def _percentiles(ms):
    return {"p50": float(np.percentile(ms, 50)), "p99": float(np.percentile(ms, 99)),
            "max": float(np.max(ms))}


def _median_percentiles(rounds):
    """The median over rounds of each round's p50 and p99; the largest max."""
    return {"p50": float(np.median([r["p50"] for r in rounds])),
            "p99": float(np.median([r["p99"] for r in rounds])),
            "max": float(max(r["max"] for r in rounds))}


def _mpc_mim_round(cfg, p1, our_steps, quick):
    """One closed loop of the same recursive MPC by mim_solvers' SQP on Crocoddyl's C++
    quadrotor (`peers.quadrotor_mpc_mim`), single-threaded as ours, over our steps (the
    first 100 in a quick run); None without the peer."""
    steps = min(100, our_steps) if quick else our_steps
    return peers.quadrotor_mpc_mim(cfg, steps, plan=(p1.plan.X, p1.plan.U), threads=1)


def _mpc_mim(cfg, theirs, ours_ms, plain_ms):
    """The peer's rounds against ours (offset-free, and without the estimate as the peer)
    over the same steps: medians of the rounds' percentiles, their ratios."""
    if theirs[0] is None:
        return {"skipped": "crocoddyl, pinocchio or mim_solvers is not installed: "
                           + peers.INSTALL}
    r = theirs[-1]
    ours = _median_percentiles([_percentiles(ms[: r["steps"]]) for ms in ours_ms])
    plain = _median_percentiles([_percentiles(ms[: r["steps"]]) for ms in plain_ms])
    step = _median_percentiles([t["step_ms"] for t in theirs])
    wall = float(np.median([t["wall_s"] for t in theirs]))
    return {**r, "rounds": len(theirs), "step_ms": step,
            "solve_ms": _median_percentiles([t["solve_ms"] for t in theirs]), "wall_s": wall,
            "realtime_factor": r["steps"] * cfg.model.dt / wall,
            "p50_ratio_peer_over_ours": step["p50"] / ours["p50"],
            "p99_ratio_peer_over_ours": step["p99"] / ours["p99"],
            "p50_ratio_peer_over_ours_no_estimate": step["p50"] / plain["p50"],
            "p99_ratio_peer_over_ours_no_estimate": step["p99"] / plain["p99"],
            "ours_step_ms_same_steps": ours, "ours_no_estimate_step_ms_same_steps": plain}


def part3(runs, quick, part1_time):
    """Part 3 (barrier states) against IPOPT and fatrop on the constrained NLP, h_i(x_k) >= 0
    at every state and no barrier, warm started from the barrier-state solution (from the
    hover guess IPOPT does not find a feasible answer in 3000 iterations: not run; fatrop is
    tried from there once, `_part3_fatrop_cold`), and core_ddp's constrained route
    (`solve_constrained`, augmented-Lagrangian DDP) on the same NLP from the hover guess and
    from the barrier-state path; all of them taking turns run by run."""
    from core_ddp import solve_constrained
    from quadrotor import config, part1
    from quadrotor import part3 as p3
    cfg = config.load()
    prob = part1.build(cfg)
    first = p3.solve_barrier(cfg, prob).result              # the peers' warm start
    X_dbas, U_dbas = first.X[:, :12], first.U
    fns = {"dbas": lambda: p3.solve_barrier(cfg, prob)}
    for start, U0 in (("hover", prob.U0), ("dbas", U_dbas)):
        fns[f"constrained_{start}"] = lambda U0=U0: solve_constrained(
            prob.dynamics, prob.cost, prob.x0, U0, state_constraints=p3.safety_functions())
    out = {}
    for name, builder in (("ipopt", peers.ipopt), ("fatrop", peers.fatrop)):
        peer = builder(problems.quadrotor_part1(cfg), tol=1e-9, warm=(X_dbas, U_dbas),
                       state_constraints=p3.safety_functions())
        if peer is None:
            what = "casadi is" if name == "ipopt" else "casadi's fatrop plugin is"
            out[f"{name}_warm"] = {"skipped": f"{what} not installed: {peers.INSTALL}"}
        else:
            fns[f"{name}_warm"] = peer[1]
    timed = measure_in_turn(fns, runs)
    t, b = timed["dbas"]
    res, reg = b.result, b.regularization
    X, U = res.X[:, :12], res.U
    out = {"time_s": t, "iterations": res.iterations, "cost": res.cost,
           "part1_cost": prob.cost.total(X, U), "min_h": res.info["min_h"],
           "converged": res.converged, "regularization": reg,
           "multiple_of_part1": t["median"] / part1_time, **out}
    for name in ("ipopt", "fatrop"):
        if f"{name}_warm" not in timed:
            continue
        ti, r = timed[f"{name}_warm"]
        out[f"{name}_warm"] = {"time_s": ti, "iterations": r["iterations"], "cost": r["cost"],
                               "success": r["success"], "status": r["status"],
                               "min_h": p3.min_h(r["X"]),
                               f"ratio_{name}_over_ours": ti["median"] / t["median"],
                               "dbas_above_constrained_optimum":
                                   out["part1_cost"] / r["cost"] - 1}
    out["fatrop_cold"] = _part3_fatrop_cold(quick)
    out["constrained"] = _part3_constrained(timed, p3, out)
    return out


def _part3_constrained(timed, p3, out):
    """The constrained route's rows from its timed runs, with the ratio of fatrop's
    warm-started time to each."""
    fatrop = out.get("fatrop_warm", {}).get("time_s", {}).get("median")
    ipopt = out.get("ipopt_warm", {}).get("cost")
    rows = {}
    for start in ("hover", "dbas"):
        t, r = timed[f"constrained_{start}"]
        rows[start] = {"time_s": t, "iterations": r.iterations, "cost": r.cost,
                       "converged": r.converged,
                       "outer_iterations": r.info["constraints"]["outer_iterations"],
                       "max_violation": r.info["constraints"]["max_violation"],
                       "clearance_m": p3.clearance(r.X)}
        if fatrop is not None:
            rows[start]["ratio_fatrop_warm_over_ours"] = fatrop / t["median"]
        if ipopt is not None:
            rows[start]["cost_gap_to_ipopt_warm"] = r.cost / ipopt - 1
    return rows


FATROP_COLD_MAX_ITER = 300
FATROP_COLD_TIMEOUT_S = 120.0


def _part3_fatrop_cold(quick):
    """fatrop on part 3's constrained NLP from the hover guess, once, in a child process
    killed after FATROP_COLD_TIMEOUT_S: its iteration limit does not bound it (with a limit
    of 500 it got no further than iteration 314, still computing 15 minutes later)."""
    if quick:
        return {"skipped": "not run in a quick run"}
    if not peers.have_fatrop():
        return {"skipped": f"casadi's fatrop plugin is not installed: {peers.INSTALL}"}
    r, why = peers.in_child("benchmarks.cases:_fatrop_cold_child", (FATROP_COLD_MAX_ITER,),
                            FATROP_COLD_TIMEOUT_S)
    base = {"max_iter": FATROP_COLD_MAX_ITER, "timeout_s": FATROP_COLD_TIMEOUT_S}
    if r is None:
        return {**base, "status": why, "success": False}
    return {**base, **r}


def _fatrop_cold_child(max_iter):
    from quadrotor import config, part1
    from quadrotor import part3 as p3
    cfg = config.load()
    _, run = peers.fatrop(problems.quadrotor_part1(cfg), tol=1e-9,
                          state_constraints=p3.safety_functions(), max_iter=max_iter)
    t0 = time.perf_counter()
    r = run()
    goal = part1.build(cfg).goal
    return {"time_s": time.perf_counter() - t0, "iterations": r["iterations"],
            "cost": r["cost"], "success": r["success"], "status": r["status"],
            "min_h": p3.min_h(r["X"]),
            "final_position_error_m": float(np.linalg.norm(r["X"][-1, :3] - goal[:3]))}


@continuous(states=("x", "y", "theta"), controls=("v", "omega"))
def v_unicycle(x, u, p):
    """xdot = (v cos theta, v sin theta, omega), u = (v, omega): Crocoddyl's unicycle, whose
    step is explicit Euler."""
    return [u.v * sym.cos(x.theta), u.v * sym.sin(x.theta), u.omega]


def unicycle(runs, quick):
    x0, N, dt = np.array([-1.2, -0.6, 0.0]), 300, 0.033
    dyn = v_unicycle.discretize("euler", dt)
    cost = QuadraticCost(np.eye(3), np.eye(2), 100.0**2 * np.eye(3))
    out = {}
    for method in ("ddp", "hybrid"):
        t, res = measure(lambda: solve(dyn, cost, x0, np.zeros((N, 2)), method=method,
                                       tol_cost=1e-14), runs)
        out[method] = {"time_s": t, "iterations": res.iterations, "cost": res.cost}
    peer = peers.unicycle_crocoddyl(x0, N, dt)
    if peer is None:
        out["crocoddyl"] = {"skipped": f"crocoddyl is not installed: {peers.INSTALL}"}
    else:
        _, run = peer
        t, r = measure(run, runs)
        ours = out["ddp"]
        out["crocoddyl"] = {"time_s": t, "iterations": r["iterations"], "cost": r["cost"],
                            "time_ratio_ours_over_crocoddyl":
                                ours["time_s"]["median"] / t["median"],
                            "cost_gap_rel": (ours["cost"] - r["cost"]) / abs(r["cost"])}
    return out


def robotarium(runs, quick):
    from robotarium_app.local import config
    from robotarium_app.onboard import planner, session
    from robotarium_app.onboard.adapter import open_robotarium
    cfg = config.AppConfig()
    t, p = measure(lambda: planner.plan(cfg.plan.start, cfg.plan.goal, cfg.plan), runs)
    robot = open_robotarium(np.array(cfg.plan.start), show_figure=False)
    log = session.track(robot, p, "ffb", True)
    ms = log.loop_ms
    return {"plan_time_s": t, "plan_iterations": p.iterations,
            "ffb_loop_ms": {"p50": float(np.percentile(ms, 50)),
                            "p99": float(np.percentile(ms, 99)), "max": float(ms.max())}}


def fleet(runs, quick):
    """Joint plan time of M robots (the default layout, 600 steps) against M, with the
    fitted exponent of time against M."""
    from robotarium_app.local import config
    from robotarium_app.onboard import planner
    from robotarium_app.onboard.fleet import layout
    cfg = config.AppConfig()
    rows = []
    for M in (1, 2, 4) if quick else (1, 2, 4, 8):
        starts, goals = layout(M) if M > 1 else (np.array(cfg.plan.start), np.array(cfg.plan.goal))
        reps = max(1, runs // 3) if M == 8 else runs
        t, p = measure(lambda: planner.plan(starts, goals, cfg.plan, margin=cfg.fleet.margin),
                       reps)
        row = {"M": M, "states": 3 * M, "controls": 2 * M, "plan_time_s": t,
               "iterations": p.iterations, "min_pair_distance_m": p.min_pair_distance()}
        rows.append(row)
    x = np.log([r["M"] for r in rows])
    y = np.log([r["plan_time_s"]["median"] for r in rows])
    return {"N": cfg.plan.N, "rows": rows, "fitted_exponent": float(np.polyfit(x, y, 1)[0])}


def sweep(runs, quick):
    """Robustness sweep throughput on Dask: the same tasks of about 1 s serially in this
    process and on a LocalCluster of 1 worker, alternately (R rounds, medians: this
    machine drifts by 10 % between minutes), then of 2 workers. The engine's per-task
    overhead is 1-worker time / serial time - 1; cluster start and warm-up apart."""
    import tempfile
    from pathlib import Path

    from appkit import sweep as sw
    K, R = (4, 1) if quick else (8, 3)
    text = (f'run = "part2"\nseeds = {K}\n[set]\n"part2.horizon" = 60\n'
            f'"part2.iterations" = 2\n')
    serial, dask = [], {1: [], 2: []}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.toml"
        path.write_text(text)
        spec = sw.read_spec(path, "quadrotor.sweep_task")
        sw._warm("quadrotor.sweep_task")            # this process warmed as every worker is
        for i in range(R):
            t0 = time.perf_counter()
            sw.run_serial(spec, Path(tmp) / f"serial{i}")
            serial.append(time.perf_counter() - t0)
            for workers in (1, 2) if i == R - 1 else (1,):
                table = sw.run_dask(spec, Path(tmp) / f"w{workers}-{i}", workers=workers,
                                    say=lambda line: None, progress=False)
                dask[workers].append(table.timings)
    med = float(np.median(serial))
    out = {"tasks": K, "rounds": R, "serial_s": med, "task_s": med / K}
    for w, ts in dask.items():
        t = {k: float(np.median([x[k] for x in ts])) for k in ts[0]}
        out[f"workers_{w}"] = {**t, "tasks_per_s": K / t["tasks_s"]}
    out["overhead_1_worker"] = out["workers_1"]["tasks_s"] / med - 1
    out["speedup_2_workers"] = out["workers_1"]["tasks_s"] / out["workers_2"]["tasks_s"]
    return out


def standard_problems(runs, quick):
    """The literature set (benchmarks/problems.py) against IPOPT on the same discrete problem:
    from the same guess, and IPOPT started at our answer (a local optimum stays put)."""
    from core_ddp.rollout import rollout
    out = {}
    for prob in problems.all_problems(short=quick):
        dyn = prob.dynamics()
        t, res = measure(lambda: solve(dyn, prob.cost, prob.x0, prob.guess(),
                                       control_bounds=prob.bounds, max_iter=3000), runs)
        row = {"time_s": t, "iterations": res.iterations, "cost": res.cost,
               "converged": res.converged, "reason": res.reason}
        peer = peers.ipopt(prob)
        if peer is None:
            row["ipopt"] = {"skipped": f"casadi is not installed: {peers.INSTALL}"}
        else:
            ti, r = measure(peer[1], max(1, runs // 3))
            X, U, ok = rollout(dyn, prob.x0, r["U"], compiled=False)
            row["ipopt"] = {"time_s": ti, "iterations": r["iterations"], "cost": r["cost"],
                            "status": r["status"],
                            "our_cost_of_its_controls": prob.cost.total(X, U) if ok else None,
                            "time_ratio_ipopt_over_ours": ti["median"] / t["median"]}
            warm = peers.ipopt(prob, warm=(res.X, res.U))[1]()
            row["ipopt_from_ours"] = {"cost": warm["cost"], "iterations": warm["iterations"],
                                      "status": warm["status"]}
        out[prob.name] = row
    return out


def integrators(runs, quick):
    """Part 1 under each discretization of the one quadrotor definition, run by run in
    turn."""
    from quadrotor import config, part1
    out = {}
    fns = {}
    for integrator in ("euler", "semi-implicit", "rk4"):
        prob = part1.build(config.load(overrides={"model": {"integrator": integrator}}))
        fns[integrator] = lambda prob=prob: solve(prob.dynamics, prob.cost, prob.x0, prob.U0,
                                                  max_iter=500)
    for integrator, (t, res) in measure_in_turn(fns, runs).items():
        out[integrator] = {"time_s": t, "iterations": res.iterations, "cost": res.cost,
                           "per_iteration_s": _split(res)}
    out["rk4_over_euler"] = out["rk4"]["time_s"]["median"] / out["euler"]["time_s"]["median"]
    return out


def hand_vs_generated(runs, quick):
    """Part 1 with the generated model against the project's former hand-written one (numpy
    derivatives by hand, a numba step by hand: benchmarks/hand_quadrotor.py)."""
    from quadrotor import config, part1

    from .hand_quadrotor import HandEuler, HandQuadrotor
    prob = part1.build(config.load())
    out = {}
    for name, dyn in (("generated", prob.dynamics), ("hand", HandEuler(HandQuadrotor(), prob.dt))):
        t, res = measure(lambda: solve(dyn, prob.cost, prob.x0, prob.U0), runs)
        out[name] = {"time_s": t, "iterations": res.iterations, "cost": res.cost,
                     "per_iteration_s": _split(res)}
    out["generated_over_hand"] = (out["generated"]["time_s"]["median"]
                                  / out["hand"]["time_s"]["median"])
    return out
