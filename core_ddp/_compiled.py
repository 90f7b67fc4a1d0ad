"""The backward pass and the rollout compiled with numba (used when numba is installed).

`backward_compiled` is the same recursion as `core_ddp.backward.backward_pass`:
augmented Q matrix per step (products over the nonzeros of F_t only),
optional second-order term from the model's sparse `hessian_entries`,
control or state regularization, the lambda_min(Q_uu) > xi test by Cholesky
of Q_uu - xi I, gains from a Cholesky solve or, where the unconstrained step
leaves the box, from the projected-Newton box QP of `core_ddp.boxqp` (same
steps and result codes), value update with the unregularised blocks. numba
removes the per-call overhead of the ~35 small numpy / LAPACK calls a step
costs in Python.

`rollout_compiled` is `core_ddp.rollout.rollout` for models with a
`compiled_step`, barrier states included; `compile_generated` compiles a
generated model's step and derivatives (`core_ddp.codegen`). They have
explicit signatures, so numba compiles them (or loads them from its cache)
once; the step is passed as a first-class function, which keeps one cached
rollout kernel for every model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np


@numba.njit(cache=True)
def _cholesky(A, Lo):
    """Lower Cholesky factor of A into Lo; False when A is not positive definite."""
    m = A.shape[0]
    for j in range(m):
        s = A[j, j]
        for q in range(j):
            s -= Lo[j, q] * Lo[j, q]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        Lo[j, j] = d
        for i in range(j + 1, m):
            s = A[i, j]
            for q in range(j):
                s -= Lo[i, q] * Lo[j, q]
            Lo[i, j] = s / d
    return True


@numba.njit(cache=True)
def _solve_into(Lo, B, X):
    """X = -(Lo Lo^T)^{-1} B for B: [m, c]."""
    m, c = B.shape
    for col in range(c):
        for i in range(m):                 # forward: Lo y = b
            s = B[i, col]
            for q in range(i):
                s -= Lo[i, q] * X[q, col]
            X[i, col] = s / Lo[i, i]
        for i in range(m - 1, -1, -1):     # backward: Lo^T x = y
            s = X[i, col]
            for q in range(i + 1, m):
                s -= Lo[q, i] * X[q, col]
            X[i, col] = s / Lo[i, i]
        for i in range(m):
            X[i, col] = -X[i, col]


@numba.njit(cache=True)
def _free_factor(H, free, Lf):
    """Cholesky of H[free][:, free] into Lf[:nf, :nf]; returns (ok, nf)."""
    m = H.shape[0]
    nf = 0
    for i in range(m):
        if free[i]:
            nf += 1
    Hf = np.empty((nf, nf))
    a = 0
    for i in range(m):
        if free[i]:
            b = 0
            for j in range(m):
                if free[j]:
                    Hf[a, b] = H[i, j]
                    b += 1
            a += 1
    return _cholesky(Hf, Lf[:nf, :nf]), nf


@numba.njit(cache=True)
def _clamped(x, grad, lo, hi, out):
    m = x.shape[0]
    n_clamped = 0
    for i in range(m):
        out[i] = (x[i] <= lo[i] and grad[i] > 0.0) or (x[i] >= hi[i] and grad[i] < 0.0)
        if out[i]:
            n_clamped += 1
    return n_clamped


@numba.njit(cache=True)
def _refresh_free(H, clamped, old, free, Lf, force):
    """When the clamped set changed (or force): free = not clamped, re-factor the free block."""
    changed = force
    for i in range(clamped.shape[0]):
        if clamped[i] != old[i]:
            changed = True
    if not changed:
        return True
    any_free = False
    for i in range(clamped.shape[0]):
        free[i] = not clamped[i]
        any_free = any_free or free[i]
    return _free_factor(H, free, Lf)[0] if any_free else True


@numba.njit(cache=True)
def box_qp_compiled(H, g, lo, hi, x0, max_iter, tol_grad, tol_rel, step_factor, min_step,
                    armijo, x, free, Lf):
    """`core_ddp.boxqp.box_qp` in numba: fills x, free and the factor Lf of the free block;
    returns the result code (see boxqp.RESULT_MESSAGES)."""
    m = g.shape[0]
    for i in range(m):
        x[i] = min(max(x0[i], lo[i]), hi[i])
    value = x @ g + 0.5 * (x @ (H @ x))
    clamped = np.zeros(m, dtype=np.bool_)
    old = np.zeros(m, dtype=np.bool_)
    search = np.empty(m)
    cand = np.empty(m)
    rhs = np.empty((m, 1))
    sol = np.empty((m, 1))
    result = 1
    first = True
    for _ in range(max_iter):
        grad = g + H @ x
        nc = _clamped(x, grad, lo, hi, clamped)
        if nc == m:
            result = 5
            break
        if not _refresh_free(H, clamped, old, free, Lf, first):
            return -1
        nf = m - nc
        first = False
        for i in range(m):
            old[i] = clamped[i]
        gn = 0.0
        for i in range(m):
            if free[i]:
                gn += grad[i] * grad[i]
        if math.sqrt(gn) < tol_grad:
            result = 4
            break
        xc = np.zeros(m)
        for i in range(m):
            if clamped[i]:
                xc[i] = x[i]
        gc = g + H @ xc
        a = 0
        for i in range(m):
            if free[i]:
                rhs[a, 0] = gc[i]
                a += 1
        _solve_into(Lf[:nf, :nf], rhs[:nf], sol[:nf])        # sol = -Hff^-1 gc_free
        a = 0
        for i in range(m):
            if free[i]:
                search[i] = sol[a, 0] - x[i]
                a += 1
            else:
                search[i] = 0.0
        sdotg = search @ grad
        if sdotg >= 0.0:
            result = 0
            break
        step = 1.0
        while True:
            for i in range(m):
                cand[i] = min(max(x[i] + step * search[i], lo[i]), hi[i])
            vc = cand @ g + 0.5 * (cand @ (H @ cand))
            if (vc - value) / (step * sdotg) > armijo:
                break
            step *= step_factor
            if step < min_step:
                return 2
        improvement = value - vc
        for i in range(m):
            x[i] = cand[i]
        value = vc
        if improvement < tol_rel * abs(value):
            result = 3
            break
    grad = g + H @ x        # the factor must describe the free set at the returned x
    _clamped(x, grad, lo, hi, clamped)
    if not _refresh_free(H, clamped, old, free, Lf, False):
        return -1
    return result


@numba.njit(cache=True)
def _q_matrix(Lt, Ft, V, W, Z, rows, cols, vals):
    """Z = L_t + F_t^T Vbar F_t (the augmented Q matrix), using only F_t's nonzeros.

    Lt, Z: [p, p]; Ft: [a, p]; V: [a, a] symmetric; W: [a, p] and rows, cols,
    vals: [a * p] scratch. F_t (1, f_x, f_u) is mostly zeros for most models.
    """
    a, p = Ft.shape
    nnz = 0
    for r in range(a):
        for c in range(p):
            if Ft[r, c] != 0.0:
                rows[nnz], cols[nnz], vals[nnz] = r, c, Ft[r, c]
                nnz += 1
    W[:, :] = 0.0
    for e in range(nnz):                   # W = V F_t
        r, c, v = rows[e], cols[e], vals[e]
        for i in range(a):
            W[i, c] += V[r, i] * v
    Z[:, :] = Lt
    for e in range(nnz):                   # Z += F_t^T W
        r, c, v = rows[e], cols[e], vals[e]
        for j in range(p):
            Z[c, j] += v * W[r, j]


@numba.njit(cache=True)
def backward_compiled(L, F, T_index, T_values, Vx_N, Vxx_N, mu, state_reg, xi, second_order, K, k,
                      Quu_store, has_bounds, lower, upper, U, k_warm, qp):
    """Returns (ok, failed_at, dV1, dV2); fills K [N, m, n], k [N, m], Quu_store [N, m, m].

    has_bounds: lower, upper, U, k_warm are [N, m] (absolute limits, nominal
    controls, box-QP warm start); qp: (max_iter, tol_grad, tol_rel,
    step_factor, min_step, armijo).
    """
    N, p, _ = L.shape
    n = F.shape[1] - 1
    m = p - 1 - n
    a = 1 + n
    V = np.zeros((a, a))
    for i in range(n):
        V[0, 1 + i] = Vx_N[i]
        V[1 + i, 0] = Vx_N[i]
        for j in range(n):
            V[1 + i, 1 + j] = Vxx_N[i, j]
    Z = np.empty((p, p))
    Wq = np.empty((a, p))
    rows = np.empty(a * p, dtype=np.int64)
    cols = np.empty(a * p, dtype=np.int64)
    vals = np.empty(a * p)
    Quu = np.empty((m, m))
    Qur = np.empty((m, a))
    Lo = np.zeros((m, m))
    A = np.empty((m, m))
    G = np.empty((m, a))
    Wv = np.empty((m, a))
    xq = np.empty(m)
    gq = np.empty(m)
    free = np.ones(m, dtype=np.bool_)
    Lf = np.zeros((m, m))
    lo = np.empty(m)
    hi = np.empty(m)
    rows_k = np.empty((m, n))
    Kf = np.empty((m, n))
    dV1 = 0.0
    dV2 = 0.0
    for t in range(N - 1, -1, -1):
        Ft = F[t]
        _q_matrix(L[t], Ft, V, Wq, Z, rows, cols, vals)
        if second_order:   # sum_i V'_x,i d2 f_i from the model's hessian_entries
            for e in range(T_index.shape[0]):
                v = V[0, 1 + T_index[e, 0]] * T_values[t, e]
                j, q = 1 + T_index[e, 1], 1 + T_index[e, 2]
                Z[j, q] += v
                if j != q:
                    Z[q, j] += v
        for i in range(m):
            for j in range(m):
                Quu[i, j] = Z[a + i, a + j]
            for j in range(a):
                Qur[i, j] = Z[a + i, j]
        if mu != 0.0:
            if state_reg:      # eqs. 21-22: f_u^T (V'_xx + mu I) [f_x, f_u]
                for i in range(m):
                    for j in range(1, p):
                        s = 0.0
                        for r in range(1, a):
                            s += Ft[r, a + i] * Ft[r, j]
                        if j >= a:
                            Quu[i, j - a] += mu * s
                        else:
                            Qur[i, j] += mu * s
            else:              # eq. 20
                for i in range(m):
                    Quu[i, i] += mu
        for i in range(m):
            for j in range(m):
                A[i, j] = Quu[i, j]
            A[i, i] -= xi
        if not _cholesky(A, Lo):
            return False, t, 0.0, 0.0
        Quu_store[t] = Quu
        if not _cholesky(Quu, Lo):
            return False, t, 0.0, 0.0
        _solve_into(Lo, Qur, G)
        if has_bounds:
            inside = True
            for i in range(m):
                ui = U[t, i] + G[i, 0]
                if ui < lower[t, i] or ui > upper[t, i]:
                    inside = False
            if not inside:
                for i in range(m):
                    lo[i] = lower[t, i] - U[t, i]
                    hi[i] = upper[t, i] - U[t, i]
                    gq[i] = Z[a + i, 0]
                code = box_qp_compiled(Quu, gq, lo, hi, k_warm[t], int(qp[0]),
                                       qp[1], qp[2], qp[3], qp[4], qp[5], xq, free, Lf)
                if code < 1:
                    return False, t, 0.0, 0.0
                G[:, :] = 0.0
                nf = 0
                for i in range(m):
                    G[i, 0] = xq[i]
                    if free[i] and code != 5:
                        for j in range(n):
                            rows_k[nf, j] = Qur[i, 1 + j]
                        nf += 1
                if nf > 0:
                    _solve_into(Lf[:nf, :nf], rows_k[:nf], Kf[:nf])
                    r = 0
                    for i in range(m):
                        if free[i]:
                            for j in range(n):
                                G[i, 1 + j] = Kf[r, j]
                            r += 1
        for i in range(m):
            k[t, i] = G[i, 0]
            for j in range(n):
                K[t, i, j] = G[i, 1 + j]
        # Value update with the unregularised blocks (Tassa et al. 2014, eq. 11):
        # Vbar = Z_top + G^T (Z_uu G + Z_u) + Z_u^T G, and the expected reduction terms.
        for i in range(m):
            for j in range(a):
                s = Z[a + i, j]
                for q in range(m):
                    s += Z[a + i, a + q] * G[q, j]
                Wv[i, j] = s
        for i in range(m):
            dV1 += G[i, 0] * Z[a + i, 0]
            dV2 += 0.5 * G[i, 0] * (Wv[i, 0] - Z[a + i, 0])
        for i in range(a):
            for j in range(i, a):
                s = Z[i, j]
                for q in range(m):
                    s += G[q, i] * Wv[q, j] + Z[a + q, i] * G[q, j]
                V[i, j] = s
        for i in range(a):
            for j in range(i):
                V[i, j] = V[j, i]      # V is symmetric: G^T Z_uu G + G^T Z_u + Z_u^T G
        V[0, 0] = 0.0
    return True, -1, dV1, dV2


# ---- generated models and the rollout ------------------------------------------------------
_V = numba.types.float64[::1]
_M = numba.types.float64[:, ::1]
_T3 = numba.types.float64[:, :, ::1]
_BOOL = numba.types.boolean
STEP_SIGNATURE = numba.types.void(_V, _V, _V, numba.float64, _V)   # step(x, u, p, t, out)
DERIVATIVES_SIGNATURE = numba.types.void(_M, _M, _V, _V, _T3, _T3, _M)


@dataclass(frozen=True)
class Kernels:
    """A generated model's functions compiled: step(x, u, p, t, out) and
    derivatives(X, U, P, T, f_x, f_u, values) (see `core_ddp.codegen`)."""

    step: object
    derivatives: object


_kernels: dict = {}


def compile_generated(code) -> Kernels:
    """The compiled kernels of a `core_ddp.generated.Code` (compiled, or loaded from numba's
    cache beside the generated module, once per process)."""
    if code.key not in _kernels:
        _kernels[code.key] = Kernels(_jit(code.step, STEP_SIGNATURE),
                                     _jit(code.derivatives_loop, DERIVATIVES_SIGNATURE))
    return _kernels[code.key]


def _jit(func, signature):
    """func compiled for `signature`, with numpy's float semantics (1/0 is inf, not an
    exception); without numba's cache where it has no source file."""
    try:
        return numba.njit(signature, cache=True, error_model="numpy")(func)
    except RuntimeError as exc:
        if "no locator available" not in str(exc):
            raise
        return numba.njit(signature, error_model="numpy")(func)


