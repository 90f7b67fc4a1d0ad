"""Projected-Newton box QP: minimise 0.5 x^T H x + g^T x subject to lower <= x <= upper.

The algorithm of Tassa, Mansard and Todorov, "Control-Limited Differential
Dynamic Programming" (ICRA 2014), its projected-Newton QP: Newton steps on the free set,
a projected Armijo line search, and a re-factorisation whenever the clamped
set changes.  The control-limited backward pass takes its feed-forward term
from ``x`` and its feedback gains from ``chol_free`` on the ``free`` set.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from .options import BoxQPOptions

RESULT_MESSAGES = {
    -1: "Hessian of the free subspace is not positive definite",
    0: "no descent direction found",
    1: "maximum number of iterations reached",
    2: "line search failed (step below minimum)",
    3: "improvement smaller than tolerance",
    4: "gradient norm smaller than tolerance",
    5: "all dimensions are clamped",
}


@dataclass
class BoxQPResult:
    """x: [m] minimiser; free: [m] bool; chol_free: upper Cholesky factor of H[free][:, free]."""

    x: np.ndarray
    result: int
    free: np.ndarray
    chol_free: np.ndarray | None
    iterations: int

    @property
    def message(self) -> str:
        return RESULT_MESSAGES[self.result]


def box_qp(H, g, lower, upper, x0, options: BoxQPOptions = BoxQPOptions()) -> BoxQPResult:
    """Solve the box QP from the warm start x0 (clipped into the box).

    H: [m, m] symmetric positive definite; g, lower, upper, x0: [m]; options: its
    iteration limit, tolerances and line search.
    """
    o = options
    x = np.clip(x0, lower, upper)
    value = x @ g + 0.5 * x @ H @ x
    old_clamped = None
    chol = None
    result = 1
    it = 0
    for it in range(1, o.max_iter + 1):
        grad = g + H @ x
        clamped = ((x <= lower) & (grad > 0)) | ((x >= upper) & (grad < 0))
        free = ~clamped
        if clamped.all():
            result = 5
            break
        if old_clamped is None or np.any(clamped != old_clamped):
            idx = np.flatnonzero(free)
            chol, info = lapack.dpotrf(H[np.ix_(idx, idx)], lower=0, clean=1)
            if info != 0:
                return BoxQPResult(x, -1, free, None, it)
        old_clamped = clamped
        if np.linalg.norm(grad[free]) < o.tol_grad:
            result = 4
            break
        # Newton step on the free set with the clamped coordinates held fixed.
        grad_clamped = g + H @ (x * clamped)
        search = np.zeros_like(x)
        newton, _ = lapack.dpotrs(chol, grad_clamped[free], lower=0)
        search[free] = -newton - x[free]
        sdotg = search @ grad
        if sdotg >= 0:
            result = 0
            break
        step = 1.0
        while True:
            candidate = np.clip(x + step * search, lower, upper)
            new_value = candidate @ g + 0.5 * candidate @ H @ candidate
            if (new_value - value) / (step * sdotg) > o.armijo:
                break
            step *= o.step_factor
            if step < o.min_step:
                return BoxQPResult(x, 2, free, chol, it)
        improvement = value - new_value
        x, value = candidate, new_value
        if improvement < o.tol_rel * abs(value):
            result = 3
            break
    else:
        result = 1
    # The factor must describe the free set at the returned x.
    grad = g + H @ x
    clamped = ((x <= lower) & (grad > 0)) | ((x >= upper) & (grad < 0))
    free = ~clamped
    if old_clamped is None or np.any(clamped != old_clamped):
        idx = np.flatnonzero(free)
        if idx.size:
            chol, info = lapack.dpotrf(H[np.ix_(idx, idx)], lower=0, clean=1)
            if info != 0:
                return BoxQPResult(x, -1, free, None, it)
        else:
            chol = None
    return BoxQPResult(x, result, free, chol, it)
