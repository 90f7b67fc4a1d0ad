"""Discrete barrier states (DBaS): obstacle avoidance as augmented dynamics.

Almubarak, Stachowicz, Sadegh and Theodorou, "Safety Embedded Differential Dynamic
Programming using Discrete Barrier States" (IEEE RA-L 2022). Given dynamics x+ = f(x, u) and
safety functions h_i(x) (safe where h_i > 0), the augmented system is

    z = (x, w),   x+ = f(x, u),   w+ = beta(f(x, u)) - beta(x_eq),

with one barrier state per obstacle (``combine="each"``, beta_i = B(h_i)), one on the
product of the h_i (``combine="product"``, beta = B(prod_i h_i), one state for all), or one
on the product of each group of h_i (``combine`` a list of lists of indices: one robot's
walls in one state, say). B is a barrier function:

    "log": -log h,   "inverse": 1 / h,   "log-ratio": -log(h / (h + 1)).

Derivatives follow from the chain rule: with J = [f_x, f_u] and the gradient
and Hessian of beta at y = f(x, u),

    d w+ / dz = beta_y J,
    d2 (lam . z+) = sum_i (lam_x + sum_j lam_w,j beta_j,y)_i d2 f_i
                    + J^T (sum_j lam_w,j beta_j,yy) J.

A state with some h_i <= 0 (where B is undefined, or where a product could turn positive
again) has NaN barrier states, so the solver's line search rejects any rollout that leaves
the safe set. The cost of the barrier states is `BarrierStateCost`, d(w) = alpha ||w||^2,
added to the original cost lifted with `LiftedCost`.
"""

from __future__ import annotations

import functools

import numpy as np

from ._checks import InfeasibleStart, as_finite_array
from ._reduce import reduce_last
from .models import CompiledStep, Cost, Dynamics, constant_rows, contract_entries
from .policy import Policy

try:  # the compiled barrier step, where numba is installed (not in the Robotarium upload)
    from ._compiled import (
        barrier_derivatives,
        barrier_step,
        compile_generated,
        concat_h,
        quadric_h,
        quadric_parameters,
    )
except ImportError:
    barrier_derivatives = barrier_step = compile_generated = concat_h = quadric_h = \
        quadric_parameters = None

BARRIERS = ("log", "inverse", "log-ratio")
LAYOUT = ("R_ptr", "R", "cols_ptr", "cols", "base_ptr", "base_a", "base_e", "base_pair",
          "out_ptr")         # `_entry_layout`'s arrays, in the order the compiled kernel takes
COMBINES = ("product", "each")


# ---- safety functions ---------------------------------------------------------------
class SafetyFunction:
    """h(x) > 0 on the safe set. Batched: h(X) [B], gradient(X) [B, n], hessian(X) [B, n, n];
    `compiled_h` gives the compiled rollout a kernel of h (without one, a problem with this
    safety function rolls out in numpy)."""

    name = "h"

    def h(self, X):
        raise NotImplementedError

    def gradient(self, X):
        raise NotImplementedError

    def hessian(self, X):
        raise NotImplementedError

    def compiled_h(self):
        """(kernel h(y, u, p, t, out [1]) of `core_ddp._compiled`, its p), or None."""
        return None


class QuadraticSafety(SafetyFunction):
    """h = x^T A x + b^T x + c (A symmetric): balls, half-spaces, ellipsoids, slabs.

    The barrier dynamics evaluate all quadratic safety functions of a problem
    together, in one batched expression.
    """

    def __init__(self, A, b, c, name="h"):
        self.A = as_finite_array(A, f"{name} A", ndim=2)
        self.b = as_finite_array(b, f"{name} b", ndim=1)
        self.c = float(c)
        self.n, self.name = self.b.shape[0], name
        if self.A.shape != (self.n, self.n) or not np.allclose(self.A, self.A.T):
            raise ValueError(f"{name}: A must be symmetric {self.n}x{self.n}, got {self.A.shape}")

    def h(self, X):
        """X: [B, >= n]; extra columns (barrier states) are ignored."""
        X = X[:, : self.n]
        return reduce_last((X @ self.A) * X) + X @ self.b + self.c

    def gradient(self, X):
        return 2.0 * X[:, : self.n] @ self.A + self.b

    def hessian(self, X):
        return np.broadcast_to(2.0 * self.A, (X.shape[0], self.n, self.n))