@numba.njit(numba.types.Tuple((_M, _M, _BOOL))(
    numba.types.FunctionType(STEP_SIGNATURE), _V, numba.float64, numba.float64, _V, _M, _T3,
    _M, _M, _M, _BOOL, _BOOL, numba.int64, _T3, _M, _V, numba.int64, _BOOL, _V), cache=True)
def rollout_compiled(step, p, t0, t_step, x0, U_ff, K, X_bar, lower, upper, feedback, bounded,
                     nx, A, b, c, barrier, product, beta_eq):
    """`core_ddp.rollout.rollout` for a model with a compiled step.

    u_t = U_ff_t + K_t (x_t - X_bar_t) (eq. 19; feedback only if `feedback`),
    clipped into [lower_t, upper_t] if `bounded`; x_{t+1} = step(x_t, u_t) at
    time t0 + t t_step on the first nx states. Barrier states (eq. 16), when A:
    [p, nx, nx] has p > 0: h_i = y^T A_i y + b_i . y + c_i at y = x_{t+1},
    w = B(h) - beta_eq per h_i or on prod h_i, B coded 0 log, 1 inverse, 2
    log-ratio (`barrier.BARRIERS`). Stops at the first non-finite or unsafe
    state (the rest stays NaN) and returns (X [N+1, n], U [N, m], all finite).
    """
    N, m = U_ff.shape
    n = x0.shape[0]
    n_h = A.shape[0]
    X = np.full((N + 1, n), np.nan)
    U = np.full((N, m), np.nan)
    X[0] = x0
    h = np.empty(max(n_h, 1))
    for t in range(N):
        x, u, y = X[t], U[t], X[t + 1]
        for i in range(m):
            v = U_ff[t, i]
            if feedback:
                for j in range(n):
                    v += K[t, i, j] * (x[j] - X_bar[t, j])
            if bounded:
                v = min(max(v, lower[t, i]), upper[t, i])
            u[i] = v
        step(x[:nx], u, p, t0 + t * t_step, y[:nx])
        for j in range(nx):
            if not math.isfinite(y[j]):
                return X, U, False
        if n_h == 0:
            continue
        for i in range(n_h):
            s = c[i]
            for j in range(nx):
                s += b[i, j] * y[j]
                for q in range(nx):
                    s += A[i, j, q] * y[j] * y[q]
            if not s > 0.0:
                y[nx:] = np.nan
                return X, U, False
            h[i] = s
        if product:
            H = 1.0
            for i in range(n_h):
                H *= h[i]
            h[0] = H
        for i in range(n - nx):
            H = h[i]
            if barrier == 0:
                w = -math.log(H)
            elif barrier == 1:
                w = 1.0 / H
            else:
                w = math.log1p(1.0 / H)
            y[nx + i] = w - beta_eq[i]
    return X, U, True
