"""The backward pass compiled with numba (used when numba is installed).

The same recursion as `core_ddp.backward.backward_pass` for problems without
control limits (limits need the box QP, which stays in Python): augmented Q
matrix per step, optional second-order term from the tensor T, control or
state regularization, the lambda_min(Q_uu) > xi test by Cholesky of
Q_uu - xi I, gains from a Cholesky solve, value update with the
unregularised blocks. numba removes the per-call overhead of the ~35 small
numpy / LAPACK calls a step costs in Python.
"""

from __future__ import annotations

import math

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
def backward_compiled(L, F, T, Vx_N, Vxx_N, mu, state_reg, xi, second_order, K, k, Quu_store):
    """Returns (ok, failed_at, dV1, dV2); fills K [N, m, n], k [N, m], Quu_store [N, m, m]."""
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
    Quu = np.empty((m, m))
    Qur = np.empty((m, a))
    Lo = np.zeros((m, m))
    A = np.empty((m, m))
    G = np.empty((m, a))
    dV1 = 0.0
    dV2 = 0.0
    for t in range(N - 1, -1, -1):
        Ft = F[t]
        Z = L[t] + Ft.T @ (V @ Ft)
        if second_order:
            H = (V[0, 1:].copy() @ T[t]).reshape((n + m, n + m))
            Z[1:, 1:] += H
        for i in range(m):
            for j in range(m):
                Quu[i, j] = Z[a + i, a + j]
            for j in range(a):
                Qur[i, j] = Z[a + i, j]
        if mu != 0.0:
            if state_reg:      # eqs. 21-22: f_u^T (V'_xx + mu I) [f_x, f_u]
                fu = np.ascontiguousarray(Ft[1:, a:])
                R = mu * (fu.T @ np.ascontiguousarray(Ft[1:, 1:]))
                for i in range(m):
                    for j in range(m):
                        Quu[i, j] += R[i, n + j]
                    for j in range(n):
                        Qur[i, 1 + j] += R[i, j]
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
        for i in range(m):
            k[t, i] = G[i, 0]
            for j in range(n):
                K[t, i, j] = G[i, 1 + j]
        Zu = np.ascontiguousarray(Z[a:, :a])
        Zuu = np.ascontiguousarray(Z[a:, a:])
        g0 = G[:, 0].copy()
        W = Zuu @ G + Zu
        dV1 += g0 @ Z[a:, 0].copy()
        dV2 += 0.5 * (g0 @ (Zuu @ g0))
        V = np.ascontiguousarray(Z[:a, :a]) + G.T @ W + Zu.T @ G
        V = 0.5 * (V + V.T)
        V[0, 0] = 0.0
    return True, -1, dV1, dV2
