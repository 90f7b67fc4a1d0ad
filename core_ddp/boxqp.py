"""Box QPs min 0.5 x^T H x + g^T x, lower <= x <= upper, G at once: the projected Newton
of Tassa, Mansard and Todorov ("Control-Limited Differential Dynamic Programming", ICRA
2014), after the active sets the unconstrained minimiser and the warm start suggest (for
two controls, the exact minimiser over the box's faces); `box_qp` is one problem's."""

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
    """Solve the box QP from the warm start x0 (clipped into the box) by the projected-Newton
    iterations (`_projected_newton`, one problem).

    H: [m, m] symmetric positive definite; g, lower, upper, x0: [m]; options: its
    iteration limit, tolerances and line search.
    """
    args = (np.asarray(a, dtype=float)[None] for a in (H, g, lower, upper, x0))
    x, result, free, iterations = _projected_newton(*args, options)
    idx = np.flatnonzero(free[0])
    chol = lapack.dpotrf(np.asarray(H, float)[np.ix_(idx, idx)], lower=0, clean=1)[0] \
        if idx.size and result[0] >= 0 else None
    return BoxQPResult(x[0], int(result[0]), free[0], chol, int(iterations[0]))


def masked(H, free):
    """H [G, m, m] with the rows and columns outside `free` [G, m] replaced by the identity's:
    solving with it solves on the free block and leaves the clamped coordinates at 0."""
    keep = free[:, :, None] & free[:, None, :]
    return np.where(keep, H, np.eye(H.shape[1]))


def box_qp_batched(H, g, lower, upper, x0, options: BoxQPOptions = BoxQPOptions()):
    """`box_qp` of G problems at once: H [G, m, m], g, lower, upper, x0 [G, m]. Returns
    (x [G, m], result [G] (`RESULT_MESSAGES`), free [G, m]), free the set at the returned
    x, on which `masked(H, free)` gives the gains.

    First two guesses of the active set are tried: the bounds that the unconstrained
    minimiser violates, then those the warm start x0 lies on; the clamped coordinates at
    their bounds, the free ones solved for, a point that satisfies the optimality
    conditions (inside the box, every clamped gradient pointing out of it) is the
    minimiser (H is positive definite). The other problems take the projected-Newton
    iterations of `box_qp`, batched (each stops on its own test).
    """
    G, m = g.shape
    if m == 2:
        x = _box_qp_2(H, g, lower, upper)
        grad = g + (H @ x[:, :, None])[:, :, 0]
        free = ~(((x <= lower) & (grad > 0)) | ((x >= upper) & (grad < 0)))
        return x, np.where(free.any(axis=1), 4, 5), free
    x_free = -solve_small(H, g[:, :, None])[:, :, 0]
    x = np.zeros((G, m))
    free = np.ones((G, m), dtype=bool)
    solved = np.zeros(G, dtype=bool)
    for point in (x_free, np.clip(x0, lower, upper)):
        todo = np.flatnonzero(~solved)
        if todo.size == 0:
            break
        y, f, ok = _active_set(H[todo], g[todo], lower[todo], upper[todo], point[todo])
        x[todo[ok]], free[todo[ok]], solved[todo[ok]] = y[ok], f[ok], True
    result = np.where(free.any(axis=1), 4, 5)
    if not solved.all():
        rest = np.flatnonzero(~solved)
        x[rest], result[rest], free[rest], _ = _projected_newton(
            H[rest], g[rest], lower[rest], upper[rest], x0[rest], options)
    return x, result, free


def _box_qp_2(H, g, lower, upper):
    """The minimiser of every two-dimensional box QP [G, 2], exactly: of the nine faces of
    the box (the inside, four edges, four corners), the candidate that minimises the
    quadratic on its face's line and lies in the box with the least value (H positive
    definite: the minimiser is in the relative interior of one face)."""
    a, b, d = H[:, 0, 0], H[:, 0, 1], H[:, 1, 1]
    g1, g2 = g[:, 0], g[:, 1]
    det = a * d - b * b
    lo1, lo2, hi1, hi2 = lower[:, 0], lower[:, 1], upper[:, 0], upper[:, 1]
    with np.errstate(invalid="ignore", over="ignore"):    # infinite bounds: inf, nan
        one = np.stack([lo1, hi1, -(g1 + b * lo2) / a, -(g1 + b * hi2) / a,
                        (b * g2 - d * g1) / det, lo1, lo1, hi1, hi1], axis=1)       # [G, 9]
        two = np.stack([-(g2 + b * lo1) / d, -(g2 + b * hi1) / d, lo2, hi2,
                        (b * g1 - a * g2) / det, lo2, hi2, lo2, hi2], axis=1)
        value = 0.5 * (a[:, None] * one * one + 2 * b[:, None] * one * two
                       + d[:, None] * two * two) + g1[:, None] * one + g2[:, None] * two
        inside = (one >= lo1[:, None]) & (one <= hi1[:, None]) & (two >= lo2[:, None]) & \
            (two <= hi2[:, None]) & np.isfinite(value)     # an infinite bound's faces: none
    best = np.argmin(np.where(inside, value, np.inf), axis=1)
    rows = np.arange(len(g))
    return np.stack([one[rows, best], two[rows, best]], axis=1)


