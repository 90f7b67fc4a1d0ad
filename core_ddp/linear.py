"""Linear dynamics x+ = A x + B u + c, as a definition (one per size; A, B, c its parameters)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ._checks import as_finite_array
from .define import discrete
from .generated import GeneratedDynamics


@lru_cache(maxsize=None)
def linear_definition(n: int, m: int):
    """The definition of x+ = A x + B u + c with n states and m controls."""
    params = {"A": np.zeros((n, n)), "B": np.zeros((n, m)), "c": np.zeros(n)}

    @discrete(states=n, controls=m, params=params, name=f"linear_{n}_{m}")
    def linear(x, u, p):
        return list(p.A.dot(x) + p.B.dot(u) + p.c)

    return linear


class LinearDynamics(GeneratedDynamics):
    """Time-invariant linear dynamics x_{k+1} = A x_k + B u_k + c.

    A: [n, n], B: [n, m], c: [n] (default zero).
    """

    def __init__(self, A, B, c=None):
        from .codegen import generate
        A = as_finite_array(A, "A", ndim=2)
        B = as_finite_array(B, "B", ndim=2)
        n = A.shape[0]
        if A.shape != (n, n):
            raise ValueError(f"A must be square, got shape {A.shape}")
        if B.shape[0] != n:
            raise ValueError(f"B must have {n} rows to match A, got shape {B.shape}")
        c = np.zeros(n) if c is None else as_finite_array(c, "c", shape=(n,))
        self.A, self.B, self.c = A, B, c
        code = generate(linear_definition(n, B.shape[1]), "discrete")
        super().__init__(code, code.parameters({"A": A, "B": B, "c": c}))
