"""Dynamics made of generated code (`core_ddp.codegen`): a `Code` and its parameter values."""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ._checks import as_finite_array
from .models import CompiledStep, Dynamics

try:  # numba's compiled kernels, where it is installed (not in the Robotarium upload)
    from ._compiled import compile_generated
except ImportError:
    compile_generated = None


GENERATION_SECONDS: dict[str, float] = {}   # key -> seconds this process spent generating
_PATTERNS: dict = {}                         # key -> Code.jacobian_pattern


@dataclass(frozen=True, eq=False)
class Code:
    """The generated functions of one model and scheme (see `core_ddp.codegen`).

    params: ((name, shape), ...) in the order of the parameter vector p (a discretization's
    dt last); defaults: the definition's parameter values (flat, dt not among them);
    hess_index: [E, 3] of (i, j, k), j <= k, the second derivatives the model has;
    time_step: "dt" (continuous: t advances by dt a step) or "1" (discrete).
    """

    name: str
    kind: str
    scheme: str
    key: str
    states: tuple
    controls: tuple
    outputs: tuple
    params: tuple
    defaults: tuple
    timed: bool
    time_step: str
    hess_index: tuple
    step: Callable
    f: Callable
    derivatives: Callable

    @property
    def n(self) -> int:
        return len(self.states)

    @property
    def derivatives_loop(self) -> Callable:
        """The derivatives row by row (what numba compiles), beside the step in the
        generated module."""
        module = sys.modules[self.step.__module__]
        return getattr(module, self.step.__name__[: -len("step")] + "derivatives_loop")

    @property
    def m(self) -> int:
        return len(self.controls)

    @property
    def jacobian_pattern(self) -> np.ndarray | None:
        """[outputs, n + m] bool: the entries of [f_x, f_u] the module's batched derivatives
        write, read off its text (they start from zeros: every other entry is zero
        everywhere); None when the text cannot be read."""
        if self.key not in _PATTERNS:
            try:
                text = Path(sys.modules[self.step.__module__].__file__).read_text()
            except (KeyError, AttributeError, TypeError, OSError, ValueError):
                text = None
            pattern = None if text is None else \
                np.zeros((len(self.outputs) or self.n, self.n + self.m), dtype=bool)
            for block, i, a in re.findall(r"^    (f_[xu])\[:, (\d+), (\d+)\] =", text or "",
                                          re.M):
                pattern[int(i), int(a) + (self.n if block == "f_u" else 0)] = True
            _PATTERNS[self.key] = pattern
        return _PATTERNS[self.key]

    def parameters(self, overrides=None, dt=None) -> np.ndarray:
        """p: the defaults with `overrides` {name: value} applied (checked by name and
        shape), then dt for a discretized model."""
        own = self.params[:-1] if self.time_step == "dt" else self.params   # dt comes last
        names = [name for name, _ in own]
        shapes = dict(own)
        sizes = [int(np.prod(shapes[name])) for name in names]
        flat = np.array(self.defaults, dtype=float)
        values = dict(zip(names, np.split(flat, np.cumsum(sizes)[:-1]) if names else []))
        for name, value in (overrides or {}).items():
            if name not in values:
                raise ValueError(f"{self.name} has no parameter {name!r}; it has {names}")
            values[name] = as_finite_array(value, f"parameter {name} of {self.name}",
                                           shape=shapes[name]).ravel()
        parts = [values[name] for name in names]
        if self.time_step == "dt":
            if dt is None or not (np.isfinite(dt) and dt > 0):
                raise ValueError(f"{self.name} ({self.scheme}) needs a step dt > 0, got {dt!r}")
            parts.append(np.array([float(dt)]))
        return np.concatenate(parts) if parts else np.zeros(0)