def _active_set(H, g, lower, upper, point, rounds=3):
    """The active set `point` suggests (coordinates at or beyond a bound clamped there),
    then up to `rounds` corrections (clamp what the solution violates, free what is
    clamped against its gradient): (x, free, whether x is optimal) [G]."""
    at_lower, at_upper = point <= lower, point >= upper
    for _ in range(rounds + 1):
        free = ~(at_lower | at_upper)
        x = np.where(at_lower, lower, np.where(at_upper, upper, 0.0))
        Hm = masked(H, free)
        if not positive_definite(Hm).all():
            return x, free, np.zeros(len(g), dtype=bool)
        rhs = np.where(free, g + (H @ x[:, :, None])[:, :, 0], 0.0)
        x = np.where(free, -solve_small(Hm, rhs[:, :, None])[:, :, 0], x)
        grad = g + (H @ x[:, :, None])[:, :, 0]
        below, above = free & (x < lower), free & (x > upper)
        release = (at_lower & (grad < 0)) | (at_upper & (grad > 0))
        ok = ~np.any(below | above | release, axis=1)
        if ok.all():
            break
        at_lower = (at_lower & ~release) | below
        at_upper = (at_upper & ~release) | above
    return x, free, ok


def _projected_newton(H, g, lower, upper, x0, o: BoxQPOptions):
    """The projected-Newton iterations of G problems, each to its own test: (x [G, m],
    result [G] (`RESULT_MESSAGES`), free [G, m] at x, iterations [G])."""
    G, m = g.shape
    x = np.clip(x0, lower, upper)

    def times_H(y):
        return (H @ y[:, :, None])[:, :, 0]

    def values(y):
        return (y * (g + 0.5 * times_H(y))).sum(axis=1)
    value = values(x)
    result = np.ones(G, dtype=int)
    running = np.ones(G, dtype=bool)
    iterations = np.zeros(G, dtype=int)
    for _ in range(o.max_iter):
        if not running.any():
            break
        iterations[running] += 1
        grad = g + times_H(x)
        clamped = ((x <= lower) & (grad > 0)) | ((x >= upper) & (grad < 0))
        free = ~clamped
        stop = running & clamped.all(axis=1)
        result[stop], running[stop] = 5, False
        Hm = masked(H, free)
        bad = running & ~positive_definite(Hm)
        result[bad], running[bad] = -1, False
        small = running & (np.linalg.norm(np.where(free, grad, 0.0), axis=1) < o.tol_grad)
        result[small], running[small] = 4, False
        if not running.any():
            break
        # Newton step on the free set with the clamped coordinates held fixed
        grad_clamped = np.where(free, g + times_H(np.where(clamped, x, 0.0)), 0.0)
        Hr = np.where(running[:, None, None], Hm, np.eye(m))
        newton = np.linalg.solve(Hr, grad_clamped[:, :, None])[:, :, 0]
        search = np.where(free, -newton - x, 0.0)
        sdotg = (search * grad).sum(axis=1)
        none = running & (sdotg >= 0)
        result[none], running[none] = 0, False
        # the projected Armijo line search, each problem its own step
        step = np.ones(G)
        searching = running.copy()
        candidate, new_value = x.copy(), value.copy()
        while searching.any():
            c = np.clip(x + step[:, None] * search, lower, upper)
            v = values(c)
            with np.errstate(divide="ignore", invalid="ignore"):
                good = searching & ((v - value) / (step * sdotg) > o.armijo)
            candidate[good], new_value[good] = c[good], v[good]
            searching &= ~good
            step[searching] *= o.step_factor
            fail = searching & (step < o.min_step)
            result[fail], running[fail], searching[fail] = 2, False, False
        moved = running.copy()
        improvement = value - new_value
        x[moved], value[moved] = candidate[moved], new_value[moved]
        done = moved & (improvement < o.tol_rel * np.abs(value))
        result[done], running[done] = 3, False
    grad = g + times_H(x)
    free = ~(((x <= lower) & (grad > 0)) | ((x >= upper) & (grad < 0)))
    bad = (result >= 1) & free.any(axis=1) & ~positive_definite(masked(H, free))
    result[bad] = -1
    return x, result, free, iterations


def positive_definite(A) -> np.ndarray:
    """Whether each matrix of A [G, m, m] is positive definite, by Cholesky factorisations:
    for m <= 2 the factorisation's own tests written out (a > 0, a d - b^2 > 0), else one
    batched call, and the matrices one by one only when some factorisation fails."""
    m = A.shape[-1]
    if m == 1:
        return A[:, 0, 0] > 0
    if m == 2:
        a = A[:, 0, 0]
        return (a > 0) & (a * A[:, 1, 1] - A[:, 0, 1] * A[:, 1, 0] > 0)
    try:
        np.linalg.cholesky(A)
        return np.ones(A.shape[0], dtype=bool)
    except np.linalg.LinAlgError:
        return np.array([lapack.dpotrf(a, lower=1, clean=0)[1] == 0 for a in A])


def solve_small(A, B) -> np.ndarray:
    """A^{-1} B for each A [G, m, m] (nonsingular) and B [G, m, c]: a division for m = 1,
    else numpy's batched solve (written out for m = 2 it is slower: more numpy calls)."""
    if A.shape[-1] == 1:
        return B / A[:, :1, :1]
    return np.linalg.solve(A, B)
