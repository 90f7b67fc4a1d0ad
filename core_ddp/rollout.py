"""Forward passes: simulate the dynamics under a control sequence or a policy."""

from __future__ import annotations

import numpy as np

try:  # the compiled rollout, where numba is installed (not in the Robotarium upload)
    from ._compiled import rollout_compiled, rollout_settings
except ImportError:
    rollout_compiled = rollout_settings = None

_EMPTY3, _EMPTY2, _EMPTY1 = np.zeros((0, 0, 0)), np.zeros((0, 0)), np.zeros(0)
_NO_GROUP = np.zeros(0, dtype=np.int64)


def rollout(dynamics, x0, U_bar, policy=None, eps=1.0, bounds=None, compiled=True):
    """Simulate x_{t+1} = f(x_t, u_t) from x0.

    Without `policy` the controls are U_bar: [N, m]. With a `Policy` (X, U, K, k)
    they are u_t = U_t + eps k_t + K_t (x_t - X_t), the line search of DDP: the
    feed-forward term is scaled, the feedback acts on the deviation from the
    nominal trajectory. bounds: (lower [N, m], upper [N, m]); every applied control is
    clipped into the box. compiled: use the model's `compiled_step` where it
    has one and numba is installed. Returns X: [N+1, n], U: [N, m] and
    whether every state is finite (the compiled rollout stops at the first
    state that is not: the rest stays NaN).
    """
    if policy is not None:
        U_ff = policy.U + eps * policy.k   # the feed-forward part, batched
    else:
        U_ff = U_bar
    if compiled and rollout_compiled is not None:
        spec = dynamics.compiled_step()
        if spec is not None:
            return _rollout_compiled(spec, dynamics, x0, U_ff, policy, bounds)
    N = U_bar.shape[0]
    X = np.empty((N + 1, x0.shape[0]))
    U = np.empty_like(U_bar)
    X[0] = x = x0
    step, timed = dynamics.step, getattr(dynamics, "timed", False)
    if policy is not None:
        K, X_bar = policy.K, policy.X
    lower, upper = bounds if bounds is not None else (None, None)
    with np.errstate(all="ignore"):
        for t in range(N):
            u = U_ff[t] if policy is None else U_ff[t] + K[t] @ (x - X_bar[t])
            if lower is not None:
                u = np.minimum(np.maximum(u, lower[t]), upper[t])
            x = step(x, u, t) if timed else step(x, u)
            U[t] = u
            X[t + 1] = x
    return X, U, bool(np.isfinite(X).all())


def _rollout_compiled(spec, dynamics, x0, U_ff, policy, bounds):
    def f(a):
        return np.ascontiguousarray(a, dtype=float)

    K, X_bar = (f(policy.K), f(policy.X)) if policy is not None else (_EMPTY3, _EMPTY2)
    box = np.stack([f(bounds[0]), f(bounds[1])]) if bounds is not None else _EMPTY3
    stage = spec.barrier
    if stage is None:
        settings = rollout_settings(spec.t0, spec.t_step)
        A, b, c, group, beta_eq = _EMPTY3, _EMPTY2, _EMPTY1, _NO_GROUP, _EMPTY1
    else:
        settings = rollout_settings(spec.t0, spec.t_step, stage.barrier)
        A, b, c, beta_eq = f(stage.A), f(stage.b), f(stage.c), f(stage.beta_eq)
        group = np.ascontiguousarray(stage.group, dtype=np.int64)
    return rollout_compiled(spec.fn, f(spec.params), settings, f(x0), f(U_ff), K, X_bar, box,
                            A, b, c, group, beta_eq)
