"""The backward pass and the rollout compiled with numba (used when numba is installed).

`backward_compiled` is the same recursion as `core_ddp.backward.backward_pass`,
read from the derivative blocks (products over the nonzeros of f_x, f_u only),
optional second-order term from the model's sparse `hessian_entries`,
control or state regularization, the lambda_min(Q_uu) > xi test by Cholesky
of Q_uu - xi I, gains from a Cholesky solve or, where the unconstrained step
leaves the box, from the projected-Newton box QP of `core_ddp.boxqp` (same
steps and result codes), value update with the unregularised blocks. numba
removes the per-call overhead of the ~35 small numpy / LAPACK calls a step
costs in Python.

`rollout_compiled` is `core_ddp.rollout.rollout` for models with a
`compiled_step`; `compile_generated` compiles a generated model's step and
derivatives (`core_ddp.codegen`). They have explicit signatures, so numba
compiles them (or loads them from its cache) once; the step (a C callback) and
the Q-block kernel are passed by their addresses and called there (`_call_step`,
`_call_q`), which keeps one cached rollout kernel for every model. (Passed as
numba's first-class functions instead, each call's unboxing looked the address
up in Python again: about 6 us a call, a third of a 100-step rollout.) Every
kernel has numpy's float semantics (error_model "numpy": no test for a zero
divisor at each division, which also kept the loops from vectorising; the
backward pass of 100 quadrotor steps 128 -> 111 us).
Composite models build their step from their parts' steps: `stacked_step` (M
copies side by side) and `barrier_step` (a model's step followed by its barrier
states, with the safety kernels `quadric_h` and `concat_h`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numba
import numpy as np
from llvmlite import ir
from numba.extending import intrinsic

from ._qkernel import NONE as NO_KERNEL  # noqa: F401 - for core_ddp.backward
from ._qkernel import SIGNATURE as Q_KERNEL_SIGNATURE
from ._qkernel import kernel as kernel_of_pattern  # noqa: F401 - for core_ddp.backward
from .options import BoxQPOptions, Options

# ---- what crosses into numba ----------------------------------------------------------------
# The solver's settings enter the compiled backward pass as one float array, by these
# indices (`backward_settings`); the rollout's as another (`rollout_settings`). Nothing else
# is packed: the arrays keep their names.
BACKWARD_SETTINGS = ("mu", "xi", "state_regularization", "second_order") + tuple(
    f"boxqp_{f.name}" for f in fields(BoxQPOptions))
(MU, XI, STATE_REG, SECOND_ORDER, QP_MAX_ITER, QP_TOL_GRAD, QP_TOL_REL, QP_STEP_FACTOR,
 QP_MIN_STEP, QP_ARMIJO) = range(len(BACKWARD_SETTINGS))
ROLLOUT_SETTINGS = ("t0", "t_step")
R_T0, R_T_STEP = range(len(ROLLOUT_SETTINGS))


def backward_settings(mu: float, options: Options, second_order: bool) -> np.ndarray:
    """[len(BACKWARD_SETTINGS)] the settings of one backward pass, in that order."""
    q = options.boxqp
    return np.array([mu, options.xi, options.regularization == "state", second_order,
                     q.max_iter, q.tol_grad, q.tol_rel, q.step_factor, q.min_step, q.armijo],
                    dtype=float)


def rollout_settings(t0: float, t_step: float) -> np.ndarray:
    """[len(ROLLOUT_SETTINGS)]: the time of step k is t0 + k t_step."""
    return np.array([t0, t_step], dtype=float)


def _call_at(address_and_args, signature):
    """(its typing, its code) for an intrinsic that calls the C function at an address (an
    intp) with `signature`'s arguments, passed as numba holds them (the C callback of a
    cfunc of that signature takes them so)."""
    def codegen(context, builder, sig, args):
        fn = ir.FunctionType(ir.VoidType(), [context.get_value_type(a) for a in signature.args])
        builder.call(builder.inttoptr(args[0], fn.as_pointer()), args[1:])
        return context.get_dummy_value()
    return numba.types.void(*address_and_args), codegen


@intrinsic
def _call_q(typingctx, address, lx, lu, lxx, lux, luu, fx, fu, Vx, Vxx, Qz, Qzz):
    """The Q-block kernel at `address` (`core_ddp._qkernel`) on the blocks' addresses."""
    return _call_at((address, lx, lu, lxx, lux, luu, fx, fu, Vx, Vxx, Qz, Qzz),
                    Q_KERNEL_SIGNATURE)


@numba.njit(cache=True, error_model="numpy")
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


