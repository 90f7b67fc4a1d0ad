"""Robotarium: a unicycle path planned with DDP, run without and with feedback.

Mode "both": feed-forward, a planned drive back, then feed-forward + feedback. The planned
path is drawn on the arena floor; each experiment saves robotarium_<name>.npz in the
working directory. Edit SETTINGS below, then upload this file as it is. To run it locally
in the Robotarium simulator:

    pip install numpy scipy matplotlib cvxopt robotarium-python-simulator
    python main.py
"""

from __future__ import annotations

# One robot drives from the start pose of SETTINGS to its goal pose, around the floor
# obstacles, on a path planned with Differential Dynamic Programming (core_ddp, below);
# with fleet.robots > 1, that many robots are planned jointly, kept fleet.margin apart.
# Each experiment is planned from the poses measured at its start, before a robot moves.
# The planned path, start, goal and obstacles are drawn on the figure that the testbed
# projects on the floor. Built by `python -m submission --mode both` from the packages
# core_ddp and robotarium_app: after SETTINGS comes their code, one section per source file
# in one namespace, only what this run needs.

# ---- SETTINGS: the experiment ------------------------------------------------------------
# Poses are (x m, y m, theta rad) in the arena x in [-1.6, 1.6] m, y in [-1.0, 1.0] m; one
# step is 0.033 s. Every value is checked when the file starts, with the errors of
# `python -m robotarium_app`, before any robot moves. The defaults are the app's own
# (robotarium_app/config.py).
SETTINGS = {
    "experiment": {
        "mode": "both",   # "ff", "ffb" or "both" (ff, drive back to the start, ffb)
        "return_N": 500,  # steps of the planned drive back to the start (mode both)
    },
    "fleet": {
        "robots": 1,    # robots planned jointly and run together (1: plan.start to plan.goal)
        "starts": [],   # start poses [[x, y, theta], ...] ([]: on an ellipse)
        "goals": [],    # goal poses ([]: across the centre from the starts)
        "margin": 0.2,  # m between two robots' centres (about 0.135 m collide)
    },
    "plan": {
        "start": [-1.2, -0.6, 0.0],        # start pose (x m, y m, theta rad); the robot starts here
        "goal": [1.1, 0.55, 0.0],          # goal pose
        "N": 600,                          # steps of TIME_STEP (0.033 s): 19.8 s
        "Q": [0.0, 0.0, 0.0],              # running weights on x - goal
        "R": [0.001, 0.001],               # weights on the wheel speeds (rad/s)^2
        "Qf": [10000.0, 10000.0, 1000.0],  # terminal weights on x_N - goal
        "wheel_margin": 0.9,               # plan within this fraction of the wheel-speed limit
        "wall_clearance": 0.05,            # m kept from the walls beyond the robot radius
        "obstacles": [[0.0, 0.0, 0.25]],   # discs (x, y, radius m) drawn on the floor, avoided
        "obstacle_clearance": 0.03,        # m kept from an obstacle beyond the robot radius
        "barrier": "inverse",              # barrier function of the barrier states
        "alpha": 0.001,                    # barrier-state cost weight
        "warmup_scale": 0.1,               # warm-up solve: terminal weights Qf scaled by this ...
        "warmup_iterations": 30,           # ... for this many Gauss-Newton (iLQR) iterations
        "max_iter": 300,                   # then DDP ("hybrid") on the full cost, warm started
    },
}


import math
import numbers
import os
import sys
import time
import warnings
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Callable

import numpy as np
from scipy.linalg import lapack

# --- appkit/settings.py ---
# Settings as frozen dataclasses whose fields carry their checks: one loader for both apps.
#
#     @dataclass(frozen=True)
#     class PlanConfig:
#         N: int = setting(600, "steps of 0.033 s", positive=True)
#         goal: tuple = setting((1.1, 0.55, 0.0), "goal pose", length=3)
#         barrier: str = setting("inverse", "barrier function", choices=BARRIERS)
#
# A config is a frozen dataclass of such sections. `load(Config, path, overrides)`
# reads the defaults, then a TOML file, then `--set section.key=VALUE` overrides
# (`parse_set`); every value is checked against its field before anything runs,
# and an error names `section.key` and the value. `describe` lists the settings
# with their help (for a settings block, a docs page or `--help`).

def setting(default, help: str = "", *, choices=None, length=None, positive=False,
            nonnegative=False, at_most=None, check: Callable | None = None):
    """A dataclass field with its default, its help and its checks.

    choices: the allowed values of a string; length: the length (or the tuple of
    allowed lengths) of a vector of numbers; positive / nonnegative / at_most: bounds
    on a number (every entry of a vector); check: value -> checked value, raising
    ValueError(reason) for anything else (lists of obstacles, say).
    """
    meta = {"help": help, "choices": None if choices is None else tuple(choices),
            "length": (length,) if isinstance(length, int) else length, "positive": positive,
            "nonnegative": nonnegative, "at_most": at_most, "check": check}
    return field(default=default, metadata=meta)


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def check_value(name: str, f, value):
    """`value` checked against the field `f` of a section; ValueError naming `name`."""
    default, meta = f.default, f.metadata
    if meta.get("check") is not None:
        try:
            return meta["check"](value)
        except ValueError as exc:
            raise ValueError(f"{name} {exc}, got {value!r}") from None
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"{name} must be true or false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{name} must be an integer, got {value!r}")
    elif isinstance(default, float):
        if not _number(value):
            raise ValueError(f"{name} must be a finite number, got {value!r}")
        value = float(value)
    elif isinstance(default, str):
        if value not in meta.get("choices", ()):
            raise ValueError(f"{name} must be one of {meta['choices']}, got {value!r}")
        return value
    elif isinstance(default, tuple):
        lengths = meta.get("length")
        if not isinstance(value, (list, tuple)) or (lengths and len(value) not in lengths):
            what = " or ".join(map(str, lengths)) if lengths else "some"
            raise ValueError(f"{name} must be a list of {what} numbers, got {value!r}")
        if not all(_number(v) for v in value):
            raise ValueError(f"{name} must hold finite numbers, got {value!r}")
        value = tuple(float(v) for v in value)
    _bounds(name, meta, value)
    return value


def _bounds(name, meta, value):
    values = value if isinstance(value, tuple) else (value,)
    if meta.get("positive") and not all(v > 0 for v in values):
        raise ValueError(f"{name} must be positive, got {value!r}")
    if meta.get("nonnegative") and not all(v >= 0 for v in values):
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    if meta.get("at_most") is not None and not all(v <= meta["at_most"] for v in values):
        raise ValueError(f"{name} must be at most {meta['at_most']}, got {value!r}")


def apply(config, data, source: str = "config"):
    """A copy of `config` with the nested {section: {key: value}} `data` applied."""
    if not isinstance(data, dict):
        raise ValueError(f"{source} must map sections to settings, got {data!r}")
    sections = {f.name for f in fields(config)}
    updated = {}
    for section, values in data.items():
        if section not in sections:
            raise ValueError(f"unknown section [{section}] in {source}; known: {sorted(sections)}")
        if not isinstance(values, dict):
            raise ValueError(f"[{section}] in {source} must map keys to values, got {values!r}")
        current = getattr(config, section)
        known = {f.name: f for f in fields(current)}
        for key in values:
            if key not in known:
                raise ValueError(f"unknown key {section}.{key} in {source}; known: "
                                 f"{sorted(known)}")
        updated[section] = replace(current, **{k: check_value(f"{section}.{k}", known[k], v)
                                               for k, v in values.items()})
    return replace(config, **updated)


# --- core_ddp/_checks.py ---
# Input checks shared by the models and the solver: each error names the
# argument and what is wrong with it.

class InfeasibleStart(ValueError):
    """The problem is well formed but cannot start: the first rollout from x0 is not
    finite, or x0 is not strictly safe. (A receding-horizon controller counts it as a
    failed re-plan; any other ValueError is a wrong argument.)"""


def as_finite_array(value, name, *, ndim=None, shape=None) -> np.ndarray:
    """`value` as a float array, refusing non-numbers, NaN/inf and wrong shapes."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric, got {value!r}") from exc
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must be {ndim}-dimensional, got shape {arr.shape}")
    if shape is not None and arr.shape != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{name} must be finite, but {name}{list(bad)} = {arr[tuple(bad)]}")
    return arr


def check_symmetric_block(arr, name, *, rtol=1e-9, atol=1e-12):
    """Refuse a non-square or non-symmetric Hessian block (last two axes)."""
    if arr.ndim < 2 or arr.shape[-1] != arr.shape[-2]:
        raise ValueError(f"{name} must be square, got shape {arr.shape}")
    gap = np.abs(arr - np.swapaxes(arr, -1, -2))
    scale = atol + rtol * np.abs(arr).max(initial=0.0)
    if gap.max(initial=0.0) > scale:
        raise ValueError(f"{name} must be symmetric; largest asymmetry {gap.max():.3g}")


def as_weight_matrix(value, name, *, size=None) -> np.ndarray:
    """A square, symmetric, finite weight matrix (a vector means its diagonal)."""
    arr = as_finite_array(value, name)
    if arr.ndim == 1:
        arr = np.diag(arr)
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1]:
        raise ValueError(f"{name} must be a square matrix, got shape {arr.shape}")
    if size is not None and arr.shape[0] != size:
        raise ValueError(f"{name} must be {size}x{size}, got shape {arr.shape}")
    check_symmetric_block(arr, name)
    return arr


def memory_estimate(N: int, n: int, m: int) -> int:
    """Bytes a solve of N steps, n states and m controls holds at once, roughly: the
    trajectories and a trial, the derivative blocks, the gains and (numpy recursion) the
    augmented matrices, per step."""
    p = 1 + n + m
    per_step = 4 * n * n + 4 * n * m + 2 * m * m + 4 * (n + m) + p * p + (1 + n) * p
    return 8 * int(N) * per_step


def physical_memory() -> int | None:
    """This machine's physical memory in bytes, where the system says."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_memory(N: int, n: int, m: int, name: str):
    """ValueError naming `name` when N steps cannot fit in this machine's memory."""
    need, have = memory_estimate(N, n, m), physical_memory()
    if have is not None and need > have:
        raise ValueError(f"{name} = {N} steps (n = {n}, m = {m}) need about "
                         f"{_size(need)} of memory; this machine has {_size(have)}")


def _size(b: float) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB"):
        if b < 1024 or unit == "TB":
            return f"{b:.0f} {unit}" if unit == "B" else f"{b:.1f} {unit}"
        b /= 1024


# --- core_ddp/models.py ---
# What a problem is made of: discrete-time dynamics and a cost.
#
# Every method is batched over the horizon: a leading axis of length B (usually
# N, the number of steps) indexes time, so numpy does the heavy lifting and only
# the backward recursion walks the steps one by one.
#
# Shapes (n states, m controls):
#
# * ``X: [B, n]``, ``U: [B, m]``;
# * dynamics ``f(X, U) -> [B, n]``, ``jacobians(X, U) -> (f_x [B, n, n], f_u [B, n, m])``,
#   ``hessian_contraction(X, U, lam) -> (f_xx [B, n, n], f_ux [B, m, n], f_uu [B, m, m])``
#   where ``lam: [B, n]`` and each block is ``sum_i lam[:, i] * d2 f_i``, or
#   ``hessian_entries(X, U) -> (index [E, 3], values [B, E])``, its sparse
#   entries (`SecondOrder`);
# * running cost ``running(X, U) -> [B]`` and ``running_derivatives(X, U) ->
#   (l_x [B, n], l_u [B, m], l_xx [B, n, n], l_ux [B, m, n], l_uu [B, m, m])``;
# * terminal cost ``terminal(x) -> float`` and ``terminal_derivatives(x) ->
#   (l_x [n], l_xx [n, n])``.
#
# Row b of a running evaluation is time step b of the horizon, which is how a
# cost with a time-varying reference knows the time.

class FiniteDifferenceWarning(UserWarning):
    """A model without exact derivatives: central finite differences are used (slower)."""


_warned: set = set()


def _warn_once(model, what: str):
    name = type(model).__name__
    if (name, what) in _warned:
        return
    _warned.add((name, what))
    warnings.warn(f"{name} has no {what}: core_ddp takes central finite differences of "
                  f"{'f' if what == 'jacobians' else 'its jacobians'} ({2 * (model.n + model.m)} "
                  f"evaluations per step, and less accurate); core_ddp.define gives exact "
                  f"derivatives from one definition", FiniteDifferenceWarning, stacklevel=4)


def _central(fun, Z, h):
    """d fun / d Z per row by central differences of relative step h: Z [B, d] -> [B, *, d]."""
    cols = []
    for j in range(Z.shape[1]):
        step = h * np.maximum(1.0, np.abs(Z[:, j]))
        dz = np.zeros_like(Z)
        dz[:, j] = step
        diff = np.asarray(fun(Z + dz)) - np.asarray(fun(Z - dz))
        cols.append(diff / (2.0 * step.reshape((-1,) + (1,) * (diff.ndim - 1))))
    return np.stack(cols, axis=-1)


def finite_difference_jacobians(f, X, U, h=6e-6):
    """(f_x [B, n, n], f_u [B, n, m]) of f(X, U) by central differences."""
    return _central(lambda Z: f(Z, U), X, h), _central(lambda Z: f(X, Z), U, h)


class SecondOrder:
    # The second derivatives of a model, in either of two forms; implement one.
    #
    # ``hessian_contraction(X, U, lam)``: (f_xx [B, n, n], f_ux [B, m, n],
    # f_uu [B, m, m]) = sum_i lam[:, i] d2 f_i, for lam: [B, n].
    #
    # ``hessian_entries(X, U)``: (index [E, 3] of int, values [B, E]), the
    # entries of d2 f_i / dz2 at z = (x, u) that the model knows can be
    # nonzero: T[b, i, j, k] = T[b, i, k, j] = values[b, e] for (i, j, k) =
    # index[e], each listed once with j <= k, every other entry zero. The
    # backward pass contracts these with V'_x at each step, so a sparse list
    # is what makes the DDP term cheap.
    #
    # Each defaults to the other: the entries from the contraction at every
    # basis vector (dense), the contraction from the entries. A model with
    # neither gets every entry by central differences of its jacobians (dense,
    # with a `FiniteDifferenceWarning` once).

    def hessian_contraction(self, X: np.ndarray, U: np.ndarray, lam: np.ndarray):
        return contraction_from_entries(*self.hessian_entries(X, U), lam, self.n, self.m)

    def hessian_entries(self, X: np.ndarray, U: np.ndarray):
        if type(self).hessian_contraction is not SecondOrder.hessian_contraction:
            return entries_from_contraction(self.hessian_contraction, X, U, self.n, self.m,
                                            type(self).__name__)
        _warn_once(self, "second derivatives")
        return finite_difference_entries(self, X, U)


def finite_difference_entries(model, X, U, h=1e-4):
    """Every entry (i, j <= k) of d2 f_i / dz2 by central differences of model.jacobians."""
    n, m = model.n, model.m

    def jac(Z):
        f_x, f_u = model.jacobians(Z[:, :n], Z[:, n:])
        return np.concatenate([f_x, f_u], axis=2)

    T = _central(jac, np.concatenate([X, U], axis=1), h)          # [B, n, n+m, n+m]
    T = 0.5 * (T + np.swapaxes(T, 2, 3))
    j, k = np.triu_indices(n + m)
    index = np.array([(i, a, b) for i in range(n) for a, b in zip(j, k)], dtype=np.int64)
    return index, T[:, index[:, 0], index[:, 1], index[:, 2]]


def check_contraction(blocks, B, n, m, who):
    """Refuse (f_xx, f_ux, f_uu) of the wrong shapes, naming the block (f_ux is d2 / du dx:
    rows u, columns x)."""
    expected = {"f_xx": (B, n, n), "f_ux": (B, m, n), "f_uu": (B, m, m)}
    if not (isinstance(blocks, (tuple, list)) and len(blocks) == 3):
        raise ValueError(f"hessian_contraction of {who} must return (f_xx, f_ux, f_uu), "
                         f"got {type(blocks).__name__}")
    for (name, shape), block in zip(expected.items(), blocks):
        got = np.shape(block)
        if got != shape:
            hint = " (that is f_xu: rows x, columns u; transpose it)" \
                if name == "f_ux" and got == (B, n, m) and n != m else ""
            raise ValueError(f"hessian_contraction of {who} returned {name} of shape {got}, "
                             f"expected {shape}{hint}")


_checked_index: list = [None, None]     # the last index checked, and its (n, m)


def check_entries(index, values, B, n, m, who):
    """Refuse `hessian_entries` that the backward pass cannot use, naming what is wrong."""
    values = np.asarray(values)
    if index is _checked_index[0] and _checked_index[1] == (n, m) and \
            values.shape == (B, len(index)):
        return              # the same index array as last time (a model's own constant)
    index = np.asarray(index)
    if index.ndim != 2 or index.shape[1:] != (3,) or values.shape != (B, index.shape[0]):
        raise ValueError(f"hessian_entries of {who} must be index (E, 3) and values ({B}, E), "
                         f"got {index.shape} and {values.shape}")
    i, j, k = index.T if index.size else (np.zeros(0),) * 3
    bad = ~((0 <= i) & (i < n) & (0 <= j) & (j <= k) & (k < n + m))
    if np.any(bad):
        e = int(np.argmax(bad))
        raise ValueError(f"hessian_entries of {who}: entry {e} is {tuple(index[e])}; each must "
                         f"be (i, j, k) with 0 <= i < {n} and 0 <= j <= k < {n + m}")
    p = n + m
    if len(np.unique((i * p + j) * p + k)) != len(index):
        raise ValueError(f"hessian_entries of {who} lists some (i, j, k) more than once")
    _checked_index[:] = [index, (n, m)]


