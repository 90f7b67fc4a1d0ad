"""Part 3: the quadrotor around the three spheres, strictly safe, on a coarser horizon."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from core_ddp import BarrierDynamics, assert_derivatives, check_dynamics
from quadrotor import config, part1, part3

ROOT = Path(__file__).resolve().parents[1]
COARSE = {"part1": {"N": 200}, "model": {"dt": 0.04}}


@pytest.mark.parametrize("combine", ["product", "each"])
def test_quadrotor_barrier_derivatives(combine):
    prob = part1.build(config.load())
    g = BarrierDynamics(prob.dynamics, part3.safety_functions(), prob.goal, "inverse", combine)
    rng = np.random.default_rng(0)
    X = np.hstack([rng.uniform(-3, -1, (5, 3)), rng.standard_normal((5, 3)),
                   rng.uniform(-0.5, 0.5, (5, 3)), rng.standard_normal((5, 3))])
    Z = np.hstack([X, np.zeros((5, g.q))])
    assert_derivatives(check_dynamics(g, Z, rng.uniform(0.5, 2, (5, 4))), tol=1e-6)


def test_sheet_obstacles():
    h1, h2, h3 = part3.safety_functions()
    x = np.zeros((1, 12))
    x[0, :3] = (1.0, 2.0, 3.0)
    assert h1.h(x)[0] == pytest.approx((1 - 2.2) ** 2 + (2 - 2.2) ** 2 + (3 - 1) ** 2 - 1)
    assert h2.h(x)[0] == pytest.approx(1 + 2.2**2 + 9 - 1)
    assert h3.h(x)[0] == pytest.approx(4 + 4 + 2.5**2 - 1)


def test_part3_on_a_coarser_horizon_is_strictly_safe_and_reaches_the_goal():
    cfg = config.load(overrides={**COARSE, "part3": {"compare": False}})
    r = part3.run(cfg, part1.run(cfg), progress=False)
    s, X = r.summaries["part3"], r.arrays["trajectory_part3.npz"]["X"]
    assert min(s.part1_min_h) < 0, "part 1's path must cross an obstacle"
    assert s.converged, s.reason
    # Strictly safe at every time step, checked independently of the solver's report.
    for sf in part3.safety_functions():
        assert sf.h(X).min() > 0
    assert s.final_position_error_m < 0.05 and s.final_speed_mps < 0.05


def test_cli_part3_with_mpc_writes_its_files_and_keys(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[model]\ndt = 0.04\n[part1]\nN = 200\n[part2]\nhorizon = 25\n"
                   "[part3]\ncompare = false\n")
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "quadrotor", "part3", "--mpc", "--no-video",
                           "--barrier",
                           "inverse", "--combine", "product", "--alpha", "1.0", "--config",
                           str(cfg), "--out", str(out)], capture_output=True, text=True,
                          cwd=ROOT, env={"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    s = json.loads((out / "summary.json").read_text())
    for key in ("cost", "iterations", "converged", "solve_time_s", "final_state",
                "final_position_error_m", "final_speed_mps", "min_h", "barrier", "combine",
                "alpha", "part1_min_h"):
        assert key in s["part3"], key
    assert len(s["part3"]["min_h"]) == 3 and min(s["part3"]["min_h"]) > 0
    assert min(s["part3_mpc"]["min_h"]) > 0
    assert "final_position_error_m" in s["part3_mpc"]
    with np.load(out / "trajectory_part3.npz") as z:
        assert z["X"].shape == (201, 12) and z["W"].shape == (201, 1) and z["U"].shape == (200, 4)
    for name in ("part3_path3d", "part3_safety", "part3_barrier_states", "part3_states",
                 "part3_thrusts", "part3_convergence"):
        assert (out / f"{name}.png").stat().st_size > 1000


def test_the_clearance_between_time_steps_is_the_segments_densely_sampled():
    """segment_clearance against 2,001 points on each segment: never below them, and
    within the sampling's own error (the segment's length over 2,000) of their minimum;
    on a path whose segments cut a sphere's edge between two outside ends, below the
    clearance at the steps."""
    from quadrotor.part3 import SPHERES, clearance, segment_clearance
    c, r, _ = SPHERES[0]
    c = np.asarray(c)
    # a chord of the sphere's cap: both ends 1 cm outside, its middle 3 cm inside
    side = np.sqrt((r + 0.01) ** 2 - (r - 0.03) ** 2)
    X = np.array([c + [-side, 0, r - 0.03], c + [side, 0, r - 0.03], c + [side, 0.5, 2.0]])
    got = segment_clearance(X)
    s = np.linspace(0, 1, 2001)[:, None]
    dense = np.concatenate([X[t] + s * (X[t + 1] - X[t]) for t in range(len(X) - 1)])
    want = clearance(dense)
    longest = np.linalg.norm(np.diff(X, axis=0), axis=1).max()
    for g, w in zip(got, want):
        assert g <= w + 1e-12 and w - g <= longest / 2000
    assert got[0] == pytest.approx(-0.03, abs=1e-9) and clearance(X)[0] > 0.009


def test_the_line_searchs_rejected_trials_are_the_rollouts_that_enter_a_sphere():
    """Each iteration's count of rejected trials (IterationRecord.non_finite) against the
    trials rolled out again here: the step sizes of Options().eps down to the one it took,
    from the previous iterate with the iteration's gains, each flown on the quadrotor's own
    step and checked against the spheres' surfaces (not the barrier states)."""
    from core_ddp import Options, solve
    cfg = config.load()
    prob = part1.build(cfg)
    c = cfg.part3
    main = part3.solve_barrier(cfg, prob)
    seen = []
    res = solve(main.dynamics, main.cost, main.z0, prob.U0, method=c.method,
                regularization=main.regularization, max_iter=c.max_iter,
                callback=lambda info: seen.append(info))
    assert sum(r.non_finite for r in res.log) > 0      # the case this test is about
    g, eps = main.dynamics, Options().eps
    guess = [main.z0]                                  # the first iteration's nominal
    for t in range(len(prob.U0)):
        guess.append(g.step(guess[-1], prob.U0[t], t))
    for i, (info, rec) in enumerate(zip(seen, res.log)):
        Zn, Un = (np.array(guess), prob.U0) if i == 0 else (seen[i - 1].X, seen[i - 1].U)
        tried = eps[: eps.index(rec.eps) + 1] if rec.accepted else eps
        entered = 0
        for e in tried[:-1] if rec.accepted else tried:
            z = Zn[0].copy()
            for t in range(len(Un)):
                u = Un[t] + e * info.k[t] + info.K[t] @ (z - Zn[t])
                x = prob.dynamics.step(z[:12], u, t)
                if min(part3.clearance(x[None])) <= 0:
                    entered += 1
                    break
                z = g.step(z, u, t)
        assert rec.non_finite == entered, rec.iteration


