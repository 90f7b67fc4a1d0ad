"""The numba backward pass against the numpy one, step for step (where numba is installed)."""

import numpy as np
import pytest

from core_ddp import Ball, LinearDynamics, QuadraticCost, barrier_problem
from core_ddp.backward import backward_pass
from core_ddp.options import Options
from core_ddp.solver import expand
from tests.problems import BentInput, Pendulum, random_lq

pytest.importorskip("numba")


def expansions():
    rng = np.random.default_rng(0)
    pend = Pendulum()
    cost = QuadraticCost(np.diag([0.1, 0.0]), [[0.01]], np.diag([1000.0, 100.0]),
                         x_ref=np.array([np.pi, 0.0]))
    X = np.cumsum(0.05 * rng.standard_normal((41, 2)), axis=0)
    yield "pendulum", expand(pend, cost, X, 0.3 * rng.standard_normal((40, 1)), "ddp")
    A, B, Q, R, Qf, x0, N = random_lq(rng, 4, 2, 30)
    yield "lq", expand(LinearDynamics(A, B), QuadraticCost(Q, R, Qf),
                        rng.standard_normal((31, 4)), rng.standard_normal((30, 2)), "ddp")
    yield "bent", expand(BentInput(), QuadraticCost(np.zeros((2, 2)), 0.1 * np.eye(2),
                                                     100 * np.eye(2)),
                          np.tile([10.0, -10.0], (6, 1)), np.zeros((5, 2)), "ddp")
    g, c, z0 = barrier_problem(Pendulum(), cost, [Ball((1.0, 0.0), 0.4, (0, 1), 2)], np.zeros(2),
                               np.array([0.0, 0.1]), 0.5)
    Z = np.tile(z0, (41, 1))
    yield "barrier", expand(g, c, Z, np.zeros((40, 1)), "ddp")


@pytest.mark.parametrize("name, exp", list(expansions()))
@pytest.mark.parametrize("mu, reg", [(0.0, "control"), (0.3, "control"), (0.3, "state"),
                                     (2e3, "state")])