@numba.njit(cache=True, error_model="numpy")
def _solve_rows(Lo, B, X):
    """X = -(Lo Lo^T)^{-1} B for B: [m, c], row by row (the inner loops run along the c
    columns: the gains [k, K] have 1 + n)."""
    m, c = B.shape
    for i in range(m):                     # forward: Lo Y = B
        for j in range(c):
            X[i, j] = B[i, j]
        for q in range(i):
            v = Lo[i, q]
            for j in range(c):
                X[i, j] -= v * X[q, j]
        d = Lo[i, i]
        for j in range(c):
            X[i, j] /= d
    for i in range(m - 1, -1, -1):         # backward: Lo^T X = Y
        for q in range(i + 1, m):
            v = Lo[q, i]
            for j in range(c):
                X[i, j] -= v * X[q, j]
        d = Lo[i, i]
        for j in range(c):
            X[i, j] /= d
    for i in range(m):
        for j in range(c):
            X[i, j] = -X[i, j]


@numba.njit(cache=True, error_model="numpy")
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


@numba.njit(cache=True, error_model="numpy")
def _clamped(x, grad, lo, hi, out):
    m = x.shape[0]
    n_clamped = 0
    for i in range(m):
        out[i] = (x[i] <= lo[i] and grad[i] > 0.0) or (x[i] >= hi[i] and grad[i] < 0.0)
        if out[i]:
            n_clamped += 1
    return n_clamped


@numba.njit(cache=True, error_model="numpy")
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


@numba.njit(cache=True, error_model="numpy")
def _box_active_set(H, g, lo, hi, guess, x, free, Lf, rounds):
    """The active set `guess` suggests (coordinates at or beyond a bound clamped there), then
    up to `rounds` corrections (clamp what the solution violates, free what is clamped
    against its gradient): fills x, free and the factor Lf of the free block; returns the
    result code 4 (or 5: all clamped) when x satisfies the optimality conditions of the
    box QP (H positive definite), else 0 (`boxqp.box_qp_batched` in numpy)."""
    m = g.shape[0]
    at_lo = np.empty(m, dtype=np.bool_)
    at_hi = np.empty(m, dtype=np.bool_)
    rhs = np.empty((m, 1))
    sol = np.empty((m, 1))
    for i in range(m):
        at_lo[i] = guess[i] <= lo[i]
        at_hi[i] = guess[i] >= hi[i]
    for _ in range(rounds + 1):
        nf = 0
        for i in range(m):
            free[i] = not (at_lo[i] or at_hi[i])
            x[i] = lo[i] if at_lo[i] else (hi[i] if at_hi[i] else 0.0)
            if free[i]:
                nf += 1
        if nf > 0:
            ok, _ = _free_factor(H, free, Lf)
            if not ok:
                return 0
            a = 0
            for i in range(m):
                if free[i]:
                    s = g[i]
                    for j in range(m):
                        if not free[j]:
                            s += H[i, j] * x[j]
                    rhs[a, 0] = s
                    a += 1
            _solve_rows(Lf[:nf, :nf], rhs[:nf], sol[:nf])
            a = 0
            for i in range(m):
                if free[i]:
                    x[i] = sol[a, 0]
                    a += 1
        optimal = True
        for i in range(m):
            grad = g[i]
            for j in range(m):
                grad += H[i, j] * x[j]
            if free[i]:
                if x[i] < lo[i]:
                    at_lo[i], optimal = True, False
                elif x[i] > hi[i]:
                    at_hi[i], optimal = True, False
            elif (at_lo[i] and grad < 0.0) or (at_hi[i] and grad > 0.0):
                at_lo[i], at_hi[i], optimal = False, False, False
        if optimal:
            return 4 if nf > 0 else 5
    return 0


@numba.njit(cache=True, error_model="numpy")
def box_qp_compiled(H, g, lo, hi, x0, settings, x, free, Lf):
    """`core_ddp.boxqp.box_qp` in numba: fills x, free and the factor Lf of the free block;
    returns the result code (see boxqp.RESULT_MESSAGES). settings: BACKWARD_SETTINGS."""
    max_iter, tol_grad, tol_rel = int(settings[QP_MAX_ITER]), settings[QP_TOL_GRAD], \
        settings[QP_TOL_REL]
    step_factor, min_step, armijo = settings[QP_STEP_FACTOR], settings[QP_MIN_STEP], \
        settings[QP_ARMIJO]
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
        _solve_rows(Lf[:nf, :nf], rhs[:nf], sol[:nf])        # sol = -Hff^-1 gc_free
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


