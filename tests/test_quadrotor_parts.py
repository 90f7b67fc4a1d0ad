"""Parts 1 and 2: the goal is reached, MPC beats open loop under a disturbance,
re-plan failures are counted, bad configs are refused with the key named."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from appkit.fields import apply
from appkit.settings import parse_set
from core_ddp import InfeasibleStart, Policy
from core_ddp import solve as core_solve
from quadrotor import config, mpc, part1, part2

ROOT = Path(__file__).resolve().parents[1]


def test_part1_default_problem_reaches_the_goal():
    r = part1.run(config.load())
    prob, res, s = r.problem, r.plan, r.summaries["part1"]
    assert res.converged, res.reason
    assert prob.U0.shape == (800, 4) and prob.dt == 0.01
    assert s.final_position_error_m < 0.01
    assert s.final_speed_mps < 0.01
    # The plan is dynamically consistent: replaying U open loop reproduces X.
    x = prob.x0
    for u in res.U:
        x = prob.dynamics.step(x, u)
    np.testing.assert_allclose(x, res.X[-1], atol=1e-9)


def test_part1_shortened_coarser_horizon_with_the_printed_rotation():
    cfg = config.load(overrides={"part1": {"N": 200}, "model": {"dt": 0.02, "rotation": "printed"}})
    r = part1.run(cfg)
    s = r.summaries["part1"]
    assert r.plan.converged
    assert s.final_position_error_m < 0.01 and s.final_speed_mps < 0.01


def test_each_plans_flight_is_what_scipy_integrates_of_the_continuous_dynamics(short_run):
    """The integrators' rows against an independent integration: each plan's thrusts held
    over their steps, the sheet's continuous eqs. 6-10 integrated by scipy's adaptive
    RK45 (interval by interval, tight tolerances); Euler strays from its plan, RK4 not."""
    from scipy.integrate import solve_ivp

    from quadrotor import model as quad
    cfg, r = short_run
    prob, rows = r.problem, r.summaries["part1"].integrators
    F = quad.quadrotor(cfg.model.rotation)
    for row in rows:
        dyn = part1.make_dynamics(apply(cfg, {"model": {"integrator": row["integrator"]}}),
                                  prob.params)
        plan = r.plan if row["integrator"] == cfg.model.integrator else core_solve(
            dyn, prob.cost, prob.x0, prob.U0, method=cfg.part1.method,
            max_iter=cfg.part1.max_iter)
        x, flown = prob.x0, [prob.x0]
        for u in plan.U:
            x = solve_ivp(lambda t, y, u=u: F.value(y, u), (0.0, prob.dt), x, rtol=1e-11,
                          atol=1e-12).y[:, -1]
            flown.append(x)
        flown = np.array(flown)
        deviation = np.linalg.norm(flown[:, :3] - plan.X[:, :3], axis=1).max()
        assert row["flown_deviation_m"] == pytest.approx(deviation, rel=1e-3, abs=1e-8)
        assert row["flown_final_error_m"] == pytest.approx(
            np.linalg.norm(flown[-1, :3] - prob.goal[:3]), rel=1e-3, abs=1e-8)
    by = {row["integrator"]: row for row in rows}
    assert by["rk4"]["flown_deviation_m"] < 1e-3 * by["euler"]["flown_deviation_m"]


def test_the_tracking_lqr_baseline_has_the_gains_of_a_riccati_recursion(short_run):
    """TrackingLQR's gains against the discrete-time Riccati recursion written out here on
    the model's Jacobians along the plan (finite-horizon LQR of the tracking cost)."""
    cfg, r = short_run
    prob, plan = r.problem, r.plan
    c1 = cfg.part1
    Q, R, Qf = (np.diag(w) for w in (cfg.part2.tracking_Q, c1.R, c1.Qf))
    A, B = prob.dynamics.jacobians(plan.X[:-1], plan.U)
    P, K = Qf, np.empty((len(plan.U), 4, 12))
    for t in reversed(range(len(plan.U))):
        K[t] = -np.linalg.solve(R + B[t].T @ P @ B[t], B[t].T @ P @ A[t])
        P = Q + A[t].T @ P @ (A[t] + B[t] @ K[t])
        P = 0.5 * (P + P.T)
    lqr = mpc.TrackingLQR(prob, plan, cfg.part2.tracking_Q, c1.R, c1.Qf)
    np.testing.assert_allclose(lqr.gains, K, rtol=1e-7, atol=1e-9 * np.abs(K).max())


