"""Discrete-time dynamics from continuous ones: explicit Euler and classic RK4,
with exact first derivatives and the exact second-order contraction.

A continuous model xdot = F(x, u) is a `ContinuousDynamics`: batched
``F(X, U) -> [B, n]``, ``jacobians(X, U) -> (F_x [B, n, n], F_u [B, n, m])``
and ``hessian_contraction(X, U, lam) -> (F_xx, F_ux, F_uu)`` or
``hessian_entries(X, U)`` as in `core_ddp.models`, plus an optional fast
unbatched ``F_point(x, u) -> [n]`` and ``compiled_F()`` for the rollout.

RK4 second order: with z = (x, u), stage inputs y_s = x + c_s h k_{s-1},
Y_s = d(y_s, u)/dz, and f = x + h sum_s w_s k_s, the contraction is

    sum_i lam_i d2 f_i = h sum_s Y_s^T H_F(y_s, u; a_s) Y_s,
    a_4 = w_4 lam,  a_{s-1} = w_{s-1} lam + c_s h F_x(y_s, u)^T a_s,

an adjoint sweep that needs one contraction of F per stage (it follows from
the chain rule and the linearity of the contraction in its vector).
"""

from __future__ import annotations

import numpy as np

from .models import CompiledStep, Dynamics, SecondOrder


class ContinuousDynamics(SecondOrder):
    """Base class of xdot = F(x, u); see the module docstring for the methods
    (second derivatives of F in either form of `core_ddp.models.SecondOrder`)."""

    n: int
    m: int

    def F(self, X, U):
        raise NotImplementedError

    def F_point(self, x, u):
        return self.F(x[None, :], u[None, :])[0]

    def euler_point(self, x, u, dt):
        """x + dt F(x, u) for one state (override with a scalar version for speed)."""
        return x + dt * self.F_point(x, u)

    def compiled_F(self):
        """(fn, params): F for the compiled rollout, fn(x, u, p, xdot) made with
        `core_ddp.rollout.step_kernel`; or None (the default)."""
        return None

    def jacobians(self, X, U):
        raise NotImplementedError


def _blocks(f_xx, f_ux, f_uu):
    """(xx [B,n,n], ux [B,m,n], uu [B,m,m]) -> one symmetric [B, n+m, n+m] block."""
    top = np.concatenate([f_xx, np.swapaxes(f_ux, 1, 2)], axis=2)
    bottom = np.concatenate([f_ux, f_uu], axis=2)
    return np.concatenate([top, bottom], axis=1)


def _split(H, n):
    return H[:, :n, :n], H[:, n:, :n], H[:, n:, n:]


class _Discretized(Dynamics):
    def __init__(self, model: ContinuousDynamics, dt: float):
        if not (isinstance(dt, (int, float)) and np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive finite number, got {dt!r}")
        self.model, self.dt = model, float(dt)
        self.n, self.m = model.n, model.m


class Euler(_Discretized):
    """x_{k+1} = x_k + dt F(x_k, u_k)."""

    def f(self, X, U):
        return X + self.dt * self.model.F(X, U)

    def step(self, x, u):
        return self.model.euler_point(x, u, self.dt)

    def compiled_step(self):
        spec = self.model.compiled_F()
        return None if spec is None else CompiledStep(spec[0], spec[1], self.dt)

    def jacobians(self, X, U):
        F_x, F_u = self.model.jacobians(X, U)
        return np.eye(self.n) + self.dt * F_x, self.dt * F_u

    def hessian_contraction(self, X, U, lam):
        F_xx, F_ux, F_uu = self.model.hessian_contraction(X, U, lam)
        return self.dt * F_xx, self.dt * F_ux, self.dt * F_uu

    def hessian_entries(self, X, U):
        index, values = self.model.hessian_entries(X, U)
        return index, self.dt * values


class RK4(_Discretized):
    """The classic fourth-order Runge-Kutta step of length dt, control held constant."""

    C = (0.0, 0.5, 0.5, 1.0)           # stage offsets c_s
    W = (1 / 6, 1 / 3, 1 / 3, 1 / 6)   # stage weights w_s

    def f(self, X, U):
        return self._stages(X, U)[-1]

    def step(self, x, u):
        h, F = self.dt, self.model.F_point
        k1 = F(x, u)
        k2 = F(x + 0.5 * h * k1, u)
        k3 = F(x + 0.5 * h * k2, u)
        k4 = F(x + h * k3, u)
        return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    def _stages(self, X, U):
        """Stage inputs y_s [4, B, n] and the next state [B, n]."""
        h = self.dt
        ys, ks = [], []
        y = X
        for s in range(4):
            if s:
                y = X + self.C[s] * h * ks[-1]
            ys.append(y)
            ks.append(self.model.F(y, U))
        x_next = X + h * sum(w * k for w, k in zip(self.W, ks))
        return ys, x_next

    def _stage_jacobians(self, X, U):
        """Per stage: y_s, F_x(y_s), F_u(y_s) and Y_s = d(y_s, u)/dz [B, n+m, n+m]."""
        n, m, h = self.n, self.m, self.dt
        B = X.shape[0]
        eye = np.eye(n + m)
        out = []
        D_prev = None  # d k_{s-1} / dz: [B, n, n+m]
        for s in range(4):
            Y = np.broadcast_to(eye, (B, n + m, n + m)).copy()
            if s:
                Y[:, :n, :] += self.C[s] * h * D_prev
            y = X + (self.C[s] * h * self.model.F(out[-1][0], U) if s else 0.0)
            F_x, F_u = self.model.jacobians(y, U)
            D_prev = np.concatenate([F_x, F_u], axis=2) @ Y
            out.append((y, F_x, F_u, Y, D_prev))
        return out

    def jacobians(self, X, U):
        n = self.n
        stages = self._stage_jacobians(X, U)
        D = sum(w * st[4] for w, st in zip(self.W, stages))
        f_z = self.dt * D
        f_z[:, :, :n] += np.eye(n)
        return f_z[:, :, :n], f_z[:, :, n:]

    def hessian_contraction(self, X, U, lam):
        n, h = self.n, self.dt
        stages = self._stage_jacobians(X, U)
        H = 0.0
        a = self.W[3] * lam
        for s in range(3, -1, -1):
            y, F_x, _, Y, _ = stages[s]
            Hs = _blocks(*self.model.hessian_contraction(y, U, a))
            H = H + np.swapaxes(Y, 1, 2) @ Hs @ Y
            if s:
                a = self.W[s - 1] * lam + self.C[s] * h * np.einsum("bij,bi->bj", F_x, a)
        return _split(h * H, n)
