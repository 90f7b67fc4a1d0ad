"""Forward passes: simulate the dynamics under a control sequence or a policy."""

from __future__ import annotations

import numpy as np


def rollout(dynamics, x0, U_bar, policy=None, eps=1.0, bounds=None):
    """Simulate x_{t+1} = f(x_t, u_t) from x0.

    Without `policy` the controls are U_bar: [N, m]. With a `Policy` (X, U, K, k)
    they are eq. 19, u_t = U_t + eps k_t + K_t (x_t - X_t): the feed-forward
    term is scaled, the feedback acts on the deviation from the nominal
    trajectory. bounds: (lower [N, m], upper [N, m]); every applied control is
    clipped into the box. Returns X: [N+1, n], U: [N, m] and whether every
    state is finite.
    """
    N = U_bar.shape[0]
    X = np.empty((N + 1, x0.shape[0]))
    U = np.empty_like(U_bar)
    X[0] = x = x0
    step = dynamics.step
    if policy is not None:
        U_ff = policy.U + eps * policy.k   # feed-forward part of eq. 19, batched
        K, X_bar = policy.K, policy.X
    lower, upper = bounds if bounds is not None else (None, None)
    with np.errstate(all="ignore"):
        for t in range(N):
            if policy is None:
                u = U_bar[t]
            else:
                u = U_ff[t] + K[t] @ (x - X_bar[t])
            if lower is not None:
                u = np.minimum(np.maximum(u, lower[t]), upper[t])
            x = step(x, u)
            U[t] = u
            X[t + 1] = x
    return X, U, bool(np.isfinite(X).all())