@numba.njit(cache=True, error_model="numpy")
def _q_blocks(lx, lu, lxx, lux, luu, fx, fu, Vx, Vxx, Qz, Qzz, M, Mt, J):
    """The Q-function of one step from the blocks, over z = (x, u) (p = n + m):
    Qz [p] = l_z + J^T V'_x, Qzz [p, p] = l_zz + J^T V'_xx J with J = [f_x, f_u], using
    only J's nonzeros (J [n, p] scratch; M [n, p] = V'_xx J, built as Mt [p, n] from rows
    of the symmetric V'_xx); every loop that carries the flops runs along a contiguous
    row. Qzz full: its upper triangle summed, the lower the mirror (Qzz is symmetric)."""
    n, m = fu.shape
    p = n + m
    for r in range(n):
        for c in range(n):
            J[r, c] = fx[r, c]
        for c in range(m):
            J[r, n + c] = fu[r, c]
    Mt[:, :] = 0.0
    for r in range(n):                     # Mt[c] = sum_r J[r, c] V'_xx[r]
        for c in range(p):
            v = J[r, c]
            if v != 0.0:
                for i in range(n):
                    Mt[c, i] += v * Vxx[r, i]
    for r in range(n):
        for c in range(p):
            M[r, c] = Mt[c, r]
    for a in range(n):                     # Qzz = l_zz, Qz = l_z
        Qz[a] = lx[a]
        for b in range(n):
            Qzz[a, b] = lxx[a, b]
        for b in range(m):
            Qzz[a, n + b] = lux[b, a]
    for a in range(m):
        Qz[n + a] = lu[a]
        for b in range(n):
            Qzz[n + a, b] = lux[a, b]
        for b in range(m):
            Qzz[n + a, n + b] = luu[a, b]
    for r in range(n):                     # Qz += J^T V'_x, Qzz[c, c:] += J[r, c] M[r, c:]
        for c in range(p):
            v = J[r, c]
            if v != 0.0:
                Qz[c] += v * Vx[r]
                for b in range(c, p):
                    Qzz[c, b] += v * M[r, b]
    for c in range(p):                     # the lower triangle: the upper's mirror
        for b in range(c):
            Qzz[c, b] = Qzz[b, c]


_A1, _A2, _A3 = (numba.types.Array(numba.float64, d, "A") for d in (1, 2, 3))
_R1, _R2, _R3 = (numba.types.Array(numba.float64, d, "A", readonly=True) for d in (1, 2, 3))
_I2 = numba.types.Array(numba.int64, 2, "A", readonly=True)
BACKWARD_SIGNATURE = numba.types.Tuple((numba.boolean, numba.int64, numba.float64, numba.float64,
                                        _A3, _A2, _A3))(
    _R2, _R2, _R3, _R3, _R3, _R3, _R3, _I2, _R2, _R1, _R2, _R1, _R3, numba.intp,
    numba.boolean)


@numba.njit(cache=True, error_model="numpy")
def _steps_c2(a):
    """Whether each a[t] of a [N, k] array is contiguous (a kernel reads it by address)."""
    return a.shape[1] <= 1 or a.strides[1] == 8


@numba.njit(cache=True, error_model="numpy")
def _steps_c3(a):
    """Whether each a[t] of a [N, r, c] array is C-contiguous."""
    return (a.shape[2] <= 1 or a.strides[2] == 8) and (a.shape[1] <= 1
                                                       or a.strides[1] == 8 * a.shape[2])


def _cached(name: str) -> bool:
    """Whether numba's cache holds `name` of this module for its present source: numba's
    own test, an index whose stamp is the sha256 of the source file (numba >= 0.57; a
    touched but unchanged file is still cached). An index of this module that cannot be
    read is removed on the way: numba would stop the import on it, and it is only a cache."""
    import hashlib
    import pickle
    from pathlib import Path
    here = Path(__file__)
    folder = Path(numba.config.CACHE_DIR) if numba.config.CACHE_DIR else here.parent / "__pycache__"
    stamp = hashlib.sha256(here.read_bytes()).digest()
    fresh = False
    for index in folder.rglob(f"{here.stem}.*.nbi") if folder.is_dir() else ():
        try:
            with open(index, "rb") as f:
                pickle.load(f)                              # numba's version
                same = pickle.loads(f.read())[0] == stamp
        except Exception:       # damaged (or another numba's format): rebuilt by numba
            try:
                index.unlink()
            except OSError:
                pass
            continue
        fresh = fresh or (same and index.name.startswith(f"{here.stem}.{name}-"))
    return fresh


FIRST_COMPILE = not _cached("backward_compiled")   # a fresh machine (or a changed source)
if FIRST_COMPILE:
    import sys
    import time
    print("core_ddp: compiling the solver's kernels for this machine, once (well under a "
          "minute; later imports load them from numba's cache)", file=sys.stderr, flush=True)
    _t0 = time.perf_counter()