def test_unguarded_barrier_states_are_the_inverse_barrier_inside_the_spheres_too():
    """The ablation's barrier state inside sphere 2 (at its centre, 0.5 m off): finite and
    1/(h1 h2 h3) - 1/(h1 h2 h3)(goal), with the sheet's h_i written out here; the guarded
    state there is NaN (the line search rejects it)."""
    prob = part1.build(config.load())
    h = [lambda p: (p[0] - 2.2) ** 2 + (p[1] - 2.2) ** 2 + (p[2] - 1) ** 2 - 1,
         lambda p: p[0] ** 2 + (p[1] + 0.2) ** 2 + p[2] ** 2 - 1,
         lambda p: (p[0] - 3) ** 2 + p[1] ** 2 + (p[2] - 0.5) ** 2 - 1]
    args = (prob.dynamics, part3.safety_functions(), prob.goal, "inverse", "product")
    free, guarded = part3.Unguarded(*args), BarrierDynamics(*args)
    z = np.zeros(13)
    z[:3] = (0.0, -0.2, 0.5)
    u = np.full(4, 1.2263)
    y = prob.dynamics.step(z[:12], u)
    H = np.prod([f(y[:3]) for f in h])
    Hg = np.prod([f(prob.goal[:3]) for f in h])
    assert H < 0
    np.testing.assert_allclose(free.step(z, u)[12], 1 / H - 1 / Hg, rtol=1e-9)
    assert np.isnan(guarded.step(z, u)[12])