class Ball(QuadraticSafety):
    """Outside a ball: h = sum_k (x[indices[k]] - center[k])^2 - radius^2."""

    def __init__(self, center, radius, indices, n, name="ball"):
        center = as_finite_array(center, f"{name} center", ndim=1)
        indices = np.asarray(indices, dtype=int)
        if indices.shape != center.shape:
            raise ValueError(f"{name}: indices {indices} must match center {center}")
        if not (np.isfinite(radius) and radius > 0):
            raise ValueError(f"{name}: radius must be positive, got {radius!r}")
        if indices.min() < 0 or indices.max() >= n:
            raise ValueError(f"{name}: indices {indices} outside the state of size {n}")
        A = np.zeros((n, n))
        A[indices, indices] = 1.0
        b = np.zeros(n)
        b[indices] = -2.0 * center
        super().__init__(A, b, center @ center - radius**2, name)
        self.center, self.radius, self.indices = center, float(radius), indices

    def h(self, X):     # the quadric's value by its few entries (A is zero elsewhere)
        d = X[:, self.indices] - self.center
        return np.einsum("bi,bi->b", d, d) - self.radius**2

    def gradient(self, X):
        g = np.zeros((X.shape[0], self.n))
        g[:, self.indices] = 2.0 * (X[:, self.indices] - self.center)
        return g


class Separation(QuadraticSafety):
    """Two points kept apart: h = sum_k (x[a_k] - x[b_k])^2 - distance^2 (the centres of
    two robots of a fleet, say, with a = (x_i, y_i) and b = (x_j, y_j) of the joint state)."""

    def __init__(self, a, b, distance, n, name="separation"):
        a, b = np.asarray(a, dtype=int), np.asarray(b, dtype=int)
        if a.shape != b.shape or a.ndim != 1 or np.intersect1d(a, b).size:
            raise ValueError(f"{name}: a {a} and b {b} must be disjoint lists of the same length")
        if not (np.isfinite(distance) and distance > 0):
            raise ValueError(f"{name}: distance must be positive, got {distance!r}")
        if min(a.min(), b.min()) < 0 or max(a.max(), b.max()) >= n:
            raise ValueError(f"{name}: indices outside the state of size {n}")
        A = np.zeros((n, n))
        A[a, a] = A[b, b] = 1.0
        A[a, b] = A[b, a] = -1.0
        super().__init__(A, np.zeros(n), -float(distance) ** 2, name)
        self.first, self.second, self.distance = a, b, float(distance)


class HalfSpace(QuadraticSafety):
    """h = a . x - b (safe on the side a points to)."""

    def __init__(self, a, b, name="half-space"):
        a = as_finite_array(a, f"{name} a", ndim=1)
        super().__init__(np.zeros((a.shape[0], a.shape[0])), a, -float(b), name)


class DefinedSafety(SafetyFunction):
    """h(x) > 0 written once as a definition (`core_ddp.define.function` of the states, one
    output), with its exact gradient and Hessian from generated code. For an obstacle
    that is not a quadric (a superellipse, a smoothed box); balls, half-spaces and other
    quadrics are `QuadraticSafety`, which the compiled rollout also evaluates.

    params: parameter overrides by name (a centre, a size, ...).
    """

    def __init__(self, definition, params=None, name=None):
        from .codegen import generate
        from .generated import GeneratedFunction
        if getattr(definition, "kind", None) != "function" or definition.m or \
                len(definition.outputs) != 1:
            raise ValueError(f"a DefinedSafety needs a function definition of x with one output, "
                             f"got {definition!r}")
        code = generate(definition, "function")
        self.g = GeneratedFunction(code, code.parameters(params))
        self.n, self.name = definition.n, name or definition.name

    def h(self, X):
        return self.g.values(X[:, : self.n])[:, 0]

    def gradient(self, X):
        return self.g.derivatives(X[:, : self.n])[0][:, 0]

    def hessian(self, X):
        return self.g.hessians(X[:, : self.n])[:, 0]

    def compiled_h(self):
        """The definition's generated code compiled: its step writes h into out[0]."""
        if compile_generated is None or not self.g.compiled:
            return None
        return compile_generated(self.g.code).step, self.g.p


# ---- barrier functions B(h) with B', B'' ----------------------------------------------
def barrier_function(kind):
    """(B, B', B'') of the named barrier, each a function of h > 0."""
    if kind == "log":
        return (lambda h: -np.log(h), lambda h: -1.0 / h, lambda h: 1.0 / h**2)
    if kind == "inverse":
        return (lambda h: 1.0 / h, lambda h: -1.0 / h**2, lambda h: 2.0 / h**3)
    if kind == "log-ratio":
        return (lambda h: np.log1p(1.0 / h), lambda h: -1.0 / h + 1.0 / (h + 1.0),
                lambda h: 1.0 / h**2 - 1.0 / (h + 1.0) ** 2)
    raise ValueError(f"barrier must be one of {BARRIERS}, got {kind!r}")