@numba.njit(BACKWARD_SIGNATURE, cache=True, error_model="numpy")
def backward_compiled(l_x, l_u, l_xx, l_ux, l_uu, f_x, f_u, T_index, T_values, Vx_N, Vxx_N,
                      settings, box, q_kernel, has_kernel):
    """Returns (ok, failed_at, dV1, dV2, K [N, m, n], k [N, m], Q_uu [N, m, m]).

    The blocks are those of `core_ddp.backward.Expansion` (any strides: broadcast views
    of a constant Hessian work); settings: BACKWARD_SETTINGS (`backward_settings`); box:
    [4, N, m] the absolute limits lower, upper, the nominal controls U and the box QP's
    warm start, or [4, 0, m] without limits. q_kernel: the address of the model's Q-block
    kernel (`core_ddp._qkernel`), used when has_kernel and every step's blocks are C-contiguous
    (else `_q_blocks`, the same sums).
    """
    mu, xi = settings[MU], settings[XI]
    state_reg, second_order = settings[STATE_REG] != 0.0, settings[SECOND_ORDER] != 0.0
    has_bounds = box.shape[1] > 0
    lower, upper, U, k_warm = box[0], box[1], box[2], box[3]
    N, n, m = f_u.shape
    p = n + m
    K = np.empty((N, m, n))
    k = np.empty((N, m))
    Quu_store = np.empty((N, m, m))
    Vx = Vx_N.copy()
    Vxx = Vxx_N.copy()
    Qz = np.empty(p)
    Qzz = np.empty((p, p))
    M = np.empty((n, p))
    Mt = np.empty((p, n))
    Jt = np.empty((n, p))
    Quu = np.empty((m, m))
    Qur = np.empty((m, 1 + n))        # [Q_u, Q_ux]
    Lo = np.zeros((m, m))
    A = np.empty((m, m))
    G = np.empty((m, 1 + n))          # [k, K]
    W = np.empty((m, 1 + n))          # Q_uu G + [Q_u, Q_ux], unregularised
    xq = np.empty(m)
    gq = np.empty(m)
    free = np.ones(m, dtype=np.bool_)
    Lf = np.zeros((m, m))
    lo = np.empty(m)
    hi = np.empty(m)
    rows_k = np.empty((m, n))
    Kf = np.empty((m, n))
    guess = np.empty(m)
    dV1 = 0.0
    dV2 = 0.0
    by_kernel = has_kernel and _steps_c2(l_x) and _steps_c2(l_u) and _steps_c3(l_xx) and \
        _steps_c3(l_ux) and _steps_c3(l_uu) and _steps_c3(f_x) and _steps_c3(f_u)
    for t in range(N - 1, -1, -1):
        fx, fu = f_x[t], f_u[t]
        if by_kernel:      # Qz, Qzz as below, from straight-line code for J's pattern
            _call_q(q_kernel, l_x[t].ctypes.data, l_u[t].ctypes.data, l_xx[t].ctypes.data,
                    l_ux[t].ctypes.data, l_uu[t].ctypes.data, fx.ctypes.data, fu.ctypes.data,
                    Vx.ctypes.data, Vxx.ctypes.data, Qz.ctypes.data, Qzz.ctypes.data)
        else:
            _q_blocks(l_x[t], l_u[t], l_xx[t], l_ux[t], l_uu[t], fx, fu, Vx, Vxx, Qz, Qzz, M,
                      Mt, Jt)
        if second_order:   # sum_i V'_x,i d2 f_i from the model's hessian_entries
            for e in range(T_index.shape[0]):
                v = Vx[T_index[e, 0]] * T_values[t, e]
                a, b = T_index[e, 1], T_index[e, 2]
                Qzz[a, b] += v
                if a != b:
                    Qzz[b, a] += v
        for i in range(m):
            Qur[i, 0] = Qz[n + i]
            for j in range(n):
                Qur[i, 1 + j] = Qzz[n + i, j]
            for j in range(m):
                Quu[i, j] = Qzz[n + i, n + j]
        if mu != 0.0:
            if state_reg:      # mu I on V'_xx: f_u^T (V'_xx + mu I) [f_x, f_u], eqs. 21-22
                for i in range(m):
                    for j in range(p):
                        s = 0.0
                        for r in range(n):
                            s += fu[r, i] * (fx[r, j] if j < n else fu[r, j - n])
                        if j >= n:
                            Quu[i, j - n] += mu * s
                        else:
                            Qur[i, 1 + j] += mu * s
            else:              # mu I on Q_uu, eq. 20
                for i in range(m):
                    Quu[i, i] += mu
        for i in range(m):
            for j in range(m):
                A[i, j] = Quu[i, j]
            A[i, i] -= xi
        if not _cholesky(A, Lo):
            return False, t, 0.0, 0.0, K, k, Quu_store
        Quu_store[t] = Quu
        if not _cholesky(Quu, Lo):
            return False, t, 0.0, 0.0, K, k, Quu_store
        _solve_rows(Lo, Qur, G)
        exact = mu == 0.0          # G = -Q_uu^-1 [Q_u, Q_ux] of the unregularised Q_uu
        if has_bounds:
            inside = True
            for i in range(m):
                ui = U[t, i] + G[i, 0]
                if ui < lower[t, i] or ui > upper[t, i]:
                    inside = False
            if not inside:
                exact = False
                for i in range(m):
                    lo[i] = lower[t, i] - U[t, i]
                    hi[i] = upper[t, i] - U[t, i]
                    gq[i] = Qz[n + i]
                for i in range(m):
                    guess[i] = G[i, 0]             # the unconstrained step, then the warm start
                code = _box_active_set(Quu, gq, lo, hi, guess, xq, free, Lf, 3)
                if code == 0:
                    code = _box_active_set(Quu, gq, lo, hi, k_warm[t], xq, free, Lf, 3)
                if code == 0:
                    code = box_qp_compiled(Quu, gq, lo, hi, k_warm[t], settings, xq, free, Lf)
                if code < 1:
                    return False, t, 0.0, 0.0, K, k, Quu_store
                G[:, :] = 0.0
                nf = 0
                for i in range(m):
                    G[i, 0] = xq[i]
                    if free[i] and code != 5:
                        for j in range(n):
                            rows_k[nf, j] = Qur[i, 1 + j]
                        nf += 1
                if nf > 0:
                    _solve_rows(Lf[:nf, :nf], rows_k[:nf], Kf[:nf])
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
        if exact:   # the general update below reduces to the Schur complement:
            # V_x = Q_x + Q_ux^T k, V_xx = Q_xx + Q_ux^T K, dV = (k^T Q_u, k^T Q_uu k / 2)
            for i in range(m):
                s = 0.0
                for q in range(m):
                    s += Qzz[n + i, n + q] * G[q, 0]
                dV1 += G[i, 0] * Qz[n + i]
                dV2 += 0.5 * G[i, 0] * s
            for a in range(n):
                Vx[a] = Qz[a]
                for b in range(n):
                    Vxx[a, b] = Qzz[a, b]
            for i in range(m):             # row by row: the inner loops run along rows
                g = G[i, 0]
                for a in range(n):
                    q = Qzz[n + i, a]
                    Vx[a] += q * g
                    for b in range(n):
                        Vxx[a, b] += q * G[i, 1 + b]
            for a in range(n):             # symmetric to the last bit
                for b in range(a):
                    v = 0.5 * (Vxx[a, b] + Vxx[b, a])
                    Vxx[a, b] = v
                    Vxx[b, a] = v
            continue
        # Value update with the unregularised blocks (Tassa, Erez and Todorov 2012, II-F):
        # V_x = Q_x + K^T Q_uu k + K^T Q_u + Q_ux^T k,
        # V_xx = Q_xx + K^T Q_uu K + K^T Q_ux + Q_ux^T K.
        # Row by row, so that the inner loops run along rows; each entry's sum is taken in
        # the same order (q, then i ascending) as written entry by entry.
        for i in range(m):                 # W = Q_uu [k, K] + [Q_u, Q_ux]
            W[i, 0] = Qz[n + i]
            for j in range(n):
                W[i, 1 + j] = Qzz[n + i, j]
            for q in range(m):
                c = Qzz[n + i, n + q]
                for j in range(1 + n):
                    W[i, j] += c * G[q, j]
            dV1 += G[i, 0] * Qz[n + i]
            dV2 += 0.5 * G[i, 0] * (W[i, 0] - Qz[n + i])
        for a in range(n):
            Vx[a] = Qz[a]
            for b in range(a, n):
                Vxx[a, b] = Qzz[a, b]
        for i in range(m):
            for a in range(n):
                Ka, Qa = G[i, 1 + a], Qzz[n + i, a]
                Vx[a] += Ka * W[i, 0] + Qa * G[i, 0]
                for b in range(a, n):
                    Vxx[a, b] += Ka * W[i, 1 + b] + Qa * G[i, 1 + b]
        for a in range(n):
            for b in range(a + 1, n):
                Vxx[b, a] = Vxx[a, b]
    return True, -1, dV1, dV2, K, k, Quu_store