@pytest.fixture(scope="module")
def short_run():
    cfg = config.load(overrides={"part1": {"N": 200}, "model": {"dt": 0.02},
                                 "part2": {"horizon": 40, "wind": [0.0, 0.3, 0.0]}})
    return cfg, part1.run(cfg)


def test_mpc_beats_open_loop_and_feedback_under_a_disturbance(short_run):
    cfg, p1 = short_run
    s = part2.run(cfg, p1, progress=False).summaries["part2"]
    assert s.mpc.final_position_error_m < 0.02
    assert s.mpc.final_position_error_m < 0.1 * s.open_loop.final_position_error_m
    assert s.mpc.final_position_error_m < s.feedback.final_position_error_m
    assert s.mpc.replan_failures == 0
    # The offset-free estimator finds the plant's mass (model 0.5 kg, plant x1.1).
    assert abs(s.mpc.estimated_mass_kg - 0.55) < 0.02


def test_the_spread_over_seeds_is_the_statistics_of_each_seeds_own_closed_loop(short_run):
    """part2.spread against the closed loops run here, seed by seed, on the same plant:
    the mean, the sample standard deviation and the worst final error, the failures; the
    seeds' errors differ (the noise is drawn from each seed)."""
    cfg, p1 = short_run
    cfg = apply(cfg, {"part2": {"seed": 3, "seeds": 4}})
    got = part2.spread(cfg, p1.problem, p1.plan)
    errors, failures = [], 0
    for k in range(3, 7):
        m = mpc.run_mpc(apply(cfg, {"part2": {"seed": k}}), p1.problem, p1.plan, False)
        r = m.summary(cfg, p1.problem.goal, p1.plan.U.shape[0])
        errors.append(r.final_position_error_m)
        failures += r.replan_failures
    assert (got.count, got.first, got.last) == (4, 3, 6) and len(set(errors)) == 4
    e = got.final_position_error_m
    assert e["mean"] == pytest.approx(np.mean(errors), rel=1e-12)
    assert e["sd"] == pytest.approx(np.std(errors, ddof=1), rel=1e-12)
    assert e["max"] == max(errors) and got.replan_failures == failures
    assert part2.spread(apply(cfg, {"part2": {"seeds": 0}}), p1.problem, p1.plan) is None


def test_the_tradeoff_paragraph_names_the_most_accurate_windows_cheaper_run():
    """The trade-off's paragraph on rows of a full run: the fastest and the most accurate
    pairs, the most accurate window with 1 iteration (almost as accurate within 5 %, else
    its own error), and what more iterations buy and cost, recomputed here."""
    from types import SimpleNamespace

    from quadrotor.tradeoff import TradeoffRow
    data = [(25, 1, 9.0157e-3, 0.2198), (25, 3, 9.0149e-3, 0.4092), (50, 1, 4.9239e-3, 0.2631),
            (50, 3, 4.9234e-3, 0.5207), (100, 1, 1.1641e-3, 0.4707), (100, 3, 1.1628e-3, 0.7564),
            (200, 1, 9.5064e-4, 0.4681), (200, 3, 9.4900e-4, 1.1041)]
    rows = [TradeoffRow(h, it, e, t, 2 * t, 0, None, [0.98 * t, t, 1.02 * t])
            for h, it, e, t in data]
    text, = part2.tradeoff_discussion(SimpleNamespace(tradeoff=rows, short_windows=None))
    assert "Each pair is timed 3 times, the pairs taking turns." in text
    assert f"the repeats of one pair differ by up to {100 * (1.02 / 0.98 - 1):.0f} %." in text
    assert "The fastest is a window of 25 steps with 1 iteration per step. It ends " \
           "{part2.tradeoff.0.final_position_error_m:.2cm} from the goal" in text
    assert "overlap" not in text               # 0.2242 ms at most, against 0.2578 at least
    assert "The most accurate is a window of 200 steps with 3 iterations per step. It ends " \
           "{part2.tradeoff.7.final_position_error_m:.2cm} from the goal" in text
    assert (9.5064e-4 - 9.4900e-4) <= 0.05 * 9.4900e-4
    assert "With 1 iteration per step, the same window takes " \
           "{part2.tradeoff.6.step_p50_ms:.2f} ms per re-plan, and it is almost as accurate." \
           in text
    gain = max(abs(data[i][2] - data[i + 1][2]) for i in range(0, 8, 2))
    cost = min(data[i + 1][3] / data[i][3] for i in range(0, 8, 2))
    assert f"change the final error by at most {gain * 1e6:.2g} µm. By the medians, they cost " \
           f"at least {cost:.1f} times the time per re-plan. The window is what moves the " \
           f"error." in text
    rows[6].final_position_error_m = 2e-3          # the cheaper run no longer near
    rows[2].step_p50_runs_ms = [0.2240, 0.2631, 0.27]    # reaches below the fastest's slowest
    text, = part2.tradeoff_discussion(SimpleNamespace(tradeoff=rows, short_windows=None))
    assert "Its timings overlap those of a window of 50 steps with 1 iteration per step, so " \
           "the two are not told apart by speed." in text
    assert "per re-plan, and it ends {part2.tradeoff.6.final_position_error_m:.2cm} from the " \
           "goal." in text and "almost as accurate" not in text