@pytest.mark.parametrize("second_order", [True, False])
def test_compiled_equals_numpy(name, exp, mu, reg, second_order):
    opts = Options(regularization=reg, xi=1e-9)
    fast = backward_pass(exp, mu, opts, second_order)
    slow = backward_pass(exp, mu, opts.updated(compiled=False), second_order)
    assert fast.ok == slow.ok and fast.failed_at == slow.failed_at
    if slow.ok:
        np.testing.assert_allclose(fast.K, slow.K, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(fast.k, slow.k, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(fast.dV, slow.dV, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(fast.Q_uu, slow.Q_uu, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("mu", [0.0, 0.5])
def test_compiled_box_qp_path_equals_numpy(seed, mu):
    rng = np.random.default_rng(seed)
    A, B, Q, R, Qf, x0, N = random_lq(rng, 4, 3, 25)
    X = 3 * rng.standard_normal((N + 1, 4))
    U = 0.2 * rng.standard_normal((N, 3))
    exp = expand(LinearDynamics(A, B), QuadraticCost(Q, R, Qf), X, U, "ddp")
    lim = rng.uniform(0.1, 0.5)
    bounds = (np.full((N, 3), -lim), np.full((N, 3), lim))
    k_warm = np.zeros((N, 3))
    args = dict(bounds=bounds, U=U, k_warm=k_warm)
    fast = backward_pass(exp, mu, Options(), True, **args)
    slow = backward_pass(exp, mu, Options(compiled=False), True, **args)
    assert fast.ok == slow.ok
    assert np.any(np.isclose(np.abs(U + slow.k), lim)), "the box must be active somewhere"
    np.testing.assert_allclose(fast.k, slow.k, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(fast.K, slow.K, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(fast.dV, slow.dV, rtol=1e-8, atol=1e-10)


# ---- the compiled rollout against the Python one and the batched f ---------------------
def _rollout_cases():
    from core_ddp import HalfSpace
    from quadrotor import model as quad
    from quadrotor.model import Params
    from robotarium_app.onboard.model import WheelUnicycle
    rng = np.random.default_rng(3)
    hover = Params().hover_thrust
    for rotation in ("transposed", "printed"):
        dyn = quad.dynamics(rotation, "euler", 0.01, Params(m=0.55), force=(0.3, -0.1, 0.05))
        x0 = np.concatenate([[-3, -2, -1], 0.3 * rng.standard_normal(9)])
        yield f"quadrotor-{rotation}", dyn, x0, hover + 0.3 * rng.standard_normal((60, 4)), None
    yield "unicycle", WheelUnicycle(), np.array([-1.2, -0.6, 0.3]), rng.uniform(-8, 8, (80, 2)), 6.0
    A, B, *_ = random_lq(rng, 4, 2, 30)
    yield "linear", LinearDynamics(A, B, rng.standard_normal(4)), rng.standard_normal(4), \
        rng.standard_normal((30, 2)), None
    dyn = quad.dynamics()
    spheres = [Ball(c, r, (0, 1, 2), 12) for c, r in (((1, 1, 1), 0.5), ((0, 2, 3), 1.0))]
    for barrier, combine in (("inverse", "product"), ("log", "each"), ("log-ratio", "each")):
        g, _, z0 = barrier_problem(dyn, QuadraticCost(np.eye(12), np.eye(4), np.eye(12)), spheres,
                                   np.r_[-3, -2, -1, np.zeros(9)], np.r_[5, 3, 2, np.zeros(9)],
                                   1.0, barrier=barrier, combine=combine)
        U = hover + 0.2 * rng.standard_normal((60, 4))
        yield f"quadrotor-{barrier}-{combine}", g, z0, U, None
    walls = [HalfSpace([1.0, 0, 0], -1.5), HalfSpace([-1.0, 0, 0], -1.5),
             Ball((0.0, 0.0), 0.3, (0, 1), 3)]
    g, _, z0 = barrier_problem(WheelUnicycle(), QuadraticCost(np.eye(3), np.eye(2), np.eye(3)),
                               walls, np.array([-1.2, -0.6, 0.0]), np.array([1.0, 0.5, 0.0]), 1.0)
    yield "unicycle-barrier", g, z0, rng.uniform(-3, 3, (80, 2)), 2.5
    from core_ddp import Stacked
    from robotarium_app.onboard.config import PlanConfig
    from robotarium_app.onboard.fleet import layout
    from robotarium_app.onboard.planner import Arena, barrier_groups, safety_functions
    starts, goals = layout(3)       # three robots: per-robot products and pair barriers
    safety = safety_functions(PlanConfig(), Arena(), 3, 0.2)
    g, _, z0 = barrier_problem(Stacked(WheelUnicycle(), 3),
                               QuadraticCost(np.eye(9), np.eye(6), np.eye(9)), safety,
                               starts.reshape(-1), goals.reshape(-1), 1.0,
                               combine=barrier_groups(3, 1, len(safety)))
    yield "fleet-grouped-barriers", g, z0, rng.uniform(-3, 3, (80, 6)), 2.5
    yield "quadrotor-semi-implicit", quad.dynamics(integrator="semi-implicit"), x0, \
        hover + 0.3 * rng.standard_normal((60, 4)), None


@pytest.mark.parametrize("name, dyn, x0, U, limit", list(_rollout_cases()),
                         ids=[c[0] for c in _rollout_cases()])
@pytest.mark.parametrize("with_policy", [False, True])
def test_compiled_rollout_equals_python_and_f(name, dyn, x0, U, limit, with_policy):
    from core_ddp.policy import Policy
    from core_ddp.rollout import rollout
    assert dyn.compiled_step() is not None, f"{name} should have a compiled step"
    rng = np.random.default_rng(7)
    N, m, n = U.shape[0], dyn.m, dyn.n
    bounds = None if limit is None else (np.full((N, m), -limit), np.full((N, m), limit))
    controls = U
    if with_policy:
        X_bar, _, _ = rollout(dyn, x0, U, compiled=False)
        controls = Policy(X_bar + 0.01 * rng.standard_normal(X_bar.shape), U,
                          0.05 * rng.standard_normal((N, m, n)), rng.standard_normal((N, m)))
    fast = rollout(dyn, x0, controls, 0.5, bounds, compiled=True)
    slow = rollout(dyn, x0, controls, 0.5, bounds, compiled=False)
    assert fast[2] and slow[2]
    np.testing.assert_allclose(fast[0], slow[0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fast[1], slow[1], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fast[0][1:], dyn.f(fast[0][:-1], fast[1]), rtol=1e-12, atol=1e-12)
    if limit is not None:
        assert np.abs(fast[1]).max() == limit, "the box must clip somewhere"


def test_compiled_rollout_stops_where_the_python_one_fails():
    from core_ddp.rollout import rollout
    cases = {c[0]: c for c in _rollout_cases()}
    # a pitch beyond theta_max (the model's NaN) and a path into a sphere (barrier NaN)
    _, quad, x0, U, _ = cases["quadrotor-transposed"]
    U_flip = U.copy()
    U_flip[:, [2, 3]] += 3.0
    _, g, z0, Ub, _ = cases["quadrotor-inverse-product"]
    z_close = g.lift(np.r_[0.2, 0.2, 0.2, 2.0, 2.0, 2.0, np.zeros(6)])   # flying into (1, 1, 1)
    for dyn, start, controls in ((quad, x0, U_flip), (g, z_close, Ub)):
        fast = rollout(dyn, start, controls, compiled=True)
        slow = rollout(dyn, start, controls, compiled=False)
        assert not fast[2] and not slow[2]
        first_fast = np.argmax(~np.isfinite(fast[0]).all(axis=1))
        first_slow = np.argmax(~np.isfinite(slow[0]).all(axis=1))
        assert first_fast == first_slow > 0
        np.testing.assert_allclose(fast[0][:first_fast], slow[0][:first_slow], rtol=1e-12)


def test_first_compile_notice_reads_numba_cache_as_numba_does(tmp_path, monkeypatch):
    """`_cached` (whether the import says it compiles) against indexes written by numba's
    own cache code: fresh for this source's stamp, stale for another, and a damaged index
    is removed (numba would stop the import on it)."""
    import hashlib
    from pathlib import Path

    import numba
    from numba.core.caching import IndexDataCacheFile

    from core_ddp import _compiled

    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path))
    source = Path(_compiled.__file__)
    stamp = hashlib.sha256(source.read_bytes()).digest()
    base = f"{source.stem}.backward_compiled-1.py311"
    assert not _compiled._cached("backward_compiled")               # no cache at all
    IndexDataCacheFile(str(tmp_path), base, b"another source")._save_index({})
    assert not _compiled._cached("backward_compiled")
    IndexDataCacheFile(str(tmp_path), base, stamp)._save_index({})
    assert _compiled._cached("backward_compiled")
    assert not _compiled._cached("rollout_compiled")                # another kernel's index
    damaged = tmp_path / f"{source.stem}.rollout_compiled-1.py311.nbi"
    damaged.write_bytes(b"not an index")
    assert _compiled._cached("backward_compiled") and not damaged.exists()


# ---- the Q-block kernel of a Jacobian pattern (core_ddp._qkernel) ----------------------
def _call_kernel(kernel, blocks):
    """Qz, Qzz of one step from the kernel, called through ctypes at its address."""
    import ctypes
    lx, lu, lxx, lux, luu, fx, fu, Vx, Vxx = (np.ascontiguousarray(b) for b in blocks)
    n, m = fu.shape
    Qz, Qzz = np.full(n + m, np.nan), np.full((n + m, n + m), np.nan)
    fn = ctypes.CFUNCTYPE(None, *[ctypes.c_uint64] * 11)(kernel.address)
    fn(*(a.ctypes.data for a in (lx, lu, lxx, lux, luu, fx, fu, Vx, Vxx, Qz, Qzz)))
    return Qz, Qzz


@pytest.mark.parametrize("seed", range(4))
def test_q_kernel_is_the_q_function_and_the_loops_bits(seed, tmp_path):
    """Qz = l_z + J^T V'_x and Qzz = l_zz + J^T V'_xx J (numpy, to rounding) for a random
    sparse J, and bit for bit what the loops of `_q_blocks` give."""
    from core_ddp import _compiled, _qkernel
    rng = np.random.default_rng(seed)
    n, m = rng.integers(2, 9), rng.integers(1, 4)
    pattern = rng.random((n, n + m)) < 0.4
    pattern[:, rng.integers(n + m)] = False          # a column of zeros too
    J = np.where(pattern, rng.standard_normal(pattern.shape), 0.0)
    W = rng.standard_normal((n + m, n + m))
    l_zz, V = W @ W.T, rng.standard_normal((n, n))
    V = V + V.T
    l_z, Vx = rng.standard_normal(n + m), rng.standard_normal(n)
    blocks = (l_z[:n], l_z[n:], l_zz[:n, :n], l_zz[n:, :n], l_zz[n:, n:], J[:, :n], J[:, n:],
              Vx, V)
    Qz, Qzz = _call_kernel(_qkernel.kernel(pattern, tmp_path), blocks)
    np.testing.assert_allclose(Qz, l_z + J.T @ Vx, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(Qzz, l_zz + J.T @ V @ J, rtol=1e-13, atol=1e-12)
    Qz2, Qzz2 = np.empty(n + m), np.empty((n + m, n + m))
    _compiled._q_blocks(*blocks, Qz2, Qzz2, np.empty((n, n + m)), np.empty((n + m, n)),
                        np.empty((n, n + m)))
    assert np.array_equal(Qz, Qz2) and np.array_equal(Qzz, Qzz2)


def test_backward_pass_with_the_kernel_gives_the_same_bits_and_falls_back_on_views():
    """Part 1's quadrotor: the backward pass with its kernel equals the loops' bit for bit;
    blocks whose steps are not C-contiguous (a transposed view) take the loops."""
    import dataclasses

    from core_ddp import solve
    from quadrotor import config, part1
    prob = part1.build(config.load())
    rng = np.random.default_rng(1)
    done = solve(prob.dynamics, prob.cost, prob.x0, prob.U0)
    moved = done.X + 0.01 * rng.standard_normal(done.X.shape)
    for X, second_order in ((done.X, True), (moved, False)):     # DDP at the optimum; GN
        exp = expand(prob.dynamics, prob.cost, X, done.U, "ddp")
        assert exp.q_kernel is not None
        loops = dataclasses.replace(exp, q_kernel=None)
        transposed = dataclasses.replace(exp, l_ux=np.swapaxes(
            np.swapaxes(exp.l_ux, 1, 2).copy(), 1, 2))
        a, b, c = (backward_pass(e, 0.0, Options(), second_order)
                   for e in (exp, loops, transposed))
        assert a.ok
        for x, y in ((a, b), (a, c)):
            assert y.ok and np.array_equal(x.K, y.K) and np.array_equal(x.k, y.k)
            assert x.dV == y.dV


def test_jacobian_pattern_of_generated_code_holds_its_nonzeros_and_a_wrong_one_is_refused():
    """The quadrotor's pattern (read off its generated module) holds every nonzero of f_x,
    f_u at random states; a model claiming a zero that is not one stops the first iteration
    with an error naming the entry."""
    from core_ddp import solve
    from core_ddp._checks import ModelError
    from quadrotor import config, part1
    prob = part1.build(config.load())
    rng = np.random.default_rng(2)
    f_x, f_u, _, _ = prob.dynamics.derivatives(rng.standard_normal((50, 12)),
                                               rng.standard_normal((50, 4)))
    seen = np.concatenate([np.any(f_x != 0, axis=0), np.any(f_u != 0, axis=0)], axis=1)
    pattern = prob.dynamics.jacobian_pattern()
    assert pattern.shape == (12, 16) and not np.any(seen & ~pattern)
    assert np.array_equal(seen, pattern)               # and nothing more, at random states

    class Claims(LinearDynamics):
        def jacobian_pattern(self):
            return np.eye(2, 3, dtype=bool)             # A[0, 1] and B claimed zero
    A, B = np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.0], [0.1]])
    cost = QuadraticCost(np.eye(2), np.eye(1), np.eye(2))
    with pytest.raises(ModelError, match=r"entry \(0, 1\) of \[f_x, f_u\]"):
        solve(Claims(A, B), cost, np.ones(2), np.zeros((5, 1)))

    class Misshapen(LinearDynamics):
        def jacobian_pattern(self):
            return np.ones((3, 3), dtype=bool)
    with pytest.raises(ValueError, match=r"jacobian_pattern\(\) of Misshapen must be a bool "
                                         r"array of shape \(2, 3\), got dtype bool, shape "
                                         r"\(3, 3\)"):
        solve(Misshapen(A, B), cost, np.ones(2), np.zeros((5, 1)))


def test_q_kernel_cache_on_disk_is_rebuilt_when_damaged_and_large_patterns_get_none(
        tmp_path, monkeypatch):
    """A damaged cache file is compiled again (and replaced); the kernel it gives is right;
    a pattern past Q_KERNEL_MAX_WORK gets no kernel (the loops)."""
    from core_ddp import _qkernel
    from core_ddp.options import Q_KERNEL_MAX_WORK
    monkeypatch.setattr(_qkernel, "_kernels", {})
    pattern = np.eye(3, 4, dtype=bool)
    first = _qkernel.kernel(pattern, tmp_path)
    files = list(tmp_path.iterdir())
    assert len(files) == 1
    files[0].write_bytes(b"damaged")
    monkeypatch.setattr(_qkernel, "_kernels", {})
    again = _qkernel.kernel(pattern, tmp_path)
    assert again is not first and files[0].read_bytes() != b"damaged"
    blocks = (np.ones(3), np.ones(1), np.eye(3), np.zeros((1, 3)), np.eye(1),
              np.eye(3), np.zeros((3, 1)), np.arange(3.0), np.eye(3))
    Qz, Qzz = _call_kernel(again, blocks)             # J = [I, 0], V'_x = (0, 1, 2)
    assert np.array_equal(Qz, [1.0, 2.0, 3.0, 1.0])
    assert np.array_equal(Qzz, np.diag([2.0, 2.0, 2.0, 1.0]))
    big = np.ones((60, 80), dtype=bool)
    assert _qkernel.work(big) > Q_KERNEL_MAX_WORK and _qkernel.kernel(big, tmp_path) is None


def test_an_expansion_with_its_kernel_pickles_and_an_llvm_that_refuses_the_ir_keeps_the_loops(
        tmp_path, monkeypatch):
    """An Expansion pickles and deep-copies with its kernel (found again by its pattern, the
    same pass to the bit); IR that this LLVM cannot read leaves the loops, with a warning,
    not an error."""
    import copy
    import pickle

    from core_ddp import _qkernel
    A, B = np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.0], [0.1]])
    exp = expand(LinearDynamics(A, B), QuadraticCost(np.eye(2), np.eye(1), np.eye(2)),
                 np.ones((6, 2)), np.zeros((5, 1)), "ddp")
    assert exp.q_kernel is not None
    first = backward_pass(exp, 0.0, Options(), True)
    for other in (pickle.loads(pickle.dumps(exp)), copy.deepcopy(exp)):
        assert other.q_kernel is not None
        again = backward_pass(other, 0.0, Options(), True)
        assert np.array_equal(first.K, again.K) and np.array_equal(first.k, again.k)
    monkeypatch.setattr(_qkernel, "_kernels", {})
    monkeypatch.setattr(_qkernel, "PTR", "no-such-type")
    with pytest.warns(_qkernel.KernelFallback, match="LLVM refused the IR") as caught:
        assert _qkernel.kernel(np.eye(2, 3, dtype=bool), tmp_path) is None
    assert "\n" not in str(caught[0].message)              # one line: LLVM's first
    assert not list(tmp_path.iterdir())