# ---- generated models and the rollout ------------------------------------------------------
IMPORT_COMPILE_S = 0.0       # seconds this process spent compiling at import
if FIRST_COMPILE:
    IMPORT_COMPILE_S = time.perf_counter() - _t0
    print(f"core_ddp: kernels compiled in {IMPORT_COMPILE_S:.1f} s", file=sys.stderr,
          flush=True)


_V = numba.types.float64[::1]
_M = numba.types.float64[:, ::1]
_T3 = numba.types.float64[:, :, ::1]
_BOOL = numba.types.boolean
# the rollout's inputs, read only: a caller's read-only arrays (np.load with mmap_mode,
# np.broadcast_to) pass without a copy
_RV, _RM, _RT3 = (numba.types.Array(numba.float64, d, "C", readonly=True) for d in (1, 2, 3))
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
        _kernels[code.key] = Kernels(_jit(code.step, STEP_SIGNATURE, cfunc=True),
                                     _jit(code.derivatives_loop, DERIVATIVES_SIGNATURE))
    return _kernels[code.key]


def _jit(func, signature, cfunc=False):
    """func compiled for `signature`, with numpy's float semantics (1/0 is inf, not an
    exception); a C callback where `cfunc` (a step, called by the rollout at its address);
    without numba's cache where it has no source file."""
    make = numba.cfunc if cfunc else numba.njit
    try:
        out = make(signature, cache=True, error_model="numpy")(func)
    except RuntimeError as exc:
        if "no locator available" not in str(exc):
            raise
        out = make(signature, error_model="numpy")(func)
    return out