def test_the_mpc_aimed_at_the_goal_solves_part_1s_problem_and_retries_open_loop(short_run,
                                                                               monkeypatch):
    """With the window to t_f, the first re-plan from the plan's start on the nominal model
    is part 1's problem warm started at its optimum: it returns the plan's first thrust. A
    warm start whose rollout leaves the domain is solved again from its controls alone."""
    cfg, p1 = short_run
    prob, plan = p1.problem, p1.plan
    N = plan.U.shape[0]
    goal = apply(cfg, {"part2": {"horizon": N, "shrink": True}})
    controller = mpc.RecursiveMPC(goal, prob, plan)
    np.testing.assert_allclose(controller(0, prob.x0), plan.U[0], atol=1e-6)
    assert controller.stats.failures == 0
    guesses, real_solve = [], mpc.solve

    def gains_blow_up(dynamics, cost, x0, guess, **kw):
        guesses.append(guess)
        if len(guesses) == 1:
            raise InfeasibleStart("the warm start's rollout is not finite")
        return real_solve(dynamics, cost, x0, guess, **kw)
    monkeypatch.setattr(mpc, "solve", gains_blow_up)
    u = controller(1, controller.prev_x)
    assert controller.stats.failures == 0 and np.all(np.isfinite(u))
    assert hasattr(guesses[0], "K") and isinstance(guesses[1], np.ndarray)
    np.testing.assert_array_equal(guesses[1], guesses[0].feedforward())


def test_the_rk4_plant_takes_rk4_steps_of_the_euler_plants_dynamics(short_run):
    """make_plant's RK4 steps against RK4 written out here on F, read off the Euler plant
    (same mass, wind and noise): F(x, u) = (step(x, u) - x) / dt."""
    cfg, _ = short_run
    euler, rk4 = mpc.make_plant(cfg), mpc.make_plant(cfg, 0, "rk4")
    dt = cfg.model.dt
    x, u = np.zeros(12), np.full(4, 1.3)
    x[6:9] = (0.1, -0.2, 0.3)
    x[9:12] = (0.2, -0.1, 0.05)

    def F(y):
        return (euler.dynamics.step(y, u) - y) / dt
    k1 = F(x)
    k2 = F(x + dt / 2 * k1)
    k3 = F(x + dt / 2 * k2)
    k4 = F(x + dt * k3)
    np.testing.assert_allclose(rk4.dynamics.step(x, u), x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4),
                               rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(rk4.noise_std, euler.noise_std)


def test_without_disturbances_all_three_controllers_reach_the_goal(short_run):
    cfg, p1 = short_run
    cfg = apply(cfg, {"part2": {"disturbances": False}})
    s = part2.run(cfg, p1, progress=False).summaries["part2"]
    for k in ("open_loop", "feedback", "mpc"):
        assert getattr(s, k).final_position_error_m < 0.01, k


def test_failed_replans_keep_the_previous_policy_and_are_counted(short_run, monkeypatch):
    cfg, p1 = short_run
    prob, plan = p1.problem, p1.plan
    real_solve = mpc.solve
    calls = {"n": 0, "injected": 0, "again": False}

    def flaky_solve(*args, **kwargs):      # every 10th re-plan fails, its open-loop retry too
        calls["n"] += 1
        if calls["again"] or calls["n"] % 10 == 0:
            calls["injected"] += not calls["again"]
            calls["again"] = not calls["again"]
            raise InfeasibleStart("injected failure")
        return real_solve(*args, **kwargs)

    monkeypatch.setattr(mpc, "solve", flaky_solve)
    controller = mpc.RecursiveMPC(cfg, prob, plan)
    X, U, diverged = mpc.simulate(controller, mpc.make_plant(cfg), prob.x0, plan.U.shape[0])
    assert diverged is None
    assert controller.stats.failures == calls["injected"] >= plan.U.shape[0] // 11
    assert "injected failure" in controller.stats.failure_reasons[0]
    assert np.linalg.norm(X[-1, :3] - prob.goal[:3]) < 0.05


