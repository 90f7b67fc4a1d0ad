"""Every threshold of the solver, in one documented defaults block.

`Options` is a frozen dataclass: `solve(..., **overrides)` builds one with
`Options(**overrides)`, which refuses unknown names and nonsensical values
before any work starts. The box QP's settings are its own block,
`Options.boxqp` (`BoxQPOptions`), passed down whole to `core_ddp.boxqp`.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field, fields, replace

METHODS = ("hybrid", "ddp", "ilqr")
REGULARIZATIONS = ("control", "state", "none")


def _integer(v) -> bool:
    """An int of any kind (numpy's included), not a bool."""
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


def _default_eps() -> tuple[float, ...]:
    # Line-search step sizes 1 > 1/2 > ... > 2^-10 on the feed-forward term.
    return tuple(0.5**i for i in range(11))


@dataclass(frozen=True)
class BoxQPOptions:
    """The projected-Newton box QP of the control-limited backward pass (Tassa, Mansard
    and Todorov 2014). step_factor, min_step and armijo are those of the
    authors' boxQP.m; the two tolerances are tighter than its 1e-8, so that the
    feed-forward step converges with the solver's tol_step."""

    max_iter: int = 100                 # projected-Newton iterations
    tol_grad: float = 1e-10             # stop when the free gradient norm is below this
    tol_rel: float = 1e-12              # stop when the relative improvement is below this
    step_factor: float = 0.6            # line-search backtracking factor, in (0, 1)
    min_step: float = 1e-22             # the line search fails below this step
    armijo: float = 0.1                 # Armijo constant, in (0, 1)

    def __post_init__(self):
        if not _integer(self.max_iter) or self.max_iter < 1:
            raise ValueError(f"boxqp.max_iter must be a positive integer, got {self.max_iter!r}")
        object.__setattr__(self, "max_iter", int(self.max_iter))
        for name in ("tol_grad", "tol_rel", "min_step"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"boxqp.{name} must be a finite number >= 0, got {value!r}")
        for name in ("step_factor", "armijo"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0 < value < 1):
                raise ValueError(f"boxqp.{name} must be in (0, 1), got {value!r}")


@dataclass(frozen=True)
class ALOptions:
    """The augmented-Lagrangian outer loop of `core_ddp.solve_constrained` (ALTRO's, Howell,
    Jackson and Manchester 2019): penalty schedule, the inner tolerance's schedule, the stop."""

    rho_init: float = 0.1               # initial penalty (in the cost's units per h^2: part 3's
                                        # fewest iterations among 0.03 to 10)
    rho_factor: float = 10.0            # penalty growth when the violation falls too little
    rho_max: float = 1e10               # stop with reason "rho_max" above this
    progress: float = 0.25              # the violation must fall below this fraction of the
                                        # previous one, or rho grows
    tol_violation: float = 1e-6         # converged: every max(0, -h_j) below this (h's units)
    tol_cost_first: float = 1e-4        # the first inner solve's tol_cost ...
    tol_cost_factor: float = 0.1        # ... times this each outer iteration, down to the
                                        # solver's own tol_cost
    max_outer: int = 30                 # outer iterations (inner solve + multiplier update)

    def __post_init__(self):
        if not _integer(self.max_outer) or self.max_outer < 1:
            raise ValueError(f"al.max_outer must be a positive integer, got {self.max_outer!r}")
        object.__setattr__(self, "max_outer", int(self.max_outer))

        def real(v):
            return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)
        for name in ("rho_init", "rho_max", "tol_violation", "tol_cost_first"):
            value = getattr(self, name)
            if not (real(value) and value > 0):
                raise ValueError(f"al.{name} must be a finite number > 0, got {value!r}")
        if not (real(self.rho_factor) and self.rho_factor > 1):
            raise ValueError(f"al.rho_factor must be a finite number > 1, got "
                             f"{self.rho_factor!r}")
        for name in ("progress", "tol_cost_factor"):
            value = getattr(self, name)
            if not (real(value) and 0 < value < 1):
                raise ValueError(f"al.{name} must be in (0, 1), got {value!r}")
        for name in ("rho_init", "rho_max", "tol_violation", "tol_cost_first", "rho_factor",
                     "progress", "tol_cost_factor"):
            object.__setattr__(self, name, float(getattr(self, name)))
        if self.rho_max < self.rho_init:
            raise ValueError(f"al.rho_max ({self.rho_max!r}) must be >= al.rho_init "
                             f"({self.rho_init!r})")


Q_KERNEL_MAX_WORK = 12_000   # the largest pattern given a straight-line Q-block kernel
                             # (`core_ddp._qkernel`), by `_qkernel.work` (multiply-adds and
                             # Q_zz entries a step): LLVM compiles it in about 1.5 s at most


MAX_ITER = {   # the default iteration limit of each method: Gauss-Newton converges
    "ddp": 200,     # linearly where V'_x f_xx matters (part 1: 390 iterations, against 10
    "hybrid": 200,  # to 21 for full DDP steps; docs/performance.md), so it gets more
    "ilqr": 1000,
}


