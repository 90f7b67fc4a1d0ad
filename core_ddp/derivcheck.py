"""Compare a model's supplied derivatives with central finite differences.

`check_dynamics` and `check_cost` return a dict {block name: largest error},
where the error of a block is max |supplied - finite difference| divided by
(1 + max |finite difference|); `assert_derivatives` raises when any exceeds
a tolerance.  The finite differences are central, of step h, taken of the
model's own values (f, l) and first derivatives (for the second-order blocks).
"""

from __future__ import annotations

import numpy as np

from ._checks import as_finite_array
from .models import check_contraction, check_entries, contraction_from_entries


def _points(obj, X, U):
    """X [B, n], U [B, m] checked against obj.n, obj.m; ValueError naming X or U."""
    X, U = as_finite_array(X, "X", ndim=2), as_finite_array(U, "U", ndim=2)
    n, m = getattr(obj, "n", X.shape[1]), getattr(obj, "m", U.shape[1])
    if X.shape[1] != n or U.shape != (X.shape[0], m):
        raise ValueError(f"X and U must be batches of points, [B, {n}] and [B, {m}]; got "
                         f"{X.shape} and {U.shape}")
    return X, U


def _central(fun, Z, h):
    """d fun / d Z by central differences, per row: Z [B, d] -> [B, *out, d]."""
    cols = []
    for j in range(Z.shape[1]):
        dz = np.zeros_like(Z)
        dz[:, j] = h
        cols.append((np.asarray(fun(Z + dz)) - np.asarray(fun(Z - dz))) / (2 * h))
    return np.stack(cols, axis=-1)


def _err(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b), initial=0.0) / (1.0 + np.max(np.abs(b), initial=0.0)))


def check_dynamics(dynamics, X, U, h=1e-6, second_order=True, seed=0) -> dict:
    """Errors of f_x, f_u and (optionally) of the contraction blocks f_xx, f_ux, f_uu,
    from both forms of the second derivatives: ``hessian_contraction`` and
    ``hessian_entries`` (the one the backward pass uses; "entries f_xx", ...).

    X: [B, n], U: [B, m] points to check at; the contraction is checked with a
    random lam: [B, n] (seeded).
    """
    X, U = _points(dynamics, X, U)
    n = X.shape[1]
    f_x, f_u = dynamics.jacobians(X, U)
    out = {
        "f_x": _err(f_x, _central(lambda Z: dynamics.f(Z, U), X, h)),
        "f_u": _err(f_u, _central(lambda Z: dynamics.f(X, Z), U, h)),
    }
    if second_order:
        lam = np.random.default_rng(seed).standard_normal((X.shape[0], n))

        def grad_x(Xp, Up):  # d (lam . f) / dx: [B, n]
            return np.einsum("bi,bij->bj", lam, dynamics.jacobians(Xp, Up)[0])

        def grad_u(Xp, Up):  # d (lam . f) / du: [B, m]
            return np.einsum("bi,bij->bj", lam, dynamics.jacobians(Xp, Up)[1])

        fd = (_central(lambda Z: grad_x(Z, U), X, h),
              _central(lambda Z: grad_u(Z, U), X, h),   # f_ux[b, i, j] = d2 / du_i dx_j
              _central(lambda Z: grad_u(X, Z), U, h))
        m, B, who = U.shape[1], X.shape[0], type(dynamics).__name__
        contraction = dynamics.hessian_contraction(X, U, lam)
        check_contraction(contraction, B, n, m, who)
        index, values = dynamics.hessian_entries(X, U)
        check_entries(index, values, B, n, m, who)
        for prefix, blocks in (("", contraction),
                               ("entries ", contraction_from_entries(index, values, lam, n, m))):
            for name, block, ref in zip(("f_xx", "f_ux", "f_uu"), blocks, fd):
                out[prefix + name] = _err(block, ref)
    return out


def check_cost(cost, X, U, h=1e-6) -> dict:
    """Errors of the running (l_x, l_u, l_xx, l_ux, l_uu) and terminal (lf_x, lf_xx) derivatives.

    X: [B, n], U: [B, m]; the terminal derivatives are checked at X[-1].
    """
    X, U = _points(cost, X, U)
    l_x, l_u, l_xx, l_ux, l_uu = cost.running_derivatives(X, U)
    out = {
        "l_x": _err(l_x, _central(lambda Z: cost.running(Z, U), X, h)),
        "l_u": _err(l_u, _central(lambda Z: cost.running(X, Z), U, h)),
        "l_xx": _err(l_xx, _central(lambda Z: cost.running_derivatives(Z, U)[0], X, h)),
        "l_ux": _err(l_ux, _central(lambda Z: cost.running_derivatives(Z, U)[1], X, h)),
        "l_uu": _err(l_uu, _central(lambda Z: cost.running_derivatives(X, Z)[1], U, h)),
    }
    x = X[-1:]
    lf_x, lf_xx = cost.terminal_derivatives(x[0])
    out["lf_x"] = _err(lf_x, _central(lambda Z: np.array([cost.terminal(z) for z in Z]), x, h)[0])
    out["lf_xx"] = _err(lf_xx, _central(lambda Z: np.array([cost.terminal_derivatives(z)[0]
                                                             for z in Z]), x, h)[0])
    return out


def assert_derivatives(errors: dict, tol=1e-6):
    """Raise AssertionError naming every block whose error exceeds tol."""
    bad = {k: v for k, v in errors.items() if not v <= tol}
    if bad:
        raise AssertionError(f"derivatives disagree with central differences (tol {tol:g}): {bad}")