def test_a_bug_in_a_replan_stops_the_run_and_too_many_failures_fail_the_part(short_run,
                                                                             monkeypatch):
    cfg, p1 = short_run
    real_solve = mpc.solve

    def broken(*args, **kwargs):            # a wrong argument is a bug, not a failed re-plan
        raise ValueError("U0.k must have shape (40, 4), got (500, 4)")

    monkeypatch.setattr(mpc, "solve", broken)
    with pytest.raises(ValueError, match="U0.k must have shape"):
        part2.run(cfg, p1, progress=False)

    calls = {"n": 0, "again": False}

    def infeasible_every_20th(dynamics, cost, x0, guess, **kwargs):   # and its retry
        if calls["again"]:                 # the open-loop retry of a failed warm start
            calls["again"] = False
            raise InfeasibleStart("the initial rollout from x0 with U0 is not finite")
        if isinstance(guess, Policy):      # a warm start: a re-plan's first attempt
            calls["n"] += 1
            if calls["n"] % 20 == 0:
                calls["again"] = True
                raise InfeasibleStart("the initial rollout from x0 with U0 is not finite")
        return real_solve(dynamics, cost, x0, guess, **kwargs)

    monkeypatch.setattr(mpc, "solve", infeasible_every_20th)
    r = part2.run(cfg, p1, progress=False)             # 5 % of re-plans fail: above 1 %
    assert r.summaries["part2"].mpc.replan_failures == p1.plan.U.shape[0] // 20
    # Both MPC runs (disturbed and undisturbed plant) fail 5 % of their re-plans.
    assert len(r.errors) == 2 and all("re-plans failed (5.0 % > part2.max_failed_share = 1 %)"
                                      in e for e in r.errors)
    calls["n"] = 0
    relaxed = apply(cfg, {"part2": {"max_failed_share": 0.1}})
    assert part2.run(relaxed, p1, progress=False).errors == []


@pytest.mark.parametrize("data, match", [
    ({"part1": {"horizon": 3}}, "unknown key part1.horizon"),
    ({"part4": {}}, r"unknown section \[part4\]"),
    ({"part1": {"x0": [1.0, 2.0]}}, "part1.x0 must be a list of 3 or 12 numbers"),
    ({"part1": {"Qf": [1.0] * 11}}, "part1.Qf must be a list of 12 numbers"),
    ({"model": {"dt": 0.0}}, "model.dt must be positive"),
    ({"model": {"dt": float("nan")}}, "model.dt must be a finite number"),
    ({"part2": {"horizon": -5}}, "part2.horizon must be positive"),
    ({"part1": {"R": [1.0, float("nan"), 1.0, 1.0]}}, "part1.R must hold finite numbers"),
    ({"part1": {"N": 2.5}}, "part1.N must be an integer"),
    ({"model": {"rotation": "euler"}}, "model.rotation must be one of"),
    ({"part2": {"estimator_forgetting": 1.5}}, r"estimator_forgetting must be at most 1.0"),
])
def test_bad_config_is_refused_naming_the_key(data, match):
    with pytest.raises(ValueError, match=match):
        apply(config.Config(), data)


def test_cli_refuses_a_bad_config_file_before_running(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[part2]\nhorizon = 0\n")
    proc = subprocess.run([sys.executable, "-m", "quadrotor", "part1", "--config", str(bad),
                           "--out", str(tmp_path / "out")], capture_output=True, text=True,
                          cwd=ROOT)
    assert proc.returncode == 2
    assert "part2.horizon must be positive" in proc.stderr
    assert not (tmp_path / "out").exists()


def test_cli_writes_every_promised_file_and_key(tmp_path):
    cfg = tmp_path / "small.toml"
    cfg.write_text("[model]\ndt = 0.02\n[part1]\nN = 150\ngoal_tolerance = [0.05, 0.1]\n"
                   "[part2]\nhorizon = 30\ntradeoff_horizons = [30]\ntradeoff_iterations = [1]\n")
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "quadrotor", "all", "--config", str(cfg),
                           "--out", str(out)], capture_output=True, text=True, cwd=ROOT,
                          env={"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    for name in ("report.pdf", "summary.json", "trajectory_part1.npz", "trajectory_part2.npz",
                 "part1_states.png", "part1_thrusts.png", "part1_path3d.png",
                 "part1_convergence.png", "part2_path3d.png", "part2_positions.png",
                 "part2_tracking_error.png", "part2_states.png", "part2_thrusts.png",
                 "part2_step_times.png", "quadrotor_part1.mp4", "quadrotor_part2.mp4"):
        assert (out / name).stat().st_size > 1000, name
    s = json.loads((out / "summary.json").read_text())
    for key in ("cost", "iterations", "converged", "solve_time_s", "final_state",
                "final_position_error_m", "final_speed_mps"):
        assert key in s["part1"], key
    assert len(s["part1"]["final_state"]) == 12
    for ctrl in ("open_loop", "feedback", "mpc"):
        assert {"final_position_error_m", "final_speed_mps"} <= set(s["part2"][ctrl])
    assert {"p50", "p99", "max"} <= set(s["part2"]["mpc"]["step_time_ms"])
    assert s["part2"]["mpc"]["realtime_factor"] > 0
    assert s["part2"]["disturbances"]["mass_scale"] == 1.1
    with np.load(out / "trajectory_part1.npz") as z:
        assert z["X"].shape == (151, 12) and z["K"].shape == (150, 4, 12)
        assert z["t"][-1] == pytest.approx(3.0)
    with np.load(out / "trajectory_part2.npz") as z:
        assert z["X_mpc"].shape == (151, 12)
    assert (out / "report.pdf").read_bytes()[:4] == b"%PDF"