_stacked: dict = {}


def stacked_step(base, M: int, n0: int, m0: int):
    """A compiled step of M copies of the compiled step `base` (n0 states, m0 controls each,
    one parameter vector): copy r on x[r n0:], u[r m0:] (`core_ddp.stacked.Stacked`)."""
    key = (id(base), M, n0, m0)
    if key not in _stacked:
        @numba.cfunc(STEP_SIGNATURE, error_model="numpy")
        def step(x, u, p, t, out):
            for r in range(M):
                base(x[r * n0:(r + 1) * n0], u[r * m0:(r + 1) * m0], p, t,
                     out[r * n0:(r + 1) * n0])
        _stacked[key] = (base, step)      # base kept alive with its copies
    return _stacked[key][1]


@intrinsic
def _call_step(typingctx, address, x, u, p, t, out):
    """The compiled step at `address` (a cfunc of STEP_SIGNATURE): out = f(x, u, p, t)."""
    return _call_at((address, x, u, p, t, out), STEP_SIGNATURE)


@numba.njit(numba.types.Tuple((_M, _M, _BOOL))(
    numba.intp, _V, _RV, _RV, _RM, _RT3, _RM, _RT3), cache=True)
def rollout_compiled(step, p, settings, x0, U_ff, K, X_bar, box):
    """`core_ddp.rollout.rollout` for a model with a compiled step, at address `step`.

    u_t = U_ff_t + K_t (x_t - X_bar_t) (the feedback only when K: [N, m, n] is not
    empty), clipped into [box[0, t], box[1, t]] when box: [2, N, m] is not empty;
    x_{t+1} = step(x_t, u_t, p, time) at time t0 + t t_step (settings:
    ROLLOUT_SETTINGS, `rollout_settings`). Stops at the first state that is not
    finite (the rest stays NaN; a barrier step writes NaN where a state is unsafe) and
    returns (X [N+1, n], U [N, m], all finite).
    """
    t0, t_step = settings[R_T0], settings[R_T_STEP]
    feedback, bounded = K.shape[0] > 0, box.shape[1] > 0
    N, m = U_ff.shape
    n = x0.shape[0]
    X = np.full((N + 1, n), np.nan)
    U = np.full((N, m), np.nan)
    X[0] = x0
    for t in range(N):
        x, u, y = X[t], U[t], X[t + 1]
        for i in range(m):
            v = U_ff[t, i]
            if feedback:
                for j in range(n):
                    v += K[t, i, j] * (x[j] - X_bar[t, j])
            if bounded:
                v = min(max(v, box[0, t, i]), box[1, t, i])
            u[i] = v
        _call_step(step, x, u, p, t0 + t * t_step, y)
        for j in range(n):
            if not math.isfinite(y[j]):
                return X, U, False
    return X, U, True


@numba.njit(numba.float64(_R2, _R2, _R1, _R1, _R1, _R1, _R1, _R1), cache=True,
            error_model="numpy")