class GeneratedDynamics(Dynamics):
    """x+ = f(x, u) from generated code: exact f_x, f_u and sparse second derivatives.

    code: a `Code`; p: its parameter vector (`Code.parameters`); t0: the time (or
    step) of row 0, for a model that depends on t; compiled: use the kernels numba
    compiles from the code (where numba is installed; a large model's first
    compilation takes a while, then numba's cache serves it). `with_params(name=value)`
    gives the same model with other parameter values (no new code).
    """

    def __init__(self, code: Code, p, t0: float = 0.0, compiled: bool = True):
        self.code = code
        self.n, self.m = code.n, code.m
        size = sum(int(np.prod(shape)) for _, shape in code.params)
        self.p = np.ascontiguousarray(as_finite_array(p, f"parameters of {code.name}",
                                                      shape=(size,)))
        self.t0 = float(t0)
        self.compiled = bool(compiled)
        self.timed = code.timed
        self.state_names = code.states
        self.name = f"{code.name} ({code.scheme})"
        self._dt = self.p[-1] if code.time_step == "dt" else 1.0
        self._index = np.array(code.hess_index, dtype=np.int64).reshape(-1, 3)
        self._out = np.empty(self.n)

    def _spans(self) -> dict:
        """{name: (start, stop, shape)} of each parameter in p (computed once per model)."""
        spans = self.__dict__.get("_spans_cache")
        if spans is None:
            start, spans = 0, {}
            for name, shape in self.code.params:
                size = int(np.prod(shape))
                spans[name] = (start, start + size, tuple(shape))
                start += size
            self._spans_cache = spans
        return spans

    def with_params(self, **overrides) -> "GeneratedDynamics":
        """The same model with other parameter values {name: value} (dt too, if stepped)."""
        p = self.p.copy()
        spans = self._spans()
        for name, value in overrides.items():
            if name not in spans:
                raise ValueError(f"{self.code.name} has no parameter {name!r}; it has "
                                 f"{list(spans)}")
            a, b, shape = spans[name]
            v = np.asarray(value, dtype=float)
            if v.shape != shape or not np.isfinite(v).all():
                raise ValueError(f"parameter {name} of {self.code.name} must be finite with "
                                 f"shape {shape}, got {value!r}")
            if name == "dt" and not v > 0:
                raise ValueError(f"dt of {self.code.name} must be > 0, got {value!r}")
            p[a:b] = v.ravel()
        new = object.__new__(type(self))
        new.__dict__.update(self.__dict__)
        new.p = p
        new._dt = p[-1] if self.code.time_step == "dt" else 1.0
        return new

    def times(self, B: int):
        """The time of each of B rows (row b is step b)."""
        return self.t0 + self._dt * np.arange(B) if self.timed else np.zeros(B)

    # -- Dynamics ----------------------------------------------------------------------------
    def f(self, X, U):
        return self.code.f(X, U, self.p, self.times(X.shape[0]))

    def step(self, x, u, t: int = 0):
        """x+ [n] of x [n], u [m] at step t (time t0 + t dt)."""
        out = np.empty(self.n)
        self.code.step(x, u, self.p, self.t0 + self._dt * t, out)
        return out

    def jacobians(self, X, U):
        f_x, f_u, _, _ = self.derivatives(X, U)
        return f_x, f_u

    def hessian_entries(self, X, U):
        _, _, index, values = self.derivatives(X, U)
        return index, values

    def derivatives(self, X, U, second_order: bool = True, compiled: bool = True):
        """(f_x [B, n, n], f_u [B, n, m], hess_index [E, 3], values [B, E]) in one pass."""
        T = self.times(X.shape[0])
        if compile_generated is not None and compiled and self.compiled:
            return self._derivatives_compiled(X, U, T)
        f_x, f_u, values = self.code.derivatives(X, U, self.p, T)
        return f_x, f_u, self._index, values

    def _derivatives_compiled(self, X, U, T):
        B = X.shape[0]
        f_x, f_u = np.zeros((B, self.n, self.n)), np.zeros((B, self.n, self.m))
        values = np.empty((B, len(self._index)))
        compile_generated(self.code).derivatives(np.ascontiguousarray(X, dtype=float),
                                                 np.ascontiguousarray(U, dtype=float), self.p,
                                                 T, f_x, f_u, values)
        return f_x, f_u, self._index, values

    @property
    def generation_s(self) -> float:
        """The seconds this process spent generating the model's code (0: from a cache)."""
        return GENERATION_SECONDS.get(self.code.key, 0.0)

    def prepare(self) -> float:
        """Compile the kernels (or load them from numba's cache); the seconds it took."""
        if compile_generated is None or not self.compiled:
            return 0.0
        import time
        t0 = time.perf_counter()
        compile_generated(self.code)
        return time.perf_counter() - t0

    def jacobian_pattern(self):
        """The entries of [f_x, f_u] the generated code writes (`Code.jacobian_pattern`)."""
        return self.code.jacobian_pattern

    def compiled_step(self):
        if compile_generated is None or not self.compiled:
            return None
        return CompiledStep(compile_generated(self.code).step, self.p, t0=self.t0,
                            t_step=float(self._dt))


