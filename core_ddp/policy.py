"""The affine policy of DDP, one object for every place that applies it.

    u_t = U_t + eps k_t + K_t dx_t,   dx_t = difference(x_t, X_t)   (x_t - X_t by default),

clipped into `bounds`: eq. 19 of the course sheet. With k = 0 it is a plan's tracking
controller; with the k of a backward pass and eps in (0, 1], the line search of Algorithm 2.
`difference` is for states on a manifold (an angle wrapped to (-pi, pi]). The solver's
rollout, recursive MPC and a robot's control loop all call `action`; a receding horizon
warm-starts from `shifted` and `window`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class Policy:
    """u_t = U_t + eps k_t + K_t difference(x, X_t), clipped into bounds.

    X: [N+1, n] nominal states; U: [N, m] nominal controls; K: [N, m, n] gains, or [N, B,
    m / B, n / B] for B agents that do not react to each other (block diagonal: the
    controls and states are the agents' in turn); k: [N, m] feed-forward step (None: zero);
    difference: (x [..., n], X_t [..., n]) -> dx [..., n] on rows (None: x - X_t); bounds:
    (lower, upper), each a scalar, [m] or [N, m] (None: unbounded).
    """

    X: np.ndarray
    U: np.ndarray
    K: np.ndarray
    k: np.ndarray | None = None
    difference: Callable | None = None
    bounds: tuple | None = None

    @property
    def N(self) -> int:
        return self.U.shape[0]

    def action(self, t: int, x, eps: float = 1.0) -> np.ndarray:
        """u_t [m] at the state x [n] (eq. 19 with step size eps)."""
        u = self.U[t] if self.k is None else self.U[t] + eps * self.k[t]
        dx = x - self.X[t] if self.difference is None else self.difference(x, self.X[t])
        K = self.K[t].reshape(-1, *self.K.shape[-2:])                # [B, m / B, n / B]
        u = u + (K @ dx.reshape(len(K), -1, 1)).reshape(-1)
        if self.bounds is not None:
            lower, upper = self.bounds
            u = np.minimum(np.maximum(u, _row(lower, t)), _row(upper, t))
        return u

    def feedforward(self, eps: float = 1.0) -> np.ndarray:
        """U + eps k [N, m], the part of every action that does not depend on x."""
        return self.U if self.k is None else self.U + eps * self.k

    def open_loop(self) -> "Policy":
        """The same plan without feedback: u_t = U_t + k_t (clipped)."""
        return replace(self, K=np.zeros_like(self.K))

    def shifted(self, steps: int = 1) -> "Policy":
        """The policy `steps` steps later, the tail padded by repeating the last step: after
        the first control is applied, the rest of the plan is the next plan's guess."""
        def shift(a):
            if a is None:
                return None
            k = min(steps, a.shape[0])
            return np.concatenate([a[k:], np.repeat(a[-1:], k, axis=0)])
        return Policy(shift(self.X), shift(self.U), shift(self.K), shift(self.k),
                      self.difference, None if self.bounds is None else tuple(
                          b if np.ndim(b) < 2 else shift(b) for b in self.bounds))

    def window(self, H: int) -> "Policy":
        """The first H steps, padded by repeating the last step when the policy is shorter."""
        extra = H - self.N
        if extra == 0:
            return self

        def cut(a, rows):
            if a is None:
                return None
            if extra > 0:
                return np.concatenate([a, np.repeat(a[-1:], extra, axis=0)])
            return a[:rows]
        return replace(self, X=cut(self.X, H + 1), U=cut(self.U, H), K=cut(self.K, H),
                       k=cut(self.k, H), bounds=None if self.bounds is None else tuple(
                           b if np.ndim(b) < 2 else cut(b, H) for b in self.bounds))


def _row(b, t):
    """Row t of a bound given as a scalar, [m] or [N, m]."""
    return b[t] if np.ndim(b) == 2 else b