def test_ctrl_c_during_a_kernel_build_arrives_after_it():
    """SIGINT while LLVM compiles is held back (llvmlite would swallow it) and raised as a
    KeyboardInterrupt once the build is done."""
    import os
    import signal
    import time

    from core_ddp._qkernel import _signals_held
    reached = False
    with pytest.raises(KeyboardInterrupt):
        with _signals_held():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
            reached = True
    assert reached


def test_an_infinite_bound_of_two_controls_solves_as_compiled_in_numpy():
    # the numpy backward pass's closed-form box QP of two controls, with one control
    # unbounded, against the compiled kernels' projected Newton
    from core_ddp import QuadraticCost, solve
    A = np.array([[1, 0.1], [0, 1.0]])
    B = np.array([[0.0, 0.005], [0.1, 0.0]])
    cost = QuadraticCost(np.eye(2), 0.1 * np.eye(2), 10 * np.eye(2))
    bounds = ([-1.0, -np.inf], [1.0, np.inf])
    fast, slow = (solve(LinearDynamics(A, B), cost, np.array([1.0, 0.0]), np.zeros((20, 2)),
                        control_bounds=bounds, compiled=c) for c in (True, False))
    assert fast.converged and slow.converged, slow.reason
    assert slow.cost == pytest.approx(fast.cost, rel=1e-9)
    np.testing.assert_allclose(slow.U, fast.U, rtol=1e-7, atol=1e-9)


