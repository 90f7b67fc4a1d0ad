"""The consensus of agents kept apart (core_ddp.consensus) against independent oracles: the
constrained optimum of the joint problem found by scipy's SLSQP with the exact (non-convex)
separation constraints, trajectories of bounded speed for the reachable pairs, and the
same run on a Dask cluster."""

import numpy as np
import pytest
from scipy.optimize import minimize

from core_ddp import LinearDynamics, Options, Policy
from core_ddp.agents import AgentCosts, solve_agents
from core_ddp.consensus import (
    ConsensusError,
    ConsensusOptions,
    reachable_pairs,
    shortfall,
    solve_consensus,
)

N, DT, D = 40, 0.1, 0.4
TIGHT = ConsensusOptions(tol_primal=1e-6, tol_dual=1e-6, slack=3e-6, max_iter=3000)
OPTS = Options(method="ilqr", max_iter=50)


def three_agents():
    """Three single integrators in the plane swapping places across a unit circle."""
    dyn = LinearDynamics(np.eye(2), DT * np.eye(2))
    phi = np.pi / 2 + 2 * np.pi * np.arange(3) / 3
    x0 = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    q = np.zeros((3, N + 1, 2))
    q[:, :N], q[:, N] = 0.1, 100.0
    costs = AgentCosts(q, np.repeat(-x0[:, None], N + 1, axis=1), np.eye(2))
    alone = solve_agents(dyn, costs, x0, np.zeros((3, N, 2)), options=OPTS)
    return dyn, costs, x0, Policy(alone.X, alone.U, alone.K)


def pairs_of(A):
    return np.stack(np.triu_indices(A, 1), axis=1)


def test_consensus_is_the_constrained_optimum_of_the_joint_problem():
    dyn, costs, x0, warm = three_agents()
    res = solve_consensus(dyn, costs, x0, warm, pairs_of(3), (0, 1), D, options=OPTS,
                          consensus=TIGHT)
    assert res.converged
    X, U = res.agents.X, res.agents.U
    J = costs.totals(X, U).sum()
    d = D + TIGHT.slack
    ia, ib = np.triu_indices(3, 1)

    def unpack(z):
        Uz = z.reshape(3, N, 2)
        return np.concatenate([x0[:, None], x0[:, None] + DT * np.cumsum(Uz, axis=1)],
                              axis=1), Uz

    def separation(z):
        Xz, _ = unpack(z)
        gap = Xz[ia, 1:] - Xz[ib, 1:]
        return ((gap * gap).sum(axis=2) - d**2).ravel()

    # The oracle: the joint problem with the exact constraints |p_a - p_b| >= d, from a
    # perturbed start (it finds the optimum near there, by its own means)
    z0 = U + 0.05 * np.random.default_rng(0).standard_normal(U.shape)
    sol = minimize(lambda z: costs.totals(*unpack(z)).sum(), z0.ravel(), method="SLSQP",
                   constraints=[{"type": "ineq", "fun": separation}],
                   options={"maxiter": 1000, "ftol": 1e-14})
    assert sol.success, sol.message
    assert J == pytest.approx(sol.fun, rel=1e-6)
    assert J > costs.totals(warm.X, warm.U).sum() + 0.5     # the constraints are felt

    def active(Xs):
        gap = np.linalg.norm(Xs[ia] - Xs[ib], axis=2)
        return [tuple(np.flatnonzero(g < d + 1e-4)) for g in gap]
    assert active(X) == active(unpack(sol.x)[0])
    assert all(len(steps) >= 2 for steps in active(X))
    assert res.min_distance >= D