class BarrierDynamics(Dynamics):
    """The augmented system z = (x, w) around `base` dynamics (eq. 16 of the course sheet;
    the module docstring).

    safety: list of `SafetyFunction`; x_eq: [n] target equilibrium (must be
    safe); barrier: "log" | "inverse" | "log-ratio"; combine: "each" (one
    state per h_i), "product" (one state on prod h_i) or groups [[i, ...], ...]
    (one state on the product of each group; every h_i in exactly one group).
    """

    def __init__(self, base: Dynamics, safety, x_eq, barrier="log", combine="each"):
        self.B, self.dB, self.ddB = barrier_function(barrier)
        if not safety:
            raise ValueError("safety must hold at least one safety function")
        self.base, self.safety = base, list(safety)
        self.groups = _groups(combine, len(self.safety))
        self.barrier, self.combine = barrier, combine if isinstance(combine, str) else "groups"
        self.nx, self.m = base.n, base.m
        self.timed = getattr(base, "timed", False)
        self._spec = None                  # the composed compiled step, built on first use
        if all(isinstance(s, QuadraticSafety) for s in self.safety):
            self._A = np.stack([s.A for s in self.safety])          # [p, nx, nx]
            self._b = np.stack([s.b for s in self.safety])          # [p, nx]
            self._c = np.array([s.c for s in self.safety])          # [p]
            # the support S: the states some h_i depends on (positions, for balls)
            self._S = np.flatnonzero(np.any(self._A != 0, axis=(0, 2))
                                     | np.any(self._b != 0, axis=0))
            self._A_S = np.ascontiguousarray(self._A[:, self._S][:, :, self._S])   # [p, s, s]
            self._b_S = np.ascontiguousarray(self._b[:, self._S])                  # [p, s]
            # h = vec(x_S x_S^T) . vec(A_i) + b_i . x_S + c_i as two products ([s^2, p], [s, p])
            p, s = self._b_S.shape
            self._A_vec = np.ascontiguousarray(self._A_S.reshape(p, s * s).T)
            self._b_T = np.ascontiguousarray(self._b_S.T)
        else:
            self._A = None
            self._S = np.arange(self.nx)
        self.q = len(self.groups)
        self.n = self.nx + self.q
        self._group_of = np.empty(len(self.safety), dtype=np.int64)   # state of each h_i
        for r, g in enumerate(self.groups):
            self._group_of[g] = r
        # The states each barrier row depends on, as positions in S (its own safety
        # functions' support; all of S for a safety function that is not quadratic).
        if self._A is not None:
            own = [np.flatnonzero(np.any(self._A_S[i] != 0, axis=0) | (self._b_S[i] != 0))
                   for i in range(len(self.safety))]
        else:
            own = [np.arange(len(self._S))] * len(self.safety)
        self._row_support = [np.unique(np.concatenate([own[i] for i in g]))
                             for g in self.groups]
        x_eq = as_finite_array(x_eq, "x_eq", shape=(self.nx,))
        h_eq = self._h(x_eq[None])[0]
        if np.any(h_eq <= 0):
            i = int(np.argmin(h_eq))
            raise ValueError(f"x_eq is not strictly safe: {self.safety[i].name} = {h_eq[i]:.6g}")
        self.x_eq = x_eq
        self.beta_eq = self._beta(x_eq[None])[0]
        self.name = f"{getattr(base, 'name', type(base).__name__)} with barrier states"
        names = getattr(base, "state_names", None) or [f"x{i}" for i in range(base.n)]
        self.state_names = tuple(names) + tuple(
            "w" if self.q == 1 and len(self.safety) > 1
            else f"w ({', '.join(self.safety[i].name for i in g)})" for g in self.groups)

    # -- barrier of the combined safety functions -----------------------------------
    def _h(self, X):
        """h_i(X) [B, p]."""
        if self._A is not None:
            XS = X[:, self._S]
            outer = (XS[:, :, None] * XS[:, None, :]).reshape(len(XS), -1)
            return outer @ self._A_vec + XS @ self._b_T + self._c
        return np.stack([s.h(X) for s in self.safety], axis=1)

    def _quadratic(self, XS):
        """h [B, p] and G = dh/dx_S [B, p, s] of the quadratic safety functions, from the
        support of the states XS = X[:, S] [B, s] (A and b are zero outside it)."""
        p, s = self._b_S.shape
        AX = (XS @ self._A_S.reshape(p * s, s).T).reshape(len(XS), p, s)      # A_i x_S
        return reduce_last(AX * XS[:, None, :]) + XS @ self._b_S.T + self._c, \
            2.0 * AX + self._b_S

    def _beta(self, X):
        """beta(x) [B, q]; NaN wherever some h_i <= 0."""
        h = self._h(X)
        if np.all(h > 0):                     # the rollout's usual case
            return self.B(self._combined(h))
        with np.errstate(all="ignore"):
            beta = self.B(self._combined(h))
        beta[np.any(h <= 0, axis=1)] = np.nan
        return beta

    def _beta_gradient(self, X):
        """beta_y [B, q, s] at X [B, nx] alone (what a Gauss-Newton pass needs): for a
        product H = prod_i h_i, H_y = sum_i (H / h_i) G_i, well defined on the safe set."""
        if self._A is None:
            return self._beta_derivatives(X)[1]
        h, G = self._quadratic(X[:, self._S])                             # [B, p], [B, p, s]
        if self.combine != "each":
            with np.errstate(all="ignore"):
                parts = [(np.prod(h[:, g], axis=1),
                          np.einsum("bi,bin->bn", np.prod(h[:, g], axis=1)[:, None] / h[:, g],
                                    G[:, g]) if len(g) > 1 else G[:, g[0]])
                         for g in self.groups]
            h, G = (np.stack(a, axis=1) for a in zip(*parts))
        with np.errstate(all="ignore"):
            return self.dB(h)[:, :, None] * G

    def _beta_derivatives(self, X):
        """beta [B, q], beta_y [B, q, s], beta_yy [B, q, s, s] at X [B, nx]: derivatives
        with respect to the support x_S, the s states the safety functions depend on."""
        if self._A is not None:
            h, G = self._quadratic(X[:, self._S])                         # [B, p], [B, p, s]
            Hh = np.broadcast_to(2.0 * self._A_S, (X.shape[0],) + self._A_S.shape)  # [B, p, s, s]
        else:
            h = self._h(X)
            G = np.stack([s.gradient(X) for s in self.safety], axis=1)   # [B, p, n]
            Hh = np.stack([s.hessian(X) for s in self.safety], axis=1)   # [B, p, n, n]
        if self.combine != "each":
            parts = [self._product(h[:, g], G[:, g], Hh[:, g],
                                   None if self._A is None else self._A_S[g])
                     for g in self.groups]
            h, G, Hh = (np.stack(a, axis=1) for a in zip(*parts))
        with np.errstate(all="ignore"):
            beta, d1, d2 = self.B(h), self.dB(h), self.ddB(h)
        beta_y = d1[:, :, None] * G
        beta_yy = d2[:, :, None, None] * (G[:, :, :, None] * G[:, :, None, :]) \
            + d1[:, :, None, None] * Hh
        return beta, beta_y, beta_yy

    @staticmethod
    def _product(h, G, Hh, A):
        """H = prod_i h_i of one group and its derivatives: [B], [B, s], [B, s, s]. H_y =
        sum_i o_i G_i and H_yy = sum_i o_i Hh_i + G^T R G, with o_i = prod_{l != i} h_l and
        R_ij = prod_{l != i, j} h_l (i != j), R_ii = 0. A: the constant Hessians / 2
        [p, s, s] of quadratic safety functions (or None)."""
        B, p = h.shape
        if p == 1:
            return h[:, 0], G[:, 0], Hh[:, 0]
        one, two = _leave_out(p)
        others = np.prod(h[:, one], axis=2)                      # [B, p]
        R = np.zeros((B, p, p))
        i, j = np.nonzero(~np.eye(p, dtype=bool))
        R[:, i, j] = np.prod(h[:, two], axis=2)                  # [B, p (p - 1)]
        gH = np.einsum("bi,bin->bn", others, G)
        n = G.shape[2]
        if A is not None:     # constant Hh: one [B, p] x [p, s*s] product
            hH = (others @ (2.0 * A).reshape(p, n * n)).reshape(B, n, n)
        else:
            hH = np.einsum("bi,binm->bnm", others, Hh)
        return np.prod(h, axis=1), gH, hH + np.swapaxes(G, 1, 2) @ (R @ G)

    def _combined(self, h):
        """H [B, q]: each group's product of h [B, p] (h itself for "each"), a column at a
        time (numpy's product along a short row is slower)."""
        if self.combine == "each":
            return h
        products = [functools.reduce(np.multiply, (h[:, i] for i in g)) for g in self.groups]
        return products[0][:, None] if self.q == 1 else np.stack(products, axis=1)

    # -- public helpers -------------------------------------------------------------
    def lift(self, x, name="x0") -> np.ndarray:
        """z = (x, w) [n] for a state x [nx]; InfeasibleStart naming a violated h_i."""
        x = as_finite_array(x, name, shape=(self.nx,))
        h = self._h(x[None])[0]
        if np.any(h <= 0):
            i = int(np.argmin(h))
            raise InfeasibleStart(f"{name} is not strictly safe: {self.safety[i].name}({name}) "
                                  f"= {h[i]:.6g} <= 0")
        return np.concatenate([x, self._beta(x[None])[0] - self.beta_eq])

    def gains_on_x(self, K, Z) -> np.ndarray:
        """Feedback gains on x alone, K_x + K_w beta_x(x): [N, m, nx].

        K: [N, m, n] gains on z = (x, w) about Z: [>= N, n]. Since w = beta(x) -
        beta(x_eq) is a function of x, a controller that measures only x
        feeds back through both blocks (chain rule).
        """
        N = K.shape[0]
        _, beta_y, _ = self._beta_derivatives(Z[:N, : self.nx])     # [N, q, s]
        K_x = K[:, :, : self.nx].copy()
        K_x[:, :, self._S] += K[:, :, self.nx :] @ beta_y
        return K_x

    def policy_on_x(self, policy: Policy) -> Policy:
        """The policy on z = (x, w) as a policy on x alone (`gains_on_x`): X [N+1, nx]."""
        return Policy(policy.X[:, : self.nx], policy.U, self.gains_on_x(policy.K, policy.X),
                      policy.k, None, policy.bounds)

    def min_h(self, Z) -> np.ndarray:
        """The minimum of every h_i over the states Z [T, n] (or [T, nx]): [p]."""
        return self._h(Z[:, : self.nx]).min(axis=0)

    def summary(self, Z, U) -> dict:
        """What `solve` reports in `result.info`."""
        return {"min_h": self.min_h(Z).tolist(), "safety_functions": [s.name for s in self.safety]}

    # -- Dynamics interface -------------------------------------------------------
    def f(self, Z, U):
        Y = self.base.f(Z[:, : self.nx], U)
        return np.concatenate([Y, self._beta(Y) - self.beta_eq], axis=1)

    def step(self, z, u, t: int = 0):
        """z+ [n] of z [n], u [m] at step t: the base model's step, then eq. 15."""
        y = self.base.step(z[: self.nx], u, t)
        if self._A is not None:   # the rollout's hot path
            h = (self._A @ y) @ y + self._b @ y + self._c
            H = h if self.combine == "each" else self._combined(h[None])[0]
            with np.errstate(all="ignore"):
                w = self.B(H) - self.beta_eq
            if not (h > 0).all():
                w[:] = np.nan
            return np.concatenate([y, w])
        return np.concatenate([y, self._beta(y[None])[0] - self.beta_eq])

    def __getstate__(self):
        """Pickled without its composed step (a compiled function: rebuilt where it runs)
        and without the layouts of its compiled derivatives (a cache, rebuilt on use)."""
        state = dict(self.__dict__)
        state["_spec"] = None
        state.pop("_layouts", None)
        return state

    def prepare(self) -> float:
        """The base model's compilation and the composition of the barrier step."""
        import time
        spent = self.base.prepare()
        t0 = time.perf_counter()
        self.compiled_step()
        return spent + time.perf_counter() - t0

    def compiled_step(self):
        """The base model's compiled step followed by the barrier states (`_compiled.
        barrier_step`), or None where the base or a safety function has no compiled form."""
        if self._spec is None:
            self._spec = self._compose() or False
        return self._spec or None

    def _compose(self):
        base = self.base.compiled_step()
        if base is None or barrier_step is None:
            return None
        blocks, i, p = [], 0, len(self.safety)       # (kernel, values, parameters)
        while i < p:
            if isinstance(self.safety[i], QuadraticSafety):   # a run of quadrics: one kernel
                j = i
                while j < p and isinstance(self.safety[j], QuadraticSafety) and \
                        self.safety[j].n == self.safety[i].n:
                    j += 1
                run = self.safety[i:j]
                blocks.append((quadric_h, j - i, quadric_parameters(
                    np.stack([s.A for s in run]), np.stack([s.b for s in run]),
                    np.array([s.c for s in run]))))
                i = j
                continue
            own = self.safety[i].compiled_h()
            if own is None:
                return None
            blocks.append((own[0], 1, np.asarray(own[1], dtype=float)))
            i += 1
        h, k, P = blocks[0][0], blocks[0][1], len(blocks[0][2])
        for g, k_g, p_g in blocks[1:]:
            h, k, P = concat_h(h, k, P, g), k + k_g, P + len(p_g)
        params = np.concatenate([base.params] + [b[2] for b in blocks]
                                + [self._group_of.astype(float), self.beta_eq])
        fn = barrier_step(base.fn, self.nx, len(base.params), h, p, P,
                          BARRIERS.index(self.barrier))
        return CompiledStep(fn, np.ascontiguousarray(params), base.t0, base.t_step)

    def jacobian_pattern(self):
        """The base model's pattern on the x rows (w+ does not read w); each barrier row
        the union of the rows of the support S it reads through f_S (`derivatives`)."""
        base = self.base.jacobian_pattern()
        if base is None or self.__dict__.get("_pattern_of") is base:
            return None if base is None else self._pattern
        nx, n = self.nx, self.n
        pattern = np.zeros((n, n + self.m), dtype=bool)
        pattern[:nx, :nx], pattern[:nx, n:] = base[:, :nx], base[:, nx:]
        pattern[nx:, :nx], pattern[nx:, n:] = base[self._S, :nx].any(axis=0), \
            base[self._S, nx:].any(axis=0)
        self._pattern, self._pattern_of = pattern, base
        return pattern

    def derivatives(self, Z, U, second_order: bool = True, compiled: bool = True):
        """(g_x, g_u, index, values) of the augmented system along (Z, U), from one
        evaluation of the base model's derivatives (`Dynamics.derivatives`)."""
        nx, S = self.nx, self._S
        X = Z[:, :nx]
        f_x, f_u, index_f, values_f = self.base.derivatives(X, U, second_order, compiled)
        if compiled and barrier_derivatives is not None and self._A is not None:
            return self._compiled_derivatives(X, U, f_x, f_u, index_f, values_f, second_order)
        if second_order:
            _, beta_y, beta_yy = self._beta_derivatives(self.base.f(X, U))
        else:
            beta_y = self._beta_gradient(self.base.f(X, U))
        B = X.shape[0]
        g_x = np.zeros((B, self.n, self.n))
        g_x[:, :nx, :nx] = f_x
        g_x[:, nx:, :nx] = beta_y @ f_x[:, S]
        g_u = np.concatenate([f_u, beta_y @ f_u[:, S]], axis=1)
        if not second_order:
            return g_x, g_u, None, None
        index, values = self._entries(f_x, f_u, np.asarray(index_f), values_f, beta_y, beta_yy)
        return g_x, g_u, index, values

    def _compiled_derivatives(self, X, U, f_x, f_u, index_f, values_f, second_order):
        """`derivatives` by the compiled kernel `_compiled.barrier_derivatives` (quadric
        safety functions): the same blocks and entries, in the layout `_entry_layout`."""
        S, B = self._S, X.shape[0]
        index_f = np.asarray(index_f)
        layout = self._entry_layout(np.concatenate([np.any(f_x[:, S] != 0, axis=0), np.any(
            f_u[:, S] != 0, axis=0)], axis=1), index_f) if second_order else None
        g_x, g_u = np.empty((B, self.n, self.n)), np.empty((B, self.n, self.m))
        E = values_f.shape[1] if second_order else 0
        values = np.empty((B, E + (layout["out_ptr"][-1] if layout else 0)))
        values[:, :E] = values_f if second_order else 0.0
        empty = np.zeros(1, dtype=np.int64)
        barrier_derivatives(self.base.f(X, U), f_x, f_u, S, self._A_S, self._b_S, self._c,
                            self._group_of, BARRIERS.index(self.barrier), second_order,
                            *(layout[k] for k in LAYOUT) if layout else (empty,) * len(LAYOUT),
                            g_x, g_u, values)
        return (g_x, g_u) + ((layout["index"], values) if second_order else (None, None))

    def _entry_layout(self, touched, index_f) -> dict:
        """Where each barrier row's Hessian entries lie (`_entries` computes them in numpy),
        for the columns `touched` [s, nx + m] by the support's Jacobian rows and the base
        model's entries index_f [E, 3]; kept per (touched, index_f). As flat int64 arrays,
        by row r: R (its support rows, positions in S), cols (its (x, u) columns), the base
        entries on its rows (base_a: row in S, base_e: column of the base's values,
        base_pair: their (j <= k) pair of cols), out_ptr (its first pair), and the whole
        index [E + pairs, 3] in z = (x, w, u)."""
        key = (touched.tobytes(), index_f.tobytes())
        cache = self.__dict__.setdefault("_layouts", {})
        if key in cache:
            return cache[key]
        nx, S = self.nx, self._S
        parts = {k: [] for k in ("R", "cols", "base_a", "base_e", "base_pair")}
        ptr = {k: [0] for k in ("R_ptr", "cols_ptr", "base_ptr", "out_ptr")}
        index = [index_f]
        for r in range(self.q):
            R = self._row_support[r]
            on_R = np.flatnonzero(np.isin(index_f[:, 0], S[R]))
            cols = np.union1d(np.flatnonzero(touched[R].any(axis=0)), index_f[on_R, 1:].ravel())
            j, k = np.searchsorted(cols, index_f[on_R, 1]), np.searchsorted(cols, index_f[on_R, 2])
            c = len(cols)
            parts["R"].append(R)
            parts["cols"].append(cols)
            parts["base_a"].append(np.searchsorted(S, index_f[on_R, 0]))
            parts["base_e"].append(on_R)
            parts["base_pair"].append(j * c - j * (j - 1) // 2 + (k - j))
            for name, n_r in (("R_ptr", len(R)), ("cols_ptr", c), ("base_ptr", len(on_R)),
                              ("out_ptr", c * (c + 1) // 2)):
                ptr[name].append(ptr[name][-1] + n_r)
            jj, kk = np.triu_indices(c)
            index.append(np.stack([np.full_like(jj, nx + r), cols[jj], cols[kk]], axis=1))
        index = np.concatenate(index).astype(np.int64)
        index[:, 1:] += self.q * (index[:, 1:] >= nx)                # (x, u) -> (x, w, u)
        layout = {k: np.concatenate(v).astype(np.int64) for k, v in parts.items()}
        layout.update({k: np.array(v, dtype=np.int64) for k, v in ptr.items()}, index=index)
        cache[key] = layout
        return layout

    def jacobians(self, Z, U):
        return self.derivatives(Z, U, second_order=False)[:2]

    def hessian_entries(self, Z, U):
        return self.derivatives(Z, U)[2:]

    def _entries(self, f_x, f_u, index_f, values_f, beta_y, beta_yy):
        """The base model's entries on the x rows; on each barrier row
        beta_y . d2 f_S + J_S^T beta_yy J_S, J_S = d f_S / d(x, u) the rows of the
        support, dense over the (x, u) columns it touches (for balls around a
        position: the positions and velocities). w rows and columns stay zero:
        w+ does not depend on w. Indices are in z = (x, w, u)."""
        nx, q, S = self.nx, self.q, self._S
        J_S = np.concatenate([f_x[:, S], f_u[:, S]], axis=2)        # [B, s, nx + m]
        touched = np.any(J_S != 0, axis=0)                          # [s, nx + m]
        index, values = [index_f], [values_f]
        for r in range(q):
            # Row r depends on the states R of its own safety functions only (one robot's
            # position, say), and its entries on the (x, u) columns those rows touch.
            R = self._row_support[r]                                 # positions in S
            on_R = np.isin(index_f[:, 0], S[R])
            cols = np.union1d(np.flatnonzero(touched[R].any(axis=0)),
                              index_f[on_R, 1:].ravel())
            J_C = J_S[:, R][:, :, cols]                              # [B, r, c]
            local = np.stack([np.searchsorted(S[R], index_f[on_R, 0]),
                              np.searchsorted(cols, index_f[on_R, 1]),
                              np.searchsorted(cols, index_f[on_R, 2])], axis=1)
            H = contract_entries(local, values_f[:, on_R], beta_y[:, r][:, R], len(cols)) + \
                np.swapaxes(J_C, 1, 2) @ beta_yy[:, r][:, R][:, :, R] @ J_C   # [B, c, c]
            j, k = np.triu_indices(len(cols))
            index.append(np.stack([np.full_like(j, nx + r), cols[j], cols[k]], axis=1))
            values.append(H[:, j, k])
        index = np.concatenate(index).astype(np.int64)
        index[:, 1:] += q * (index[:, 1:] >= nx)                  # (x, u) -> (x, w, u)
        return index, np.concatenate(values, axis=1)


class LiftedCost(Cost):
    """A cost of x used on z = (x, w): derivatives padded with zeros for w."""

    def __init__(self, cost: Cost, q: int):
        self.cost, self.q = cost, q
        self.nx, self.m = cost.n, cost.m
        self.n = cost.n + q

    def running(self, Z, U):
        return self.cost.running(Z[:, : self.nx], U)

    def terminal(self, z):
        return self.cost.terminal(z[: self.nx])

    def running_derivatives(self, Z, U):
        l_x, l_u, l_xx, l_ux, l_uu = self.cost.running_derivatives(Z[:, : self.nx], U)
        B, q = Z.shape[0], self.q
        L_x = np.concatenate([l_x, np.zeros((B, q))], axis=1)
        if constant_rows(l_xx) and constant_rows(l_ux):    # a constant Hessian stays one
            L_xx = np.zeros((self.n, self.n))
            L_xx[: self.nx, : self.nx] = l_xx[0]
            L_ux = np.concatenate([l_ux[0], np.zeros((self.m, q))], axis=1)
            return (L_x, l_u, np.broadcast_to(L_xx, (B, self.n, self.n)),
                    np.broadcast_to(L_ux, (B, self.m, self.n)), l_uu)
        L_xx = np.zeros((B, self.n, self.n))
        L_xx[:, : self.nx, : self.nx] = l_xx
        L_ux = np.concatenate([l_ux, np.zeros((B, self.m, q))], axis=2)
        return L_x, l_u, L_xx, L_ux, l_uu

    def terminal_derivatives(self, z):
        l_x, l_xx = self.cost.terminal_derivatives(z[: self.nx])
        L_xx = np.zeros((self.n, self.n))
        L_xx[: self.nx, : self.nx] = l_xx
        return np.concatenate([l_x, np.zeros(self.q)]), L_xx


class BarrierStateCost(Cost):
    """d(w) = alpha ||w||^2 on every running step and alpha_f ||w_N||^2 at the end (eq. 17).

    nx: size of x; q: number of barrier states; m: number of controls.
    """

    def __init__(self, nx, q, m, alpha, alpha_f=None):
        alpha_f = alpha if alpha_f is None else alpha_f
        for name, v in (("alpha", alpha), ("alpha_f", alpha_f)):
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        self.nx, self.q, self.m, self.n = nx, q, m, nx + q
        self.alpha, self.alpha_f = float(alpha), float(alpha_f)

    def running(self, Z, U):
        W = Z[:, self.nx :]
        return self.alpha * np.einsum("bi,bi->b", W, W)

    def terminal(self, z):
        w = z[self.nx :]
        return self.alpha_f * float(w @ w)

    def running_derivatives(self, Z, U):
        B = Z.shape[0]
        l_x = np.zeros((B, self.n))
        l_x[:, self.nx :] = 2.0 * self.alpha * Z[:, self.nx :]
        l_xx = np.zeros((self.n, self.n))
        idx = np.arange(self.nx, self.n)
        l_xx[idx, idx] = 2.0 * self.alpha
        return (l_x, np.zeros((B, self.m)), np.broadcast_to(l_xx, (B, self.n, self.n)),
                np.broadcast_to(np.zeros((self.m, self.n)), (B, self.m, self.n)),
                np.broadcast_to(np.zeros((self.m, self.m)), (B, self.m, self.m)))

    def terminal_derivatives(self, z):
        l_x = np.zeros(self.n)
        l_x[self.nx :] = 2.0 * self.alpha_f * z[self.nx :]
        l_xx = np.zeros((self.n, self.n))
        idx = np.arange(self.nx, self.n)
        l_xx[idx, idx] = 2.0 * self.alpha_f
        return l_x, l_xx


_LEAVE_OUT: dict = {}


def _leave_out(p: int):
    """Index arrays of the h_l with l != i, [p, p-1], and with l != i, j for the pairs i != j
    in row order, [p (p-1), p-2] (each in increasing l, the order np.delete keeps)."""
    if p not in _LEAVE_OUT:
        one = np.array([[k for k in range(p) if k != i] for i in range(p)], dtype=np.int64)
        two = np.array([[k for k in range(p) if k not in (i, j)] for i in range(p)
                        for j in range(p) if i != j], dtype=np.int64).reshape(p * (p - 1), -1)
        _LEAVE_OUT[p] = (one, two)
    return _LEAVE_OUT[p]


def _groups(combine, p: int) -> list:
    """The groups of h_i that share a barrier state: [[0], [1], ...] for "each", [all] for
    "product", or the given lists (each index 0..p-1 exactly once)."""
    if isinstance(combine, str):
        if combine not in COMBINES:
            raise ValueError(f"combine must be one of {COMBINES} or a list of groups, got "
                             f"{combine!r}")
        return [[i] for i in range(p)] if combine == "each" else [list(range(p))]
    groups = [list(map(int, g)) for g in combine]
    if sorted(i for g in groups for i in g) != list(range(p)) or not all(groups):
        raise ValueError(f"combine groups must hold each of the {p} safety functions exactly "
                         f"once, got {combine!r}")
    return groups


def barrier_problem(dynamics: Dynamics, cost: Cost, safety, x0, x_eq, alpha, *,
                    barrier="log", combine="each", alpha_f=None):
    """(augmented dynamics, cost + d(w), z0) for `solve`; z0 checks that x0 is safe."""
    g = BarrierDynamics(dynamics, safety, x_eq, barrier, combine)
    total = LiftedCost(cost, g.q) + BarrierStateCost(g.nx, g.q, g.m, alpha, alpha_f)
    return g, total, g.lift(x0)