class GeneratedFunction:
    """y = g(x, u) from generated code (a `core_ddp.define.function` definition): values,
    Jacobians and second derivatives, batched over rows (row b at time t0 + b t_step).

    code: a `Code` of kind "function"; p: its parameter vector (`Code.parameters`).
    """

    def __init__(self, code: Code, p, t0: float = 0.0, t_step: float = 1.0,
                 compiled: bool = True):
        if code.kind != "function":
            raise ValueError(f"{code.name} is a {code.kind} model, not a function")
        self.code, self.n, self.m, self.k = code, code.n, code.m, len(code.outputs)
        size = sum(int(np.prod(shape)) for _, shape in code.params)
        self.p = np.ascontiguousarray(as_finite_array(p, f"parameters of {code.name}",
                                                      shape=(size,)))
        self.t0, self.t_step, self.compiled = float(t0), float(t_step), bool(compiled)
        self.name = code.name
        self.index = np.array(code.hess_index, dtype=np.int64).reshape(-1, 3)

    def prepare(self) -> float:
        """Compile the kernels (or load them from numba's cache); the seconds it took."""
        if compile_generated is None or not self.compiled:
            return 0.0
        import time
        t0 = time.perf_counter()
        compile_generated(self.code)
        return time.perf_counter() - t0

    def _inputs(self, X, U):
        X = np.ascontiguousarray(X, dtype=float)
        U = np.zeros((X.shape[0], 0)) if U is None else np.ascontiguousarray(U, dtype=float)
        T = self.t0 + self.t_step * np.arange(X.shape[0]) if self.code.timed \
            else np.zeros(X.shape[0])
        return X, U, T

    def values(self, X, U=None) -> np.ndarray:
        """y [B, k]."""
        X, U, T = self._inputs(X, U)
        return self.code.f(X, U, self.p, T)

    def derivatives(self, X, U=None):
        """(y_x [B, k, n], y_u [B, k, m], index [E, 3], values [B, E]) with index rows
        (output, j, k) over z = (x, u), j <= k."""
        X, U, T = self._inputs(X, U)
        B = X.shape[0]
        if compile_generated is not None and self.compiled:
            y_x, y_u = np.zeros((B, self.k, self.n)), np.zeros((B, self.k, self.m))
            values = np.empty((B, len(self.index)))
            compile_generated(self.code).derivatives(X, U, self.p, T, y_x, y_u, values)
        else:
            y_x, y_u, values = self.code.derivatives(X, U, self.p, T)
        return y_x, y_u, self.index, values

    def hessians(self, X, U=None) -> np.ndarray:
        """d2 y_i / dz2 [B, k, n+m, n+m]."""
        _, _, index, values = self.derivatives(X, U)
        H = np.zeros((values.shape[0], self.k, self.n + self.m, self.n + self.m))
        i, a, b = index.T
        H[:, i, a, b] = values
        H[:, i, b, a] = values
        return H