def quadratic_total(X, U, x_ref, u_ref, q, r, q_N, qf):
    """`core_ddp.models.QuadraticCost.total` for diagonal weights (q, r, q_N: the diagonals
    of Q, R, Qf) about constant references x_ref [n], u_ref [m], without the cross and
    linear running terms: sum_t 0.5 (dx^T Q dx + du^T R du) + 0.5 dx_N^T Qf dx_N + qf .
    dx_N of X [N+1, n], U [N, m]."""
    N, m = U.shape
    n = X.shape[1]
    J = 0.0
    for t in range(N):
        for i in range(n):
            d = X[t, i] - x_ref[i]
            J += 0.5 * q[i] * d * d
        for i in range(m):
            d = U[t, i] - u_ref[i]
            J += 0.5 * r[i] * d * d
    for i in range(n):
        d = X[N, i] - x_ref[i]
        J += (0.5 * q_N[i] * d + qf[i]) * d
    return J


# ---- barrier states by composition ---------------------------------------------------------
# A safety kernel has the step's signature, h(y, u, p, t, out): out [k] the values of k
# safety functions at the state y. `quadric_h` evaluates quadrics packed in p; a
# `core_ddp.define.function` compiles to one of its own (its step); `concat_h` puts two
# side by side; `barrier_step` appends the barrier states to a model's step.
@numba.cfunc(STEP_SIGNATURE, cache=True, error_model="numpy")
def quadric_h(y, u, p, t, out):
    """h_i = y^T A_i y + b_i . y + c_i of P = len(out) quadrics of the first n states, with
    p = (n, A [P, n, n], b [P, n], c [P]) flattened (`quadric_parameters`)."""
    P, n = out.shape[0], int(p[0])
    b0 = 1 + P * n * n
    c0 = b0 + P * n
    for i in range(P):
        s = p[c0 + i]
        for j in range(n):
            s += p[b0 + i * n + j] * y[j]
            for q in range(n):
                s += p[1 + (i * n + j) * n + q] * y[j] * y[q]
        out[i] = s


def quadric_parameters(A, b, c) -> np.ndarray:
    """p of `quadric_h` for A [P, n, n], b [P, n], c [P]."""
    return np.concatenate([[A.shape[1]], np.ravel(A), np.ravel(b), np.ravel(c)]).astype(float)


_composed: dict = {}


def concat_h(f, k_f: int, P_f: int, g):
    """The safety kernel of f's k_f values (parameters p[:P_f]) followed by g's."""
    key = ("concat", id(f), k_f, P_f, id(g))
    if key not in _composed:
        @numba.cfunc(STEP_SIGNATURE, error_model="numpy")
        def h(y, u, p, t, out):
            f(y, u, p[:P_f], t, out[:k_f])
            g(y, u, p[P_f:], t, out[k_f:])
        _composed[key] = (f, g, h)        # f and g kept alive with their composition
    return _composed[key][-1]


def barrier_step(base, nx: int, P_base: int, h, n_h: int, P_h: int, barrier: int):
    """The step of z = (x, w): x+ = base(x, u, p[:P_base], t) on the first nx states, the
    n_h safety values h(x+, p[P_base:P_base + P_h]) and w+_r = B(prod of the h_i of group
    r) - beta_eq_r (Almubarak et al. 2022, eq. 15 of the course sheet), with the rest of p
    (group [n_h] as floats, beta_eq [q]); B coded 0 log, 1 inverse, 2 log-ratio
    (`barrier.BARRIERS`). Every w+ is NaN where some h_i <= 0 or x+ is not finite."""
    key = ("barrier", id(base), nx, P_base, id(h), n_h, P_h, barrier)
    if key not in _composed:
        P_group = P_base + P_h

        @numba.cfunc(STEP_SIGNATURE, error_model="numpy")
        def step(z, u, p, t, out):
            base(z[:nx], u, p[:P_base], t, out[:nx])
            q = out.shape[0] - nx
            for j in range(nx):
                if not math.isfinite(out[j]):
                    out[nx:] = np.nan
                    return
            values = np.empty(n_h)
            h(out[:nx], u[:0], p[P_base:P_group], t, values)
            H = np.ones(q)
            for i in range(n_h):
                if not values[i] > 0.0:
                    out[nx:] = np.nan
                    return
                H[int(p[P_group + i])] *= values[i]
            for r in range(q):
                if barrier == 0:
                    w = -math.log(H[r])
                elif barrier == 1:
                    w = 1.0 / H[r]
                else:
                    w = math.log1p(1.0 / H[r])
                out[nx + r] = w - p[P_group + n_h + r]
        _composed[key] = (base, h, step)
    return _composed[key][-1]




