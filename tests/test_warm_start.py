"""Warm starts: from a previous solution's policy (IADP(x0, K, k, N)) and shifted
by one step, as recursive MPC uses them."""

import numpy as np

from core_ddp import QuadraticCost, solve
from tests.problems import Pendulum

N = 60
COST = QuadraticCost(np.zeros((2, 2)), [[0.01]], np.diag([1000.0, 100.0]),
                     x_ref=np.array([np.pi, 0.0]))


def test_warm_start_from_a_converged_policy_needs_no_work():
    cold = solve(Pendulum(), COST, np.zeros(2), np.zeros((N, 1)))
    warm = solve(Pendulum(), COST, np.zeros(2), cold.policy)
    assert warm.costs[0] == cold.cost
    assert warm.converged and warm.iterations <= 1


def test_policy_warm_start_from_a_perturbed_state_beats_open_loop_guess():
    cold = solve(Pendulum(), COST, np.zeros(2), np.zeros((N, 1)))
    x_new = np.array([0.1, -0.2])
    warm = solve(Pendulum(), COST, x_new, cold.policy)
    replay = solve(Pendulum(), COST, x_new, cold.U)
    # The closed-loop first rollout starts closer to the new optimum than
    # replaying the old controls open loop, and both reach the same optimum.
    assert warm.costs[0] < replay.costs[0]
    assert abs(warm.cost - replay.cost) <= 1e-6 * replay.cost


def test_shifted_policy_is_the_plan_one_step_later():
    cold = solve(Pendulum(), COST, np.zeros(2), np.zeros((N, 1)))
    shifted = cold.policy.shifted(1)
    np.testing.assert_array_equal(shifted.X[:-1], cold.X[1:])
    np.testing.assert_array_equal(shifted.U[:-1], cold.U[1:])
    np.testing.assert_array_equal(shifted.U[-1], cold.U[-1])
    np.testing.assert_array_equal(shifted.K[:-1], cold.K[1:])


def test_a_read_only_warm_start_solves_as_a_writeable_one():
    # Read-only arrays (np.load with mmap_mode, np.broadcast_to) into the compiled rollout
    # of a generated model: the same iterations and cost as writeable copies.
    from core_ddp import Policy
    from quadrotor import config, part1
    prob = part1.build(config.load())
    first = solve(prob.dynamics, prob.cost, prob.x0, prob.U0[:50], max_iter=2)
    frozen = [a.copy() for a in (first.X, first.U, first.K)]
    for a in frozen:
        a.setflags(write=False)
    a = solve(prob.dynamics, prob.cost, prob.x0, Policy(*frozen), max_iter=2)
    b = solve(prob.dynamics, prob.cost, prob.x0, Policy(first.X, first.U, first.K), max_iter=2)
    assert a.costs.tolist() == b.costs.tolist() and a.iterations == b.iterations
