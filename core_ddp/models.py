"""What a problem is made of: discrete-time dynamics and a cost.

Every method is batched over the horizon: a leading axis of length B (usually N, the
number of steps) indexes time; only the backward recursion walks the steps one by one.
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

Row b of a running evaluation is time step b (a cost's time-varying reference).
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np

from ._checks import as_finite_array, as_weight_matrix

try:  # the compiled total of a quadratic cost, where numba is installed
    from ._compiled import quadratic_total
except ImportError:
    quadratic_total = None


class CompiledStep(NamedTuple):
    """A model's step for the compiled rollout (`core_ddp.rollout`).

    fn(x [n], u [m], p, t, out [n]), a numba cfunc of `core_ddp._compiled.STEP_SIGNATURE`
    (called by the rollout at its address, `fn.address`), writes
    x+ into out, NaN where the model is undefined; params: p [P], the model's
    numbers; t0, t_step: the time of step k is t0 + k t_step. Composite models
    (`Stacked`, `BarrierDynamics`) compose their parts' steps into one.
    """

    fn: object
    params: np.ndarray
    t0: float = 0.0
    t_step: float = 1.0


class FiniteDifferenceWarning(UserWarning):
    """A model without exact derivatives: central finite differences are used (slower)."""


_warned: set = set()


def _warn_once(model, what: str):
    name = type(model).__name__
    if (name, what) in _warned:
        return
    _warned.add((name, what))
    warnings.warn(f"{name} has no {what}: core_ddp takes central finite differences of "
                  f"{'f' if what == 'jacobians' else 'its jacobians'} ({2 * (model.n + model.m)} "
                  f"evaluations per step, and less accurate); core_ddp.define gives exact "
                  f"derivatives from one definition", FiniteDifferenceWarning, stacklevel=4)


def _central(fun, Z, h):
    """d fun / d Z per row by central differences of relative step h: Z [B, d] -> [B, *, d]."""
    cols = []
    for j in range(Z.shape[1]):
        step = h * np.maximum(1.0, np.abs(Z[:, j]))
        dz = np.zeros_like(Z)
        dz[:, j] = step
        diff = np.asarray(fun(Z + dz)) - np.asarray(fun(Z - dz))
        cols.append(diff / (2.0 * step.reshape((-1,) + (1,) * (diff.ndim - 1))))
    return np.stack(cols, axis=-1)


def finite_difference_jacobians(f, X, U, h=6e-6):
    """(f_x [B, n, n], f_u [B, n, m]) of f(X, U) by central differences."""
    return _central(lambda Z: f(Z, U), X, h), _central(lambda Z: f(X, Z), U, h)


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

    Each defaults to the other: the entries from the contraction at every basis vector
    (dense), the contraction from the entries. A model with neither gets every entry by
    central differences of its jacobians (dense, with a `FiniteDifferenceWarning` once).
    """

    def hessian_contraction(self, X: np.ndarray, U: np.ndarray, lam: np.ndarray):
        return contraction_from_entries(*self.hessian_entries(X, U), lam, self.n, self.m)

    def hessian_entries(self, X: np.ndarray, U: np.ndarray):
        if type(self).hessian_contraction is not SecondOrder.hessian_contraction:
            return entries_from_contraction(self.hessian_contraction, X, U, self.n, self.m,
                                            type(self).__name__)
        _warn_once(self, "second derivatives")
        return finite_difference_entries(self, X, U)


def has_second_order(model) -> bool:
    """Whether the model implements either form of `SecondOrder` (else: finite differences)."""
    return (type(model).hessian_contraction is not SecondOrder.hessian_contraction
            or type(model).hessian_entries is not SecondOrder.hessian_entries)


def finite_difference_entries(model, X, U, h=1e-4):
    """Every entry (i, j <= k) of d2 f_i / dz2 by central differences of model.jacobians."""
    n, m = model.n, model.m

    def jac(Z):
        f_x, f_u = model.jacobians(Z[:, :n], Z[:, n:])
        return np.concatenate([f_x, f_u], axis=2)

    T = _central(jac, np.concatenate([X, U], axis=1), h)          # [B, n, n+m, n+m]
    T = 0.5 * (T + np.swapaxes(T, 2, 3))
    j, k = np.triu_indices(n + m)
    index = np.array([(i, a, b) for i in range(n) for a, b in zip(j, k)], dtype=np.int64)
    return index, T[:, index[:, 0], index[:, 1], index[:, 2]]