def test_a_kernel_numba_cannot_build_falls_back_to_the_loops_with_one_warning(monkeypatch):
    """numba's `cpu_target` made to disappear (an internal a release may move): part 1
    solves to the same bits as with the kernel switched off, saying so in one warning;
    Options(q_kernel=False) never builds one."""
    import numba.core.registry

    from core_ddp import _qkernel, solve
    from quadrotor import config, part1
    prob = part1.build(config.load(overrides={"part1": {"N": 100}}))
    monkeypatch.setattr(_qkernel, "_kernels", {})
    off = solve(prob.dynamics, prob.cost, prob.x0, prob.U0, q_kernel=False)
    assert _qkernel._kernels == {}                      # switched off: nothing built
    monkeypatch.delattr(numba.core.registry, "cpu_target")
    with pytest.warns(_qkernel.KernelFallback) as caught:
        fell = solve(prob.dynamics, prob.cost, prob.x0, prob.U0)
        solve(prob.dynamics, prob.cost, prob.x0, prob.U0)          # said once, not per solve
    assert len(caught) == 1
    message = str(caught[0].message)
    assert "cpu_target" in message and "\n" not in message and "compiled loops" in message
    assert np.array_equal(fell.X, off.X) and np.array_equal(fell.K, off.K)
    assert fell.cost == off.cost and fell.iterations == off.iterations