def test_set_overrides_parse_toml_values_and_refuse_bad_keys():
    data = parse_set(["part1.N=400", "part1.goal=[1, 2, 3]", "model.integrator=rk4",
                             "part2.shrink=false", "model.dt=0.02"])
    cfg = apply(config.Config(), data)
    assert cfg.part1.N == 400 and cfg.part1.goal == (1.0, 2.0, 3.0)
    assert cfg.model.integrator == "rk4" and cfg.part2.shrink is False and cfg.model.dt == 0.02
    with pytest.raises(ValueError, match="--set takes section.key=VALUE"):
        parse_set(["N=3"])
    with pytest.raises(ValueError, match="unknown key part1.steps"):
        apply(config.Config(), parse_set(["part1.steps=3"]))


def test_disturbance_estimate_is_the_forgetting_weighted_least_squares_fit():
    # RLS with forgetting lambda ends where the batch fit does: theta minimises
    # sum_t lambda^(T-t) |a_t - Phi_t theta|^2 + lambda^T |theta|^2_(P0^-1), solved here by
    # its normal equations (Phi_t = [T_t b_t, I], a_t the residual of the module doc).
    from quadrotor import model as quad
    params, dt, lam = quad.Params(), 0.01, 0.97
    est = mpc.DisturbanceEstimator(params, dt, lam, True, "transposed")
    P0 = est.P
    rng = np.random.default_rng(3)
    info, rhs = np.linalg.inv(P0), np.zeros(4)
    for _ in range(60):
        x_prev = 0.3 * rng.standard_normal(12)
        x_now = x_prev + 0.02 * rng.standard_normal(12)
        u = 1.2 + 0.2 * rng.standard_normal(4)
        est.update(x_prev, u, x_now)
        Tb = u.sum() * quad.thrust_direction(x_prev, "transposed")
        a = (x_now[3:6] - x_prev[3:6]) / dt - Tb / params.m + np.array([0.0, 0.0, params.g])
        Phi = np.hstack([Tb[:, None], np.eye(3)])
        info, rhs = lam * info + Phi.T @ Phi, lam * rhs + Phi.T @ a
    np.testing.assert_allclose(est.theta, np.linalg.solve(info, rhs), rtol=1e-8)
    np.testing.assert_allclose(est.P, np.linalg.inv(info), rtol=1e-8, atol=1e-14)


def test_the_window_cost_settles_where_it_last_halves_in_the_first_half():
    """`mpc.settling` on a made-up record: a peak, a fall that halves within five re-plans
    for the last time at step 15 (0.78 < 2.0 / 2; at 16, 0.76 is not below 1.5 / 2), a
    slow drift after, and the halvings of a short window late in the flight (ignored)."""
    from quadrotor.mpc import SETTLE_STEPS, settling
    J = [1.0, 100.0, 80, 50, 30, 20, 12, 8, 5, 3, 2, 1.5, 0.9, 0.85, 0.8, 0.78, 0.76, 0.75,
         0.74, 0.73] + [0.7] * 20 + [0.1, 0.01] * 10
    U = np.ones((len(J), 4))
    U[14:, :] = 1.1                     # the thrusts step up at step 14
    w = settling(J, 0.01, U)
    assert SETTLE_STEPS == 5 and (w["peak"], w["peak_s"]) == (100.0, 0.01)
    assert w["settled_s"] == pytest.approx(0.15)
    assert (w["settled_from"], w["settled_to"]) == (2.0, 0.78)
    assert w["thrust_step_s"] == pytest.approx(0.14)
