"""The DDP backward pass: the Riccati-like recursion for V and the policy (K, k).

The quadratic model of each step is kept in one augmented matrix indexed by
(1, x, u), of size p = 1 + n + m:

    Z_t = L_t + F_t^T Vbar_{t+1} F_t,     F_t = [[1, 0, 0], [0, f_x, f_u]],
    Vbar = [[0, V_x^T], [V_x, V_xx]],
    L_t = [[0, l_x^T, l_u^T], [l_x, l_xx, l_xu], [l_u, l_ux, l_uu]],

so that Z_t holds Q_x, Q_u (row 0) and Q_xx, Q_ux, Q_uu (lower blocks) of the Q-function of
Jacobson and Mayne ("Differential Dynamic Programming", 1970) in one product; DDP adds sum_i
V'_x,i d2 f_i to the (x, u) blocks. Gains solve Q_uu [k, K] = -[Q_u, Q_ux] with a Cholesky
factor, or the box QP when controls are limited (Tassa, Mansard and Todorov,
"Control-Limited Differential Dynamic Programming", ICRA 2014). Regularization as in Tassa,
Erez and Todorov, "Synthesis and Stabilization of Complex Behaviors through Online
Trajectory Optimization" (IROS 2012), section II-F.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .boxqp import box_qp_batched, masked, positive_definite, solve_small
from .models import dense_tensor
from .options import Options

try:  # the compiled recursion, where numba is installed (not in the Robotarium upload)
    from ._compiled import NO_KERNEL, backward_compiled, backward_settings, kernel_of_pattern
except ImportError:
    backward_compiled = backward_settings = kernel_of_pattern = NO_KERNEL = None

_compiled_ready = backward_compiled is None


def ensure_compiled() -> float:
    """Compile (or load from numba's cache) the compiled backward pass once per process,
    on a one-step problem; returns the seconds it took (0 after the first call)."""
    global _compiled_ready
    if _compiled_ready:
        return 0.0
    import time
    t0 = time.perf_counter()
    one = np.ones((1, 1))
    exp = Expansion(np.ones((1, 2)), np.ones((1, 1)), np.eye(2)[None], np.zeros((1, 1, 2)),
                    one[None], np.eye(2)[None], np.ones((1, 2, 1)), np.ones(2), np.eye(2),
                    np.array([[0, 0, 2]]), np.ones((1, 1)))
    backward_pass(exp, 0.0, Options(), True, bounds=(-one, one), U=np.zeros((1, 1)),
                  k_warm=np.zeros((1, 1)))
    _compiled_ready = True
    return time.perf_counter() - t0


def q_kernel(dynamics):
    """The compiled Q-block kernel of the model's `jacobian_pattern` (`core_ddp._qkernel`;
    built once per process, loaded from disk after the first), or None: no numba, no
    pattern, or one too large."""
    if kernel_of_pattern is not None:
        pattern = dynamics.jacobian_pattern()
        n, m = dynamics.n, dynamics.m
        if pattern is not None and (not isinstance(pattern, np.ndarray) or pattern.dtype != bool
                                    or pattern.shape != (n, n + m)):
            got = f"dtype {pattern.dtype}, shape {pattern.shape}" if isinstance(
                pattern, np.ndarray) else type(pattern).__name__
            raise ValueError(f"jacobian_pattern() of {type(dynamics).__name__} must be a bool "
                             f"array of shape ({n}, {n + m}), got {got}")
        return kernel_of_pattern(pattern)
    return None


@dataclass
class Expansion:
    """Derivatives along a nominal trajectory (N steps, n states, m controls).

    Running cost l_x [N, n], l_u [N, m], l_xx [N, n, n], l_ux [N, m, n], l_uu [N, m, m];
    dynamics f_x [N, n, n], f_u [N, n, m]; terminal cost Vx_N [n], Vxx_N [n, n]; T_index
    [E, 3] and T_values [N, E]: the second derivatives of every f_i at every step as the
    model's `hessian_entries` (None for Gauss-Newton): sum_i lam_i d2 f_i at step t has lam_i
    T_values[t, e] at (j, k) and (k, j) for (i, j, k) = T_index[e]. Blocks may be broadcast
    views (a constant Hessian is not copied N times). q_kernel: the compiled Q-block kernel
    of the model's Jacobian pattern (`core_ddp._qkernel`), or None. The numpy recursion
    builds the augmented L_t and F_t of the module docstring from them on first use.
    """

    l_x: np.ndarray
    l_u: np.ndarray
    l_xx: np.ndarray
    l_ux: np.ndarray
    l_uu: np.ndarray
    f_x: np.ndarray
    f_u: np.ndarray
    Vx_N: np.ndarray
    Vxx_N: np.ndarray
    T_index: np.ndarray | None = None
    T_values: np.ndarray | None = None
    q_kernel: object = None
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def shape(self) -> tuple[int, int, int]:
        """(N, n, m)."""
        return self.f_u.shape[0], self.f_u.shape[1], self.f_u.shape[2]

    @property
    def L(self) -> np.ndarray:
        """[N, p, p] the augmented running-cost blocks (numpy recursion)."""
        if "L" not in self._cache:
            N, n, m = self.shape
            p = 1 + n + m
            ix, iu = slice(1, 1 + n), slice(1 + n, p)
            L = np.zeros((N, p, p))
            L[:, 0, ix] = L[:, ix, 0] = self.l_x
            L[:, 0, iu] = L[:, iu, 0] = self.l_u
            L[:, ix, ix] = self.l_xx
            L[:, iu, ix] = self.l_ux
            L[:, ix, iu] = np.swapaxes(self.l_ux, 1, 2)
            L[:, iu, iu] = self.l_uu
            self._cache["L"] = L
        return self._cache["L"]

    @property
    def F(self) -> np.ndarray:
        """[N, 1+n, p] the augmented dynamics blocks (numpy recursion)."""
        if "F" not in self._cache:
            N, n, m = self.shape
            F = np.zeros((N, 1 + n, 1 + n + m))
            F[:, 0, 0] = 1.0
            F[:, 1:, 1: 1 + n] = self.f_x
            F[:, 1:, 1 + n:] = self.f_u
            self._cache["F"] = F
        return self._cache["F"]

    def dense_T(self) -> np.ndarray:
        """T [N, n, (n+m)^2] with sum_i lam_i d2 f_i = lam @ T[t], for the numpy recursion;
        built once per expansion (the backward pass may run several times on it)."""
        if "T" not in self._cache:
            N, n, m = self.shape
            self._cache["T"] = dense_tensor(self.T_index, self.T_values, n, m).reshape(
                N, n, (n + m) ** 2)
        return self._cache["T"]


@dataclass
class BackwardResult:
    """Outcome of one backward pass.

    ok: False when some Q_uu failed the lambda_min > xi test (at step
    `failed_at`); K: [N, m, n]; k: [N, m]; dV: (sum k^T Q_u, 0.5 sum k^T Q_uu k)
    so the expected reduction of step size eps is -(eps dV[0] + eps^2 dV[1]);
    Q_uu: [N, m, m] the regularised Q_uu used for the gains.
    """

    ok: bool
    K: np.ndarray
    k: np.ndarray
    dV: tuple
    Q_uu: np.ndarray
    failed_at: int = -1


def backward_pass(exp: Expansion, mu: float, options: Options, second_order: bool,
                  bounds=None, U=None, k_warm=None) -> BackwardResult:
    """Run the recursion from t = N-1 down to 0 at regularization mu.

    options: what it reads of the solver's `Options` (regularization, xi, boxqp,
    compiled). second_order: add the DDP term sum_i V'_x,i d2 f_i (needs exp.T_index,
    T_values); mu as eq. 20 ("control") or eqs. 21-22 ("state"). bounds: (lower [N, m],
    upper [N, m]) absolute control limits, U: [N, m] nominal controls and k_warm: [N, m]
    warm start of the box QP. The numba recursion (`core_ddp._compiled`) runs where it is
    installed and options.compiled is set.
    """
    N, n, m = exp.shape
    if options.compiled and backward_compiled is not None:
        if second_order:
            T_index = np.ascontiguousarray(exp.T_index)
            T_values = np.ascontiguousarray(exp.T_values)
        else:
            T_index, T_values = np.zeros((0, 3), dtype=np.int64), np.zeros((N, 0))
        box = np.zeros((4, 0, m)) if bounds is None else \
            np.stack([bounds[0], bounds[1], U, k_warm]).astype(float, copy=False)
        f = np.asarray
        kernel = exp.q_kernel               # read by address: only for blocks of its shape
        kernel = kernel if kernel is not None and kernel.shape == (n, n + m) else None
        ok, failed_at, dV1, dV2, K, k, Quu = backward_compiled(
            f(exp.l_x, float), f(exp.l_u, float), f(exp.l_xx, float), f(exp.l_ux, float),
            f(exp.l_uu, float), f(exp.f_x, float), f(exp.f_u, float), T_index, T_values,
            np.ascontiguousarray(exp.Vx_N, dtype=float),
            np.ascontiguousarray(exp.Vxx_N, dtype=float),
            backward_settings(mu, options, second_order), box,
            (kernel or NO_KERNEL).address, kernel is not None)
        return BackwardResult(bool(ok), K, k, (dV1, dV2), Quu, int(failed_at))

    (result,) = backward_agents([exp], [mu], options, second_order, bounds,
                                None if U is None else U[None],
                                None if k_warm is None else k_warm[None])
    return result


def backward_agents(exps: list, mu, options: Options, second_order: bool, bounds=None, U=None,
                    k_warm=None) -> list:
    """`backward_pass` of G agents' problems of one shape at once, in numpy: one Python loop
    over the steps, every product batched over the agents (`core_ddp.agents`).

    exps: G Expansions (N steps, n states, m controls each); mu: [G], each agent's own;
    bounds: (lower [N, m], upper [N, m]) shared; U, k_warm: [G, N, m]. Returns G
    BackwardResults; an agent whose Q_uu fails lambda_min > xi at some step has ok False
    (the others go on).
    """
    G = len(exps)
    N, n, m = exps[0].shape
    p = 1 + n + m
    iu, top = slice(1 + n, p), slice(0, 1 + n)
    L = np.stack([e.L for e in exps])                              # [G, N, p, p]
    F = np.stack([e.F for e in exps])                              # [G, N, 1+n, p]
    T = np.stack([e.dense_T() for e in exps]) if second_order else None
    mu = np.asarray(mu, dtype=float)
    eye_m = np.eye(m)
    # mu on the u-rows of Z_t, every step at once: mu I on Q_uu (eq. 20), or
    # mu f_u^T [f_x, f_u] (V'_xx + mu I: eqs. 21-22)
    reg = np.zeros((G, N, m, p))
    if options.regularization == "control":
        reg[:, :, :, iu] = mu[:, None, None, None] * eye_m
    else:
        reg[:, :, :, 1:] = mu[:, None, None, None] * (
            np.swapaxes(F[:, :, 1:, iu], 2, 3) @ F[:, :, 1:, 1:])
    if bounds is not None:                       # the box about the nominal controls
        lo, hi = bounds[0][None] - U, bounds[1][None] - U                  # [G, N, m]
    K = np.zeros((G, N, m, n))
    k = np.zeros((G, N, m))
    Quu_store = np.zeros((G, N, m, m))
    Z_rows = np.zeros((G, N, m, p))          # the unregularised u-rows: Q_u, Q_ux, Q_uu
    failed_at = np.full(G, -1)
    failed = False
    V = np.zeros((G, 1 + n, 1 + n))
    V[:, 0, 1:] = V[:, 1:, 0] = np.stack([e.Vx_N for e in exps])
    V[:, 1:, 1:] = np.stack([e.Vxx_N for e in exps])
    for t in range(N - 1, -1, -1):
        Ft = F[:, t]
        Z = L[:, t] + Ft.transpose(0, 2, 1) @ (V @ Ft)
        if second_order:   # sum_i V'_x,i d2 f_i
            Z[:, 1:, 1:] += (V[:, 0:1, 1:] @ T[:, t]).reshape(G, n + m, n + m)
        Z_rows[:, t] = Z[:, iu, :]
        Qu_rows = Z[:, iu, :] + reg[:, t]
        Quu = Qu_rows[:, :, iu]
        # lambda_min(Q_uu) > xi, by a Cholesky factorisation of Q_uu - xi I, agent by agent
        ok = positive_definite(Quu - options.xi * eye_m)
        if failed or not ok.all():              # a failed agent carries on, discarded
            failed_at[~ok & (failed_at < 0)] = t
            failed = True
            Quu = np.where((failed_at >= 0)[:, None, None], eye_m, Quu)
        Quu_store[:, t] = Quu
        Gt = -solve_small(Quu, Qu_rows[:, :, top])                       # [G, m, 1+n]
        if bounds is not None:   # outside the box: the box QP, all such agents at once
            g0 = Gt[:, :, 0]
            outside = np.any((g0 < lo[:, t]) | (g0 > hi[:, t]), axis=1)
            if failed:
                outside &= failed_at < 0
            if outside.any():
                out = np.flatnonzero(outside)
                x, result, free = box_qp_batched(Quu[out], Z[out][:, iu, 0], lo[out, t],
                                                 hi[out, t], k_warm[out, t], options.boxqp)
                failed_at[out[result < 1]] = t
                failed |= bool(np.any(result < 1))
                rows = np.where(free[:, :, None], Qu_rows[out][:, :, 1:top.stop], 0.0)
                gains = -solve_small(masked(Quu[out], free), rows)
                Gt[out, :, 0] = x
                Gt[out, :, 1:] = np.where((result == 5)[:, None, None], 0.0, gains)
        k[:, t], K[:, t] = Gt[:, :, 0], Gt[:, :, 1:]
        # Value update with the unregularised blocks (Tassa, Erez and Todorov 2012, II-F)
        Zu, Zuu = Z[:, iu, top], Z[:, iu, iu]
        V = Z[:, top, top] + Gt.transpose(0, 2, 1) @ (Zuu @ Gt + Zu) \
            + Zu.transpose(0, 2, 1) @ Gt
        V = 0.5 * (V + V.transpose(0, 2, 1))
        V[:, 0, 0] = 0.0
        if failed:
            V[failed_at >= 0] = 0.0      # a failed agent's pass is discarded: keep it finite
    # the expected reduction's terms: sum_t k^T Q_u and 0.5 sum_t k^T Q_uu k (unregularised)
    dV1 = np.einsum("gti,gti->g", k, Z_rows[..., 0])
    dV2 = 0.5 * np.einsum("gti,gtij,gtj->g", k, Z_rows[..., iu], k)
    return [BackwardResult(bool(failed_at[g] < 0), K[g], k[g], (float(dV1[g]), float(dV2[g])),
                           Quu_store[g], int(failed_at[g])) for g in range(G)]