def check_contraction(blocks, B, n, m, who):
    """Refuse (f_xx, f_ux, f_uu) of the wrong shapes, naming the block (f_ux is d2 / du dx:
    rows u, columns x)."""
    expected = {"f_xx": (B, n, n), "f_ux": (B, m, n), "f_uu": (B, m, m)}
    if not (isinstance(blocks, (tuple, list)) and len(blocks) == 3):
        raise ValueError(f"hessian_contraction of {who} must return (f_xx, f_ux, f_uu), "
                         f"got {type(blocks).__name__}")
    for (name, shape), block in zip(expected.items(), blocks):
        got = np.shape(block)
        if got != shape:
            hint = " (that is f_xu: rows x, columns u; transpose it)" \
                if name == "f_ux" and got == (B, n, m) and n != m else ""
            raise ValueError(f"hessian_contraction of {who} returned {name} of shape {got}, "
                             f"expected {shape}{hint}")


_checked_index: list = [None, None]     # the last index checked, and its (n, m)


def check_entries(index, values, B, n, m, who):
    """Refuse `hessian_entries` that the backward pass cannot use, naming what is wrong."""
    values = np.asarray(values)
    if index is _checked_index[0] and _checked_index[1] == (n, m) and \
            values.shape == (B, len(index)):
        return              # the same index array as last time (a model's own constant)
    index = np.asarray(index)
    if index.ndim != 2 or index.shape[1:] != (3,) or values.shape != (B, index.shape[0]):
        raise ValueError(f"hessian_entries of {who} must be index (E, 3) and values ({B}, E), "
                         f"got {index.shape} and {values.shape}")
    i, j, k = index.T if index.size else (np.zeros(0),) * 3
    bad = ~((0 <= i) & (i < n) & (0 <= j) & (j <= k) & (k < n + m))
    if np.any(bad):
        e = int(np.argmax(bad))
        raise ValueError(f"hessian_entries of {who}: entry {e} is {tuple(index[e])}; each must "
                         f"be (i, j, k) with 0 <= i < {n} and 0 <= j <= k < {n + m}")
    p = n + m
    if len(np.unique((i * p + j) * p + k)) != len(index):
        raise ValueError(f"hessian_entries of {who} lists some (i, j, k) more than once")
    _checked_index[:] = [index, (n, m)]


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