@dataclass(frozen=True)
class Options:
    """Solver settings; every field has the default given below.

    Methods, by what the backward pass keeps of the term sum_i V'_x,i d2 f_i: ``"ddp"``
    always (quadratic convergence near the optimum); ``"ilqr"`` never (Gauss-Newton: linear
    where V'_x f_xx is comparable to the cost Hessian); ``"hybrid"`` (default) a full DDP
    pass whenever every Q_uu passes lambda_min(Q_uu) > xi at the current mu, a Gauss-Newton
    pass in the iterations where one does not (mu rises only when even that fails): no huge
    mu while the terminal gradient is large, pure DDP near the optimum. Regularization:
    ``"control"`` adds mu I to Q_uu (eq. 20); ``"state"`` adds mu I to V'_xx inside Q_uu and
    Q_ux (eqs. 21-22; Tassa, Erez and Todorov 2012). Either way Q_uu must pass
    lambda_min(Q_uu) > xi, tested by a Cholesky factorisation of Q_uu - xi I, or mu rises.
    """

    method: str = "hybrid"              # "hybrid" | "ddp" | "ilqr"
    regularization: str = "control"     # "control": mu I on Q_uu; "state": on V'_xx in Q_uu, Q_ux;
                                        # "none": mu stays 0, a failed pass or step ends it
    max_iter: int | None = None         # outer iterations (backward pass + line search);
                                        # None: MAX_ITER of the method (`iteration_limit`)
    tol_cost: float = 1e-10             # converged: |J_old - J_new| <= tol_cost |J_old|
    tol_step: float = 1e-7              # converged: mean_t max_i |k_t,i| / (|u_t,i| + 1) < this
    xi: float = 1e-9                    # Q_uu accepted when lambda_min(Q_uu) > xi (Cholesky)
    mu_init: float = 0.0                # initial regularization
    mu_min: float = 1e-6                # smallest non-zero mu; a decrease below it sets mu = 0
    mu_max: float = 1e10                # solver stops with reason "mu_max" above this
    mu_factor: float = 1.6              # base factor of the mu schedule (Tassa et al. 2012)
    eps: tuple[float, ...] = _default_eps()  # line-search step sizes, decreasing, eps[0] == 1
    accept_ratio: float = 1e-4          # step accepted when actual / expected reduction > this
    eps_batch: int = 4                  # numpy: step sizes rolled out together, the next ones
                                        # only for agents that reject all of these (20 robots:
                                        # 1 to 1/8 cover all but 4 of 3,038 accepted steps)
    hybrid_progress: float = 1e-3       # hybrid: no more Gauss-Newton passes once one cuts J less
    boxqp: BoxQPOptions = field(default_factory=BoxQPOptions)   # control limits' QP; a
                                        # dict of its fields is accepted
    compiled: bool = True               # numba backward pass and rollout where installed
    q_kernel: bool = True               # compiled: the model's Q-block kernel (`_qkernel`);
                                        # False, or one that cannot be built: the loops
    check: bool = True                  # scan a warm start's values and the first
                                        # iteration's derivatives (finite, symmetric
                                        # Hessians; shapes are always checked); a controller
                                        # re-solving a checked problem may skip it
    verbose: bool = False               # print one line per iteration

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.regularization not in REGULARIZATIONS:
            raise ValueError(
                f"regularization must be one of {REGULARIZATIONS}, got {self.regularization!r}"
            )
        if self.max_iter is not None:
            if not _integer(self.max_iter) or self.max_iter < 0:
                raise ValueError(f"max_iter must be a non-negative integer, got "
                                 f"{self.max_iter!r}")
            object.__setattr__(self, "max_iter", int(self.max_iter))
        for name in ("tol_cost", "tol_step", "xi", "mu_init", "mu_min", "accept_ratio",
                     "hybrid_progress"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not (math.isfinite(self.mu_max) and self.mu_max > self.mu_min):
            raise ValueError(f"mu_max must be finite and > mu_min, got {self.mu_max!r}")
        for name in ("compiled", "q_kernel", "verbose", "check"):
            if not isinstance(getattr(self, name), (bool, numbers.Integral)) or \
                    getattr(self, name) not in (0, 1):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}")
        if not self.mu_factor > 1:
            raise ValueError(f"mu_factor must be > 1, got {self.mu_factor!r}")
        eps = tuple(float(e) for e in self.eps)
        if (
            not eps
            or eps[0] != 1.0
            or any(not (0 < e <= 1) for e in eps)
            or any(b >= a for a, b in zip(eps, eps[1:]))
        ):
            raise ValueError(f"eps must decrease strictly from 1 within (0, 1], got {self.eps!r}")
        if not (isinstance(self.eps_batch, numbers.Integral) and not isinstance(
                self.eps_batch, bool) and self.eps_batch >= 1):
            raise ValueError(f"eps_batch must be an integer >= 1, got {self.eps_batch!r}")
        object.__setattr__(self, "eps", eps)
        if isinstance(self.boxqp, dict):
            unknown = sorted(set(self.boxqp) - {f.name for f in fields(BoxQPOptions)})
            if unknown:
                raise ValueError(f"unknown box-QP option(s) {unknown}; known: "
                                 f"{[f.name for f in fields(BoxQPOptions)]}")
            object.__setattr__(self, "boxqp", BoxQPOptions(**self.boxqp))
        elif not isinstance(self.boxqp, BoxQPOptions):
            raise ValueError(f"boxqp must be a BoxQPOptions or a dict of its fields, got "
                             f"{self.boxqp!r}")

    @property
    def iteration_limit(self) -> int:
        """max_iter, or the method's own limit when it is None (`MAX_ITER`)."""
        return MAX_ITER[self.method] if self.max_iter is None else self.max_iter

    def updated(self, **overrides) -> "Options":
        """A copy with `overrides` applied (validated like the constructor)."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"unknown solver option(s) {unknown}; known: {sorted(known)}")
        return replace(self, **overrides)