def test_reachable_pairs_hold_every_pair_that_meets_at_a_bounded_speed():
    rng = np.random.default_rng(3)
    A, T, speed, d = 40, 8.0, 0.25, 0.2
    starts = rng.uniform([-4, -3], [4, 3], (A, 2))
    goals = starts + rng.uniform(-1.5, 1.5, (A, 2))
    pairs = {tuple(p) for p in reachable_pairs(starts, goals, speed, T, d)}
    assert 0 < len(pairs) < A * (A - 1) / 8          # far fewer than all pairs
    t = np.linspace(0, T, 401)
    met = 0
    for _ in range(30):            # paths of speed <= `speed`: the line plus a random bend
        s = t / T
        bend = rng.uniform(-1, 1, (A, 2)) * np.sin(np.pi * s)[:, None, None]
        P = starts + (goals - starts) * s[:, None, None] + bend
        v = np.linalg.norm(np.diff(P, axis=0), axis=2).max(axis=0) / (t[1] - t[0])
        P = np.where((v <= speed)[None, :, None], P, np.nan)        # keep the slow ones
        gap = np.linalg.norm(P[:, :, None] - P[:, None, :], axis=3).min(axis=0)
        for a, b in zip(*np.nonzero(np.triu(gap <= d, 1))):
            assert (a, b) in pairs
            met += 1
    assert met > 0


def test_a_consensus_short_of_iterations_raises_and_names_its_residuals():
    dyn, costs, x0, warm = three_agents()
    with pytest.raises(ConsensusError, match=r"did not converge: max_iter.*after 2 iterations "
                                             r"\(primal [0-9.e-]+, dual [0-9.e-]+\)"):
        solve_consensus(dyn, costs, x0, warm, pairs_of(3), (0, 1), D, options=OPTS,
                        consensus=ConsensusOptions(max_iter=2))


def test_shortfall_names_the_first_pair_that_comes_too_close():
    P = np.zeros((2, 5, 2))
    P[1, :, 0] = [1.0, 0.8, 0.3, 0.5, 1.0]
    assert shortfall(P, [[0, 1]], 0.4) == "agents 1 and 2 come 0.3 apart at step 2, less " \
                                          "than 0.4"
    assert shortfall(P, [[0, 1]], 0.2) == ""


@pytest.mark.parametrize("kw, message", [
    ({"rho": 0.0}, "consensus rho must be a positive number, got 0.0"),
    ({"max_iter": 2.5}, "consensus max_iter must be a positive integer, got 2.5"),
    ({"rho_factor": 1.0}, "rho_factor and rho_balance must be > 1"),
    ({"slack": 0.01}, r"slack \(0.01\) must exceed twice tol_primal"),
])
def test_bad_consensus_options_are_named(kw, message):
    with pytest.raises(ValueError, match=message):
        ConsensusOptions(**kw)


def test_dask_runs_the_consensus_bit_for_bit():
    from appkit.cluster import cluster, executor
    dyn, costs, x0, warm = three_agents()
    c = ConsensusOptions(group_size=1)
    here = solve_consensus(dyn, costs, x0, warm, pairs_of(3), (0, 1), D, options=OPTS,
                           consensus=c)
    with cluster(workers=2) as client:
        there = solve_consensus(dyn, costs, x0, warm, pairs_of(3), (0, 1), D, options=OPTS,
                                consensus=c, executor=executor(client))
    assert here.iterations == there.iterations
    for name in ("X", "U", "K"):
        assert np.array_equal(getattr(here.agents, name), getattr(there.agents, name)), name


def test_a_generated_model_passes_from_process_to_process(tmp_path):
    """What a Dask worker does with a model generated into the cache: load it, and hand
    it on to another worker."""
    import pickle
    import subprocess
    import sys
    dyn = LinearDynamics(np.eye(2), DT * np.eye(2))
    (tmp_path / "a.pkl").write_bytes(pickle.dumps(dyn))
    hop = ("import pickle, sys; d = pickle.loads(open(sys.argv[1], 'rb').read()); "
           "open(sys.argv[2], 'wb').write(pickle.dumps(d))")
    for src, dst in (("a", "b"), ("b", "c")):
        subprocess.run([sys.executable, "-c", hop, str(tmp_path / f"{src}.pkl"),
                        str(tmp_path / f"{dst}.pkl")], check=True, cwd=tmp_path)
    back = pickle.loads((tmp_path / "c.pkl").read_bytes())
    x, u = np.array([[0.3, -0.2]]), np.array([[1.0, 2.0]])
    np.testing.assert_array_equal(back.f(x, u), dyn.f(x, u))
