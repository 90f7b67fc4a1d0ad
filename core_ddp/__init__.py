"""core_ddp: Differential Dynamic Programming and iLQR for discrete-time optimal control.

    from core_ddp import LinearDynamics, QuadraticCost, solve
    result = solve(dynamics, cost, x0, U0)          # result.X, .U, .K, .k, .reason

A problem is a `Dynamics` (x_{k+1} = f(x_k, u_k) with f_x, f_u and, for DDP,
the contraction sum_i lam_i d2 f_i) and a `Cost` (running l(x, u) and
terminal l_f(x) with gradients and Hessians), both evaluated in batches over
the horizon; `core_ddp.define` writes a model once and generates both. See
`Options` for every setting of `solve`. DDP as in Jacobson and Mayne (1970),
with the regularization and line search of Tassa, Erez and Todorov (2012) and
the control limits of Tassa, Mansard and Todorov (2014); state and control
constraints by an augmented Lagrangian around it (`solve_constrained`, ALTRO's outer
loop: Howell, Jackson and Manchester 2019).
"""

from ._checks import InfeasibleStart, check_memory
from .barrier import (
    Ball,
    BarrierDynamics,
    BarrierStateCost,
    DefinedSafety,
    HalfSpace,
    LiftedCost,
    QuadraticSafety,
    SafetyFunction,
    Separation,
    barrier_problem,
)
from .boxqp import BoxQPResult, box_qp
from .constrained import solve_constrained
from .costs import DefinedCost, ResidualCost
from .derivcheck import assert_derivatives, check_cost, check_dynamics
from .linear import LinearDynamics
from .models import Cost, Dynamics, QuadraticCost, SumCost
from .options import ALOptions, BoxQPOptions, Options
from .policy import Policy
from .solver import IterationInfo, IterationRecord, Result, solve
from .stacked import Stacked

__all__ = [
    "Ball", "BarrierDynamics", "BarrierStateCost", "DefinedSafety", "HalfSpace", "LiftedCost",
    "QuadraticSafety", "SafetyFunction", "Separation", "Stacked", "barrier_problem",
    "ALOptions", "BoxQPOptions", "BoxQPResult", "Cost", "DefinedCost", "Dynamics",
    "InfeasibleStart",
    "IterationInfo", "IterationRecord", "LinearDynamics", "Options", "Policy", "QuadraticCost",
    "ResidualCost", "Result", "SumCost", "assert_derivatives", "box_qp", "check_cost",
    "check_dynamics", "check_memory", "solve", "solve_constrained",
]
