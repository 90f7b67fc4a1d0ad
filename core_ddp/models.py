"""What a problem is made of: discrete-time dynamics and a cost.

Every method is batched over the horizon: a leading axis of length B (usually
N, the number of steps) indexes time, so numpy does the heavy lifting and only
the backward recursion walks the steps one by one.

Shapes (n states, m controls):

* ``X: [B, n]``, ``U: [B, m]``;
* dynamics ``f(X, U) -> [B, n]``, ``jacobians(X, U) -> (f_x [B, n, n], f_u [B, n, m])``,
  ``hessian_contraction(X, U, lam) -> (f_xx [B, n, n], f_ux [B, m, n], f_uu [B, m, m])``
  where ``lam: [B, n]`` and each block is ``sum_i lam[:, i] * d2 f_i``, or
  ``hessian_entries(X, U) -> (index [E, 3], values [B, E])``, its sparse
  entries (`SecondOrder`);
* running cost ``running(X, U) -> [B]`` and ``running_derivatives(X, U) ->
  (l_x [B, n], l_u [B, m], l_xx [B, n, n], l_ux [B, m, n], l_uu [B, m, m])``;
* terminal cost ``terminal(x) -> float`` and ``terminal_derivatives(x) ->
  (l_x [n], l_xx [n, n])``.

Row b of a running evaluation is time step b of the horizon, which is how a
cost with a time-varying reference knows the time.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._checks import as_finite_array, as_weight_matrix
from .rollout import step_kernel


class BarrierStage(NamedTuple):
    """Barrier states appended by the compiled rollout (eq. 16): h_i = y^T A_i y + b_i . y + c_i
    at y = x+, w = B(h) - beta_eq per h_i, or on prod h_i if `product`.

    A: [p, nx, nx], b: [p, nx], c: [p]; barrier: index of B in
    `core_ddp.barrier.BARRIERS`; beta_eq: [q].
    """

    A: np.ndarray
    b: np.ndarray
    c: np.ndarray
    barrier: int
    product: bool
    beta_eq: np.ndarray


class CompiledStep(NamedTuple):
    """A model's step for the compiled rollout (`core_ddp.rollout`).

    fn(x [nx], u [m], p, out [nx]), made with `step_kernel`, writes x+ into
    out (dt = 0) or, for a continuous model under Euler (dt > 0), xdot; it
    writes NaN where the model is undefined. params: p [P], the model's
    numbers. barrier: what `BarrierDynamics` adds, or None.
    """

    fn: object
    params: np.ndarray
    dt: float = 0.0
    barrier: BarrierStage | None = None


class SecondOrder:
    """The second derivatives of a model, in either of two forms; implement one.

    ``hessian_contraction(X, U, lam)``: (f_xx [B, n, n], f_ux [B, m, n],
    f_uu [B, m, m]) = sum_i lam[:, i] d2 f_i, for lam: [B, n].

    ``hessian_entries(X, U)``: (index [E, 3] of int, values [B, E]), the
    entries of d2 f_i / dz2 at z = (x, u) that the model knows can be
    nonzero: T[b, i, j, k] = T[b, i, k, j] = values[b, e] for (i, j, k) =
    index[e], each listed once with j <= k, every other entry zero. The
    backward pass contracts these with V'_x at each step, so a sparse list
    is what makes the DDP term cheap.

    Each defaults to the other: the entries from the contraction at every
    basis vector (dense), the contraction from the entries.
    """

    def hessian_contraction(self, X: np.ndarray, U: np.ndarray, lam: np.ndarray):
        if type(self).hessian_entries is SecondOrder.hessian_entries:
            raise NotImplementedError(
                f"{type(self).__name__} has neither hessian_contraction nor hessian_entries; "
                "use method='ilqr'")
        return contraction_from_entries(*self.hessian_entries(X, U), lam, self.n, self.m)

    def hessian_entries(self, X: np.ndarray, U: np.ndarray):
        return entries_from_contraction(self.hessian_contraction, X, U, self.n, self.m)


def has_second_order(model) -> bool:
    """Whether the model implements either form of `SecondOrder`."""
    return (type(model).hessian_contraction is not SecondOrder.hessian_contraction
            or type(model).hessian_entries is not SecondOrder.hessian_entries)


def dense_tensor(index, values, n, m) -> np.ndarray:
    """T [B, n, n+m, n+m] from `hessian_entries` (index [E, 3], values [B, E])."""
    p = n + m
    T = np.zeros((values.shape[0], n, p, p))
    i, j, k = np.asarray(index).T
    T[:, i, j, k] = values
    T[:, i, k, j] = values
    return T


def contract_entries(index, values, lam, p) -> np.ndarray:
    """H [B, p, p] = sum_i lam[:, i] d2 f_i / dz2 from `hessian_entries`; p = n + m."""
    i, j, k = np.asarray(index).T
    cells, pair = np.unique(j * p + k, return_inverse=True)   # the distinct (j, k) cells
    gather = np.zeros((len(i), len(cells)))                    # entry e -> its cell
    gather[np.arange(len(i)), pair] = 1.0
    summed = (lam[:, i] * values) @ gather                     # [B, cells]
    H = np.zeros((lam.shape[0], p * p))
    H[:, cells] = summed
    H[:, (cells % p) * p + cells // p] = summed                # (k, j), the same for j = k
    return H.reshape(-1, p, p)


def contraction_from_entries(index, values, lam, n, m):
    """(f_xx, f_ux, f_uu) = sum_i lam_i d2 f_i from `hessian_entries`."""
    H = contract_entries(index, values, lam, n + m)
    return H[:, :n, :n], H[:, n:, :n], H[:, n:, n:]


def entries_from_contraction(contract, X, U, n, m):
    """Every entry (i, j <= k) of d2 f_i / dz2, from a contraction at the n basis vectors."""
    B, p = X.shape[0], n + m
    f_xx, f_ux, f_uu = contract(np.repeat(X, n, axis=0), np.repeat(U, n, axis=0),
                                np.tile(np.eye(n), (B, 1)))
    T = np.empty((B * n, p, p))
    T[:, :n, :n] = f_xx
    T[:, n:, :n] = f_ux
    T[:, :n, n:] = np.swapaxes(f_ux, 1, 2)
    T[:, n:, n:] = f_uu
    j, k = np.triu_indices(p)
    index = np.array([(i, a, b) for i in range(n) for a, b in zip(j, k)], dtype=np.int64)
    return index, T.reshape(B, n, p, p)[:, index[:, 0], index[:, 1], index[:, 2]]


class Dynamics(SecondOrder):
    """Base class of discrete-time dynamics x_{k+1} = f(x_k, u_k).

    Subclasses set ``n`` and ``m`` and implement ``f`` and ``jacobians``; DDP
    (``method="ddp"`` or ``"hybrid"``) also needs one form of `SecondOrder`.
    ``step`` (one unbatched transition, used by the rollout) defaults to a
    one-row call of ``f``; override it where a scalar implementation is
    faster.
    """

    n: int
    m: int

    def f(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """x: [n], u: [m] -> x_next: [n]."""
        return self.f(x[None, :], u[None, :])[0]

    def compiled_step(self) -> CompiledStep | None:
        """The step for the compiled rollout, or None (default: the rollout calls `step`)."""
        return None

    def jacobians(self, X: np.ndarray, U: np.ndarray):
        raise NotImplementedError


class Cost:
    """Base class of a cost J = sum_k l(x_k, u_k) + l_f(x_N).

    ``total(X, U)`` with ``X: [N+1, n]``, ``U: [N, m]`` is the objective the
    solver minimises. Costs add: ``cost_a + cost_b``.
    """

    n: int
    m: int

    def running(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def terminal(self, x: np.ndarray) -> float:
        raise NotImplementedError

    def running_derivatives(self, X: np.ndarray, U: np.ndarray):
        raise NotImplementedError

    def terminal_derivatives(self, x: np.ndarray):
        raise NotImplementedError

    def total(self, X: np.ndarray, U: np.ndarray) -> float:
        return float(np.sum(self.running(X[:-1], U)) + self.terminal(X[-1]))

    def __add__(self, other: "Cost") -> "SumCost":
        return SumCost(self, other)


class SumCost(Cost):
    """The sum of two costs of the same dimensions."""

    def __init__(self, a: Cost, b: Cost):
        if (a.n, a.m) != (b.n, b.m):
            raise ValueError(
                f"cannot add costs of dimensions (n, m) = {(a.n, a.m)} and {(b.n, b.m)}"
            )
        self.a, self.b, self.n, self.m = a, b, a.n, a.m

    def running(self, X, U):
        return self.a.running(X, U) + self.b.running(X, U)

    def terminal(self, x):
        return self.a.terminal(x) + self.b.terminal(x)

    def running_derivatives(self, X, U):
        return tuple(p + q for p, q in zip(self.a.running_derivatives(X, U),
                                           self.b.running_derivatives(X, U)))

    def terminal_derivatives(self, x):
        return tuple(p + q for p, q in zip(self.a.terminal_derivatives(x),
                                           self.b.terminal_derivatives(x)))


class LinearDynamics(Dynamics):
    """Time-invariant linear dynamics x_{k+1} = A x_k + B u_k + c.

    A: [n, n], B: [n, m], c: [n] (default zero).
    """

    def __init__(self, A, B, c=None):
        A = as_finite_array(A, "A", ndim=2)
        B = as_finite_array(B, "B", ndim=2)
        n = A.shape[0]
        if A.shape != (n, n):
            raise ValueError(f"A must be square, got shape {A.shape}")
        if B.shape[0] != n:
            raise ValueError(f"B must have {n} rows to match A, got shape {B.shape}")
        c = np.zeros(n) if c is None else as_finite_array(c, "c", shape=(n,))
        self.A, self.B, self.c = A, B, c
        self.n, self.m = n, B.shape[1]

    def f(self, X, U):
        return X @ self.A.T + U @ self.B.T + self.c

    def step(self, x, u):
        return self.A @ x + self.B @ u + self.c

    def compiled_step(self):
        if _linear_step is None:
            return None
        return CompiledStep(_linear_step, np.concatenate([self.A.ravel(), self.B.ravel(), self.c]))

    def jacobians(self, X, U):
        nb = X.shape[0]
        return (np.broadcast_to(self.A, (nb, self.n, self.n)),
                np.broadcast_to(self.B, (nb, self.n, self.m)))

    def hessian_entries(self, X, U):
        return np.zeros((0, 3), dtype=np.int64), np.zeros((X.shape[0], 0))


@step_kernel
def _linear_step(x, u, p, out):
    """out = A x + B u + c with p = (A row-major, B row-major, c)."""
    n, m = x.shape[0], u.shape[0]
    for i in range(n):
        s = p[n * n + n * m + i]
        for j in range(n):
            s += p[i * n + j] * x[j]
        for j in range(m):
            s += p[n * n + i * m + j] * u[j]
        out[i] = s


class QuadraticCost(Cost):
    """J = sum_{k<N} [0.5 (x_k - x_ref)^T Q (x_k - x_ref) + 0.5 (u_k - u_ref)^T R (u_k - u_ref)]
           + 0.5 (x_N - x_ref)^T Qf (x_N - x_ref).

    Q, Qf: [n, n] symmetric; R: [m, m] symmetric. ``x_ref`` is [n] or, for a
    time-varying reference, [N+1, n] (row N is the terminal reference);
    ``u_ref`` is [m] or [N, m]. Both default to zero.
    """

    def __init__(self, Q, R, Qf, x_ref=None, u_ref=None):
        self.Q = as_weight_matrix(Q, "Q")
        self.R = as_weight_matrix(R, "R")
        self.Qf = as_weight_matrix(Qf, "Qf", size=self.Q.shape[0])
        self.n, self.m = self.Q.shape[0], self.R.shape[0]
        self.x_ref = self._reference(x_ref, "x_ref", self.n)
        self.u_ref = self._reference(u_ref, "u_ref", self.m)

    def with_reference(self, x_ref=None, u_ref=None) -> "QuadraticCost":
        """The same weights about new references (re-checks only the references)."""
        new = object.__new__(QuadraticCost)
        new.Q, new.R, new.Qf, new.n, new.m = self.Q, self.R, self.Qf, self.n, self.m
        new.x_ref = self._reference(x_ref, "x_ref", self.n)
        new.u_ref = self._reference(u_ref, "u_ref", self.m)
        return new

    @staticmethod
    def _reference(ref, name, size):
        if ref is None:
            return np.zeros(size)
        ref = as_finite_array(ref, name)
        if ref.shape[-1:] != (size,) or ref.ndim > 2:
            raise ValueError(f"{name} must have shape ({size},) or (steps, {size}), "
                             f"got {ref.shape}")
        return ref

    def _rows(self, ref, nb):
        if ref.ndim == 1:
            return ref
        if ref.shape[0] < nb:
            raise ValueError(f"time-varying reference has {ref.shape[0]} rows, horizon needs {nb}")
        return ref[:nb]

    def running(self, X, U):
        dx = X - self._rows(self.x_ref, X.shape[0])
        du = U - self._rows(self.u_ref, U.shape[0])
        return 0.5 * (np.einsum("bi,ij,bj->b", dx, self.Q, dx)
                      + np.einsum("bi,ij,bj->b", du, self.R, du))

    def _terminal_ref(self):
        return self.x_ref if self.x_ref.ndim == 1 else self.x_ref[-1]

    def terminal(self, x):
        dx = x - self._terminal_ref()
        return 0.5 * float(dx @ self.Qf @ dx)

    def running_derivatives(self, X, U):
        nb = X.shape[0]
        dx = X - self._rows(self.x_ref, nb)
        du = U - self._rows(self.u_ref, nb)
        return (dx @ self.Q, du @ self.R,
                np.broadcast_to(self.Q, (nb, self.n, self.n)),
                np.zeros((nb, self.m, self.n)),
                np.broadcast_to(self.R, (nb, self.m, self.m)))

    def terminal_derivatives(self, x):
        return self.Qf @ (x - self._terminal_ref()), self.Qf
