"""The forward pass: simulate the dynamics under a control sequence or a policy, for one
trajectory or for A agents at once (a leading agent axis on every array)."""

from __future__ import annotations

import numpy as np

from .policy import Policy

try:  # the compiled rollout, where numba is installed (not in the Robotarium upload)
    from ._compiled import rollout_compiled, rollout_settings
except ImportError:
    rollout_compiled = rollout_settings = None

_EMPTY3, _EMPTY2 = np.zeros((0, 0, 0)), np.zeros((0, 0))


def rollout(dynamics, x0, controls, eps=1.0, bounds=None, compiled=True):
    """Simulate x_{t+1} = f(x_t, u_t, t) from x0 [n], or A trajectories from x0 [A, n].

    controls: U [N, m] ([A, N, m]), applied as they are, or a `Policy` whose arrays carry
    the same leading axis, whose action u_t = U_t + eps k_t + K_t (x_t - X_t) is the line
    search of DDP (Algorithm 2: the feed-forward step scaled, the feedback on the deviation
    from the nominal trajectory). eps: a scalar, or [A], each trajectory's step size.
    bounds: (lower [N, m], upper [N, m]), shared; every applied control is clipped into
    the box (and first into the policy's own bounds). compiled: use the model's
    `compiled_step` where it has one and numba is installed (a policy with a state
    difference of its own runs in numpy). Several trajectories in numpy step as rows of
    one call of f, so a model that depends on time takes one at a time. Returns X [(A,)
    N+1, n], U [(A,) N, m] and whether every state is finite (bool, or [A]; the compiled
    rollout stops at a trajectory's first state that is not: the rest stays NaN).
    """
    one = np.ndim(x0) == 1
    policy = controls if isinstance(controls, Policy) else None
    U_ff, K, X_bar, difference = controls, None, None, None
    if policy is not None:
        U_ff, K, X_bar, difference = policy.U, policy.K, policy.X, policy.difference
        if policy.k is not None:
            step = np.asarray(eps, dtype=float)
            U_ff = U_ff + (step[:, None, None] if step.ndim else step) * policy.k
    if one:                       # every array with the agent axis
        x0, U_ff, K, X_bar = (None if a is None else np.asarray(a)[None]
                              for a in (x0, U_ff, K, X_bar))
    if policy is not None and policy.bounds is not None:   # its own clip, then the box
        N, m = U_ff.shape[1:]
        own = [np.broadcast_to(b, (N, m)) for b in policy.bounds]
        bounds = own if bounds is None else (np.maximum(own[0], bounds[0]),
                                             np.minimum(own[1], bounds[1]))
    if compiled and rollout_compiled is not None and difference is None and (
            K is None or K.ndim == 4):                       # block gains: in numpy
        spec = dynamics.compiled_step()
        if spec is not None:
            return _squeezed(one, *_compiled(spec, x0, U_ff, K, X_bar, bounds))
    return _squeezed(one, *_numpy(dynamics, x0, U_ff, K, X_bar, difference, bounds))


def _squeezed(one, X, U, finite):
    """(X, U, finite) without the agent axis for one trajectory."""
    return (X[0], U[0], bool(finite[0])) if one else (X, U, np.asarray(finite))


def _numpy(dynamics, x0, U_ff, K, X_bar, difference, bounds):
    """The rows stepped together: one row by the model's `step` (at its step t), several
    by one call of f on the rows."""
    A, N, m = U_ff.shape
    if A > 1 and getattr(dynamics, "timed", False):
        raise ValueError("several trajectories at once need a model that does not depend "
                         "on time")
    X = np.empty((A, N + 1, x0.shape[1]))
    U = np.empty((A, N, m))
    X[:, 0] = x = x0
    lower, upper = bounds if bounds is not None else (None, None)
    with np.errstate(all="ignore"):
        for t in range(N):
            u = U_ff[:, t]
            if K is not None:
                dx = x - X_bar[:, t] if difference is None else difference(x, X_bar[:, t])
                Kt = K[:, t].reshape(A, -1, *K.shape[-2:])      # [A, B, m / B, n / B]
                u = u + (Kt @ dx.reshape(A, Kt.shape[1], -1, 1)).reshape(A, -1)
            if lower is not None:
                u = np.minimum(np.maximum(u, lower[t]), upper[t])
            x = dynamics.step(x[0], u[0], t)[None] if A == 1 else dynamics.f(x, u)
            U[:, t] = u
            X[:, t + 1] = x
    return X, U, np.isfinite(X).all(axis=(1, 2))


def _compiled(spec, x0, U_ff, K, X_bar, bounds):
    """The compiled kernel, trajectory by trajectory."""
    def f(a):
        return np.ascontiguousarray(a, dtype=float)

    box = _EMPTY3 if bounds is None else np.stack([f(bounds[0]), f(bounds[1])])
    params, settings = f(spec.params), rollout_settings(spec.t0, spec.t_step)
    X, U, finite = [], [], []
    for a in range(U_ff.shape[0]):
        Xa, Ua, ok = rollout_compiled(spec.fn.address, params, settings, f(x0[a]), f(U_ff[a]), *(
            (_EMPTY3, _EMPTY2) if K is None else (f(K[a]), f(X_bar[a]))), box)
        X.append(Xa)
        U.append(Ua)
        finite.append(ok)
    if len(X) == 1:
        return X[0][None], U[0][None], finite
    return np.stack(X), np.stack(U), np.array(finite)