def dense_tensor(index, values, n, m) -> np.ndarray:
    """T [B, n, n+m, n+m] from `hessian_entries` (index [E, 3], values [B, E])."""
    p = n + m
    T = np.zeros((values.shape[0], n, p, p))
    i, j, k = np.asarray(index).T
    T[:, i, j, k] = values
    T[:, i, k, j] = values
    return T


def contract_entries(index, values, lam, p) -> np.ndarray:
    """H [B, p, p] = sum_i lam[:, i] d2 f_i / dz2 from `hessian_entries`; p = n + m."""
    i, j, k = np.asarray(index).T
    cells, pair = np.unique(j * p + k, return_inverse=True)   # the distinct (j, k) cells
    gather = np.zeros((len(i), len(cells)))                    # entry e -> its cell
    gather[np.arange(len(i)), pair] = 1.0
    summed = (lam[:, i] * values) @ gather                     # [B, cells]
    H = np.zeros((lam.shape[0], p * p))
    H[:, cells] = summed
    H[:, (cells % p) * p + cells // p] = summed                # (k, j), the same for j = k
    return H.reshape(-1, p, p)


def contraction_from_entries(index, values, lam, n, m):
    """(f_xx, f_ux, f_uu) = sum_i lam_i d2 f_i from `hessian_entries`."""
    H = contract_entries(index, values, lam, n + m)
    return H[:, :n, :n], H[:, n:, :n], H[:, n:, n:]


def entries_from_contraction(contract, X, U, n, m, who="the model"):
    """Every entry (i, j <= k) of d2 f_i / dz2, from a contraction at the n basis vectors."""
    B, p = X.shape[0], n + m
    blocks = contract(np.repeat(X, n, axis=0), np.repeat(U, n, axis=0),
                      np.tile(np.eye(n), (B, 1)))
    check_contraction(blocks, B * n, n, m, who)
    f_xx, f_ux, f_uu = blocks
    T = np.empty((B * n, p, p))
    T[:, :n, :n] = f_xx
    T[:, n:, :n] = f_ux
    T[:, :n, n:] = np.swapaxes(f_ux, 1, 2)
    T[:, n:, n:] = f_uu
    j, k = np.triu_indices(p)
    index = np.array([(i, a, b) for i in range(n) for a, b in zip(j, k)], dtype=np.int64)
    return index, T.reshape(B, n, p, p)[:, index[:, 0], index[:, 1], index[:, 2]]


class Dynamics(SecondOrder):
    # Base class of discrete-time dynamics x_{k+1} = f(x_k, u_k).
    #
    # Subclasses set ``n`` and ``m`` and implement ``f``, and for speed and
    # accuracy ``jacobians`` and one form of `SecondOrder` (without them central
    # finite differences are taken, with a `FiniteDifferenceWarning` once);
    # `core_ddp.define` generates all of it from one definition. ``step`` (one
    # unbatched transition, used by the rollout) defaults to a one-row call of
    # ``f``. ``derivatives`` returns everything the solver needs in one call;
    # override it where the parts share work.

    n: int
    m: int

    def f(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """x: [n], u: [m] -> x_next: [n]."""
        return self.f(x[None, :], u[None, :])[0]

    def jacobians(self, X: np.ndarray, U: np.ndarray):
        """(f_x [B, n, n], f_u [B, n, m]); default: central finite differences of f."""
        _warn_once(self, "jacobians")
        return finite_difference_jacobians(self.f, X, U)

    def derivatives(self, X: np.ndarray, U: np.ndarray, second_order: bool = True,
                    compiled: bool = True):
        """(f_x [B, n, n], f_u [B, n, m], index [E, 3], values [B, E]) along the rows of X,
        U; index and values (the `hessian_entries`) are None when not second_order;
        compiled: a model with compiled code may use it."""
        f_x, f_u = self.jacobians(X, U)
        if not second_order:
            return f_x, f_u, None, None
        index, values = self.hessian_entries(X, U)
        return f_x, f_u, index, values


class Cost:
    """Base class of a cost J = sum_k l(x_k, u_k) + l_f(x_N).

    ``total(X, U)`` with ``X: [N+1, n]``, ``U: [N, m]`` is the objective the
    solver minimises. Costs add: ``cost_a + cost_b``.
    """

    n: int
    m: int

    def running(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def terminal(self, x: np.ndarray) -> float:
        raise NotImplementedError

    def running_derivatives(self, X: np.ndarray, U: np.ndarray):
        raise NotImplementedError

    def terminal_derivatives(self, x: np.ndarray):
        raise NotImplementedError

    def total(self, X: np.ndarray, U: np.ndarray) -> float:
        return float(np.sum(self.running(X[:-1], U)) + self.terminal(X[-1]))

    def __add__(self, other: "Cost") -> "SumCost":
        return SumCost(self, other)


def constant_rows(a) -> bool:
    """Whether every row of a [B, ...] is the same array (a broadcast view, stride 0)."""
    return isinstance(a, np.ndarray) and a.ndim >= 1 and a.strides[0] == 0


def add_blocks(a, b):
    """a + b for derivative blocks [B, ...], kept a broadcast view when both are constant."""
    if constant_rows(a) and constant_rows(b):
        return np.broadcast_to(a[0] + b[0], np.broadcast_shapes(a.shape, b.shape))
    return a + b


class SumCost(Cost):
    """The sum of two costs of the same dimensions."""

    def __init__(self, a: Cost, b: Cost):
        if (a.n, a.m) != (b.n, b.m):
            raise ValueError(
                f"cannot add costs of dimensions (n, m) = {(a.n, a.m)} and {(b.n, b.m)}"
            )
        self.a, self.b, self.n, self.m = a, b, a.n, a.m

    def running(self, X, U):
        return self.a.running(X, U) + self.b.running(X, U)

    def terminal(self, x):
        return self.a.terminal(x) + self.b.terminal(x)

    def running_derivatives(self, X, U):
        return tuple(add_blocks(p, q) for p, q in zip(self.a.running_derivatives(X, U),
                                                      self.b.running_derivatives(X, U)))

    def terminal_derivatives(self, x):
        return tuple(p + q for p, q in zip(self.a.terminal_derivatives(x),
                                           self.b.terminal_derivatives(x)))


class QuadraticCost(Cost):
    """J = sum_{k<N} [0.5 dx_k^T Q dx_k + 0.5 du_k^T R du_k + dx_k^T S du_k + q^T dx_k + r^T du_k]
           + 0.5 dx_N^T Qf dx_N + qf^T dx_N,   dx = x - x_ref, du = u - u_ref.

    Q, Qf: [n, n] symmetric; R: [m, m] symmetric; S: [n, m] cross term; q, qf:
    [n] and r: [m] linear terms (S, q, r, qf default to zero). ``x_ref`` is [n]
    or, for a time-varying reference, [N+1, n] (row N is the terminal
    reference); ``u_ref`` is [m] or [N, m]. Both default to zero.
    """

    def __init__(self, Q, R, Qf, x_ref=None, u_ref=None, *, S=None, q=None, r=None, qf=None):
        self.Q = as_weight_matrix(Q, "Q")
        self.R = as_weight_matrix(R, "R")
        self.Qf = as_weight_matrix(Qf, "Qf", size=self.Q.shape[0])
        self.n, self.m = n, m = self.Q.shape[0], self.R.shape[0]
        self.S = np.zeros((n, m)) if S is None else as_finite_array(S, "S", shape=(n, m))
        self.q = np.zeros(n) if q is None else as_finite_array(q, "q", shape=(n,))
        self.r = np.zeros(m) if r is None else as_finite_array(r, "r", shape=(m,))
        self.qf = np.zeros(n) if qf is None else as_finite_array(qf, "qf", shape=(n,))
        self.x_ref = self._reference(x_ref, "x_ref", self.n)
        self.u_ref = self._reference(u_ref, "u_ref", self.m)
        self._linear_terms = bool(np.any(self.S) or np.any(self.q) or np.any(self.r))

    @staticmethod
    def _reference(ref, name, size):
        if ref is None:
            return np.zeros(size)
        ref = as_finite_array(ref, name)
        if ref.shape[-1:] != (size,) or ref.ndim > 2:
            raise ValueError(f"{name} must have shape ({size},) or (steps, {size}), "
                             f"got {ref.shape}")
        return ref

    def _rows(self, ref, nb):
        if ref.ndim == 1:
            return ref
        if ref.shape[0] < nb:
            raise ValueError(f"time-varying reference has {ref.shape[0]} rows, horizon needs {nb}")
        return ref[:nb]

    def running(self, X, U):
        dx = X - self._rows(self.x_ref, X.shape[0])
        du = U - self._rows(self.u_ref, U.shape[0])
        out = 0.5 * (((dx @ self.Q) * dx).sum(axis=1) + ((du @ self.R) * du).sum(axis=1))
        if self._linear_terms:
            out += ((dx @ self.S) * du).sum(axis=1) + dx @ self.q + du @ self.r
        return out

    def total(self, X, U):
        return float(np.sum(self.running(X[:-1], U)) + self.terminal(X[-1]))

    def _terminal_ref(self):
        return self.x_ref if self.x_ref.ndim == 1 else self.x_ref[-1]

    def terminal(self, x):
        dx = x - self._terminal_ref()
        return 0.5 * float(dx @ self.Qf @ dx) + float(self.qf @ dx)

    def running_derivatives(self, X, U):
        nb = X.shape[0]
        dx = X - self._rows(self.x_ref, nb)
        du = U - self._rows(self.u_ref, nb)
        l_x, l_u = dx @ self.Q, du @ self.R
        if self._linear_terms:
            l_x, l_u = l_x + du @ self.S.T + self.q, l_u + dx @ self.S + self.r
        return (l_x, l_u, np.broadcast_to(self.Q, (nb, self.n, self.n)),
                np.broadcast_to(self.S.T, (nb, self.m, self.n)),
                np.broadcast_to(self.R, (nb, self.m, self.m)))

    def terminal_derivatives(self, x):
        return self.Qf @ (x - self._terminal_ref()) + self.qf, self.Qf


# --- core_ddp/barrier.py ---
# Discrete barrier states (DBaS): obstacle avoidance as augmented dynamics.
#
# Almubarak, Stachowicz, Sadegh and Theodorou, "Safety Embedded Differential
# Dynamic Programming using Discrete Barrier States" (IEEE RA-L 2022). Given
# dynamics x+ = f(x, u) and safety functions h_i(x) (safe where h_i > 0), the
# augmented system is
#
#     z = (x, w),   x+ = f(x, u),   w+ = beta(f(x, u)) - beta(x_eq),
#
# with one barrier state per obstacle (``combine="each"``, beta_i = B(h_i)), one
# on the product of the h_i (``combine="product"``, beta = B(prod_i h_i), one
# state for all), or one on the product of each group of h_i (``combine`` a list of
# lists of indices: one robot's walls in one state, say). B is a barrier function:
#
#     "log": -log h,   "inverse": 1 / h,   "log-ratio": -log(h / (h + 1)).
#
# Derivatives follow from the chain rule: with J = [f_x, f_u] and the gradient
# and Hessian of beta at y = f(x, u),
#
#     d w+ / dz = beta_y J,
#     d2 (lam . z+) = sum_i (lam_x + sum_j lam_w,j beta_j,y)_i d2 f_i
#                     + J^T (sum_j lam_w,j beta_j,yy) J.
#
# A state with some h_i <= 0 (where B is undefined, or where a product could
# turn positive again) has NaN barrier states, so the solver's line search
# rejects any rollout that leaves the safe set.  The cost of the barrier states
# is `BarrierStateCost`, d(w) = alpha ||w||^2, added to the original
# cost lifted with `LiftedCost`.

BARRIERS = ("log", "inverse", "log-ratio")
COMBINES = ("product", "each")


# ---- safety functions ---------------------------------------------------------------
class SafetyFunction:
    """h(x) > 0 on the safe set. Batched: h(X) [B], gradient(X) [B, n], hessian(X) [B, n, n]."""

    name = "h"

    def h(self, X):
        raise NotImplementedError

    def gradient(self, X):
        raise NotImplementedError

    def hessian(self, X):
        raise NotImplementedError


class QuadraticSafety(SafetyFunction):
    """h = x^T A x + b^T x + c (A symmetric): balls, half-spaces, ellipsoids, slabs.

    The barrier dynamics evaluate all quadratic safety functions of a problem
    together, in one batched expression.
    """

    def __init__(self, A, b, c, name="h"):
        self.A = as_finite_array(A, f"{name} A", ndim=2)
        self.b = as_finite_array(b, f"{name} b", ndim=1)
        self.c = float(c)
        self.n, self.name = self.b.shape[0], name
        if self.A.shape != (self.n, self.n) or not np.allclose(self.A, self.A.T):
            raise ValueError(f"{name}: A must be symmetric {self.n}x{self.n}, got {self.A.shape}")

    def h(self, X):
        """X: [B, >= n]; extra columns (barrier states) are ignored."""
        X = X[:, : self.n]
        return np.einsum("bi,ij,bj->b", X, self.A, X) + X @ self.b + self.c

    def gradient(self, X):
        return 2.0 * X[:, : self.n] @ self.A + self.b

    def hessian(self, X):
        return np.broadcast_to(2.0 * self.A, (X.shape[0], self.n, self.n))


class Ball(QuadraticSafety):
    """Outside a ball: h = sum_k (x[indices[k]] - center[k])^2 - radius^2."""

    def __init__(self, center, radius, indices, n, name="ball"):
        center = as_finite_array(center, f"{name} center", ndim=1)
        indices = np.asarray(indices, dtype=int)
        if indices.shape != center.shape:
            raise ValueError(f"{name}: indices {indices} must match center {center}")
        if not (np.isfinite(radius) and radius > 0):
            raise ValueError(f"{name}: radius must be positive, got {radius!r}")
        if indices.min() < 0 or indices.max() >= n:
            raise ValueError(f"{name}: indices {indices} outside the state of size {n}")
        A = np.zeros((n, n))
        A[indices, indices] = 1.0
        b = np.zeros(n)
        b[indices] = -2.0 * center
        super().__init__(A, b, center @ center - radius**2, name)
        self.center, self.radius, self.indices = center, float(radius), indices


class Separation(QuadraticSafety):
    """Two points kept apart: h = sum_k (x[a_k] - x[b_k])^2 - distance^2 (the centres of
    two robots of a fleet, say, with a = (x_i, y_i) and b = (x_j, y_j) of the joint state)."""

    def __init__(self, a, b, distance, n, name="separation"):
        a, b = np.asarray(a, dtype=int), np.asarray(b, dtype=int)
        if a.shape != b.shape or a.ndim != 1 or np.intersect1d(a, b).size:
            raise ValueError(f"{name}: a {a} and b {b} must be disjoint lists of the same length")
        if not (np.isfinite(distance) and distance > 0):
            raise ValueError(f"{name}: distance must be positive, got {distance!r}")
        if min(a.min(), b.min()) < 0 or max(a.max(), b.max()) >= n:
            raise ValueError(f"{name}: indices outside the state of size {n}")
        A = np.zeros((n, n))
        A[a, a] = A[b, b] = 1.0
        A[a, b] = A[b, a] = -1.0
        super().__init__(A, np.zeros(n), -float(distance) ** 2, name)
        self.first, self.second, self.distance = a, b, float(distance)


class HalfSpace(QuadraticSafety):
    """h = a . x - b (safe on the side a points to)."""

    def __init__(self, a, b, name="half-space"):
        a = as_finite_array(a, f"{name} a", ndim=1)
        super().__init__(np.zeros((a.shape[0], a.shape[0])), a, -float(b), name)


# ---- barrier functions B(h) with B', B'' ----------------------------------------------
def barrier_function(kind):
    """(B, B', B'') of the named barrier, each a function of h > 0."""
    if kind == "log":
        return (lambda h: -np.log(h), lambda h: -1.0 / h, lambda h: 1.0 / h**2)
    if kind == "inverse":
        return (lambda h: 1.0 / h, lambda h: -1.0 / h**2, lambda h: 2.0 / h**3)
    if kind == "log-ratio":
        return (lambda h: np.log1p(1.0 / h), lambda h: -1.0 / h + 1.0 / (h + 1.0),
                lambda h: 1.0 / h**2 - 1.0 / (h + 1.0) ** 2)
    raise ValueError(f"barrier must be one of {BARRIERS}, got {kind!r}")


class BarrierDynamics(Dynamics):
    """The augmented system z = (x, w) around `base` dynamics (see the module docstring).

    safety: list of `SafetyFunction`; x_eq: [n] target equilibrium (must be
    safe); barrier: "log" | "inverse" | "log-ratio"; combine: "each" (one
    state per h_i), "product" (one state on prod h_i) or groups [[i, ...], ...]
    (one state on the product of each group; every h_i in exactly one group).
    """

    def __init__(self, base: Dynamics, safety, x_eq, barrier="log", combine="each"):
        self.B, self.dB, self.ddB = barrier_function(barrier)
        if not safety:
            raise ValueError("safety must hold at least one safety function")
        self.base, self.safety = base, list(safety)
        self.groups = _groups(combine, len(self.safety))
        self.barrier, self.combine = barrier, combine if isinstance(combine, str) else "groups"
        self.nx, self.m = base.n, base.m
        if all(isinstance(s, QuadraticSafety) for s in self.safety):
            self._A = np.stack([s.A for s in self.safety])          # [p, nx, nx]
            self._b = np.stack([s.b for s in self.safety])          # [p, nx]
            self._c = np.array([s.c for s in self.safety])          # [p]
            # the support S: the states some h_i depends on (positions, for balls)
            self._S = np.flatnonzero(np.any(self._A != 0, axis=(0, 2))
                                     | np.any(self._b != 0, axis=0))
            self._A_S = np.ascontiguousarray(self._A[:, self._S][:, :, self._S])   # [p, s, s]
            self._b_S = np.ascontiguousarray(self._b[:, self._S])                  # [p, s]
        else:
            self._A = None
            self._S = np.arange(self.nx)
        self.q = len(self.groups)
        self.n = self.nx + self.q
        self._group_of = np.empty(len(self.safety), dtype=np.int64)   # state of each h_i
        for r, g in enumerate(self.groups):
            self._group_of[g] = r
        # The states each barrier row depends on, as positions in S (its own safety
        # functions' support; all of S for a safety function that is not quadratic).
        if self._A is not None:
            own = [np.flatnonzero(np.any(self._A_S[i] != 0, axis=0) | (self._b_S[i] != 0))
                   for i in range(len(self.safety))]
        else:
            own = [np.arange(len(self._S))] * len(self.safety)
        self._row_support = [np.unique(np.concatenate([own[i] for i in g]))
                             for g in self.groups]
        x_eq = as_finite_array(x_eq, "x_eq", shape=(self.nx,))
        h_eq = self._h(x_eq[None])[0]
        if np.any(h_eq <= 0):
            i = int(np.argmin(h_eq))
            raise ValueError(f"x_eq is not strictly safe: {self.safety[i].name} = {h_eq[i]:.6g}")
        self.x_eq = x_eq
        self.beta_eq = self._beta(x_eq[None])[0]
        self.name = f"{getattr(base, 'name', type(base).__name__)} with barrier states"
        names = getattr(base, "state_names", None) or [f"x{i}" for i in range(base.n)]
        self.state_names = tuple(names) + tuple(
            "w" if self.q == 1 and len(self.safety) > 1
            else f"w ({', '.join(self.safety[i].name for i in g)})" for g in self.groups)

    # -- barrier of the combined safety functions -----------------------------------
    def _h(self, X):
        """h_i(X) [B, p]."""
        if self._A is not None:
            return self._quadratic(X[:, self._S])[0]
        return np.stack([s.h(X) for s in self.safety], axis=1)

    def _quadratic(self, XS):
        """h [B, p] and G = dh/dx_S [B, p, s] of the quadratic safety functions, from the
        support of the states XS = X[:, S] [B, s] (A and b are zero outside it)."""
        p, n = self._b_S.shape
        AX = (XS @ self._A_S.reshape(p * n, n).T).reshape(XS.shape[0], p, n)   # A_i x
        return np.einsum("bpi,bi->bp", AX, XS) + XS @ self._b_S.T + self._c, 2.0 * AX + self._b_S

    def _beta(self, X):
        """beta(x) [B, q]; NaN wherever some h_i <= 0."""
        h = self._h(X)
        H = self._combined(h)
        with np.errstate(all="ignore"):
            beta = self.B(H)
        beta[np.any(h <= 0, axis=1)] = np.nan
        return beta

    def _beta_derivatives(self, X):
        """beta [B, q], beta_y [B, q, s], beta_yy [B, q, s, s] at X [B, nx]: derivatives
        with respect to the support x_S, the s states the safety functions depend on."""
        if self._A is not None:
            h, G = self._quadratic(X[:, self._S])                         # [B, p], [B, p, s]
            Hh = np.broadcast_to(2.0 * self._A_S, (X.shape[0],) + self._A_S.shape)  # [B, p, s, s]
        else:
            h = self._h(X)
            G = np.stack([s.gradient(X) for s in self.safety], axis=1)   # [B, p, n]
            Hh = np.stack([s.hessian(X) for s in self.safety], axis=1)   # [B, p, n, n]
        if self.combine != "each":
            parts = [self._product(h[:, g], G[:, g], Hh[:, g],
                                   None if self._A is None else self._A_S[g])
                     for g in self.groups]
            h, G, Hh = (np.stack(a, axis=1) for a in zip(*parts))
        with np.errstate(all="ignore"):
            beta, d1, d2 = self.B(h), self.dB(h), self.ddB(h)
        beta_y = d1[:, :, None] * G
        beta_yy = d2[:, :, None, None] * (G[:, :, :, None] * G[:, :, None, :]) \
            + d1[:, :, None, None] * Hh
        return beta, beta_y, beta_yy

    @staticmethod
    def _product(h, G, Hh, A):
        """H = prod_i h_i of one group and its derivatives: [B], [B, s], [B, s, s]. H_y =
        sum_i o_i G_i and H_yy = sum_i o_i Hh_i + G^T R G, with o_i = prod_{l != i} h_l and
        R_ij = prod_{l != i, j} h_l (i != j), R_ii = 0. A: the constant Hessians / 2
        [p, s, s] of quadratic safety functions (or None)."""
        B, p = h.shape
        if p == 1:
            return h[:, 0], G[:, 0], Hh[:, 0]
        others = np.stack([np.prod(np.delete(h, i, axis=1), axis=1) for i in range(p)], 1)
        R = np.zeros((B, p, p))
        for i in range(p):
            for j in range(p):
                if i != j:
                    R[:, i, j] = np.prod(np.delete(h, [i, j], axis=1), axis=1)
        gH = np.einsum("bi,bin->bn", others, G)
        n = G.shape[2]
        if A is not None:     # constant Hh: one [B, p] x [p, s*s] product
            hH = (others @ (2.0 * A).reshape(p, n * n)).reshape(B, n, n)
        else:
            hH = np.einsum("bi,binm->bnm", others, Hh)
        return np.prod(h, axis=1), gH, hH + np.swapaxes(G, 1, 2) @ (R @ G)

    def _combined(self, h):
        """H [B, q]: each group's product of h [B, p] (h itself for "each")."""
        if self.combine == "each":
            return h
        return np.stack([np.prod(h[:, g], axis=1) for g in self.groups], axis=1)

    # -- public helpers -------------------------------------------------------------
    def lift(self, x, name="x0") -> np.ndarray:
        """z = (x, w) [n] for a state x [nx]; InfeasibleStart naming a violated h_i."""
        x = as_finite_array(x, name, shape=(self.nx,))
        h = self._h(x[None])[0]
        if np.any(h <= 0):
            i = int(np.argmin(h))
            raise InfeasibleStart(f"{name} is not strictly safe: {self.safety[i].name}({name}) "
                                  f"= {h[i]:.6g} <= 0")
        return np.concatenate([x, self._beta(x[None])[0] - self.beta_eq])

    def gains_on_x(self, K, Z) -> np.ndarray:
        """Feedback gains on x alone, K_x + K_w beta_x(x): [N, m, nx].

        K: [N, m, n] gains on z = (x, w) about Z: [>= N, n]. Since w = beta(x) -
        beta(x_eq) is a function of x, a controller that measures only x
        feeds back through both blocks (chain rule).
        """
        N = K.shape[0]
        _, beta_y, _ = self._beta_derivatives(Z[:N, : self.nx])     # [N, q, s]
        K_x = K[:, :, : self.nx].copy()
        K_x[:, :, self._S] += K[:, :, self.nx :] @ beta_y
        return K_x

    def min_h(self, Z) -> np.ndarray:
        """The minimum of every h_i over the states Z [T, n] (or [T, nx]): [p]."""
        return self._h(Z[:, : self.nx]).min(axis=0)

    def summary(self, Z, U) -> dict:
        """What `solve` reports in `result.info`."""
        return {"min_h": self.min_h(Z).tolist(),
                "safety_functions": [s.name for s in self.safety]}

    # -- Dynamics interface -------------------------------------------------------
    def f(self, Z, U):
        Y = self.base.f(Z[:, : self.nx], U)
        return np.concatenate([Y, self._beta(Y) - self.beta_eq], axis=1)

    def step(self, z, u):
        y = self.base.step(z[: self.nx], u)
        if self._A is not None:   # the rollout's hot path
            h = (self._A @ y) @ y + self._b @ y + self._c
            H = h if self.combine == "each" else self._combined(h[None])[0]
            with np.errstate(all="ignore"):
                w = self.B(H) - self.beta_eq
            if not (h > 0).all():
                w[:] = np.nan
            return np.concatenate([y, w])
        return np.concatenate([y, self._beta(y[None])[0] - self.beta_eq])

    def derivatives(self, Z, U, second_order: bool = True, compiled: bool = True):
        """(g_x, g_u, index, values) of the augmented system along (Z, U), from one
        evaluation of the base model's derivatives (`Dynamics.derivatives`)."""
        nx, S = self.nx, self._S
        X = Z[:, :nx]
        f_x, f_u, index_f, values_f = self.base.derivatives(X, U, second_order, compiled)
        _, beta_y, beta_yy = self._beta_derivatives(self.base.f(X, U))
        B = X.shape[0]
        g_x = np.zeros((B, self.n, self.n))
        g_x[:, :nx, :nx] = f_x
        g_x[:, nx:, :nx] = beta_y @ f_x[:, S]
        g_u = np.concatenate([f_u, beta_y @ f_u[:, S]], axis=1)
        if not second_order:
            return g_x, g_u, None, None
        index, values = self._entries(f_x, f_u, np.asarray(index_f), values_f, beta_y, beta_yy)
        return g_x, g_u, index, values

    def jacobians(self, Z, U):
        return self.derivatives(Z, U, second_order=False)[:2]

    def hessian_entries(self, Z, U):
        return self.derivatives(Z, U)[2:]

    def _entries(self, f_x, f_u, index_f, values_f, beta_y, beta_yy):
        """The base model's entries on the x rows; on each barrier row
        beta_y . d2 f_S + J_S^T beta_yy J_S, J_S = d f_S / d(x, u) the rows of the
        support, dense over the (x, u) columns it touches (for balls around a
        position: the positions and velocities). w rows and columns stay zero:
        w+ does not depend on w. Indices are in z = (x, w, u)."""
        nx, q, S = self.nx, self.q, self._S
        J_S = np.concatenate([f_x[:, S], f_u[:, S]], axis=2)        # [B, s, nx + m]
        touched = np.any(J_S != 0, axis=0)                          # [s, nx + m]
        index, values = [index_f], [values_f]
        for r in range(q):
            # Row r depends on the states R of its own safety functions only (one robot's
            # position, say), and its entries on the (x, u) columns those rows touch.
            R = self._row_support[r]                                 # positions in S
            on_R = np.isin(index_f[:, 0], S[R])
            cols = np.union1d(np.flatnonzero(touched[R].any(axis=0)),
                              index_f[on_R, 1:].ravel())
            J_C = J_S[:, R][:, :, cols]                              # [B, r, c]
            local = np.stack([np.searchsorted(S[R], index_f[on_R, 0]),
                              np.searchsorted(cols, index_f[on_R, 1]),
                              np.searchsorted(cols, index_f[on_R, 2])], axis=1)
            H = contract_entries(local, values_f[:, on_R], beta_y[:, r][:, R], len(cols)) + \
                np.swapaxes(J_C, 1, 2) @ beta_yy[:, r][:, R][:, :, R] @ J_C   # [B, c, c]
            j, k = np.triu_indices(len(cols))
            index.append(np.stack([np.full_like(j, nx + r), cols[j], cols[k]], axis=1))
            values.append(H[:, j, k])
        index = np.concatenate(index).astype(np.int64)
        index[:, 1:] += q * (index[:, 1:] >= nx)                  # (x, u) -> (x, w, u)
        return index, np.concatenate(values, axis=1)


class LiftedCost(Cost):
    """A cost of x used on z = (x, w): derivatives padded with zeros for w."""

    def __init__(self, cost: Cost, q: int):
        self.cost, self.q = cost, q
        self.nx, self.m = cost.n, cost.m
        self.n = cost.n + q

    def running(self, Z, U):
        return self.cost.running(Z[:, : self.nx], U)

    def terminal(self, z):
        return self.cost.terminal(z[: self.nx])

    def running_derivatives(self, Z, U):
        l_x, l_u, l_xx, l_ux, l_uu = self.cost.running_derivatives(Z[:, : self.nx], U)
        B, q = Z.shape[0], self.q
        L_x = np.concatenate([l_x, np.zeros((B, q))], axis=1)
        if constant_rows(l_xx) and constant_rows(l_ux):    # a constant Hessian stays one
            L_xx = np.zeros((self.n, self.n))
            L_xx[: self.nx, : self.nx] = l_xx[0]
            L_ux = np.concatenate([l_ux[0], np.zeros((self.m, q))], axis=1)
            return (L_x, l_u, np.broadcast_to(L_xx, (B, self.n, self.n)),
                    np.broadcast_to(L_ux, (B, self.m, self.n)), l_uu)
        L_xx = np.zeros((B, self.n, self.n))
        L_xx[:, : self.nx, : self.nx] = l_xx
        L_ux = np.concatenate([l_ux, np.zeros((B, self.m, q))], axis=2)
        return L_x, l_u, L_xx, L_ux, l_uu

    def terminal_derivatives(self, z):
        l_x, l_xx = self.cost.terminal_derivatives(z[: self.nx])
        L_xx = np.zeros((self.n, self.n))
        L_xx[: self.nx, : self.nx] = l_xx
        return np.concatenate([l_x, np.zeros(self.q)]), L_xx


class BarrierStateCost(Cost):
    """d(w) = alpha ||w||^2 on every running step and alpha_f ||w_N||^2 at the end.

    nx: size of x; q: number of barrier states; m: number of controls.
    """

    def __init__(self, nx, q, m, alpha, alpha_f=None):
        alpha_f = alpha if alpha_f is None else alpha_f
        for name, v in (("alpha", alpha), ("alpha_f", alpha_f)):
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        self.nx, self.q, self.m, self.n = nx, q, m, nx + q
        self.alpha, self.alpha_f = float(alpha), float(alpha_f)

    def running(self, Z, U):
        W = Z[:, self.nx :]
        return self.alpha * np.einsum("bi,bi->b", W, W)

    def terminal(self, z):
        w = z[self.nx :]
        return self.alpha_f * float(w @ w)

    def running_derivatives(self, Z, U):
        B = Z.shape[0]
        l_x = np.zeros((B, self.n))
        l_x[:, self.nx :] = 2.0 * self.alpha * Z[:, self.nx :]
        l_xx = np.zeros((self.n, self.n))
        idx = np.arange(self.nx, self.n)
        l_xx[idx, idx] = 2.0 * self.alpha
        return (l_x, np.zeros((B, self.m)), np.broadcast_to(l_xx, (B, self.n, self.n)),
                np.broadcast_to(np.zeros((self.m, self.n)), (B, self.m, self.n)),
                np.broadcast_to(np.zeros((self.m, self.m)), (B, self.m, self.m)))

    def terminal_derivatives(self, z):
        l_x = np.zeros(self.n)
        l_x[self.nx :] = 2.0 * self.alpha_f * z[self.nx :]
        l_xx = np.zeros((self.n, self.n))
        idx = np.arange(self.nx, self.n)
        l_xx[idx, idx] = 2.0 * self.alpha_f
        return l_x, l_xx


def _groups(combine, p: int) -> list:
    """The groups of h_i that share a barrier state: [[0], [1], ...] for "each", [all] for
    "product", or the given lists (each index 0..p-1 exactly once)."""
    if isinstance(combine, str):
        if combine not in COMBINES:
            raise ValueError(f"combine must be one of {COMBINES} or a list of groups, got "
                             f"{combine!r}")
        return [[i] for i in range(p)] if combine == "each" else [list(range(p))]
    groups = [list(map(int, g)) for g in combine]
    if sorted(i for g in groups for i in g) != list(range(p)) or not all(groups):
        raise ValueError(f"combine groups must hold each of the {p} safety functions exactly "
                         f"once, got {combine!r}")
    return groups


def barrier_problem(dynamics: Dynamics, cost: Cost, safety, x0, x_eq, alpha, *,
                    barrier="log", combine="each", alpha_f=None):
    """(augmented dynamics, cost + d(w), z0) for `solve`; z0 checks that x0 is safe."""
    g = BarrierDynamics(dynamics, safety, x_eq, barrier, combine)
    total = LiftedCost(cost, g.q) + BarrierStateCost(g.nx, g.q, g.m, alpha, alpha_f)
    return g, total, g.lift(x0)


# --- core_ddp/options.py ---
# Every threshold of the solver, in one documented defaults block.
#
# `Options` is a frozen dataclass: `solve(..., **overrides)` builds one with
# `Options(**overrides)`, which refuses unknown names and nonsensical values
# before any work starts. The box QP's settings are its own block,
# `Options.boxqp` (`BoxQPOptions`), passed down whole to `core_ddp.boxqp`.

METHODS = ("hybrid", "ddp", "ilqr")
REGULARIZATIONS = ("control", "state")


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
class Options:
    # Solver settings; every field has the default given below.
    #
    # Methods (what the backward pass keeps of the second-order dynamics term
    # sum_i V'_x,i d2 f_i):
    #
    # * ``"ddp"``: always keeps it (true DDP, quadratic convergence near the
    #   optimum).
    # * ``"ilqr"``: drops it (Gauss-Newton).  Converges only linearly where
    #   V'_x f_xx is comparable to the cost Hessian, as on the quadrotor task.
    # * ``"hybrid"`` (default): a full DDP backward pass whenever every Q_uu
    #   passes the lambda_min(Q_uu) > xi test at the current mu, and a
    #   Gauss-Newton pass in the iterations where some Q_uu does not; mu is
    #   raised only when even that fails.  This avoids the huge mu pure DDP
    #   needs while the terminal gradient is large, and is pure DDP near the
    #   optimum.
    #
    # Regularization: ``"control"`` adds mu I to Q_uu; ``"state"`` adds mu I to
    # V'_xx inside Q_uu and Q_ux (penalising state deviations; Tassa, Erez and
    # Todorov 2012). Either way Q_uu must pass lambda_min(Q_uu) > xi, tested by a
    # Cholesky factorisation of Q_uu - xi I, or mu rises.

    method: str = "hybrid"              # "hybrid" | "ddp" | "ilqr"
    regularization: str = "control"     # "control": mu I on Q_uu; "state": on V'_xx in Q_uu, Q_ux
    max_iter: int = 200                 # outer iterations (backward pass + line search)
    tol_cost: float = 1e-10             # converged: |J_old - J_new| <= tol_cost |J_old|
    tol_step: float = 1e-7              # converged: mean_t max_i |k_t,i| / (|u_t,i| + 1) < this
    xi: float = 1e-9                    # Q_uu accepted when lambda_min(Q_uu) > xi (Cholesky)
    mu_init: float = 0.0                # initial regularization
    mu_min: float = 1e-6                # smallest non-zero mu; a decrease below it sets mu = 0
    mu_max: float = 1e10                # solver stops with reason "mu_max" above this
    mu_factor: float = 1.6              # base factor of the mu schedule (Tassa et al. 2012)
    eps: tuple[float, ...] = _default_eps()  # line-search step sizes, decreasing, eps[0] == 1
    accept_ratio: float = 1e-4          # step accepted when actual / expected reduction > this
    hybrid_progress: float = 1e-3       # hybrid: no more Gauss-Newton passes once one cuts J less
    boxqp: BoxQPOptions = field(default_factory=BoxQPOptions)   # control limits' QP; a
                                        # dict of its fields is accepted
    compiled: bool = True               # numba backward pass and rollout where installed
    verbose: bool = False               # print one line per iteration

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.regularization not in REGULARIZATIONS:
            raise ValueError(
                f"regularization must be one of {REGULARIZATIONS}, got {self.regularization!r}"
            )
        if not _integer(self.max_iter) or self.max_iter < 0:
            raise ValueError(f"max_iter must be a non-negative integer, got {self.max_iter!r}")
        object.__setattr__(self, "max_iter", int(self.max_iter))
        for name in ("tol_cost", "tol_step", "xi", "mu_init", "mu_min", "accept_ratio",
                     "hybrid_progress"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not (math.isfinite(self.mu_max) and self.mu_max > self.mu_min):
            raise ValueError(f"mu_max must be finite and > mu_min, got {self.mu_max!r}")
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

    def updated(self, **overrides) -> "Options":
        """A copy with `overrides` applied (validated like the constructor)."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"unknown solver option(s) {unknown}; known: {sorted(known)}")
        return replace(self, **overrides)


# --- core_ddp/boxqp.py ---
# Projected-Newton box QP: minimise 0.5 x^T H x + g^T x subject to lower <= x <= upper.
#
# The algorithm of Tassa, Mansard and Todorov, "Control-Limited Differential
# Dynamic Programming" (ICRA 2014), its projected-Newton QP: Newton steps on the free set,
# a projected Armijo line search, and a re-factorisation whenever the clamped
# set changes.  The control-limited backward pass takes its feed-forward term
# from ``x`` and its feedback gains from ``chol_free`` on the ``free`` set.

@dataclass
class BoxQPResult:
    """x: [m] minimiser; free: [m] bool; chol_free: upper Cholesky factor of H[free][:, free]."""

    x: np.ndarray
    result: int
    free: np.ndarray
    chol_free: np.ndarray | None
    iterations: int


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


# --- core_ddp/backward.py ---
# The DDP backward pass: the Riccati-like recursion for V and the policy (K, k).
#
# The quadratic model of each step is kept in one augmented matrix indexed by
# (1, x, u), of size p = 1 + n + m:
#
#     Z_t = L_t + F_t^T Vbar_{t+1} F_t,     F_t = [[1, 0, 0], [0, f_x, f_u]],
#     Vbar = [[0, V_x^T], [V_x, V_xx]],
#     L_t = [[0, l_x^T, l_u^T], [l_x, l_xx, l_xu], [l_u, l_ux, l_uu]],
#
# so that Z_t holds Q_x, Q_u (row 0) and Q_xx, Q_ux, Q_uu (lower blocks) of the
# Q-function of Jacobson and Mayne ("Differential Dynamic Programming", 1970) in one
# product; DDP adds sum_i V'_x,i d2 f_i to the (x, u) blocks. Gains solve
# Q_uu [k, K] = -[Q_u, Q_ux] with a Cholesky factor, or the box QP when controls
# are limited (Tassa, Mansard and Todorov, "Control-Limited Differential Dynamic
# Programming", ICRA 2014). Regularization as in Tassa, Erez and Todorov,
# "Synthesis and Stabilization of Complex Behaviors through Online Trajectory
# Optimization" (IROS 2012), section II-F.

@dataclass
class Expansion:
    # Derivatives along a nominal trajectory (N steps, n states, m controls).
    #
    # Running cost l_x [N, n], l_u [N, m], l_xx [N, n, n], l_ux [N, m, n], l_uu
    # [N, m, m]; dynamics f_x [N, n, n], f_u [N, n, m]; terminal cost Vx_N [n],
    # Vxx_N [n, n]; T_index [E, 3] and T_values [N, E]: the second derivatives
    # of every f_i at every step as the model's `hessian_entries` (None for
    # Gauss-Newton): sum_i lam_i d2 f_i at step t has lam_i T_values[t, e] at
    # (j, k) and (k, j) for (i, j, k) = T_index[e]. Blocks may be broadcast
    # views (a constant Hessian is not copied N times).
    #
    # The numpy recursion works on augmented matrices indexed by (1, x, u), of
    # size p = 1 + n + m, built from the blocks on first use:
    #
    #     L_t = [[0, l_x^T, l_u^T], [l_x, l_xx, l_xu], [l_u, l_ux, l_uu]],
    #     F_t = [[1, 0, 0], [0, f_x, f_u]].

    l_x: np.ndarray
    l_u: np.ndarray
    l_xx: np.ndarray
    l_ux: np.ndarray
    l_uu: np.ndarray
    f_x: np.ndarray
    f_u: np.ndarray
    Vx_N: np.ndarray
    Vxx_N: np.ndarray
    T_index: np.ndarray | None = None
    T_values: np.ndarray | None = None
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def shape(self) -> tuple[int, int, int]:
        """(N, n, m)."""
        return self.f_u.shape[0], self.f_u.shape[1], self.f_u.shape[2]

    @property
    def L(self) -> np.ndarray:
        """[N, p, p] the augmented running-cost blocks (numpy recursion)."""
        if "L" not in self._cache:
            N, n, m = self.shape
            p = 1 + n + m
            ix, iu = slice(1, 1 + n), slice(1 + n, p)
            L = np.zeros((N, p, p))
            L[:, 0, ix] = L[:, ix, 0] = self.l_x
            L[:, 0, iu] = L[:, iu, 0] = self.l_u
            L[:, ix, ix] = self.l_xx
            L[:, iu, ix] = self.l_ux
            L[:, ix, iu] = np.swapaxes(self.l_ux, 1, 2)
            L[:, iu, iu] = self.l_uu
            self._cache["L"] = L
        return self._cache["L"]

    @property
    def F(self) -> np.ndarray:
        """[N, 1+n, p] the augmented dynamics blocks (numpy recursion)."""
        if "F" not in self._cache:
            N, n, m = self.shape
            F = np.zeros((N, 1 + n, 1 + n + m))
            F[:, 0, 0] = 1.0
            F[:, 1:, 1: 1 + n] = self.f_x
            F[:, 1:, 1 + n:] = self.f_u
            self._cache["F"] = F
        return self._cache["F"]

    def dense_T(self) -> np.ndarray:
        """T [N, n, (n+m)^2] with sum_i lam_i d2 f_i = lam @ T[t], for the numpy recursion;
        built once per expansion (the backward pass may run several times on it)."""
        if "T" not in self._cache:
            N, n, m = self.shape
            self._cache["T"] = dense_tensor(self.T_index, self.T_values, n, m).reshape(
                N, n, (n + m) ** 2)
        return self._cache["T"]


@dataclass
class Policy:
    """An affine policy about a nominal trajectory: u_t = U_t + eps k_t + K_t (x_t - X_t).

    X: [N+1, n], U: [N, m], K: [N, m, n], k: [N, m].
    """

    X: np.ndarray
    U: np.ndarray
    K: np.ndarray
    k: np.ndarray


@dataclass
class BackwardResult:
    """Outcome of one backward pass.

    ok: False when some Q_uu failed the lambda_min > xi test (at step
    `failed_at`); K: [N, m, n]; k: [N, m]; dV: (sum k^T Q_u, 0.5 sum k^T Q_uu k)
    so the expected reduction of step size eps is -(eps dV[0] + eps^2 dV[1]);
    Q_uu: [N, m, m] the regularised Q_uu used for the gains.
    """

    ok: bool
    K: np.ndarray
    k: np.ndarray
    dV: tuple
    Q_uu: np.ndarray
    failed_at: int = -1


def backward_pass(exp: Expansion, mu: float, options: Options, second_order: bool,
                  bounds=None, U=None, k_warm=None) -> BackwardResult:
    # Run the recursion from t = N-1 down to 0 at regularization mu.
    #
    # options: what it reads of the solver's `Options` (regularization, xi, boxqp,
    # compiled). second_order: add the DDP term sum_i V'_x,i d2 f_i (needs
    # exp.T_index, T_values). Regularization "control" adds mu I to Q_uu; "state"
    # adds mu I to V'_xx inside Q_uu and Q_ux (Tassa, Erez and Todorov 2012, section II-F).
    # bounds: (lower [N, m], upper [N, m]) absolute control limits, U: [N, m]
    # nominal controls and k_warm: [N, m] warm start of the box QP. The numba
    # recursion (`core_ddp._compiled`) runs where it is installed and
    # options.compiled is set.
    N, n, m = exp.shape
    regularization, xi = options.regularization, options.xi

    K = np.empty((N, m, n))
    k = np.empty((N, m))
    Quu_store = np.empty((N, m, m))
    L, F = exp.L, exp.F
    p = 1 + n + m
    iu = slice(1 + n, p)
    eye_m = np.eye(m)
    dV1 = dV2 = 0.0
    V = np.zeros((1 + n, 1 + n))
    V[0, 1:] = V[1:, 0] = exp.Vx_N
    V[1:, 1:] = exp.Vxx_N
    xi_eye = xi * eye_m
    top = slice(0, 1 + n)
    if second_order:
        T = exp.dense_T()
    plain = mu == 0.0 and bounds is None   # then W = Q_uu G + Q_u,rows = 0 below
    for t in range(N - 1, -1, -1):
        Ft = F[t]
        Z = L[t] + Ft.T @ (V @ Ft)
        if second_order:   # sum_i V'_x,i d2 f_i
            Z[1:, 1:] += (V[0, 1:] @ T[t]).reshape(n + m, n + m)
        if mu == 0.0:
            Qu_rows = Z[iu, :]
            Quu = Qu_rows[:, iu]
        else:
            Quu, Qu_rows = _regularised(Z, Ft, mu, regularization, n, iu, eye_m)
        # lambda_min(Q_uu) > xi, tested by a Cholesky factorisation of Q_uu - xi I
        if lapack.dpotrf(Quu - xi_eye, lower=0, clean=0)[1] != 0:
            return BackwardResult(False, K, k, (0.0, 0.0), Quu_store, t)
        Quu_store[t] = Quu
        chol, info = lapack.dpotrf(Quu, lower=0, clean=1)
        if info != 0:
            return BackwardResult(False, K, k, (0.0, 0.0), Quu_store, t)
        G, _ = lapack.dpotrs(chol, Qu_rows[:, top], lower=0)
        G = -G
        # With limits, the unconstrained minimiser is the box QP's when it lies
        # inside the box; otherwise solve the box QP.
        if bounds is not None and not (np.all(U[t] + G[:, 0] >= bounds[0][t])
                                       and np.all(U[t] + G[:, 0] <= bounds[1][t])):
            G = np.zeros((m, 1 + n))
            qp = box_qp(Quu, Z[iu, 0], bounds[0][t] - U[t], bounds[1][t] - U[t],
                        k_warm[t], options.boxqp)
            if qp.result < 1:
                return BackwardResult(False, K, k, (0.0, 0.0), Quu_store, t)
            G[:, 0] = qp.x
            if qp.chol_free is not None:
                free = qp.free
                Kf, _ = lapack.dpotrs(qp.chol_free, Qu_rows[free, 1 : 1 + n], lower=0)
                G[free, 1:] = -Kf
        k[t] = G[:, 0]
        K[t] = G[:, 1:]

        # Value update with the unregularised blocks (Tassa, Erez and Todorov 2012, II-F):
        # Vbar = Z_top + G^T Q_uu G + G^T Q_u,rows + Q_u,rows^T G.
        Zu = Z[iu, top]
        g0 = G[:, 0]
        if plain:    # G = -Q_uu^-1 Q_u,rows: the two middle terms cancel the last one
            dV1 += g0 @ Z[iu, 0]
            dV2 -= 0.5 * (g0 @ Z[iu, 0])
            V = Z[top, top] + Zu.T @ G
        else:
            Zuu = Z[iu, iu]
            W = Zuu @ G + Zu
            dV1 += g0 @ Z[iu, 0]
            dV2 += 0.5 * g0 @ (Zuu @ g0)
            V = Z[top, top] + G.T @ W + Zu.T @ G
        V = 0.5 * (V + V.T)
        V[0, 0] = 0.0

    return BackwardResult(True, K, k, (dV1, dV2), Quu_store)


def _regularised(Z, Ft, mu, regularization, n, iu, eye_m):
    """Regularised Q_uu: [m, m] and the u-rows [Q_u, Q_ux, Q_uu]: [m, p]."""
    Qu_rows = Z[iu, :]
    if mu == 0.0:
        return Qu_rows[:, iu], Qu_rows
    if regularization == "control":          # mu I on Q_uu
        Qu_rows = Qu_rows.copy()
        Qu_rows[:, iu] += mu * eye_m
    else:                                    # f_u^T (V'_xx + mu I) [f_x, f_u]
        fu = Ft[1:, iu]
        Qu_rows = Qu_rows.copy()
        Qu_rows[:, 1:] += mu * (fu.T @ Ft[1:, 1:])
    return Qu_rows[:, iu], Qu_rows


# --- core_ddp/rollout.py ---
# Forward passes: simulate the dynamics under a control sequence or a policy.

def rollout(dynamics, x0, U_bar, policy=None, eps=1.0, bounds=None, compiled=True):
    # Simulate x_{t+1} = f(x_t, u_t) from x0.
    #
    # Without `policy` the controls are U_bar: [N, m]. With a `Policy` (X, U, K, k)
    # they are u_t = U_t + eps k_t + K_t (x_t - X_t), the line search of DDP: the
    # feed-forward term is scaled, the feedback acts on the deviation from the
    # nominal trajectory. bounds: (lower [N, m], upper [N, m]); every applied control is
    # clipped into the box. compiled: use the model's `compiled_step` where it
    # has one and numba is installed. Returns X: [N+1, n], U: [N, m] and
    # whether every state is finite (the compiled rollout stops at the first
    # state that is not: the rest stays NaN).
    if policy is not None:
        U_ff = policy.U + eps * policy.k   # the feed-forward part, batched
    else:
        U_ff = U_bar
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


# --- core_ddp/solver.py ---
# `solve`: DDP / iLQR with regularization, line search and box control limits.
#
# DDP is Jacobson and Mayne's ("Differential Dynamic Programming", 1970); the
# regularization schedule, the line search and the stopping tests follow Tassa,
# Erez and Todorov (IROS 2012), the control limits Tassa, Mansard and Todorov
# ("Control-Limited Differential Dynamic Programming", ICRA 2014). The loop:
#
# 1. `expand`: the derivatives along the nominal trajectory (kept after a
#    rejected step);
# 2. `backward`: the backward pass; where Q_uu fails lambda_min > xi, raise mu
#    and repeat;
# 3. stop if the feed-forward step is negligible;
# 4. line search: roll out u_t = U_t + eps k_t + K_t (x_t - X_t) for
#    eps = 1 > ... > eps_M, accepting on the ratio of actual to expected
#    reduction;
# 5. accepted: lower mu, stop on relative cost change; none accepted: raise mu
#    (stop when it passes mu_max).

@dataclass
class IterationRecord:
    """One line of the solver log (also what `verbose` prints)."""

    iteration: int
    cost: float            # cost after this iteration
    expected: float        # expected reduction of the accepted (or last tried) step
    actual: float          # actual reduction (0 when rejected)
    eps: float             # accepted step size (0 when rejected)
    mu: float              # regularization used by this iteration's backward pass
    time_s: float          # wall time since solve() started
    accepted: bool
    gauss_newton: bool     # this iteration's backward pass dropped the second-order term


@dataclass
class IterationInfo:
    """What a callback receives: the record plus the policy and regularised Q_uu: [N, m, m]."""

    record: IterationRecord
    X: np.ndarray
    U: np.ndarray
    K: np.ndarray
    k: np.ndarray
    Q_uu: np.ndarray


@dataclass
class Result:
    # Outcome of `solve`.
    #
    # X: [N+1, n], U: [N, m] the final trajectory; K: [N, m, n], k: [N, m] the
    # last backward pass's policy (u = U + k + K (x - X) about the previous
    # nominal, and, as a tracking controller, u = U + K (x - X)); cost: final
    # cost; costs: [iterations + 1] cost before the first and after every
    # iteration; reason: why the solver stopped; timings: seconds spent in
    # 'derivatives', 'backward', 'rollout' and 'total' (and 'compile': the
    # compilation, or loading from numba's cache, of the backward pass and of the
    # model's kernels before the clock started, near 0 after the first solve of a
    # process); info: what the dynamics'
    # optional ``summary(X, U)`` reports of the final trajectory (for barrier
    # states: the minimum of every h_i).

    X: np.ndarray
    U: np.ndarray
    K: np.ndarray
    k: np.ndarray
    cost: float
    costs: np.ndarray
    iterations: int
    converged: bool
    reason: str
    mu: float
    timings: dict
    log: list = field(default_factory=list)
    info: dict = field(default_factory=dict)

    @property
    def policy(self) -> Policy:
        """The tracking policy u_t = U_t + K_t (x_t - X_t) (feed-forward already applied)."""
        return Policy(self.X, self.U, self.K, np.zeros_like(self.k))


class _Mu:
    """The regularization schedule of Tassa et al.: a growing factor delta."""

    def __init__(self, opts: Options):
        self.o = opts
        self.value = opts.mu_init
        self.delta = 1.0

    def increase(self):
        self.delta = max(self.o.mu_factor, self.delta * self.o.mu_factor)
        self.value = max(self.o.mu_min, self.value * self.delta)

    def decrease(self):
        self.delta = min(1.0 / self.o.mu_factor, self.delta / self.o.mu_factor)
        self.value = self.value * self.delta if self.value * self.delta > self.o.mu_min else 0.0

    @property
    def exhausted(self):
        return self.value > self.o.mu_max


def solve(dynamics: Dynamics, cost: Cost, x0, U0, *, control_bounds=None, callback=None,
          options: Options | None = None, **overrides) -> Result:
    # Minimise cost.total(X, U) subject to X[t+1] = dynamics.f(X[t], U[t]), X[0] = x0.
    #
    # x0: [n]. U0: [N, m] initial controls, or a `Policy` (X [N+1, n], U [N, m],
    # K [N, m, n], k [N, m]) whose closed-loop rollout from x0 is the initial
    # trajectory (the warm start of IADP(x0, K, k, N) and of recursive MPC).
    # control_bounds: (lower, upper), each a scalar, [m] or [N, m]. callback:
    # called with an `IterationInfo` after every iteration; returning True stops
    # the solver. Options: an `Options`, and/or its fields as keywords
    # (method=, regularization=, max_iter=, verbose=, ...).
    opts = options or Options()
    if overrides:
        opts = opts.updated(**overrides)
    compile_s = 0.0   # numba's one-time compilation (backward pass, model): not in the timings
    t_start = time.perf_counter()
    n, m = _dimensions(dynamics, cost)
    x0 = as_finite_array(x0, "x0", shape=(n,))
    policy0 = _checked_policy(U0, n, m) if isinstance(U0, Policy) else None
    if policy0 is not None:
        U0 = policy0.U
    else:
        U0 = as_finite_array(U0, "U0", ndim=2)
        if U0.shape[1] != m or U0.shape[0] < 1:
            raise ValueError(f"U0 must have shape (N, {m}) with N >= 1, got {U0.shape}")
    N = U0.shape[0]
    check_memory(N, n, m, "the horizon of U0")
    bounds = _check_bounds(control_bounds, N, m)

    X, U, finite = rollout(dynamics, x0, U0, policy0, 1.0, bounds, opts.compiled)
    if not finite:
        bad = int(np.argmax(~np.isfinite(X).all(axis=1)))
        raise InfeasibleStart(f"the initial rollout from x0 with U0 is not finite (first at "
                              f"step {bad})")
    J = cost.total(X, U)
    if not np.isfinite(J):
        raise InfeasibleStart(f"the cost of the initial trajectory is not finite (J = {J})")

    mu = _Mu(opts)
    timings = {"derivatives": 0.0, "backward": 0.0, "rollout": 0.0, "compile": compile_s}
    costs = [J]
    log: list[IterationRecord] = []
    k_warm = np.zeros((N, m))
    K = np.zeros((N, m, n))
    converged, reason = False, "max_iter: iteration limit reached"
    exp = None
    use_gn = opts.method != "ddp"   # hybrid: a Gauss-Newton pass where Q_uu fails, while it pays
    if opts.verbose:
        print(f"{'iter':>4} {'cost':>14} {'expected':>11} {'actual':>11} {'eps':>8} "
              f"{'mu':>9} {'pass':>4} {'time s':>8}")

    for it in range(1, opts.max_iter + 1):
        # 1. derivatives (kept after a rejected step)
        if exp is None:
            t0 = time.perf_counter()
            exp = expand(dynamics, cost, X, U, opts.method, first=(it == 1),
                         compiled=opts.compiled)
            timings["derivatives"] += time.perf_counter() - t0

        # 2. backward pass, raising mu until every Q_uu passes
        t0 = time.perf_counter()
        while True:
            bp, gauss_newton = backward(exp, mu.value, opts, bounds, U, k_warm, use_gn)
            if bp.ok:
                break
            mu.increase()
            if mu.exhausted:
                break
        timings["backward"] += time.perf_counter() - t0
        if not bp.ok:
            reason = _not_finite(exp, dynamics) or (
                f"mu_max: Q_uu stayed below lambda_min > xi at step {bp.failed_at} "
                f"up to mu = {opts.mu_max:g}")
            break
        K = bp.K
        k_warm = bp.k

        # 3. negligible feed-forward step
        if mu.value <= opts.mu_min and _step_size(bp.k, U) < opts.tol_step:
            converged, reason = True, "step: feed-forward step below tol_step"
            break

        # 4. line search on the feed-forward step eps k
        t0 = time.perf_counter()
        nominal = Policy(X, U, bp.K, bp.k)
        accepted = False
        for eps in opts.eps:
            expected = -(eps * bp.dV[0] + eps**2 * bp.dV[1])
            Xn, Un, finite = rollout(dynamics, x0, U, nominal, eps, bounds, opts.compiled)
            with np.errstate(over="ignore", invalid="ignore"):   # a trial that blows up: rejected
                Jn = cost.total(Xn, Un) if finite else np.inf
            if not np.isfinite(Jn):
                continue
            actual = J - Jn
            ratio = actual / expected if expected > 0 else np.sign(actual)
            if ratio > opts.accept_ratio:
                accepted = True
                break
        timings["rollout"] += time.perf_counter() - t0

        # 5. accept or reject
        mu_used = mu.value
        if accepted:
            J_old, X, U, J = J, Xn, Un, Jn
            exp = None
            mu.decrease()
        else:
            mu.increase()
        if gauss_newton and opts.method == "hybrid" and (
                not accepted or J_old - J < opts.hybrid_progress * abs(J_old)):
            use_gn = False       # Gauss-Newton stalls: DDP with regularization from here on
        record = IterationRecord(it, J, expected, actual if accepted else 0.0,
                                 eps if accepted else 0.0, mu_used,
                                 time.perf_counter() - t_start, accepted, gauss_newton)
        log.append(record)
        costs.append(J)
        if opts.verbose:
            print(f"{it:4d} {J:14.8g} {expected:11.4g} {record.actual:11.4g} {record.eps:8.4g} "
                  f"{mu_used:9.3g} {'GN' if gauss_newton else 'DDP':>4} {record.time_s:8.3f}")
        if callback is not None and callback(IterationInfo(record, X, U, bp.K, bp.k, bp.Q_uu)):
            reason = "callback: stopped by the callback"
            break
        if accepted and abs(J_old - J) <= opts.tol_cost * abs(J_old):
            converged, reason = True, "cost: relative cost change below tol_cost"
            break
        if not accepted and mu.exhausted:
            reason = (f"mu_max: line search found no decrease (or only non-finite rollouts) "
                      f"up to mu = {opts.mu_max:g}")
            break

    info = dynamics.summary(X, U) if hasattr(dynamics, "summary") else {}
    timings["total"] = time.perf_counter() - t_start
    return Result(X=X, U=U, K=K, k=k_warm, cost=J, costs=np.array(costs), iterations=len(log),
                  converged=converged, reason=reason, mu=mu.value, timings=timings, log=log,
                  info=info)


def backward(exp: Expansion, mu: float, options: Options, bounds=None, U=None, k_warm=None,
             use_gn=True) -> tuple[BackwardResult, bool]:
    """One backward pass by options.method; returns (BackwardResult, Gauss-Newton used).

    "hybrid" tries the full DDP pass and, where some Q_uu fails the test at
    this mu, takes the Gauss-Newton pass for this iteration instead (while
    `use_gn`). bounds, U, k_warm: as `backward_pass`.
    """
    def run(second_order):
        return backward_pass(exp, mu, options, second_order, bounds, U, k_warm)

    if options.method == "ilqr":
        return run(False), True
    bp = run(True)
    if bp.ok or options.method == "ddp" or not use_gn:
        return bp, False
    return run(False), True


def _step_size(k, U):
    """Tassa's measure of the feed-forward step: mean_t max_i |k_t,i| / (|u_t,i| + 1)."""
    return float(np.mean(np.max(np.abs(k) / (np.abs(U) + 1.0), axis=1)))


def expand(dynamics: Dynamics, cost: Cost, X, U, method: str, first=False,
           compiled=True) -> Expansion:
    """All derivatives along X [N+1, n], U [N, m], batched over the horizon; the second
    derivatives of the dynamics unless method is "ilqr". first: also check their shapes
    and that they are finite (the first iteration)."""
    N, m = U.shape
    n = X.shape[1]
    Xr = X[:-1]
    f_x, f_u, T_index, T_values = dynamics.derivatives(Xr, U, method != "ilqr", compiled)
    l_x, l_u, l_xx, l_ux, l_uu = cost.running_derivatives(Xr, U)
    lN_x, lN_xx = cost.terminal_derivatives(X[-1])
    if first:
        _check_derivatives(dynamics, N, n, m, f_x, f_u, l_x, l_u, l_xx, l_ux, l_uu, lN_x, lN_xx)
    if method != "ilqr":
        if first:
            check_entries(T_index, T_values, N, n, m, _name(dynamics))
            if not np.all(np.isfinite(T_values)):
                raise ValueError(_not_finite_message(dynamics, "the second derivatives",
                                                     T_values, T_index))
        T_index, T_values = np.asarray(T_index, dtype=np.int64), np.asarray(T_values, dtype=float)
    return Expansion(l_x, l_u, l_xx, l_ux, l_uu, f_x, f_u, np.asarray(lN_x, float),
                     np.asarray(lN_xx, float), T_index, T_values)


def _name(dynamics) -> str:
    return getattr(dynamics, "name", None) or type(dynamics).__name__


def _not_finite_message(dynamics, what, values, index=None) -> str:
    """Where `values` [N, ...] first is not finite, said with the model's state names."""
    bad = np.argwhere(~np.isfinite(values))[0]
    names = getattr(dynamics, "state_names", None)
    row = int(index[bad[1]][0]) if index is not None else (int(bad[1]) if len(bad) > 1 else None)
    where = f", output {row}" + (f" ({names[row]})" if names and row is not None else "") \
        if row is not None else ""
    return (f"{what} of {_name(dynamics)}: not finite at step {bad[0]}{where}; the model is not "
            f"differentiable there (or overflows)")


def _not_finite(exp: Expansion, dynamics) -> str | None:
    """A reason naming the derivatives that are not finite, or None when all are."""
    for what, values, index in (("f_x", exp.f_x, None), ("f_u", exp.f_u, None),
                                ("the second derivatives", exp.T_values, exp.T_index),
                                ("the cost derivatives", exp.l_x, None),
                                ("the cost derivatives", exp.l_u, None)):
        if values is not None and not np.all(np.isfinite(values)):
            return "derivatives: " + _not_finite_message(dynamics, what, values, index)
    return None


def _check_derivatives(dynamics, N, n, m, f_x, f_u, l_x, l_u, l_xx, l_ux, l_uu, lN_x, lN_xx):
    expected = {"f_x": (N, n, n), "f_u": (N, n, m), "l_x": (N, n), "l_u": (N, m),
                "l_xx": (N, n, n), "l_ux": (N, m, n), "l_uu": (N, m, m),
                "terminal l_x": (n,), "terminal l_xx": (n, n)}
    got = dict(zip(expected, (f_x, f_u, l_x, l_u, l_xx, l_ux, l_uu, lN_x, lN_xx)))
    for name, shape in expected.items():
        arr = np.asarray(got[name])
        if arr.shape != shape:
            raise ValueError(f"{name} from the model has shape {arr.shape}, expected {shape}")
        if not np.all(np.isfinite(arr)):
            if name in ("f_x", "f_u"):
                raise ValueError(_not_finite_message(dynamics, name, arr))
            raise ValueError(f"{name} from the cost is not finite along the initial trajectory")
    for name in ("l_xx", "l_uu", "terminal l_xx"):   # first and last step suffice
        block = np.asarray(got[name])
        check_symmetric_block(block if block.ndim == 2 else block[[0, -1]], name,
                              rtol=1e-7, atol=1e-10)


def _dimensions(dynamics, cost):
    for obj, what in ((dynamics, "dynamics"), (cost, "cost")):
        for attr in ("n", "m"):
            value = getattr(obj, attr, None)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{what}.{attr} must be a positive integer, "
                                 f"got {value!r}")
    if (dynamics.n, dynamics.m) != (cost.n, cost.m):
        raise ValueError(f"dynamics (n, m) = {(dynamics.n, dynamics.m)} does not match "
                         f"cost (n, m) = {(cost.n, cost.m)}")
    return int(dynamics.n), int(dynamics.m)


def _checked_policy(policy: Policy, n, m) -> Policy:
    """A checked float copy of the warm-start policy (the caller's is left as it is)."""
    U = as_finite_array(policy.U, "U0.U", ndim=2)
    N = U.shape[0]
    if U.shape[1] != m or N < 1:
        raise ValueError(f"U0.U must have shape (N, {m}), got {U.shape}")
    return Policy(as_finite_array(policy.X, "U0.X", shape=(N + 1, n)), U,
                  as_finite_array(policy.K, "U0.K", shape=(N, m, n)),
                  as_finite_array(policy.k, "U0.k", shape=(N, m)))


def _check_bounds(control_bounds, N, m):
    """(lower, upper) broadcast to [N, m] each, or None."""
    if control_bounds is None:
        return None
    if not (isinstance(control_bounds, (tuple, list)) and len(control_bounds) == 2):
        raise ValueError(f"control_bounds must be a pair (lower, upper), got {control_bounds!r}")
    out = []
    for name, b in zip(("lower", "upper"), control_bounds):
        arr = np.array(b, dtype=float)
        if np.isnan(arr).any():
            raise ValueError(f"control_bounds {name} contains NaN: {arr}")
        try:
            out.append(np.array(np.broadcast_to(arr, (N, m))))
        except ValueError:
            raise ValueError(f"control_bounds {name} must be a scalar, ({m},) or ({N}, {m}); "
                             f"got shape {arr.shape}") from None
    lower, upper = out
    if np.any(lower > upper):
        i = np.argwhere(lower > upper)[0]
        raise ValueError(f"control_bounds lower > upper at step {i[0]}, control {i[1]}: "
                         f"{lower[tuple(i)]} > {upper[tuple(i)]}")
    return lower, upper


# --- core_ddp/stacked.py ---
# Several independent copies of one model, side by side: a fleet as one system.
#
# z = (x_1, ..., x_M) [M n], u = (u_1, ..., u_M) [M m], z+_r = f(x_r, u_r). The
# derivatives are the base model's, evaluated for all copies in one batch and
# placed on the block diagonal; the second derivatives keep the base model's
# sparse entries, shifted to each copy's block. Coupling between the copies (robots
# that must keep apart) comes from the cost or from safety functions on the joint
# state (`core_ddp.barrier`), not from the dynamics.

class Stacked(Dynamics):
    """M copies of `base` (n states, m controls each): n = M base.n, m = M base.m."""

    def __init__(self, base: Dynamics, M: int):
        if not (isinstance(M, (int, np.integer)) and M >= 1):
            raise ValueError(f"M must be a positive integer, got {M!r}")
        self.base, self.M = base, int(M)
        self.n0, self.m0 = base.n, base.m
        self.n, self.m = self.M * base.n, self.M * base.m
        self.timed = getattr(base, "timed", False)
        self.name = f"{self.M} x {getattr(base, 'name', type(base).__name__)}"
        names = getattr(base, "state_names", None)
        if names:
            self.state_names = tuple(f"{s}_{r + 1}" for r in range(self.M) for s in names)

    def _rows(self, X, U):
        """[B, M n], [B, M m] -> [B M, n], [B M, m] (copy r of row b at row b M + r)."""
        return X.reshape(-1, self.n0), U.reshape(-1, self.m0)

    def f(self, X, U):
        Xr, Ur = self._rows(X, U)
        return self.base.f(Xr, Ur).reshape(X.shape[0], self.n)

    def step(self, z, u, t_index: int = 0):
        """z [M n], u [M m] -> z+ [M n]: one batched call of the base model."""
        Xr, Ur = self._rows(z[None], u[None])
        return self.base.f(Xr, Ur).reshape(self.n)

    def jacobians(self, X, U):
        f_x, f_u = self.base.jacobians(*self._rows(X, U))
        return self._block_diagonal(f_x, f_u, X.shape[0])

    def hessian_entries(self, X, U):
        index, values = self.base.hessian_entries(*self._rows(X, U))
        return self._shifted(index), np.asarray(values).reshape(X.shape[0], -1)

    def derivatives(self, X, U, second_order: bool = True, compiled: bool = True):
        """The base model's derivatives of every copy in one call, on the block diagonal."""
        B = X.shape[0]
        f_x, f_u, index, values = self.base.derivatives(*self._rows(X, U), second_order,
                                                        compiled)
        g_x, g_u = self._block_diagonal(f_x, f_u, B)
        if not second_order:
            return g_x, g_u, None, None
        return g_x, g_u, self._shifted(index), np.asarray(values).reshape(B, -1)

    def _block_diagonal(self, f_x, f_u, B):
        M, n0, m0 = self.M, self.n0, self.m0
        g_x = np.zeros((B, M, n0, M, n0))
        g_u = np.zeros((B, M, n0, M, m0))
        r = np.arange(M)
        g_x[:, r, :, r, :] = np.asarray(f_x).reshape(B, M, n0, n0).transpose(1, 0, 2, 3)
        g_u[:, r, :, r, :] = np.asarray(f_u).reshape(B, M, n0, m0).transpose(1, 0, 2, 3)
        return g_x.reshape(B, self.n, self.n), g_u.reshape(B, self.n, self.m)

    def _shifted(self, index):
        """The base entries (i, j, k) over z0 = (x0, u0) moved to each copy's block of
        z = (x, u): x0_j -> x_{r n0 + j}, u0_j -> u_{r m0 + j}; copy by copy."""
        index = np.asarray(index, dtype=np.int64)
        n0, m0, n = self.n0, self.m0, self.n
        out = []
        for r in range(self.M):
            i, j, k = index.T

            def place(a):
                return np.where(a < n0, r * n0 + a, n + r * m0 + (a - n0))
            out.append(np.stack([r * n0 + i, place(j), place(k)], axis=1))
        return np.concatenate(out)


# --- appkit/document.py ---
# What a part puts in the report besides figures: text and tables whose numbers are
# quoted from summary.json, and the report's own settings (the [report] section).
#
# Text and table cells are templates: "{part1.iterations} iterations" quotes the entry
# part1.iterations of summary.json; after a colon comes a format ("{part1.cost:.6g}") or
# a unit: "m", "cm" and "mm" (a value in m), "ms" (a value in s), "pct" (a fraction), each
# optionally after a number of decimals (".1cm"). A list is formatted entry by entry; a missing key
# is an error naming it, so the report never quotes what summary.json does not hold.

PAGE_SIZES = ("A4", "Letter")


def _team(value) -> tuple:
    if not isinstance(value, (list, tuple)) or not all(
            isinstance(m, (list, tuple)) and len(m) == 2 and all(isinstance(s, str) for s in m)
            for m in value):
        raise ValueError('must be a list of ["name", "role"] pairs')
    return tuple((name, role) for name, role in value)


def _text(value) -> str:
    if not isinstance(value, str):
        raise ValueError("must be a string")
    return value


def _page(value) -> str:
    if value not in PAGE_SIZES:
        raise ValueError(f"must be one of {PAGE_SIZES}")
    return value


@dataclass(frozen=True)
class ReportConfig:
    """The cover page and the page size of report.pdf. Unset (empty) fields keep what an
    earlier run into the same folder set; the cover says which are still missing."""

    title: str = setting("", "the report's title (default: the project's)", check=_text)
    course: str = setting("", "course name and term, under the title", check=_text)
    team: tuple = setting((), 'the team: [["name", "role"], ...]', check=_team)
    page_size: str = setting("", '"A4" (default) or "Letter"', check=_page)


# --- robotarium_app/config.py ---
# Settings of the Robotarium app: one documented, checked field per setting.
#
# A config file (`python -m robotarium_app --config FILE`, TOML) has the sections
# [plan], [fleet], [experiment], [disturbance] and [report] (the cover of report.pdf),
# each optional; `--set section.key=VALUE` changes one setting. Every value is checked
# before anything runs (unknown keys, wrong lengths, NaN, out-of-range values are
# refused with the key named;
# `appkit.settings`; load with `appkit.settings.load(AppConfig, path, overrides)`).
# The upload's SETTINGS block lists [experiment], [fleet] and [plan] with the help texts
# below.

MODES = ("ff", "ffb", "both")


def _discs(value) -> tuple:
    """Obstacles as ((x, y, radius), ...) with finite numbers and radius > 0."""
    if not isinstance(value, (list, tuple)) or any(
            not isinstance(o, (list, tuple)) or len(o) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                       and math.isfinite(v) for v in o) or o[2] <= 0 for o in value):
        raise ValueError("must be a list of [x, y, radius] with radius > 0")
    return tuple(tuple(float(v) for v in o) for o in value)


@dataclass(frozen=True)
class PlanConfig:
    start: tuple = setting((-1.2, -0.6, 0.0), "start pose (x m, y m, theta rad); the robot "
                           "starts here", length=3)
    goal: tuple = setting((1.1, 0.55, 0.0), "goal pose", length=3)
    N: int = setting(600, "steps of TIME_STEP (0.033 s): 19.8 s", positive=True)
    Q: tuple = setting((0.0, 0.0, 0.0), "running weights on x - goal", length=3,
                       nonnegative=True)
    R: tuple = setting((1e-3, 1e-3), "weights on the wheel speeds (rad/s)^2", length=2,
                       nonnegative=True)
    Qf: tuple = setting((1e4, 1e4, 1e3), "terminal weights on x_N - goal", length=3,
                        nonnegative=True)
    wheel_margin: float = setting(0.9, "plan within this fraction of the wheel-speed limit",
                                  positive=True, at_most=1.0)
    wall_clearance: float = setting(0.05, "m kept from the walls beyond the robot radius",
                                    nonnegative=True)
    obstacles: tuple = setting(((0.0, 0.0, 0.25),), "discs (x, y, radius m) drawn on the "
                               "floor, avoided", check=_discs)
    obstacle_clearance: float = setting(0.03, "m kept from an obstacle beyond the robot "
                                        "radius", nonnegative=True)
    barrier: str = setting("inverse", "barrier function of the barrier states",
                           choices=BARRIERS)
    alpha: float = setting(1e-3, "barrier-state cost weight", positive=True)
    warmup_scale: float = setting(0.1, "warm-up solve: terminal weights Qf scaled by this ...",
                                  positive=True)
    warmup_iterations: int = setting(30, "... for this many Gauss-Newton (iLQR) iterations",
                                     nonnegative=True)
    max_iter: int = setting(300, "then DDP (\"hybrid\") on the full cost, warm started",
                            positive=True)


def _poses(value) -> tuple:
    """Poses as ((x, y, theta), ...) of finite numbers; empty: the default layout."""
    if not isinstance(value, (list, tuple)) or any(
            not isinstance(p, (list, tuple)) or len(p) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                       and math.isfinite(v) for v in p) for p in value):
        raise ValueError("must be a list of [x, y, theta] poses")
    return tuple(tuple(float(v) for v in p) for p in value)


@dataclass(frozen=True)
class FleetConfig:
    robots: int = setting(1, "robots planned jointly and run together (1: plan.start to "
                          "plan.goal)", positive=True, at_most=20)
    starts: tuple = setting((), "start poses [[x, y, theta], ...] ([]: on an ellipse)",
                            check=_poses)
    goals: tuple = setting((), "goal poses ([]: across the centre from the starts)",
                           check=_poses)
    margin: float = setting(0.2, "m between two robots' centres (about 0.135 m collide)",
                            positive=True)


@dataclass(frozen=True)
class ExperimentConfig:
    mode: str = setting("both", "\"ff\", \"ffb\" or \"both\" (ff, drive back to the start, "
                        "ffb)", choices=MODES)
    return_N: int = setting(500, "steps of the planned drive back to the start (mode both)",
                            positive=True)


@dataclass(frozen=True)
class DisturbanceConfig:
    """A local simulator is ideal: these make it imperfect (never used in the upload)."""

    enabled: bool = setting(True, "apply the imperfections below")
    wheel_scale: tuple = setting((1.0, 0.995), "executed / commanded wheel speed, left and "
                                 "right", length=2, positive=True)
    wheel_bias: tuple = setting((0.01, -0.01), "rad/s added to each wheel", length=2)
    velocity_noise: tuple = setting((0.004, 0.04), "std of noise on (v m/s, omega rad/s) per "
                                    "step", length=2, nonnegative=True)
    pose_offset: tuple = setting((0.03, -0.04, 0.08), "initial pose offset of local runs",
                                 length=3)
    seed: int = setting(0, "of the velocity noise", nonnegative=True)


@dataclass(frozen=True)
class AppConfig:
    plan: PlanConfig = field(default_factory=PlanConfig)
    fleet: FleetConfig = field(default_factory=FleetConfig)
    experiment: ExperimentConfig = field(default_factory=ExperimentConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    report: ReportConfig = field(default_factory=ReportConfig)


# --- robotarium_app/fleet.py ---
# The robots of a session: their starts and goals, from [fleet] (or [plan] for one robot),
# checked before any robot exists.
#
# Several robots are one joint system for the planner: the joint state is
# (x_1, y_1, theta_1, ..., x_M, y_M, theta_M) [3 M] and the controls the 2 M wheel speeds
# (omega_l1, omega_r1, ...); plans, data files and logs use that order.
#
# The default layout for M > 1 puts the robots on an ellipse around the arena's centre,
# the first at 45 degrees, each facing the centre, with its goal across it: for four
# robots, the corners swap along the diagonals, whose straight lines cross at the
# centre's obstacle.

ELLIPSE = (1.2, 0.7)                 # semi-axes (m) of the default layout
GOAL_TOLERANCE = 0.05                # m: a robot within this of its goal has reached it


@dataclass(frozen=True)
class Fleet:
    """starts, goals: [M, 3] poses; margin: m between two robots' centres; keys: how an
    error names robot i's start and goal ("plan.start" for one robot, else
    "fleet.starts[i]")."""

    starts: np.ndarray
    goals: np.ndarray
    margin: float
    keys: tuple = ("plan.start", "plan.goal")

    @property
    def M(self) -> int:
        return self.starts.shape[0]

    def key(self, which: str, i: int) -> str:
        return self.keys[which == "goal"] if self.M == 1 and self.keys[0] == "plan.start" \
            else f"fleet.{which}s[{i}]"


def layout(M: int) -> tuple[np.ndarray, np.ndarray]:
    """The default (starts, goals) [M, 3] on the ellipse: goal r across the centre."""
    phi = math.pi / 4 + 2 * math.pi * np.arange(M) / M
    a, b = ELLIPSE
    starts = np.stack([a * np.cos(phi), b * np.sin(phi), phi + math.pi], axis=1)
    goals = np.stack([-starts[:, 0], -starts[:, 1], starts[:, 2]], axis=1)
    starts[:, 2] = goals[:, 2] = np.arctan2(np.sin(starts[:, 2]), np.cos(starts[:, 2]))
    return starts, goals


def fleet(cfg: AppConfig) -> Fleet:
    """The session's robots: [plan] start and goal for one robot without [fleet] poses, else
    [fleet] (its default layout when empty). ValueError naming the key when they are not
    M poses each, or two robots are closer than fleet.margin at the start or the goal."""
    f = cfg.fleet
    M = f.robots
    if M == 1 and not f.starts and not f.goals:
        return Fleet(np.array([cfg.plan.start]), np.array([cfg.plan.goal]), f.margin)
    if bool(f.starts) != bool(f.goals):
        raise ValueError("fleet.starts and fleet.goals are given together or not at all")
    if f.starts:
        starts, goals = np.array(f.starts), np.array(f.goals)
        for key, poses in (("fleet.starts", starts), ("fleet.goals", goals)):
            if poses.shape[0] != M:
                raise ValueError(f"{key} has {poses.shape[0]} poses for fleet.robots = {M}")
    else:
        starts, goals = layout(M)
    for key, poses in (("fleet.starts", starts), ("fleet.goals", goals)):
        for i in range(M):
            for j in range(i + 1, M):
                d = float(np.hypot(*(poses[i, :2] - poses[j, :2])))
                if d <= f.margin:
                    what = "the same position" if d == 0 else f"{d:.3f} m apart"
                    raise ValueError(
                        f"{key}[{i}] and {key}[{j}] are {what}, not more than fleet.margin = "
                        f"{f.margin} m" + ("" if f.starts else
                                           f": {M} robots do not fit the default layout; "
                                           f"give fleet.starts and fleet.goals"))
    return Fleet(starts, goals, f.margin, ("fleet.starts", "fleet.goals"))


@dataclass(frozen=True)
class FleetMetrics:
    """How a run of several robots went, comparable between planners and controllers."""

    time_to_goals_s: float | None    # from which on every robot stayed within GOAL_TOLERANCE
    #                                  of its goal (None: not by the end of the run)
    path_length_m: float             # driven, summed over the robots
    min_pair_distance_m: float       # between two robots' centres, over the run
    min_obstacle_clearance_m: float  # robot edge to a floor obstacle (< 0: drove over it)
    final_position_errors_m: list    # robot by robot


def pair_distance(X) -> np.ndarray:
    """The closest two robots' centre distance at each time [T] of the poses X [T, 3 M]
    (M >= 2)."""
    P = np.asarray(X).reshape(len(X), -1, 3)[:, :, :2]
    i, j = np.triu_indices(P.shape[1], 1)
    return np.linalg.norm(P[:, i] - P[:, j], axis=2).min(axis=1)


def min_pair_distance(X) -> float | None:
    """The smallest centre distance between two robots over the poses X [T, 3 M] (None:
    one robot)."""
    return None if np.asarray(X).shape[1] < 6 else float(pair_distance(X).min())


def fleet_metrics(t, X, goals, cfg: AppConfig) -> FleetMetrics:
    """t [T] s, X [T, 3 M] measured poses, goals [M, 3] -> FleetMetrics."""
    P = np.asarray(X).reshape(len(X), -1, 3)[:, :, :2]
    far = (np.linalg.norm(P - np.asarray(goals)[None, :, :2], axis=2) > GOAL_TOLERANCE).any(1)
    late = np.flatnonzero(far)
    reached = 0 if late.size == 0 else late[-1] + 1
    clearance = [float((np.linalg.norm(P - (cx, cy), axis=2) - r - ROBOT_RADIUS).min())
                 for cx, cy, r in cfg.plan.obstacles]
    return FleetMetrics(
        time_to_goals_s=float(t[reached]) if reached < len(t) else None,
        path_length_m=float(np.linalg.norm(np.diff(P, axis=0), axis=2).sum()),
        min_pair_distance_m=min_pair_distance(np.asarray(X)),
        min_obstacle_clearance_m=min(clearance, default=float("inf")),
        final_position_errors_m=[float(e) for e in
                                 np.linalg.norm(P[-1] - np.asarray(goals)[:, :2], axis=1)])


# --- core_ddp/generated.py ---
# Dynamics made of generated code (`core_ddp.codegen`): a `Code` and its parameter values.

@dataclass(frozen=True, eq=False)
class Code:
    """The generated functions of one model and scheme (see `core_ddp.codegen`).

    params: ((name, shape), ...) in the order of the parameter vector p
    (a discretization's dt last); defaults: the definition's parameter values
    (flat, dt not among them); hess_index:
    [E, 3] of (i, j, k), j <= k, the second derivatives the model has;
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
    derivatives_loop: Callable

    @property
    def n(self) -> int:
        return len(self.states)

    @property
    def m(self) -> int:
        return len(self.controls)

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

    def times(self, B: int):
        """The time of each of B rows (row b is step b)."""
        return self.t0 + self._dt * np.arange(B) if self.timed else np.zeros(B)

    # -- Dynamics ----------------------------------------------------------------------------
    def f(self, X, U):
        return self.code.f(X, U, self.p, self.times(X.shape[0]))

    def step(self, x, u, t_index: int = 0):
        out = np.empty(self.n)
        self.code.step(x, u, self.p, self.t0 + self._dt * t_index, out)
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
        f_x, f_u, values = self.code.derivatives(X, U, self.p, T)
        return f_x, f_u, self._index, values


# --- robotarium_app/generated_unicycle.py ---
# Generated by core_ddp.codegen from the definition wheel_unicycle (continuous, euler).
#
# Do not edit: change the definition and generate again (core_ddp.codegen).
# key: f9aa3167177cde37b1deb57ac0f4771a1d060c6abbe85fb01f29c42585eb4ed0

def wheel_unicycle_euler_step(x, u, p, t, out):
    """x+ = f(x, u) of one state (euler)."""
    x_x, x_y, x_theta = x[0], x[1], x[2]
    u_omega_l, u_omega_r = u[0], u[1]
    p_r, p_L, p_dt = p[0], p[1], p[2]
    _s0 = u_omega_l + u_omega_r
    out[0] = (1/2)*_s0*p_dt*p_r*math.cos(x_theta) + x_x
    out[1] = (1/2)*_s0*p_dt*p_r*math.sin(x_theta) + x_y
    out[2] = x_theta - p_dt*p_r*(u_omega_l - u_omega_r)/p_L


def wheel_unicycle_euler_f(X, U, P, T):
    """x+ for the rows of X [B, 3], U [B, 2] at times T [B] (euler)."""
    x_x, x_y, x_theta = X[:, 0], X[:, 1], X[:, 2]
    u_omega_l, u_omega_r = U[:, 0], U[:, 1]
    p_r, p_L, p_dt = P[0], P[1], P[2]
    out = np.empty((X.shape[0], 3))
    _s0 = u_omega_l + u_omega_r
    out[:, 0] = (1/2)*_s0*p_dt*p_r*np.cos(x_theta) + x_x
    out[:, 1] = (1/2)*_s0*p_dt*p_r*np.sin(x_theta) + x_y
    out[:, 2] = x_theta - p_dt*p_r*(u_omega_l - u_omega_r)/p_L
    return out


def wheel_unicycle_euler_derivatives(X, U, P, T):
    """(f_x [B, 3, 3], f_u [B, 3, 2], second derivatives [B, 6] at
    WHEEL_UNICYCLE_EULER.hess_index) for the rows of X, U at times T."""
    x_theta = X[:, 2]
    u_omega_l, u_omega_r = U[:, 0], U[:, 1]
    p_r, p_L, p_dt = P[0], P[1], P[2]
    B = X.shape[0]
    f_x, f_u = np.zeros((B, 3, 3)), np.zeros((B, 3, 2))
    h = np.empty((B, 6))
    _s0 = u_omega_l + u_omega_r
    _s1 = (1/2)*p_r*np.cos(x_theta)
    _s2 = _s0*_s1
    _s3 = (1/2)*p_r*np.sin(x_theta)
    _s5 = p_r/p_L
    _f8 = -_s0*_s3*p_dt
    _f9 = _s1*p_dt
    _f11 = -_s3*p_dt
    _f14 = _s3*p_dt
    f_x[:, 0, 0] = 1
    f_x[:, 0, 2] = _f8
    f_u[:, 0, 0] = _f9
    f_u[:, 0, 1] = _f9
    f_x[:, 1, 1] = 1
    f_x[:, 1, 2] = _s2*p_dt
    f_u[:, 1, 0] = _f14
    f_u[:, 1, 1] = _f14
    f_x[:, 2, 2] = 1
    f_u[:, 2, 0] = -_s5*p_dt
    f_u[:, 2, 1] = _s5*p_dt
    h[:, 0] = -_s2*p_dt
    h[:, 1] = _f11
    h[:, 2] = _f11
    h[:, 3] = _f8
    h[:, 4] = _f9
    h[:, 5] = _f9
    return f_x, f_u, h


def wheel_unicycle_euler_derivatives_loop(X, U, P, T, f_x, f_u, h):
    """wheel_unicycle_euler_derivatives row by row into zeroed f_x, f_u and h."""
    p_r, p_L, p_dt = P[0], P[1], P[2]
    for b in range(X.shape[0]):
        x_theta = X[b, 2]
        u_omega_l, u_omega_r = U[b, 0], U[b, 1]
        _s0 = u_omega_l + u_omega_r
        _s1 = (1/2)*p_r*math.cos(x_theta)
        _s2 = _s0*_s1
        _s3 = (1/2)*p_r*math.sin(x_theta)
        _s5 = p_r/p_L
        _f8 = -_s0*_s3*p_dt
        _f9 = _s1*p_dt
        _f11 = -_s3*p_dt
        _f14 = _s3*p_dt
        f_x[b, 0, 0] = 1
        f_x[b, 0, 2] = _f8
        f_u[b, 0, 0] = _f9
        f_u[b, 0, 1] = _f9
        f_x[b, 1, 1] = 1
        f_x[b, 1, 2] = _s2*p_dt
        f_u[b, 1, 0] = _f14
        f_u[b, 1, 1] = _f14
        f_x[b, 2, 2] = 1
        f_u[b, 2, 0] = -_s5*p_dt
        f_u[b, 2, 1] = _s5*p_dt
        h[b, 0] = -_s2*p_dt
        h[b, 1] = _f11
        h[b, 2] = _f11
        h[b, 3] = _f8
        h[b, 4] = _f9
        h[b, 5] = _f9


WHEEL_UNICYCLE_EULER = Code(
    name='wheel_unicycle', kind='continuous', scheme='euler',
    key='f9aa3167177cde37b1deb57ac0f4771a1d060c6abbe85fb01f29c42585eb4ed0',
    states=('x', 'y', 'theta'),
    controls=('omega_l', 'omega_r'),
    outputs=('x', 'y', 'theta'),
    params=(('r', ()), ('L', ()), ('dt', ())),
    defaults=(0.016, 0.11),
    timed=False, time_step='dt',
    hess_index=(
        (0, 2, 2), (0, 2, 3), (0, 2, 4), (1, 2, 2), (1, 2, 3), (1, 2, 4),
    ),
    step=wheel_unicycle_euler_step,
    f=wheel_unicycle_euler_f,
    derivatives=wheel_unicycle_euler_derivatives,
    derivatives_loop=wheel_unicycle_euler_derivatives_loop,
)


# --- robotarium_app/model.py ---
# The Robotarium robot as a unicycle driven by its wheel speeds.
#
# State x = (x, y, theta) [3] (m, m, rad); control u = (omega_l, omega_r) [2],
# the left and right wheel speeds (rad/s). Body velocities
# (v, omega) = (r/2 (omega_l + omega_r), r/L (omega_r - omega_l)), and the
# simulator's own Euler step at its TIME_STEP:
#
#     x+ = x + dt (v cos theta, v sin theta, omega).
#
# Planning in wheel speeds makes the wheel-speed limit |omega_l|, |omega_r| <=
# limit a box, which is exactly the coupled (v, omega) limit of the robot
# ((2 v -+ L omega) / (2 r) within +-limit).
#
# The model is written once, `wheel_unicycle`; its code (step, exact
# derivatives) is generated into `generated_unicycle.py`, committed so that the
# Robotarium upload carries it (`python -m core_ddp.codegen write
# robotarium_app.model` regenerates it; a test fails when it is stale).

WHEEL_RADIUS = 0.016     # m
AXLE_LENGTH = 0.11       # m (the testbed's 2.1.0 value; the 2020 release says 0.105)
WHEEL_LIMIT = 12.5       # rad/s
ROBOT_RADIUS = 0.055     # m (robot diameter 0.11)
TIME_STEP = 0.033        # s


def wheels_to_unicycle(U, r=WHEEL_RADIUS, L=AXLE_LENGTH):
    """U [..., 2] wheel speeds -> [..., 2] (v, omega)."""
    U = np.asarray(U, dtype=float)
    return np.stack([0.5 * r * (U[..., 0] + U[..., 1]), r / L * (U[..., 1] - U[..., 0])], axis=-1)


def wrap(a):
    """Angles to (-pi, pi]."""
    return -np.remainder(-np.asarray(a) + math.pi, 2 * math.pi) + math.pi


class WheelUnicycle(GeneratedDynamics):
    """`wheel_unicycle` under the simulator's Euler step of dt (s), wheel radius r, axle L (m)."""

    def __init__(self, dt=TIME_STEP, r=WHEEL_RADIUS, L=AXLE_LENGTH):
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be positive, got {dt!r}")
        super().__init__(WHEEL_UNICYCLE_EULER,
                         WHEEL_UNICYCLE_EULER.parameters({"r": r, "L": L}, dt))


# --- robotarium_app/planner.py ---
# Plan unicycle paths with core_ddp: wheel-speed box limits, barrier states for the arena
# walls and the floor obstacles, and for several robots, planned jointly, one barrier state
# per pair on their squared centre distance.

# The initial guess of a joint plan: every robot turning slowly counter-clockwise on the
# spot (wheel speeds -ROUNDABOUT, +ROUNDABOUT rad/s). From standing still, robots placed
# symmetrically (the default layout) push on each other's barrier states equally from
# both sides and DDP stalls (mu_max); a common sense of turning breaks the tie, and the
# plans go round the centre like a roundabout. One robot, or robots planned without the
# pair constraint (margin None), start from standing still.
ROUNDABOUT = 0.2


class PlanError(RuntimeError):
    """The plan did not converge or is unsafe: the run must not start."""


@dataclass(frozen=True)
class Arena:
    """x in [xmin, xmax], y in [ymin, ymax] (m)."""

    xmin: float = -1.6
    xmax: float = 1.6
    ymin: float = -1.0
    ymax: float = 1.0


@dataclass
class Plan:
    """A joint plan of M robots: X [N+1, 3 M] poses, U [N, 2 M] wheel speeds, K [N, 2 M,
    3 M] feedback gains on the poses (robot r at columns 3 r.. and 2 r..)."""

    X: np.ndarray
    U: np.ndarray
    K: np.ndarray
    cost: float
    iterations: int
    converged: bool
    reason: str
    plan_time_s: float
    min_h: list
    safety_names: list
    guess: str = "standing still"     # the initial guess that converged ("roundabout")

    @property
    def M(self) -> int:
        return self.X.shape[1] // 3

    @property
    def V(self):
        """Planned body velocities (v, omega) [N, 2 M]."""
        return body_velocities(self.U)

    def min_pair_distance(self) -> float | None:
        """The smallest distance between two robots' centres along the plan (None: M = 1)."""
        return min_pair_distance(self.X)


def body_velocities(U) -> np.ndarray:
    """Wheel speeds [..., 2 M] -> (v, omega) [..., 2 M], robot by robot."""
    U = np.asarray(U, dtype=float)
    return wheels_to_unicycle(U.reshape(U.shape[:-1] + (-1, 2))).reshape(U.shape)


def safety_functions(cfg: PlanConfig, arena: Arena, M: int = 1, margin: float | None = None):
    """Walls at the robot radius plus clearance and the discs grown by the robot radius, for
    each of M robots of the joint state [3 M], and with `margin` one separation per pair
    of robots (their centres more than `margin` apart)."""
    m, n = ROBOT_RADIUS + cfg.wall_clearance, 3 * M
    out = []
    for r in range(M):
        x, y = 3 * r, 3 * r + 1
        who = "" if M == 1 else f"robot {r + 1}: "

        def unit(i, sign):
            a = np.zeros(n)
            a[i] = sign
            return a
        out += [HalfSpace(unit(x, 1.0), arena.xmin + m, f"{who}left wall"),
                HalfSpace(unit(x, -1.0), -(arena.xmax - m), f"{who}right wall"),
                HalfSpace(unit(y, 1.0), arena.ymin + m, f"{who}bottom wall"),
                HalfSpace(unit(y, -1.0), -(arena.ymax - m), f"{who}top wall")]
        out += [Ball((cx, cy), rad + ROBOT_RADIUS + cfg.obstacle_clearance, (x, y), n,
                     f"{who}obstacle {i + 1}") for i, (cx, cy, rad) in enumerate(cfg.obstacles)]
    if margin is not None:
        out += [Separation((3 * i, 3 * i + 1), (3 * j, 3 * j + 1), margin, n,
                           f"robots {i + 1} and {j + 1}")
                for i in range(M) for j in range(i + 1, M)]
    return out


def barrier_groups(M: int, obstacles: int, p: int):
    """How the safety functions of `safety_functions` share barrier states: one robot
    alone, one state each; several, one state on the product of each robot's walls and
    obstacles, and one per pair of robots (fewer states: a cheaper backward pass)."""
    if M == 1:
        return "each"
    own = 4 + obstacles
    return [list(range(r * own, (r + 1) * own)) for r in range(M)] + \
        [[i] for i in range(M * own, p)]


def check_pose(pose, name, cfg: PlanConfig, arena: Arena) -> np.ndarray:
    """A finite pose [3] strictly inside the safe set, or a ValueError naming it."""
    pose = np.asarray(pose, dtype=float)
    if pose.shape != (3,) or not np.all(np.isfinite(pose)):
        raise ValueError(f"{name} must be 3 finite numbers (x, y, theta), got {pose!r}")
    for s in safety_functions(cfg, arena):
        h = float(s.h(pose[None])[0])
        if h <= 0:
            raise ValueError(f"{name} ({pose[0]:.3f}, {pose[1]:.3f}) is not safe: {s.name} "
                             f"(h = {h:.4f}; keep the robot radius {ROBOT_RADIUS} m plus the "
                             f"clearance away)")
    return pose


def check_horizon(start, goal, N, cfg: PlanConfig, dt: float = TIME_STEP, name="plan.N"):
    """Refuse a horizon of N steps too short to cover start -> goal at the planning speed."""
    v_max = cfg.wheel_margin * WHEEL_LIMIT * WHEEL_RADIUS
    distance = float(np.hypot(goal[0] - start[0], goal[1] - start[1]))
    if distance > v_max * N * dt:
        raise ValueError(f"{name} = {N} ({N * dt:.1f} s) is too short: {distance:.2f} m at "
                         f"most {v_max:.3f} m/s needs at least "
                         f"{math.ceil(distance / v_max / dt)} steps")


def check_settings(cfg: AppConfig, arena: Arena = Arena(), dt: float = TIME_STEP) -> Fleet:
    """Everything that can be checked before a robot exists: every start and goal safe and
    apart by fleet.margin, the horizons long enough for every robot (the drive back of
    mode "both" too), the memory. ValueError naming the key; returns the fleet."""
    f = fleet(cfg)
    for i in range(f.M):
        start = check_pose(f.starts[i], f.key("start", i), cfg.plan, arena)
        goal = check_pose(f.goals[i], f.key("goal", i), cfg.plan, arena)
        check_horizon(start, goal, cfg.plan.N, cfg.plan, dt)
        if cfg.experiment.mode == "both":
            check_horizon(goal, start, cfg.experiment.return_N, cfg.plan, dt,
                          "experiment.return_N")
    n = 3 * f.M + len(safety_functions(cfg.plan, arena, f.M, f.margin if f.M > 1 else None))
    check_memory(cfg.plan.N, n, 2 * f.M, "plan.N")
    if cfg.experiment.mode == "both":
        check_memory(cfg.experiment.return_N, n, 2 * f.M, "experiment.return_N")
    return f


def plan(start, goal, cfg: PlanConfig, arena: Arena = Arena(), dt: float = TIME_STEP,
         N: int | None = None, verbose=False, margin: float | None = None) -> Plan:
    """DDP from `start` to `goal`: poses [3], or [M, 3] for M robots planned jointly, kept
    `margin` apart (None: no robot-robot constraint: M independent plans in one problem).
    A plan from standing still that stalls (a robot aimed straight at an obstacle's
    centre is a saddle) is tried once more from the roundabout guess. Raises ValueError
    or PlanError before any motion."""
    N = cfg.N if N is None else N
    starts = np.atleast_2d(np.asarray(start, dtype=float))
    goals = np.atleast_2d(np.asarray(goal, dtype=float)).copy()
    M = starts.shape[0]
    if goals.shape != starts.shape:
        raise ValueError(f"start and goal must both be [3] or [M, 3], got {starts.shape} and "
                         f"{goals.shape}")
    for r in range(M):
        who = "" if M == 1 else f" of robot {r + 1}"
        check_pose(starts[r], f"start{who}", cfg, arena)
        check_pose(goals[r], f"goal{who}", cfg, arena)
        check_horizon(starts[r], goals[r], N, cfg, dt, "horizon N")
        goals[r, 2] = starts[r, 2] + wrap(goals[r, 2] - starts[r, 2])   # the shorter turn
    dyn = WheelUnicycle(dt) if M == 1 else Stacked(WheelUnicycle(dt), M)
    safety = safety_functions(cfg, arena, M, margin if M > 1 else None)
    combine = barrier_groups(M, len(cfg.obstacles), len(safety))
    guesses = ("roundabout",) if margin is not None and M > 1 else \
        ("standing still", "roundabout")
    spent = 0.0
    for guess in guesses:
        p, failure = _attempt(dyn, safety, combine, starts, goals, guess, cfg, N, verbose)
        spent += p.plan_time_s
        if failure is None:
            p.plan_time_s = spent
            return p
    raise PlanError(failure)


def _attempt(dyn, safety, combine, starts, goals, guess, cfg, N, verbose):
    """One solve from the `guess` ("standing still" or "roundabout"): (Plan, None) or
    (Plan, why it did not reach the goal)."""
    M = starts.shape[0]
    x0, x_goal = starts.reshape(-1), goals.reshape(-1)
    limit = cfg.wheel_margin * WHEEL_LIMIT
    eye = np.eye(M)
    t0 = time.perf_counter()
    compile_s = 0.0          # numba's one-time compilation (in the first solve), not clocked
    # Warm-up: Gauss-Newton on a softer terminal cost finds the way around the
    # obstacles robustly; DDP then converges on the full cost from there.
    U0 = np.zeros((N, 2 * M))
    if guess == "roundabout":
        U0[:, 0::2], U0[:, 1::2] = -ROUNDABOUT, ROUNDABOUT
    iterations_total = 0
    stages = [(cfg.warmup_scale, "ilqr", cfg.warmup_iterations), (1.0, "hybrid", cfg.max_iter)]
    for scale, method, iterations in stages:
        if iterations == 0:
            continue
        cost = QuadraticCost(np.kron(eye, np.diag(cfg.Q)), np.kron(eye, np.diag(cfg.R)),
                             scale * np.kron(eye, np.diag(cfg.Qf)), x_ref=x_goal)
        g, total, z0 = barrier_problem(dyn, cost, safety, x0, x_goal, cfg.alpha,
                                       barrier=cfg.barrier, combine=combine)
        res = solve(g, total, z0, U0, control_bounds=(-limit, limit), max_iter=iterations,
                    method=method, regularization="state", verbose=verbose)
        U0 = res.policy
        iterations_total += res.iterations
        compile_s += res.timings["compile"]
    elapsed = time.perf_counter() - t0 - compile_s
    X = res.X[:, : 3 * M]
    p = Plan(X, res.U, g.gains_on_x(res.K, res.X), res.cost, iterations_total, res.converged,
             res.reason, elapsed, res.info["min_h"], [s.name for s in safety], guess)
    end = X[-1].reshape(M, 3)
    err = np.hypot(*(end[:, :2] - goals[:, :2]).T)
    turn = np.abs(wrap(end[:, 2] - goals[:, 2]))
    if not res.converged or err.max() > 0.02 or turn.max() > 0.05:
        r = int(np.argmax(err))
        return p, (f"the plan did not reach the goal (converged {res.converged}: "
                   f"{res.reason}; final error {err[r] * 100:.1f} cm, "
                   f"{turn[r]:.3f} rad" + ("" if M == 1 else f", robot {r + 1}") + ")")
    return p, None


def plan_alone(starts, goals, cfg: PlanConfig, arena: Arena = Arena(),
               dt: float = TIME_STEP, N: int | None = None) -> Plan:
    """Every robot planned as if it were alone (`plan` of each start [M, 3] to its goal),
    side by side as one Plan of M robots: what planning robot by robot gives."""
    plans = [plan(s, g, cfg, arena, dt, N) for s, g in zip(starts, goals)]
    M = len(plans)
    N_ = plans[0].U.shape[0]
    K = np.zeros((N_, 2 * M, 3 * M))
    for r, p in enumerate(plans):
        K[:, 2 * r: 2 * r + 2, 3 * r: 3 * r + 3] = p.K
    return Plan(np.hstack([p.X for p in plans]), np.hstack([p.U for p in plans]), K,
                float(sum(p.cost for p in plans)), sum(p.iterations for p in plans), True,
                "; ".join(sorted({p.reason for p in plans})),
                float(sum(p.plan_time_s for p in plans)),
                [h for p in plans for h in p.min_h],
                [f"robot {r + 1}: {n}" for r, p in enumerate(plans) for n in p.safety_names],
                ", ".join(sorted({p.guess for p in plans})))


# --- robotarium_app/adapter.py ---
# Every difference between the generations of the Robotarium Python API, in one place.
#
# | what | 2020 release (package registry) | 2.1.0 (the testbed now) |
# | --- | --- | --- |
# | constructor | positional or keyword | keyword only (+ skip_initialization); drives |
# | | | the robots to initial_conditions first |
# | end of script | call_at_scripts_end() | debug() |
# | figure, axes | r.figure, r.axes | r._fig, r._axes_handle |
# | time step | r.time_step | r.TIME_STEP |
# | arena | r.boundaries = [x0, y0, width, height] | r.BOUNDARIES = [xmin, xmax, ymin, ymax] |
# | error counts | r._errors[kind]: an int | an int, or {robot: count} for boundary and |
# | | | collision in later releases (their end-of-script call reports the largest) |
#
# The 2020 release's figure code fails under matplotlib >= 3.8 (it passes
# positional arguments to RegularPolygon); `open_robotarium` then carries on
# without a figure and says so. Its error counts also live in a dict that is the
# mutable default argument of `_validate`, shared by every Robotarium object of
# the process: counts are reported relative to those at this object's start.

class Robot:
    """The M robots of a Robotarium object as one joint system (poses [3 M], commands
    [2 M], robot by robot), with the API differences hidden."""

    def __init__(self, r, figure_note=""):
        self.r = r
        self.M = int(r.number_of_robots)
        self.figure_note = figure_note
        self._pose = None      # get_poses() may be called once per step(): cached
        self._baseline = self._raw_counts(shared=True)

    # -- constants ---------------------------------------------------------------
    @property
    def time_step(self) -> float:
        return float(getattr(self.r, "TIME_STEP", None) or self.r.time_step)

    @property
    def arena(self) -> Arena:
        if hasattr(self.r, "BOUNDARIES"):
            xmin, xmax, ymin, ymax = self.r.BOUNDARIES
        else:
            x0, y0, w, h = self.r.boundaries
            xmin, xmax, ymin, ymax = x0, x0 + w, y0, y0 + h
        return Arena(float(xmin), float(xmax), float(ymin), float(ymax))

    @property
    def axes(self):
        """The simulator's axes (projected on the arena floor), or None without a figure."""
        if not getattr(self.r, "show_figure", False):
            return None
        ax = getattr(self.r, "_axes_handle", None)
        if ax is None:
            ax = getattr(self.r, "axes", None)
        return ax if hasattr(ax, "plot") else None

    # -- the loop ----------------------------------------------------------------
    def pose(self) -> np.ndarray:
        """The poses (x_1, y_1, theta_1, ..., theta_M) [3 M] since the last step
        (get_poses() once per step)."""
        if self._pose is None:
            poses = np.asarray(self.r.get_poses(), dtype=float)[:, : self.M]
            self._pose = poses.T.reshape(-1).copy()
        return self._pose.copy()

    def command(self, V):
        """Body velocities (v_1, omega_1, ..., v_M, omega_M) [2 M] for the next step."""
        V = np.asarray(V, dtype=float).reshape(self.M, 2)
        self.r.set_velocities(np.arange(self.M), V.T.copy())

    def step(self):
        if self._pose is None:      # the API wants get_poses() before every step()
            self.pose()
        self.r.step()
        self._pose = None

    def _raw_counts(self, shared=False) -> dict:
        errors = getattr(self.r, "_errors", None) or {}
        if shared:   # the 2020 release: the counts every object of the process adds to
            defaults = getattr(getattr(self.r, "_validate", None), "__defaults__", None) or ()
            errors = next((d for d in defaults if isinstance(d, dict)), errors)
        return {k: _count(errors.get(k, 0)) for k in ("boundary", "collision", "actuator")}

    def error_counts(self) -> dict:
        """The simulator's own error counts since this object was opened."""
        now = self._raw_counts()
        return {k: now[k] - self._baseline[k] if now[k] >= self._baseline[k] else now[k]
                for k in now}

    def finish(self):
        """The end-of-script call of this API generation."""
        if hasattr(self.r, "debug"):
            self.r.debug()
        else:
            self.r.call_at_scripts_end()


def _count(value) -> int:
    """One error count: an int, or the largest of a {robot: count} dict."""
    if isinstance(value, dict):
        return int(max(value.values(), default=0))
    return int(value)


def open_robotarium(initial_pose, show_figure=True, sim_in_real_time=False, module=None) -> Robot:
    """Create the Robotarium object for robots at `initial_pose` [3] (one robot) or [M, 3]
    on either API.

    module: the `rps.robotarium` module (default: imported here).
    """
    if module is None:
        import rps.robotarium as module
    ic = np.atleast_2d(np.array(initial_pose, dtype=float)).T.copy()
    kwargs = dict(number_of_robots=ic.shape[1], sim_in_real_time=sim_in_real_time,
                  initial_conditions=ic)
    try:
        return Robot(module.Robotarium(show_figure=show_figure, **kwargs))
    except TypeError as exc:
        if not show_figure:
            raise
        import matplotlib.pyplot as plt
        plt.close("all")
        note = (f"the simulator could not build its figure ({type(exc).__name__}: {exc}); "
                f"carrying on without a figure")
        print(f"note: {note}")
        return Robot(module.Robotarium(show_figure=False, **kwargs), note)


# --- robotarium_app/experiment.py ---
# The experiments on a robot: feed-forward ("ff"), feed-forward + DDP feedback
# ("ffb"), and mode "both" (ff, drive back to the start, ffb) in one session.

COMMAND_LIMIT = 0.99 * WHEEL_LIMIT   # wheel speeds sent are clipped here (rad/s)
# The experiments of each mode, in order: (name, with feedback).
SESSIONS = {"ff": (("ff", False),), "ffb": (("ffb", True),),
            "both": (("ff", False), ("return", True), ("ffb", True))}


# One robot: the planned path blue, dashed, from a green start to a red goal, the executed
# path orange. Several: each robot in its own colour (planned dashed, executed solid).
ROBOT_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink",
                "tab:olive", "tab:cyan", "tab:red", "tab:gray")


def robot_color(i: int) -> str:
    return ROBOT_COLORS[i % len(ROBOT_COLORS)]


class FloorDrawing:
    """The planned paths, starts, goals, obstacles and the executed paths on the simulator's
    axes (the testbed projects them on the arena floor). A no-op without axes."""

    def __init__(self, axes, cfg, plan_: Plan, label):
        self.ax = axes
        self.lines = []
        if axes is None:
            return
        import matplotlib.patches as patches
        self.artists = []
        for x, y, r in cfg.plan.obstacles:
            self.artists.append(axes.add_patch(patches.Circle((x, y), r, color="tab:red",
                                                              alpha=0.4, zorder=0)))
        M = plan_.M
        for i in range(M):
            X = plan_.X[:, 3 * i: 3 * i + 3]
            plan_c, start_c, goal_c, exec_c = (("tab:blue", "tab:green", "tab:red", "tab:orange")
                                               if M == 1 else (robot_color(i),) * 4)
            self.artists += axes.plot(X[:, 0], X[:, 1], "--", color=plan_c, lw=2, zorder=1)
            self.artists += axes.plot(X[0, 0], X[0, 1], "o", color=start_c, ms=10, zorder=1)
            self.artists += axes.plot(X[-1, 0], X[-1, 1], "*", color=goal_c, ms=16, zorder=1)
            line, = axes.plot([], [], "-", color=exec_c, lw=2, zorder=1)
            self.lines.append(line)
        self.artists.append(axes.text(-1.55, 0.92, label, fontsize=12, zorder=1))
        self.artists += self.lines

    def update(self, X_exec):
        """X_exec [k, 3 M]: the poses measured so far."""
        for i, line in enumerate(self.lines):
            line.set_data(X_exec[:, 3 * i], X_exec[:, 3 * i + 1])

    def remove(self):
        if self.ax is not None:
            for a in self.artists:
                a.remove()


@dataclass(frozen=True)
class LoopTime:
    """This code's compute per loop iteration (ms): median, 99th percentile, maximum."""

    p50: float
    p99: float
    max: float


@dataclass(frozen=True)
class ExperimentSummary:
    """How one experiment went (the numbers of its summary.json entry)."""

    final_position_error_m: float
    final_heading_error_rad: float
    rms_tracking_error_m: float
    max_tracking_error_m: float
    simulator_errors: dict          # {"boundary": n, "collision": n, "actuator": n}
    loop_time_ms: LoopTime
    plan_time_s: float
    plan_cost: float
    plan_iterations: int
    # Several robots (the errors above are then the largest over the robots, the RMS over
    # all of them); left out of summary.json for one (appkit.results.omit_if_none).
    fleet: FleetMetrics | None = field(default=None, metadata={"omit_if_none": True})


def loop_time(ms) -> LoopTime:
    return LoopTime(float(np.percentile(ms, 50)), float(np.percentile(ms, 99)), float(ms.max()))


@dataclass
class ExperimentLog:
    """One experiment: the plan and what was executed (poses measured before each command);
    M robots side by side, robot r at columns 3 r.. of X and 2 r.. of wheels and V."""

    name: str
    plan: Plan
    t: np.ndarray = None             # [N+1] s
    X: np.ndarray = None             # [N+1, 3 M] measured poses
    wheels: np.ndarray = None        # [N, 2 M] commanded wheel speeds
    V: np.ndarray = None             # [N, 2 M] commanded (v, omega)
    loop_ms: np.ndarray = None       # [N] this code's compute per loop iteration
    errors: dict = field(default_factory=dict)   # the simulator's counts during this experiment
    prefix: str = "robotarium"       # of the data file: robotarium_<name>.npz

    def summary(self, cfg: AppConfig | None = None) -> ExperimentSummary:
        """cfg: the session's settings, needed for several robots (the obstacles of the
        fleet metrics)."""
        P, G = self.X.reshape(len(self.X), -1, 3), self.plan.X[-1].reshape(-1, 3)
        err = np.linalg.norm(P[:, :, :2] - self.plan.X.reshape(P.shape)[:, :, :2], axis=2)
        M = P.shape[1]
        if M > 1 and cfg is None:
            raise ValueError("summary of several robots needs cfg (their obstacles)")
        return ExperimentSummary(
            final_position_error_m=float(np.hypot(*(P[-1, :, :2] - G[:, :2]).T).max()),
            final_heading_error_rad=float(np.abs(wrap(P[-1, :, 2] - G[:, 2])).max()),
            rms_tracking_error_m=float(np.sqrt(np.mean(err**2))),
            max_tracking_error_m=float(err.max()),
            simulator_errors=dict(self.errors),
            loop_time_ms=loop_time(self.loop_ms),
            plan_time_s=self.plan.plan_time_s, plan_cost=self.plan.cost,
            plan_iterations=self.plan.iterations,
            fleet=None if M == 1 else fleet_metrics(self.t, self.X, G, cfg))

    @property
    def file_name(self) -> str:
        return f"{self.prefix}_{self.name}.npz"

    def arrays(self) -> dict:
        """What robotarium_<name>.npz holds: {array name: array}."""
        return dict(t=self.t, X_plan=self.plan.X, U_plan_wheels=self.plan.U, V_plan=self.plan.V,
                    K=self.plan.K, X=self.X, wheels=self.wheels, V=self.V, loop_ms=self.loop_ms)

    def save(self, folder: Path):
        np.savez(Path(folder) / self.file_name, **self.arrays())


def track(robot, plan_: Plan, name: str, feedback: bool, disturbance=None, drawing=None,
          prefix="robotarium"):
    """Run one plan on the robots: u = U_k (ff) or U_k + K_k (x_k - X_k) (ffb),
    wheel-limited."""
    N, M = plan_.U.shape[0], plan_.M
    X = np.empty((N + 1, 3 * M))
    wheels = np.empty((N, 2 * M))
    V = np.empty((N, 2 * M))
    loop_ms = np.empty(N)
    before = robot.error_counts()
    dt = robot.time_step
    for k in range(N):
        x = robot.pose()
        t0 = time.perf_counter()
        u = plan_.U[k]
        if feedback:
            dx = x - plan_.X[k]
            dx[2::3] = wrap(dx[2::3])
            u = u + plan_.K[k] @ dx
        u = np.clip(u, -COMMAND_LIMIT, COMMAND_LIMIT)
        v = body_velocities(u) if disturbance is None else disturbance(u)
        X[k], wheels[k], V[k] = x, u, body_velocities(u)
        if drawing is not None and k % 3 == 0:
            drawing.update(X[: k + 1])
        loop_ms[k] = 1e3 * (time.perf_counter() - t0)
        robot.command(v)
        robot.step()
    X[N] = robot.pose()
    after = robot.error_counts()
    log = ExperimentLog(name, plan_, dt * np.arange(N + 1), X, wheels, V, loop_ms,
                        {k: after[k] - before[k] for k in after}, prefix)
    if drawing is not None:
        drawing.update(X)
    return log


def plan_from_here(robot, goals, cfg: AppConfig, N, say, margin=None):
    """Plan from the poses measured now to goals [M, 3] (one robot: [3]), robots kept
    `margin` apart (None: each robot as if alone)."""
    here = robot.pose()
    M = here.size // 3
    if M > 1 and margin is None:
        p = plan_alone(here.reshape(M, 3), goals, cfg.plan, robot.arena, robot.time_step, N)
    else:
        p = plan(here if M == 1 else here.reshape(M, 3), goals, cfg.plan, robot.arena,
                 robot.time_step, N=N, margin=margin)
    if M == 1:
        what = (f"from ({here[0]:.3f}, {here[1]:.3f}, {here[2]:.3f}) to ({goals[0]:.3f}, "
                f"{goals[1]:.3f}, {goals[2]:.3f})")
    else:
        what = (f"{M} robots " + ("jointly" if margin is not None else "each alone")
                + ("" if margin is None else f", kept {margin} m apart (closest "
                   f"{p.min_pair_distance():.3f} m)"))
    say(f"planned {what} in {p.plan_time_s:.2f} s: {p.iterations} iterations, "
        f"cost {p.cost:.4g}, {N} steps ({N * robot.time_step:.1f} s)"
        + ("" if p.guess == "standing still" or margin is not None
           else f"; from the guess: {p.guess}"))
    return p


def run_session(robot, cfg: AppConfig, mode="both", disturbance=None, folder=None, say=print):
    """Plan and run the experiments of `mode`; returns {name: ExperimentLog} in run order.

    Each experiment is planned from the pose measured at its start; a plan
    that fails raises PlanError before the robot moves. folder: where each
    experiment's robotarium_<name>.npz is saved as soon as it ends (the testbed
    run: the working directory), or None (the caller writes `log.arrays()`).
    """
    f = fleet(cfg)
    start = np.array(robot.pose()).reshape(f.M, 3)
    goal, margin = (f.goals, f.margin) if f.M > 1 else (f.goals[0], None)
    if f.M == 1:
        start = start[0]
    prefix = "robotarium" if f.M == 1 else "fleet"
    logs = {}
    order = SESSIONS[mode]
    for name, feedback in order:
        target, N = (start, cfg.experiment.return_N) if name == "return" else (goal, cfg.plan.N)
        p = plan_from_here(robot, target, cfg, N, say, margin)
        label = {"ff": "feed-forward only", "ffb": "feed-forward + feedback",
                 "return": "driving back to the start"}[name]
        drawing = FloorDrawing(robot.axes, cfg, p, label)
        say(f"experiment {name} ({label}) starts")
        log = track(robot, p, name, feedback, disturbance, drawing, prefix)
        s = log.summary(cfg)
        say(f"experiment {name} ends: final error {s.final_position_error_m * 100:.2f} cm, "
            f"{s.final_heading_error_rad:.3f} rad; RMS tracking error "
            f"{s.rms_tracking_error_m * 100:.2f} cm; simulator errors {s.simulator_errors}; "
            f"loop compute p99 {s.loop_time_ms.p99:.3f} ms")
        if folder is not None:
            log.save(folder)
        logs[name] = log
        if name == "return":
            drawing.remove()
    return logs


# --- robotarium_app/testbed.py ---
# The entry point of the uploaded main.py: the experiments on the real testbed.
#
# No disturbances (the testbed has real ones), the figure shown (the testbed
# projects it on the arena floor), data files in the working directory, and the
# end-of-script call of the API generation at hand, also when a plan fails.

def main(settings: dict, module=None) -> int:
    """Run the experiments of `settings` ({"experiment": {...}, "fleet": {...}, "plan": {...}}, the
    SETTINGS block of main.py); returns 0, 1 when a plan failed (robots idle), or 2
    with one line on stderr when a setting is wrong (checked before any robot exists).

    module: the `rps.robotarium` module (default: imported when the robot opens).
    """
    try:
        config = apply(AppConfig(), settings, "SETTINGS")
        check_settings(config)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return run(config, module)


def run(config: AppConfig, module=None) -> int:
    """Open the robots at their starts (config.plan.start, or [fleet]) and run
    config.experiment.mode ("ff", "ffb" or "both"); returns 0, or 1 when a plan failed
    (the robots did not move)."""
    p, mode, f = config.plan, config.experiment.mode, fleet(config)
    where = (f"start {p.start}, goal {p.goal}" if f.M == 1 else
             f"{f.M} robots planned jointly, kept {f.margin} m apart")
    print(f"DDP unicycle on the Robotarium: mode {mode}, {where}, {p.N} steps "
          f"({p.N * TIME_STEP:.1f} s) per experiment", flush=True)
    robot = open_robotarium(f.starts if f.M > 1 else p.start, show_figure=True,
                            sim_in_real_time=True, module=module)
    code = 0
    try:
        run_session(robot, config, mode, disturbance=None, folder=".",
                    say=lambda s: print(s, flush=True))
    except (PlanError, ValueError) as exc:
        print(f"not run: {exc}", flush=True)
        code = 1
    finally:
        robot.finish()
    return code


# --- entry point ---
if __name__ == "__main__":
    sys.exit(main(SETTINGS))