def entries_from_contraction(contract, X, U, n, m, who="the model"):
    """Every entry (i, j <= k) of d2 f_i / dz2, from a contraction at the n basis vectors."""
    B, p = X.shape[0], n + m
    blocks = contract(np.repeat(X, n, axis=0), np.repeat(U, n, axis=0),
                      np.tile(np.eye(n), (B, 1)))
    check_contraction(blocks, B * n, n, m, who)
    f_xx, f_ux, f_uu = blocks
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

    Subclasses set ``n`` and ``m`` and implement ``f``, and for speed and accuracy
    ``jacobians`` and one form of `SecondOrder` (without them central finite differences are
    taken, with a `FiniteDifferenceWarning` once); `core_ddp.define` generates all of it
    from one definition. ``step(x, u, t)`` (one unbatched transition at step t, used by the
    rollout) defaults to a one-row call of ``f``. ``derivatives`` returns everything the
    solver needs in one call; override it where the parts share work.
    """

    n: int
    m: int

    def f(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def step(self, x: np.ndarray, u: np.ndarray, t: int = 0) -> np.ndarray:
        """x: [n], u: [m] at step t -> x_next: [n] (default: one row of f, for a model
        that does not depend on time)."""
        return self.f(x[None, :], u[None, :])[0]

    def compiled_step(self) -> CompiledStep | None:
        """The step for the compiled rollout, or None (default: the rollout calls `step`)."""
        return None

    def prepare(self) -> float:
        """Compile (or load) what the model runs compiled, before `solve` starts its clock;
        returns the seconds it took (default: nothing to do)."""
        return 0.0

    def jacobian_pattern(self) -> np.ndarray | None:
        """[n, n + m] bool: the entries of [f_x, f_u] that can be nonzero anywhere (the
        compiled backward pass then runs straight-line code for them), or None: unknown
        (the default). It must hold for every state: the first iteration checks it
        against its own f_x, f_u, but a nonzero it misses only later goes unseen."""
        return None

    def jacobians(self, X: np.ndarray, U: np.ndarray):
        """(f_x [B, n, n], f_u [B, n, m]); default: central finite differences of f."""
        _warn_once(self, "jacobians")
        return finite_difference_jacobians(self.f, X, U)

    def derivatives(self, X: np.ndarray, U: np.ndarray, second_order: bool = True,
                    compiled: bool = True):
        """(f_x [B, n, n], f_u [B, n, m], index [E, 3], values [B, E]) along the rows of X,
        U; index and values (the `hessian_entries`) are None when not second_order;
        compiled: a model with compiled code may use it."""
        f_x, f_u = self.jacobians(X, U)
        if not second_order:
            return f_x, f_u, None, None
        index, values = self.hessian_entries(X, U)
        return f_x, f_u, index, values


class Cost:
    """Base class of a cost J = sum_k l(x_k, u_k) + l_f(x_N).

    ``total(X, U)`` with ``X: [N+1, n]``, ``U: [N, m]`` is the objective the
    solver minimises. Costs add: ``cost_a + cost_b``.
    """

    n: int
    m: int

    def running(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def prepare(self) -> float:
        """Compile what the cost runs (or load it from a cache); the seconds it took, which
        `solve` reports as timings['compile']. Nothing to do by default."""
        return 0.0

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


def constant_rows(a) -> bool:
    """Whether every row of a [B, ...] is the same array (a broadcast view, stride 0)."""
    return isinstance(a, np.ndarray) and a.ndim >= 1 and a.strides[0] == 0


def add_blocks(a, b):
    """a + b for derivative blocks [B, ...], kept a broadcast view when both are constant."""
    if constant_rows(a) and constant_rows(b):
        return np.broadcast_to(a[0] + b[0], np.broadcast_shapes(a.shape, b.shape))
    return a + b


class SumCost(Cost):
    """The sum of two costs of the same dimensions."""

    def __init__(self, a: Cost, b: Cost):
        if (a.n, a.m) != (b.n, b.m):
            raise ValueError(
                f"cannot add costs of dimensions (n, m) = {(a.n, a.m)} and {(b.n, b.m)}"
            )
        self.a, self.b, self.n, self.m = a, b, a.n, a.m

    def prepare(self) -> float:
        return self.a.prepare() + self.b.prepare()

    def running(self, X, U):
        return self.a.running(X, U) + self.b.running(X, U)

    def terminal(self, x):
        return self.a.terminal(x) + self.b.terminal(x)

    def running_derivatives(self, X, U):
        return tuple(add_blocks(p, q) for p, q in zip(self.a.running_derivatives(X, U),
                                                      self.b.running_derivatives(X, U)))

    def terminal_derivatives(self, x):
        return tuple(p + q for p, q in zip(self.a.terminal_derivatives(x),
                                           self.b.terminal_derivatives(x)))


def _floats(a, columns: int) -> bool:
    """Whether a is a float64 array [rows, columns]."""
    return isinstance(a, np.ndarray) and a.dtype == np.float64 and a.ndim == 2 and \
        a.shape[1] == columns


class QuadraticCost(Cost):
    """J = sum_{k<N} [0.5 dx_k^T Q dx_k + 0.5 du_k^T R du_k + dx_k^T S du_k + q^T dx_k + r^T du_k]
           + 0.5 dx_N^T Qf dx_N + qf^T dx_N,   dx = x - x_ref, du = u - u_ref.

    Q, Qf: [n, n] symmetric; R: [m, m] symmetric; S: [n, m] cross term; q, qf:
    [n] and r: [m] linear terms (S, q, r, qf default to zero). ``x_ref`` is [n]
    or, for a time-varying reference, [N+1, n] (row N is the terminal
    reference); ``u_ref`` is [m] or [N, m]. Both default to zero.
    """

    def __init__(self, Q, R, Qf, x_ref=None, u_ref=None, *, S=None, q=None, r=None, qf=None):
        self.Q = as_weight_matrix(Q, "Q")
        self.R = as_weight_matrix(R, "R")
        self.Qf = as_weight_matrix(Qf, "Qf", size=self.Q.shape[0])
        self.n, self.m = n, m = self.Q.shape[0], self.R.shape[0]
        self.S = np.zeros((n, m)) if S is None else as_finite_array(S, "S", shape=(n, m))
        self.q = np.zeros(n) if q is None else as_finite_array(q, "q", shape=(n,))
        self.r = np.zeros(m) if r is None else as_finite_array(r, "r", shape=(m,))
        self.qf = np.zeros(n) if qf is None else as_finite_array(qf, "qf", shape=(n,))
        self.x_ref = self._reference(x_ref, "x_ref", self.n)
        self.u_ref = self._reference(u_ref, "u_ref", self.m)
        self._linear_terms = bool(np.any(self.S) or np.any(self.q) or np.any(self.r))
        if quadratic_total is not None:   # diagonal weights (and this class's terminal cost,
            W = (self.Q, self.R, self.Qf)  # not a subclass's): the compiled total reads these
            self._diagonals = tuple(np.diag(w).copy() for w in W) if all(
                np.count_nonzero(w - np.diag(np.diag(w))) == 0 for w in W) and \
                type(self).terminal is QuadraticCost.terminal else None
        self._hessians = {}       # (rows, weights' ids) -> (l_xx, l_ux, l_uu) broadcast views

    def with_reference(self, x_ref=None, u_ref=None) -> "QuadraticCost":
        """The same weights about new references (re-checks only the references)."""
        new = object.__new__(QuadraticCost)
        new.__dict__.update(self.__dict__)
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
        out = 0.5 * (((dx @ self.Q) * dx).sum(axis=1) + ((du @ self.R) * du).sum(axis=1))
        if self._linear_terms:
            out += ((dx @ self.S) * du).sum(axis=1) + dx @ self.q + du @ self.r
        return out

    def total(self, X, U):
        if quadratic_total is not None and self._diagonals is not None and not \
                self._linear_terms and self.x_ref.ndim == 1 and self.u_ref.ndim == 1 and \
                _floats(X, self.n) and _floats(U, self.m) and len(X) == len(U) + 1:
            return quadratic_total(X, U, self.x_ref, self.u_ref, *self._diagonals, self.qf)
        nb = U.shape[0]
        dx = X[:-1] - self._rows(self.x_ref, nb)
        du = U - self._rows(self.u_ref, nb)
        J = 0.5 * (np.vdot(dx @ self.Q, dx) + np.vdot(du @ self.R, du))
        if self._linear_terms:
            J += np.vdot(dx @ self.S, du) + np.sum(dx @ self.q) + np.sum(du @ self.r)
        return float(J) + self.terminal(X[-1])

    def _terminal_ref(self):
        return self.x_ref if self.x_ref.ndim == 1 else self.x_ref[-1]

    def terminal(self, x):
        dx = x - self._terminal_ref()
        return 0.5 * float(dx @ self.Qf @ dx) + float(self.qf @ dx)

    def running_derivatives(self, X, U):
        nb = X.shape[0]
        dx = X - self._rows(self.x_ref, nb)
        du = U - self._rows(self.u_ref, nb)
        l_x, l_u = dx @ self.Q, du @ self.R
        if self._linear_terms:
            l_x, l_u = l_x + du @ self.S.T + self.q, l_u + dx @ self.S + self.r
        # The views hold the weights they view, so an id is not reused while its entry lives.
        key = (nb, id(self.Q), id(self.S), id(self.R))
        if key not in self._hessians:
            c = np.ascontiguousarray    # each step's block C-contiguous (`core_ddp._qkernel`)
            self._hessians[key] = (np.broadcast_to(c(self.Q), (nb, self.n, self.n)),
                                   np.broadcast_to(c(self.S.T), (nb, self.m, self.n)),
                                   np.broadcast_to(c(self.R), (nb, self.m, self.m)))
        return (l_x, l_u) + self._hessians[key]

    def __getstate__(self):          # pickled without the views (they would pickle in full)
        return {**self.__dict__, "_hessians": {}}

    def terminal_derivatives(self, x):
        return self.Qf @ (x - self._terminal_ref()) + self.qf, self.Qf