@numba.njit(cache=True, error_model="numpy")
def barrier_derivatives(Y, f_x, f_u, S, A, b, c, group_of, kind, second, R_ptr, R, cols_ptr,
                        cols, base_ptr, base_a, base_e, base_pair, out_ptr, g_x, g_u, values):
    """`core_ddp.barrier.BarrierDynamics.derivatives` for quadric safety functions h_i =
    y^T A_i y + b_i . y + c_i of the support y = x+_S (Y [B, nx] the base's x+, S [s]),
    written into g_x [B, n, n], g_u [B, n, m] and, where `second`, the barrier rows'
    entries into values [B, E + out_ptr[q]] after the base model's E (already there).

    Per step: each group's product H_r of its h_i (group_of [p]) with its gradient and
    Hessian by the product rule; the rows beta_y (f_x, f_u)_S of B(H_r) (kind 0 log,
    1 inverse, 2 log-ratio); each row's entries J_C^T beta_yy J_C + sum_a beta_y,a d2 f_a
    over its columns C, in the layout of `BarrierDynamics._entry_layout` (by row r: R its
    support rows, cols its columns in (x, u), the base entries on its rows with base_a
    their row in S, base_e their column of values, base_pair their (j <= k) pair; its
    pairs from E + out_ptr[r] on, the upper triangle by rows)."""
    B, nx = Y.shape
    s, p, m = S.shape[0], A.shape[0], f_u.shape[2]
    q, E = g_x.shape[1] - nx, values.shape[1] - out_ptr[-1]
    h = np.empty(p)
    G = np.empty((p, s))
    H = np.empty(q)
    Hy = np.empty((q, s))
    Hyy = np.empty((q, s, s))
    beta_y = np.empty(s)
    byy = np.empty((s, s))
    J = np.empty((s, nx + m))
    for t in range(B):
        for a in range(s):
            for j in range(nx):
                J[a, j] = f_x[t, S[a], j]
            for j in range(m):
                J[a, nx + j] = f_u[t, S[a], j]
        for i in range(nx):
            for j in range(nx):
                g_x[t, i, j] = f_x[t, i, j]
            for j in range(m):
                g_u[t, i, j] = f_u[t, i, j]
        g_x[t, :, nx:] = 0.0
        for i in range(p):
            v = c[i]
            for j in range(s):
                Ay = 0.0
                for k in range(s):
                    Ay += A[i, j, k] * Y[t, S[k]]
                v += (Ay + b[i, j]) * Y[t, S[j]]
                G[i, j] = 2.0 * Ay + b[i, j]
            h[i] = v
        H[:] = 1.0
        Hy[:] = 0.0
        Hyy[:] = 0.0
        for i in range(p):                        # (H h)'' = H'' h + H' G^T + G H'^T + H 2A
            r = group_of[i]
            for j in range(s):
                for k in range(s):
                    Hyy[r, j, k] = Hyy[r, j, k] * h[i] + Hy[r, j] * G[i, k] \
                        + G[i, j] * Hy[r, k] + H[r] * 2.0 * A[i, j, k]
            for j in range(s):
                Hy[r, j] = Hy[r, j] * h[i] + H[r] * G[i, j]
            H[r] *= h[i]
        for r in range(q):
            x = H[r]
            if kind == 0:
                d1, d2 = -1.0 / x, 1.0 / x ** 2
            elif kind == 1:
                d1, d2 = -1.0 / x ** 2, 2.0 / x ** 3
            else:
                d1, d2 = -1.0 / x + 1.0 / (x + 1.0), 1.0 / x ** 2 - 1.0 / (x + 1.0) ** 2
            for j in range(s):
                beta_y[j] = d1 * Hy[r, j]
            for col in range(nx + m):
                v = 0.0
                for j in range(s):
                    v += beta_y[j] * J[j, col]
                if col < nx:
                    g_x[t, nx + r, col] = v
                else:
                    g_u[t, nx + r, col - nx] = v
            if not second:
                continue
            for j in range(s):
                for k in range(s):
                    byy[j, k] = d2 * Hy[r, j] * Hy[r, k] + d1 * Hyy[r, j, k]
            c0, n_c, e = cols_ptr[r], cols_ptr[r + 1] - cols_ptr[r], E + out_ptr[r]
            for jj in range(n_c):                # J_C^T beta_yy J_C, upper triangle
                for kk in range(jj, n_c):
                    v = 0.0
                    for ia in range(R_ptr[r], R_ptr[r + 1]):
                        Ja = J[R[ia], cols[c0 + jj]]
                        if Ja != 0.0:
                            for ib in range(R_ptr[r], R_ptr[r + 1]):
                                v += Ja * byy[R[ia], R[ib]] * J[R[ib], cols[c0 + kk]]
                    values[t, e] = v
                    e += 1
            for ie in range(base_ptr[r], base_ptr[r + 1]):   # + sum_a beta_y,a d2 f_a
                values[t, E + out_ptr[r] + base_pair[ie]] += \
                    beta_y[base_a[ie]] * values[t, base_e[ie]]
