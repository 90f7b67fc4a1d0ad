"""Robotarium: a unicycle path planned with DDP, run without and with feedback.

Mode "both": feed-forward, a planned drive back, then feed-forward + feedback. The planned
path is drawn on the arena floor. Edit SETTINGS below, then upload this file as it is. To
run it locally in the Robotarium simulator:

    pip install numpy scipy matplotlib cvxopt robotarium-python-simulator
    python main.py
"""

from __future__ import annotations

# What happens when this file runs: SETTINGS is checked whole before a robot exists (a wrong
# value stops the file with one line naming it). The robots open at their starts; each
# experiment of experiment.mode is planned from the poses measured at its start with
# Differential Dynamic Programming (core_ddp, below): wheel speeds within their limit,
# barrier states off the walls and obstacles and, with fleet.robots > 1, fleet.margin
# apart. A plan that fails stops the file before a robot moves. The plans are drawn on the
# floor; each experiment saves robotarium_<name>.npz (fleets: fleet_<name>.npz) here.

# ---- SETTINGS: the experiment ------------------------------------------------------------
# Poses are (x m, y m, theta rad) in the arena x in [-1.6, 1.6] m, y in [-1.0, 1.0] m; one
# step is 0.033 s. Every value is checked when the file starts, before any robot moves.
SETTINGS = {
    "experiment": {
        "mode": "both",   # "ff", "ffb" or "both" (ff, drive back to the start, ffb)
        "return_N": 500,  # steps of the drive back (mode both; several robots: plan.N at least)
    },
    "fleet": {
        "robots": 1,        # robots planned and run together (1: plan.start to plan.goal)
        "starts": [],       # start poses [[x, y, theta], ...] ([]: a layout the testbed reaches)
        "goals": [],        # goal poses, given with fleet.starts ([]: the layout's, across y = 0)
        "margin": 0.2,      # m between two robots' centres (about 0.135 m collide)
        "planner": "auto",  # "joint", "consensus" (a DDP per robot) or "auto" (joint up to 4)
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

# ---- generated code: do not edit below this line ------------------------------------------
# `python -m submission --mode both` generates the rest of this file from the core-ddp
# sources robotarium_app/onboard and core_ddp (a section per file, what this run needs); a
# rebuild overwrites edits here: change the sources and build again. The run starts at
# main(SETTINGS) in onboard/testbed.py (onboard/ is robotarium_app/onboard/).
#
#  line  section
#    91  imports                         standard library, numpy, scipy; matplotlib, rps where used
#   104  appkit/fields.py                Settings fields that carry their checks
#   202  core_ddp/_checks.py             Input checks shared by the models and the solver
#   297  core_ddp/_reduce.py             Reductions over a short last axis written out slice by ...
#   311  core_ddp/models.py              What a problem is made of
#   529  core_ddp/policy.py              The affine policy of DDP
#   583  core_ddp/barrier.py             Discrete barrier states
#  1092  core_ddp/options.py             Every threshold of the solver
#  1253  core_ddp/boxqp.py               Box QPs min 0.5 x^T H x + g^T x
#  1438  core_ddp/backward.py            The DDP backward pass
#  1630  core_ddp/rollout.py             The forward pass
#  1698  core_ddp/solver.py              `solve`: DDP / iLQR with regularization
#  2348  core_ddp/stacked.py             Several independent copies of one model
#  2421  onboard/config.py               The settings of what runs on the robot
#  2518  onboard/fleet.py                The robots of a session
#  2660  core_ddp/generated.py           Dynamics made of generated code
#  2765  onboard/generated_unicycle.py   Generated by core_ddp.codegen from wheel_unicycle
#  2851  onboard/model.py                The robot as a unicycle driven by its wheel speeds
#  2903  onboard/planner.py              Plan unicycle paths with core_ddp
#  3208  onboard/adapter.py              Both Robotarium API generations behind one interface
#  3347  core_ddp/agents.py              M agents solved at once
#  3482  core_ddp/consensus.py           Agents coupled by pairwise separation
#  3877  onboard/consensus.py            Several robots planned by consensus
#  4092  onboard/safety.py               The safety layer between a fleet's planned wheel speeds ...
#  4196  onboard/session.py              The experiments on the robots
#  4449  onboard/testbed.py              The entry point of the uploaded main.py
#  4494  entry point                     main(SETTINGS) when the file runs


import functools
import math
import numbers
import os
import sys
import time
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Callable, Protocol

import numpy as np
from scipy.linalg import lapack

# --- appkit/fields.py ---
# Settings fields that carry their checks: the part of the settings, frozen dataclasses of
# such fields, that a program without files or a command line (an upload) carries too.
#
#     @dataclass(frozen=True)
#     class PlanConfig:
#         N: int = setting(600, "steps of 0.033 s", positive=True)
#         goal: tuple = setting((1.1, 0.55, 0.0), "goal pose", length=3)
#         barrier: str = setting("inverse", "barrier function", choices=BARRIERS)
#
# A config is a frozen dataclass of such sections. `apply(config, {section: {key:
# value}})` checks every value against its field and names `section.key` and the value in
# its error; `describe` lists the settings with their help (for a settings block or a
# docs page).

def setting(default, help: str = "", *, choices=None, length=None, positive=False,
            nonnegative=False, at_most=None, check: Callable | None = None):
    """A dataclass field with its default, its help and its checks: choices (of a string),
    length (of a vector of numbers: one or a tuple of lengths), positive / nonnegative /
    at_most (of a number, or every entry of a vector), check (value -> checked value,
    raising ValueError(reason): lists of obstacles, say)."""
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
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{name} must be finite, but {name}{list(bad)} = {arr[tuple(bad)]}")
    return arr


def finite_view(value, name, *, ndim=None, shape=None, scan=True) -> np.ndarray:
    """`as_finite_array` without a copy where `value` is already a float array (for inputs
    only read); scan False: such an array's values are not scanned (shape only)."""
    if not (isinstance(value, np.ndarray) and value.dtype == np.float64):
        return as_finite_array(value, name, ndim=ndim, shape=shape)
    if (ndim is not None and value.ndim != ndim) or (shape is not None and
                                                      value.shape != tuple(shape)):
        return as_finite_array(value, name, ndim=ndim, shape=shape)     # its message
    if scan and not np.isfinite(value).all():
        return as_finite_array(value, name, ndim=ndim, shape=shape)
    return value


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


@functools.lru_cache(maxsize=None)
def physical_memory() -> int | None:
    """This machine's physical memory in bytes, where the system says (asked once)."""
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


# --- core_ddp/_reduce.py ---
# Reductions over a short last axis written out slice by slice, in numpy's order (its bits):
# numpy reduces an axis of 2 to 7 entries ten times slower ([E, T, 2]: 1.3 ms against 0.09).

def reduce_last(a: np.ndarray, op=np.add) -> np.ndarray:
    """op.reduce(a, axis=-1) (np.add: the sum; np.logical_or: any): [...] of a [..., k]."""
    if not 0 < a.shape[-1] < 8:          # numpy's own order from 8 entries on
        return op.reduce(a, axis=-1)
    out = a[..., 0].copy()
    for j in range(1, a.shape[-1]):
        op(out, a[..., j], out=out)
    return out


# --- core_ddp/models.py ---
# What a problem is made of: discrete-time dynamics and a cost.
#
# Every method is batched over the horizon: a leading axis of length B (usually N, the
# number of steps) indexes time; only the backward recursion walks the steps one by one.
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
# Row b of a running evaluation is time step b (a cost's time-varying reference).

class SecondOrder:
    """The second derivatives of a model, in either of two forms; implement one."""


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


class Dynamics(SecondOrder):
    """Base class of discrete-time dynamics x_{k+1} = f(x_k, u_k)."""

    n: int
    m: int


class Cost:
    """Base class of a cost J = sum_k l(x_k, u_k) + l_f(x_N).

    ``total(X, U)`` with ``X: [N+1, n]``, ``U: [N, m]`` is the objective the
    solver minimises. Costs add: ``cost_a + cost_b``.
    """

    n: int
    m: int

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
        self._hessians = {}       # (rows, weights' ids) -> (l_xx, l_ux, l_uu) broadcast views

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
        nb = U.shape[0]
        dx = X[:-1] - self._rows(self.x_ref, nb)
        du = U - self._rows(self.u_ref, nb)
        J = 0.5 * (np.vdot(dx @ self.Q, dx) + np.vdot(du @ self.R, du))
        if self._linear_terms:
            J += np.vdot(dx @ self.S, du) + np.sum(dx @ self.q) + np.sum(du @ self.r)
        return float(J) + self.terminal(X[-1])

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
        # The views hold the weights they view, so an id is not reused while its entry lives.
        key = (nb, id(self.Q), id(self.S), id(self.R))
        if key not in self._hessians:
            c = np.ascontiguousarray    # each step's block C-contiguous (`core_ddp._qkernel`)
            self._hessians[key] = (np.broadcast_to(c(self.Q), (nb, self.n, self.n)),
                                   np.broadcast_to(c(self.S.T), (nb, self.m, self.n)),
                                   np.broadcast_to(c(self.R), (nb, self.m, self.m)))
        return (l_x, l_u) + self._hessians[key]

    def terminal_derivatives(self, x):
        return self.Qf @ (x - self._terminal_ref()) + self.qf, self.Qf


# --- core_ddp/policy.py ---
# The affine policy of DDP, one object for every place that applies it.
#
#     u_t = U_t + eps k_t + K_t dx_t,   dx_t = difference(x_t, X_t)   (x_t - X_t by default),
#
# clipped into `bounds`: eq. 19 of the course sheet. With k = 0 it is a plan's tracking
# controller; with the k of a backward pass and eps in (0, 1], the line search of Algorithm 2.
# `difference` is for states on a manifold (an angle wrapped to (-pi, pi]). The solver's
# rollout, recursive MPC and a robot's control loop all call `action`; a receding horizon
# warm-starts from `shifted` and `window`.

@dataclass(frozen=True)
class Policy:
    """u_t = U_t + eps k_t + K_t difference(x, X_t), clipped into bounds.

    X: [N+1, n] nominal states; U: [N, m] nominal controls; K: [N, m, n] gains, or [N, B,
    m / B, n / B] for B agents that do not react to each other (block diagonal: the
    controls and states are the agents' in turn); k: [N, m] feed-forward step (None: zero);
    difference: (x [..., n], X_t [..., n]) -> dx [..., n] on rows (None: x - X_t); bounds:
    (lower, upper), each a scalar, [m] or [N, m] (None: unbounded).
    """

    X: np.ndarray
    U: np.ndarray
    K: np.ndarray
    k: np.ndarray | None = None
    difference: Callable | None = None
    bounds: tuple | None = None

    @property
    def N(self) -> int:
        return self.U.shape[0]

    def action(self, t: int, x, eps: float = 1.0) -> np.ndarray:
        """u_t [m] at the state x [n] (eq. 19 with step size eps)."""
        u = self.U[t] if self.k is None else self.U[t] + eps * self.k[t]
        dx = x - self.X[t] if self.difference is None else self.difference(x, self.X[t])
        K = self.K[t].reshape(-1, *self.K.shape[-2:])                # [B, m / B, n / B]
        u = u + (K @ dx.reshape(len(K), -1, 1)).reshape(-1)
        if self.bounds is not None:
            lower, upper = self.bounds
            u = np.minimum(np.maximum(u, _row(lower, t)), _row(upper, t))
        return u

    def open_loop(self) -> "Policy":
        """The same plan without feedback: u_t = U_t + k_t (clipped)."""
        return replace(self, K=np.zeros_like(self.K))


def _row(b, t):
    """Row t of a bound given as a scalar, [m] or [N, m]."""
    return b[t] if np.ndim(b) == 2 else b


# --- core_ddp/barrier.py ---
# Discrete barrier states (DBaS): obstacle avoidance as augmented dynamics.
#
# Almubarak, Stachowicz, Sadegh and Theodorou, "Safety Embedded Differential Dynamic
# Programming using Discrete Barrier States" (IEEE RA-L 2022). Given dynamics x+ = f(x, u) and
# safety functions h_i(x) (safe where h_i > 0), the augmented system is
#
#     z = (x, w),   x+ = f(x, u),   w+ = beta(f(x, u)) - beta(x_eq),
#
# with one barrier state per obstacle (``combine="each"``, beta_i = B(h_i)), one on the
# product of the h_i (``combine="product"``, beta = B(prod_i h_i), one state for all), or one
# on the product of each group of h_i (``combine`` a list of lists of indices: one robot's
# walls in one state, say). B is a barrier function:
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
# A state with some h_i <= 0 (where B is undefined, or where a product could turn positive
# again) has NaN barrier states, so the solver's line search rejects any rollout that leaves
# the safe set. The cost of the barrier states is `BarrierStateCost`, d(w) = alpha ||w||^2,
# added to the original cost lifted with `LiftedCost`.

BARRIERS = ("log", "inverse", "log-ratio")
COMBINES = ("product", "each")


# ---- safety functions ---------------------------------------------------------------
class SafetyFunction:
    """h(x) > 0 on the safe set. Batched: h(X) [B], gradient(X) [B, n], hessian(X) [B, n, n];"""

    name = "h"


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
        return reduce_last((X @ self.A) * X) + X @ self.b + self.c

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

    def h(self, X):     # the quadric's value by its few entries (A is zero elsewhere)
        d = X[:, self.indices] - self.center
        return np.einsum("bi,bi->b", d, d) - self.radius**2

    def gradient(self, X):
        g = np.zeros((X.shape[0], self.n))
        g[:, self.indices] = 2.0 * (X[:, self.indices] - self.center)
        return g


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
    """The augmented system z = (x, w) around `base` dynamics (eq. 16 of the course sheet;
    the module docstring).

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
        self.timed = getattr(base, "timed", False)
        self._spec = None                  # the composed compiled step, built on first use
        if all(isinstance(s, QuadraticSafety) for s in self.safety):
            self._A = np.stack([s.A for s in self.safety])          # [p, nx, nx]
            self._b = np.stack([s.b for s in self.safety])          # [p, nx]
            self._c = np.array([s.c for s in self.safety])          # [p]
            # the support S: the states some h_i depends on (positions, for balls)
            self._S = np.flatnonzero(np.any(self._A != 0, axis=(0, 2))
                                     | np.any(self._b != 0, axis=0))
            self._A_S = np.ascontiguousarray(self._A[:, self._S][:, :, self._S])   # [p, s, s]
            self._b_S = np.ascontiguousarray(self._b[:, self._S])                  # [p, s]
            # h = vec(x_S x_S^T) . vec(A_i) + b_i . x_S + c_i as two products ([s^2, p], [s, p])
            p, s = self._b_S.shape
            self._A_vec = np.ascontiguousarray(self._A_S.reshape(p, s * s).T)
            self._b_T = np.ascontiguousarray(self._b_S.T)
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
            XS = X[:, self._S]
            outer = (XS[:, :, None] * XS[:, None, :]).reshape(len(XS), -1)
            return outer @ self._A_vec + XS @ self._b_T + self._c
        return np.stack([s.h(X) for s in self.safety], axis=1)

    def _quadratic(self, XS):
        """h [B, p] and G = dh/dx_S [B, p, s] of the quadratic safety functions, from the
        support of the states XS = X[:, S] [B, s] (A and b are zero outside it)."""
        p, s = self._b_S.shape
        AX = (XS @ self._A_S.reshape(p * s, s).T).reshape(len(XS), p, s)      # A_i x_S
        return reduce_last(AX * XS[:, None, :]) + XS @ self._b_S.T + self._c, \
            2.0 * AX + self._b_S

    def _beta(self, X):
        """beta(x) [B, q]; NaN wherever some h_i <= 0."""
        h = self._h(X)
        if np.all(h > 0):                     # the rollout's usual case
            return self.B(self._combined(h))
        with np.errstate(all="ignore"):
            beta = self.B(self._combined(h))
        beta[np.any(h <= 0, axis=1)] = np.nan
        return beta

    def _beta_gradient(self, X):
        """beta_y [B, q, s] at X [B, nx] alone (what a Gauss-Newton pass needs): for a
        product H = prod_i h_i, H_y = sum_i (H / h_i) G_i, well defined on the safe set."""
        if self._A is None:
            return self._beta_derivatives(X)[1]
        h, G = self._quadratic(X[:, self._S])                             # [B, p], [B, p, s]
        if self.combine != "each":
            with np.errstate(all="ignore"):
                parts = [(np.prod(h[:, g], axis=1),
                          np.einsum("bi,bin->bn", np.prod(h[:, g], axis=1)[:, None] / h[:, g],
                                    G[:, g]) if len(g) > 1 else G[:, g[0]])
                         for g in self.groups]
            h, G = (np.stack(a, axis=1) for a in zip(*parts))
        with np.errstate(all="ignore"):
            return self.dB(h)[:, :, None] * G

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
        one, two = _leave_out(p)
        others = np.prod(h[:, one], axis=2)                      # [B, p]
        R = np.zeros((B, p, p))
        i, j = np.nonzero(~np.eye(p, dtype=bool))
        R[:, i, j] = np.prod(h[:, two], axis=2)                  # [B, p (p - 1)]
        gH = np.einsum("bi,bin->bn", others, G)
        n = G.shape[2]
        if A is not None:     # constant Hh: one [B, p] x [p, s*s] product
            hH = (others @ (2.0 * A).reshape(p, n * n)).reshape(B, n, n)
        else:
            hH = np.einsum("bi,binm->bnm", others, Hh)
        return np.prod(h, axis=1), gH, hH + np.swapaxes(G, 1, 2) @ (R @ G)

    def _combined(self, h):
        """H [B, q]: each group's product of h [B, p] (h itself for "each"), a column at a
        time (numpy's product along a short row is slower)."""
        if self.combine == "each":
            return h
        products = [functools.reduce(np.multiply, (h[:, i] for i in g)) for g in self.groups]
        return products[0][:, None] if self.q == 1 else np.stack(products, axis=1)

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
        return {"min_h": self.min_h(Z).tolist(), "safety_functions": [s.name for s in self.safety]}

    # -- Dynamics interface -------------------------------------------------------
    def f(self, Z, U):
        Y = self.base.f(Z[:, : self.nx], U)
        return np.concatenate([Y, self._beta(Y) - self.beta_eq], axis=1)

    def step(self, z, u, t: int = 0):
        """z+ [n] of z [n], u [m] at step t: the base model's step, then eq. 15."""
        y = self.base.step(z[: self.nx], u, t)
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
        if second_order:
            _, beta_y, beta_yy = self._beta_derivatives(self.base.f(X, U))
        else:
            beta_y = self._beta_gradient(self.base.f(X, U))
        B = X.shape[0]
        g_x = np.zeros((B, self.n, self.n))
        g_x[:, :nx, :nx] = f_x
        g_x[:, nx:, :nx] = beta_y @ f_x[:, S]
        g_u = np.concatenate([f_u, beta_y @ f_u[:, S]], axis=1)
        if not second_order:
            return g_x, g_u, None, None
        index, values = self._entries(f_x, f_u, np.asarray(index_f), values_f, beta_y, beta_yy)
        return g_x, g_u, index, values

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
    """d(w) = alpha ||w||^2 on every running step and alpha_f ||w_N||^2 at the end (eq. 17).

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


_LEAVE_OUT: dict = {}


def _leave_out(p: int):
    """Index arrays of the h_l with l != i, [p, p-1], and with l != i, j for the pairs i != j
    in row order, [p (p-1), p-2] (each in increasing l, the order np.delete keeps)."""
    if p not in _LEAVE_OUT:
        one = np.array([[k for k in range(p) if k != i] for i in range(p)], dtype=np.int64)
        two = np.array([[k for k in range(p) if k not in (i, j)] for i in range(p)
                        for j in range(p) if i != j], dtype=np.int64).reshape(p * (p - 1), -1)
        _LEAVE_OUT[p] = (one, two)
    return _LEAVE_OUT[p]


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


MAX_ITER = {   # the default iteration limit of each method: Gauss-Newton converges
    "ddp": 200,     # linearly where V'_x f_xx matters (part 1: 390 iterations, against 10
    "hybrid": 200,  # to 21 for full DDP steps; docs/performance.md), so it gets more
    "ilqr": 1000,
}


@dataclass(frozen=True)
class Options:
    # Solver settings; every field has the default given below.
    #
    # Methods, by what the backward pass keeps of the term sum_i V'_x,i d2 f_i: ``"ddp"``
    # always (quadratic convergence near the optimum); ``"ilqr"`` never (Gauss-Newton: linear
    # where V'_x f_xx is comparable to the cost Hessian); ``"hybrid"`` (default) a full DDP
    # pass whenever every Q_uu passes lambda_min(Q_uu) > xi at the current mu, a Gauss-Newton
    # pass in the iterations where one does not (mu rises only when even that fails): no huge
    # mu while the terminal gradient is large, pure DDP near the optimum. Regularization:
    # ``"control"`` adds mu I to Q_uu (eq. 20); ``"state"`` adds mu I to V'_xx inside Q_uu and
    # Q_ux (eqs. 21-22; Tassa, Erez and Todorov 2012). Either way Q_uu must pass
    # lambda_min(Q_uu) > xi, tested by a Cholesky factorisation of Q_uu - xi I, or mu rises.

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


# --- core_ddp/boxqp.py ---
# Box QPs min 0.5 x^T H x + g^T x, lower <= x <= upper, G at once: the projected Newton
# of Tassa, Mansard and Todorov ("Control-Limited Differential Dynamic Programming", ICRA
# 2014), after the active sets the unconstrained minimiser and the warm start suggest (for
# two controls, the exact minimiser over the box's faces); `box_qp` is one problem's.

def masked(H, free):
    """H [G, m, m] with the rows and columns outside `free` [G, m] replaced by the identity's:
    solving with it solves on the free block and leaves the clamped coordinates at 0."""
    keep = free[:, :, None] & free[:, None, :]
    return np.where(keep, H, np.eye(H.shape[1]))


def box_qp_batched(H, g, lower, upper, x0, options: BoxQPOptions = BoxQPOptions()):
    # `box_qp` of G problems at once: H [G, m, m], g, lower, upper, x0 [G, m]. Returns
    # (x [G, m], result [G] (`RESULT_MESSAGES`), free [G, m]), free the set at the returned
    # x, on which `masked(H, free)` gives the gains.
    #
    # First two guesses of the active set are tried: the bounds that the unconstrained
    # minimiser violates, then those the warm start x0 lies on; the clamped coordinates at
    # their bounds, the free ones solved for, a point that satisfies the optimality
    # conditions (inside the box, every clamped gradient pointing out of it) is the
    # minimiser (H is positive definite). The other problems take the projected-Newton
    # iterations of `box_qp`, batched (each stops on its own test).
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
# so that Z_t holds Q_x, Q_u (row 0) and Q_xx, Q_ux, Q_uu (lower blocks) of the Q-function of
# Jacobson and Mayne ("Differential Dynamic Programming", 1970) in one product; DDP adds sum_i
# V'_x,i d2 f_i to the (x, u) blocks. Gains solve Q_uu [k, K] = -[Q_u, Q_ux] with a Cholesky
# factor, or the box QP when controls are limited (Tassa, Mansard and Todorov,
# "Control-Limited Differential Dynamic Programming", ICRA 2014). Regularization as in Tassa,
# Erez and Todorov, "Synthesis and Stabilization of Complex Behaviors through Online
# Trajectory Optimization" (IROS 2012), section II-F.

@dataclass
class Expansion:
    # Derivatives along a nominal trajectory (N steps, n states, m controls).
    #
    # Running cost l_x [N, n], l_u [N, m], l_xx [N, n, n], l_ux [N, m, n], l_uu [N, m, m];
    # dynamics f_x [N, n, n], f_u [N, n, m]; terminal cost Vx_N [n], Vxx_N [n, n]; T_index
    # [E, 3] and T_values [N, E]: the second derivatives of every f_i at every step as the
    # model's `hessian_entries` (None for Gauss-Newton): sum_i lam_i d2 f_i at step t has lam_i
    # T_values[t, e] at (j, k) and (k, j) for (i, j, k) = T_index[e]. Blocks may be broadcast
    # views (a constant Hessian is not copied N times). q_kernel: the compiled Q-block kernel
    # of the model's Jacobian pattern (`core_ddp._qkernel`), or None. The numpy recursion
    # builds the augmented L_t and F_t of the module docstring from them on first use.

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
    q_kernel: object = None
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


def backward_agents(exps: list, mu, options: Options, second_order: bool, bounds=None, U=None,
                    k_warm=None) -> list:
    """`backward_pass` of G agents' problems of one shape at once, in numpy: one Python loop
    over the steps, every product batched over the agents (`core_ddp.agents`).

    exps: G Expansions (N steps, n states, m controls each); mu: [G], each agent's own;
    bounds: (lower [N, m], upper [N, m]) shared; U, k_warm: [G, N, m]. Returns G
    BackwardResults; an agent whose Q_uu fails lambda_min > xi at some step has ok False
    (the others go on).
    """
    G = len(exps)
    N, n, m = exps[0].shape
    p = 1 + n + m
    iu, top = slice(1 + n, p), slice(0, 1 + n)
    L = np.stack([e.L for e in exps])                              # [G, N, p, p]
    F = np.stack([e.F for e in exps])                              # [G, N, 1+n, p]
    T = np.stack([e.dense_T() for e in exps]) if second_order else None
    mu = np.asarray(mu, dtype=float)
    eye_m = np.eye(m)
    # mu on the u-rows of Z_t, every step at once: mu I on Q_uu (eq. 20), or
    # mu f_u^T [f_x, f_u] (V'_xx + mu I: eqs. 21-22)
    reg = np.zeros((G, N, m, p))
    if options.regularization == "control":
        reg[:, :, :, iu] = mu[:, None, None, None] * eye_m
    else:
        reg[:, :, :, 1:] = mu[:, None, None, None] * (
            np.swapaxes(F[:, :, 1:, iu], 2, 3) @ F[:, :, 1:, 1:])
    if bounds is not None:                       # the box about the nominal controls
        lo, hi = bounds[0][None] - U, bounds[1][None] - U                  # [G, N, m]
    K = np.zeros((G, N, m, n))
    k = np.zeros((G, N, m))
    Quu_store = np.zeros((G, N, m, m))
    Z_rows = np.zeros((G, N, m, p))          # the unregularised u-rows: Q_u, Q_ux, Q_uu
    failed_at = np.full(G, -1)
    failed = False
    V = np.zeros((G, 1 + n, 1 + n))
    V[:, 0, 1:] = V[:, 1:, 0] = np.stack([e.Vx_N for e in exps])
    V[:, 1:, 1:] = np.stack([e.Vxx_N for e in exps])
    for t in range(N - 1, -1, -1):
        Ft = F[:, t]
        Z = L[:, t] + Ft.transpose(0, 2, 1) @ (V @ Ft)
        if second_order:   # sum_i V'_x,i d2 f_i
            Z[:, 1:, 1:] += (V[:, 0:1, 1:] @ T[:, t]).reshape(G, n + m, n + m)
        Z_rows[:, t] = Z[:, iu, :]
        Qu_rows = Z[:, iu, :] + reg[:, t]
        Quu = Qu_rows[:, :, iu]
        # lambda_min(Q_uu) > xi, by a Cholesky factorisation of Q_uu - xi I, agent by agent
        ok = positive_definite(Quu - options.xi * eye_m)
        if failed or not ok.all():              # a failed agent carries on, discarded
            failed_at[~ok & (failed_at < 0)] = t
            failed = True
            Quu = np.where((failed_at >= 0)[:, None, None], eye_m, Quu)
        Quu_store[:, t] = Quu
        Gt = -solve_small(Quu, Qu_rows[:, :, top])                       # [G, m, 1+n]
        if bounds is not None:   # outside the box: the box QP, all such agents at once
            g0 = Gt[:, :, 0]
            outside = np.any((g0 < lo[:, t]) | (g0 > hi[:, t]), axis=1)
            if failed:
                outside &= failed_at < 0
            if outside.any():
                out = np.flatnonzero(outside)
                x, result, free = box_qp_batched(Quu[out], Z[out][:, iu, 0], lo[out, t],
                                                 hi[out, t], k_warm[out, t], options.boxqp)
                failed_at[out[result < 1]] = t
                failed |= bool(np.any(result < 1))
                rows = np.where(free[:, :, None], Qu_rows[out][:, :, 1:top.stop], 0.0)
                gains = -solve_small(masked(Quu[out], free), rows)
                Gt[out, :, 0] = x
                Gt[out, :, 1:] = np.where((result == 5)[:, None, None], 0.0, gains)
        k[:, t], K[:, t] = Gt[:, :, 0], Gt[:, :, 1:]
        # Value update with the unregularised blocks (Tassa, Erez and Todorov 2012, II-F)
        Zu, Zuu = Z[:, iu, top], Z[:, iu, iu]
        V = Z[:, top, top] + Gt.transpose(0, 2, 1) @ (Zuu @ Gt + Zu) \
            + Zu.transpose(0, 2, 1) @ Gt
        V = 0.5 * (V + V.transpose(0, 2, 1))
        V[:, 0, 0] = 0.0
        if failed:
            V[failed_at >= 0] = 0.0      # a failed agent's pass is discarded: keep it finite
    # the expected reduction's terms: sum_t k^T Q_u and 0.5 sum_t k^T Q_uu k (unregularised)
    dV1 = np.einsum("gti,gti->g", k, Z_rows[..., 0])
    dV2 = 0.5 * np.einsum("gti,gtij,gtj->g", k, Z_rows[..., iu], k)
    return [BackwardResult(bool(failed_at[g] < 0), K[g], k[g], (float(dV1[g]), float(dV2[g])),
                           Quu_store[g], int(failed_at[g])) for g in range(G)]


# --- core_ddp/rollout.py ---
# The forward pass: simulate the dynamics under a control sequence or a policy, for one
# trajectory or for A agents at once (a leading agent axis on every array).

def rollout(dynamics, x0, controls, eps=1.0, bounds=None, compiled=True):
    # Simulate x_{t+1} = f(x_t, u_t, t) from x0 [n], or A trajectories from x0 [A, n].
    #
    # controls: U [N, m] ([A, N, m]), applied as they are, or a `Policy` whose arrays carry
    # the same leading axis, whose action u_t = U_t + eps k_t + K_t (x_t - X_t) is the line
    # search of DDP (Algorithm 2: the feed-forward step scaled, the feedback on the deviation
    # from the nominal trajectory). eps: a scalar, or [A], each trajectory's step size.
    # bounds: (lower [N, m], upper [N, m]), shared; every applied control is clipped into
    # the box (and first into the policy's own bounds). compiled: use the model's
    # `compiled_step` where it has one and numba is installed (a policy with a state
    # difference of its own runs in numpy). Several trajectories in numpy step as rows of
    # one call of f, so a model that depends on time takes one at a time. Returns X [(A,)
    # N+1, n], U [(A,) N, m] and whether every state is finite (bool, or [A]; the compiled
    # rollout stops at a trajectory's first state that is not: the rest stays NaN).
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


# --- core_ddp/solver.py ---
# `solve`: DDP / iLQR with regularization, line search and box control limits; `iterate`:
# the same loop for A agents at once.
#
# DDP is Jacobson and Mayne's ("Differential Dynamic Programming", 1970); the
# regularization schedule, the line search and the stopping tests follow Tassa,
# Erez and Todorov (IROS 2012), the control limits Tassa, Mansard and Todorov
# ("Control-Limited Differential Dynamic Programming", ICRA 2014). The loop is the
# course sheet's Algorithm 2 (IADP with line search), one small function a phase:
#
# 1. `compute_direction`: the derivatives along the nominal trajectory (kept after
#    a rejected step), then the backward pass; where some Q_uu fails
#    lambda_min > xi, raise mu (eq. 20) and repeat;
# 2. `negligible_step`: stop when the feed-forward step is negligible;
# 3. `try_step`: roll out u_t = U_t + eps k_t + K_t (x_t - X_t) (eq. 19) for
#    eps = 1 > ... > eps_M, accepting on the ratio of actual to expected reduction;
# 4. `accept_or_regularize`: accepted, lower mu; none accepted, raise mu;
# 5. `stopping_criterion`: the relative cost change, or mu past mu_max.
#
# Every phase works on arrays with a leading agent axis (X [A, N+1, n], U [A, N, m], mu [A])
# and a `live` mask: an agent that converged or failed stops moving, the others go on. `solve`
# is one agent; `core_ddp.agents.solve_agents` (the robots of a consensus) is A of one model,
# each with its own cost. One backward pass (numpy batched over the agents, or the compiled
# one agent by agent), one rollout and one regularization schedule serve both.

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
    non_finite: int = 0    # line-search trials rejected as not finite (unsafe, overflowed)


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
    # X: [N+1, n], U: [N, m] the final trajectory; K: [N, m, n], k: [N, m] the last backward
    # pass's gains (u = U + k + K (x - X) about the previous nominal; as a tracking
    # controller, `policy`); cost; costs: [iterations + 1] before the first and after every
    # iteration; reason: why the solver stopped; timings: seconds in 'derivatives',
    # 'backward', 'rollout', 'total', and 'compile' (numba's compilation or cache loading
    # before the clock started); info: the dynamics' optional ``summary(X, U)`` of the final
    # trajectory (barrier states: the minimum of each h_i).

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
        """The tracking policy u_t = U_t + K_t (x_t - X_t) (feed-forward already applied:
        k None)."""
        return Policy(self.X, self.U, self.K)


class _Mu:
    """The regularization schedule of Tassa et al.: one mu and one growing factor delta per
    agent, A of them (`solve` has one: float(mu) is its value); increase, decrease and
    exhausted (mu above mu_max) act on one agent a."""

    def __init__(self, opts: Options, A: int = 1):
        self.o = opts
        self.value = [float(opts.mu_init)] * A
        self.delta = [1.0] * A

    def __float__(self) -> float:
        return self.value[0]

    def increase(self, a: int):
        o = self.o
        if o.regularization == "none":          # nothing to raise: the solve ends here
            self.value[a] = math.inf
            return
        self.delta[a] = max(o.mu_factor, self.delta[a] * o.mu_factor)
        self.value[a] = max(o.mu_min, self.value[a] * self.delta[a])

    def decrease(self, a: int):
        o = self.o
        self.delta[a] = min(1.0 / o.mu_factor, self.delta[a] / o.mu_factor)
        v = self.value[a] * self.delta[a]
        self.value[a] = v if v > o.mu_min else 0.0

    def exhausted(self, a: int) -> bool:
        return self.value[a] > self.o.mu_max


class _Each:
    """One `Cost` as the costs of agents that all share it (the one agent of `solve`, the
    rows of its line search): `select`, `totals` [A] and `derivatives`, each part a list of
    the agents' arrays."""

    def __init__(self, cost: Cost):
        self.cost = cost
        self.hint = getattr(cost, "hint", "")

    def select(self, agents) -> "_Each":
        return self

    def totals(self, X, U) -> np.ndarray:
        return np.array([self.cost.total(x, u) for x, u in zip(X, U)], dtype=float)

    def derivatives(self, X, U) -> tuple:
        rows = [tuple(self.cost.running_derivatives(x[:-1], u))
                + tuple(self.cost.terminal_derivatives(x[-1])) for x, u in zip(X, U)]
        return tuple(list(part) for part in zip(*rows))


@dataclass
class _Loop:
    # What the iterations carry for A agents (`solve`: A = 1), agent by agent: the problem
    # (one model, the agents' costs, x0 [A, n], bounds (lower [N, m], upper [N, m]) or None);
    # each nominal X_a [N+1, n], U_a [N, m], its cost J_a, its derivatives (absent after an
    # accepted step), its last gains K_a [N, m, n], k_a [N, m], its mu, whether it goes on
    # (`live`), converged and why it stopped, its costs and log: one list entry per agent,
    # so that an accepted step or a new gain replaces a reference, not a copy.

    dynamics: Dynamics
    costs: object
    x0: np.ndarray
    bounds: tuple | None
    opts: Options
    X: list
    U: list
    J: list
    mu: _Mu
    t_start: float
    timings: dict
    K: list
    k: list
    use_gn: list        # hybrid: a Gauss-Newton pass where Q_uu fails, while it pays
    live: list
    converged: list
    reasons: list
    costs_log: list
    log: list
    exp: dict = field(default_factory=dict)

    @property
    def eps_groups(self) -> list:
        """The line search's step sizes in the groups rolled out together: eps_batch at once
        in numpy (rows of one rollout), one by one compiled or for a model of time."""
        b = 1 if getattr(self.dynamics, "timed", False) else self.opts.eps_batch
        return [self.opts.eps[i:i + b] for i in range(0, len(self.opts.eps), b)]

    def rows(self, arrays: list, agents: list) -> np.ndarray:
        """The agents' entries of `arrays` stacked [len(agents), ...] (one agent: a view)."""
        if len(agents) == 1:
            return arrays[agents[0]][None]
        return np.stack([arrays[a] for a in agents])


@dataclass
class _Trial:
    """The outcome of one agent's line search."""

    accepted: bool
    eps: float
    expected: float
    actual: float
    non_finite: int = 0     # trials before it whose rollout was not finite


def solve(dynamics: Dynamics, cost: Cost, x0, U0, *, control_bounds=None, callback=None,
          options: Options | None = None, **overrides) -> Result:
    # Minimise cost.total(X, U) subject to X[t+1] = dynamics.f(X[t], U[t]), X[0] = x0.
    #
    # x0: [n]. U0: [N, m] initial controls, or a `Policy` (X [N+1, n], U [N, m], K [N, m, n],
    # k [N, m]) whose closed-loop rollout from x0 is the initial trajectory (the warm start of
    # IADP(x0, K, k, N) and of recursive MPC). control_bounds: (lower, upper), each a scalar,
    # [m] or [N, m]. callback: called with an `IterationInfo` after every iteration; returning
    # True stops the solver. Options: an `Options`, and/or its fields as keywords (method=,
    # regularization=, max_iter=, verbose=, ...). This is `iterate` with one agent.
    opts = options or Options()
    if overrides:
        opts = opts.updated(**overrides)
    n, m = _dimensions(dynamics, cost)
    x0 = as_finite_array(x0, "x0", shape=(n,))
    if isinstance(U0, Policy):
        U0 = _checked_policy(U0, n, m, opts.check)
        warm = Policy(U0.X[None], U0.U[None], U0.K[None], None if U0.k is None else U0.k[None],
                      U0.difference, U0.bounds)
    else:
        U0 = as_finite_array(U0, "U0", ndim=2)
        if U0.shape[1] != m or U0.shape[0] < 1:
            raise ValueError(f"U0 must have shape (N, {m}) with N >= 1, got {U0.shape}")
        warm = U0[None]
    N = U0.U.shape[0] if isinstance(U0, Policy) else U0.shape[0]
    check_memory(N, n, m, "the horizon of U0")
    bounds = _check_bounds(control_bounds, N, m)
    loop = iterate(dynamics, _Each(cost), x0[None], warm, bounds, opts, callback)
    X, U = loop.X[0], loop.U[0]
    info = dynamics.summary(X, U) if hasattr(dynamics, "summary") else {}
    return Result(X=X, U=U, K=loop.K[0], k=loop.k[0], cost=loop.J[0],
                  costs=np.array(loop.costs_log[0]), iterations=len(loop.log[0]),
                  converged=loop.converged[0], reason=loop.reasons[0], mu=float(loop.mu),
                  timings=loop.timings, log=loop.log[0], info=info)


def iterate(dynamics: Dynamics, costs, x0, U0, bounds, opts: Options, callback=None) -> _Loop:
    # Algorithm 2 for A agents at once, each with its own mu, line search and stop.
    #
    # costs: the agents' costs (`select(agents)`, `totals(X, U)` [A] and `derivatives`, each
    # with the agent axis first: `_Each`, `core_ddp.agents.AgentCosts`); x0: [A, n], checked;
    # U0: [A, N, m] or a `Policy` with the agent axis first, checked; bounds: (lower [N, m],
    # upper [N, m]) or None, checked. The phases below run over the agents still live;
    # an agent that converged or failed stops moving and the others go on. callback: as
    # `solve` (one agent).
    compile_s = 0.0   # numba's one-time compilation (backward pass, model): not in the timings
    t_start = time.perf_counter()
    loop = _start(dynamics, costs, x0, U0, bounds, opts, t_start)
    loop.timings["compile"] = compile_s
    if opts.verbose:
        print(f"{'iter':>4} {'cost':>14} {'expected':>11} {'actual':>11} {'eps':>8} "
              f"{'mu':>9} {'pass':>4} {'time s':>8}")
    for it in range(1, opts.iteration_limit + 1):
        passes = compute_direction(loop, it)
        for a, (bp, _) in passes.items():
            if not bp.ok:
                _stop(loop, a, False, _not_finite(loop.exp[a], dynamics) or (
                    f"{_stop_key(opts)}: Q_uu stayed below lambda_min > xi at step "
                    f"{bp.failed_at} {_up_to(opts)}"))
            elif negligible_step(loop, a, bp):
                _stop(loop, a, True, "step: feed-forward step below tol_step")
        searching = [a for a in passes if loop.live[a]]
        if not searching:
            break
        J_old, mu_used = list(loop.J), list(loop.mu.value)
        trials = try_step(loop, searching, passes)
        accept_or_regularize(loop, trials, passes)
        records = [_record(loop, a, it, trials[a], mu_used[a], passes[a][1]) for a in searching]
        if callback is not None:
            bp = passes[0][0]
            if callback(IterationInfo(records[0], loop.X[0], loop.U[0], bp.K, bp.k, bp.Q_uu)):
                _stop(loop, 0, False, "callback: stopped by the callback")
                break
        stopping_criterion(loop, trials, J_old)
        if not any(loop.live):
            break
    loop.timings["total"] = time.perf_counter() - t_start
    return loop


def _start(dynamics, costs, x0, U0, bounds, opts, t_start) -> _Loop:
    """Roll out the initial trajectories (from U0 or its policy; a policy whose X already is
    the rollout of its U is kept) and their costs."""
    A, n = x0.shape
    warm = U0 if isinstance(U0, Policy) else None
    U_bar = warm.U if warm is not None else U0
    N, m = U_bar.shape[1], U_bar.shape[2]
    if warm is not None and _is_trajectory(dynamics, x0, warm, bounds):
        X, U, finite = np.array(warm.X, dtype=float), np.array(U_bar, dtype=float), [True] * A
    else:
        X, U, finite = rollout(dynamics, x0, U0, 1.0, bounds, opts.compiled)
    if not all(finite):
        a = int(np.argmin(finite))
        bad = int(np.argmax(~np.isfinite(X[a]).all(axis=1)))
        who = "" if A == 1 else f" of agent {a}"
        raise InfeasibleStart(f"the initial rollout{who} from x0 with U0 is not finite (first "
                              f"at step {bad})")
    J = [float(j) for j in costs.totals(X, U)]
    for a, j in enumerate(J):
        if not math.isfinite(j):
            who = "" if A == 1 else f" of agent {a}"
            raise InfeasibleStart(f"the cost of the initial trajectory{who} is not finite "
                                  f"(J = {j})")
    K, k = np.zeros((N, m, n)), np.zeros((N, m))
    return _Loop(dynamics, costs, x0, bounds, opts, list(X), list(U), J, _Mu(opts, A), t_start,
                 {"derivatives": 0.0, "backward": 0.0, "rollout": 0.0}, K=[K] * A, k=[k] * A,
                 use_gn=[opts.method != "ddp"] * A, live=[True] * A, converged=[False] * A,
                 reasons=["max_iter: iteration limit reached"] * A,
                 costs_log=[[j] for j in J], log=[[] for _ in range(A)])


def _is_trajectory(dynamics, x0, warm: Policy, bounds, rtol=1e-12) -> bool:
    """Whether the warm start's X [A, N+1, n] is the rollout of its U [A, N, m] (within
    bounds, no step k, no state difference) from x0 [A, n] to rtol of each state's size,
    checked in one batch of f over every step: the warm start from the agents' last plans
    (a consensus's), which a rollout would give back."""
    if warm.k is not None or warm.bounds is not None or getattr(dynamics, "timed", False):
        return False
    X, U = np.asarray(warm.X, dtype=float), np.asarray(warm.U, dtype=float)
    A, N, m = U.shape
    if (X[:, 0] != x0).any() or (bounds is not None and (
            np.any(U < bounds[0]) or np.any(U > bounds[1]))):
        return False
    with np.errstate(all="ignore"):
        Y = dynamics.f(X[:, :N].reshape(A * N, -1), U.reshape(A * N, m)).reshape(X[:, 1:].shape)
    return bool(np.all(np.abs(Y - X[:, 1:]) <= rtol * (1.0 + np.abs(X[:, 1:]))))


def _stop_key(opts: Options) -> str:
    return "unregularized" if opts.regularization == "none" else "mu_max"


def _up_to(opts: Options) -> str:
    """How far mu went before a stop at mu_max, in its reason."""
    return "without regularization" if opts.regularization == "none" else \
        f"up to mu = {opts.mu_max:g}"


def _stop(loop: _Loop, a: int, converged: bool, reason: str):
    loop.live[a], loop.converged[a], loop.reasons[a] = False, converged, reason


def compute_direction(loop: _Loop, it: int) -> dict:
    """Lines 3-4 of Algorithm 2 for every live agent: the derivatives along its nominal
    (kept after a rejected step; the agents whose nominal moved in one batch), then the
    backward pass, raising the agent's mu (eq. 20) until every Q_uu passes lambda_min(Q_uu)
    > xi or mu passes mu_max. Returns {agent: (its pass, Gauss-Newton used)}; a pass that
    is ok updates the agent's gains K, k."""
    opts = loop.opts
    live = [a for a, on in enumerate(loop.live) if on]
    moved = [a for a in live if a not in loop.exp]
    if moved:
        t0 = time.perf_counter()
        loop.exp.update(zip(moved, expand(
            loop.dynamics, loop.costs.select(moved), loop.rows(loop.X, moved),
            loop.rows(loop.U, moved), opts.method, first=it == 1, compiled=opts.compiled,
            scan=opts.check, kernel=opts.q_kernel)))
        loop.timings["derivatives"] += time.perf_counter() - t0
    t0 = time.perf_counter()
    passes = {}
    second = {a: opts.method != "ilqr" for a in live}     # hybrid: the full pass first
    todo = live
    while todo:
        results = _passes(loop, todo, second)
        retry = []
        for a in todo:
            bp = results[a]
            if bp.ok:
                passes[a] = (bp, not second[a])
            elif second[a] and opts.method == "hybrid" and loop.use_gn[a]:
                second[a] = False                # where it fails, Gauss-Newton at this mu
                retry.append(a)
            else:
                loop.mu.increase(a)
                if loop.mu.exhausted(a):
                    passes[a] = (bp, not second[a])
                else:
                    second[a] = opts.method != "ilqr"
                    retry.append(a)
        todo = retry
    loop.timings["backward"] += time.perf_counter() - t0
    for a, (bp, _) in passes.items():
        if bp.ok:
            loop.K[a], loop.k[a] = bp.K, bp.k
    return passes


def _passes(loop: _Loop, agents: list, second: dict) -> dict:
    """One backward pass of each agent in `agents` at its own mu: compiled agent by agent,
    else the agents of one order (with or without the DDP term) batched in numpy."""
    opts, exp, mu = loop.opts, loop.exp, loop.mu.value
    results = {}
    for order in (True, False):
        group = [a for a in agents if second[a] == order]
        if group:
            results.update(zip(group, backward_agents(
                [exp[a] for a in group], [mu[a] for a in group], opts, order, loop.bounds,
                loop.rows(loop.U, group), loop.rows(loop.k, group))))
    return results


def negligible_step(loop: _Loop, a: int, bp: BackwardResult) -> bool:
    """Converged: no regularization left and Tassa's measure of agent a's feed-forward step
    below tol_step."""
    return loop.mu.value[a] <= loop.opts.mu_min and \
        step_size(bp.k, loop.U[a]) < loop.opts.tol_step


def try_step(loop: _Loop, searching: list, passes: dict) -> dict:
    """Lines 5-10 of Algorithm 2 for the agents `searching`: roll out eq. 19 for eps =
    eps_1 = 1 > eps_2 > ... and accept each agent's first step whose actual reduction is
    more than accept_ratio of the expected -(eps dV_1 + eps^2 dV_2). Compiled, one step size
    at a time; in numpy eps_batch at a time, each (agent, step size) a row of one rollout.
    An accepted trial is the agent's new nominal (X, U, J). Returns {agent: _Trial}."""
    t0 = time.perf_counter()
    opts = loop.opts
    trials = {}
    for eps in loop.eps_groups:
        if not searching:
            break
        agents = [a for a in searching for _ in eps]             # an agent's rows, by eps
        Xt, Ut, finite = rollout(loop.dynamics, loop.x0[agents], Policy(
            loop.rows(loop.X, agents), loop.rows(loop.U, agents), loop.rows(loop.K, agents),
            loop.rows(loop.k, agents)), np.array(eps * len(searching)), loop.bounds, opts.compiled)
        with np.errstate(over="ignore", invalid="ignore"):       # a trial that blows up
            if finite.all():
                Jt = loop.costs.select(agents).totals(Xt, Ut)
            else:
                Jt = np.full(len(agents), np.inf)
                if finite.any():
                    Jt[finite] = loop.costs.select(np.array(agents)[finite]).totals(
                        Xt[finite], Ut[finite])
        still, row = [], 0
        for a in searching:
            dV1, dV2 = passes[a][0].dV
            J, accepted = loop.J[a], False
            for step in eps:
                expected = -(step * dV1 + step**2 * dV2)
                J_new = float(Jt[row])
                row += 1
                if accepted:
                    continue
                bad = trials[a].non_finite if a in trials else 0
                if not math.isfinite(J_new):                     # rejected
                    trials[a] = _Trial(False, step, expected, 0.0, bad + 1)
                    continue
                actual = J - J_new
                ratio = actual / expected if expected > 0 else np.sign(actual)
                accepted = bool(ratio > opts.accept_ratio)
                trials[a] = _Trial(accepted, step, expected, actual, bad)
                if accepted:                                     # the largest step accepted
                    loop.X[a], loop.U[a], loop.J[a] = Xt[row - 1], Ut[row - 1], J_new
            if not accepted:
                still.append(a)
        searching = still
    loop.timings["rollout"] += time.perf_counter() - t0
    return trials


def accept_or_regularize(loop: _Loop, trials: dict, passes: dict):
    """Accepted: the trial is the agent's new nominal (its derivatives to be computed), its
    mu decreases. Rejected: its mu increases. Hybrid: no more Gauss-Newton passes for an
    agent once one is rejected or cuts J by less than hybrid_progress."""
    for a, trial in trials.items():
        J_old = loop.costs_log[a][-1]    # before this iteration
        if trial.accepted:
            loop.exp.pop(a, None)
            loop.mu.decrease(a)
        else:
            loop.mu.increase(a)
        if passes[a][1] and loop.opts.method == "hybrid" and (
                not trial.accepted or J_old - loop.J[a] < loop.opts.hybrid_progress * abs(J_old)):
            loop.use_gn[a] = False   # Gauss-Newton stalls: DDP with regularization from here on


def stopping_criterion(loop: _Loop, trials: dict, J_old: list):
    """Each agent's stop after an iteration: the relative cost change of an accepted step
    below tol_cost (converged), or no step accepted up to mu_max."""
    for a, trial in trials.items():
        if not loop.live[a]:
            continue
        if trial.accepted and abs(J_old[a] - loop.J[a]) <= loop.opts.tol_cost * abs(J_old[a]):
            _stop(loop, a, True, "cost: relative cost change below tol_cost")
        elif not trial.accepted and loop.mu.exhausted(a):
            _stop(loop, a, False, f"{_stop_key(loop.opts)}: line search found no decrease "
                                  f"(or only non-finite rollouts) {_up_to(loop.opts)}")


def _record(loop: _Loop, a: int, it: int, trial: _Trial, mu_used: float, gauss_newton: bool):
    """Agent a's log line of the iteration (printed when verbose)."""
    J = loop.J[a]
    record = IterationRecord(it, J, trial.expected, trial.actual if trial.accepted else 0.0,
                             trial.eps if trial.accepted else 0.0, mu_used,
                             time.perf_counter() - loop.t_start, trial.accepted,
                             gauss_newton, trial.non_finite)
    loop.log[a].append(record)
    loop.costs_log[a].append(J)
    if loop.opts.verbose:
        who = f"{a:3d} " if len(loop.log) > 1 else ""
        print(f"{who}{it:4d} {J:14.8g} {record.expected:11.4g} {record.actual:11.4g} "
              f"{record.eps:8.4g} {mu_used:9.3g} {'GN' if gauss_newton else 'DDP':>4} "
              f"{record.time_s:8.3f}")
    return record


def step_size(k, U):
    """Tassa's measure of the feed-forward step: mean_t max_i |k_t,i| / (|u_t,i| + 1) of k,
    U [N, m] (worked on [m, N] copies: numpy's max over a short last axis is slow)."""
    r = np.abs(U.T, order="C")
    r += 1.0
    np.divide(np.abs(k.T), r, out=r)
    return float(r.max(axis=0).sum()) / r.shape[1]


def expand(dynamics: Dynamics, costs, X, U, method: str, first=False, compiled=True,
           scan=True, kernel=True):
    """All derivatives along X [N+1, n], U [N, m] of a `Cost` (one Expansion), or along A
    agents' X [A, N+1, n], U [A, N, m] of their costs (`iterate`; a list of A), batched over
    the agents and the horizon; the second derivatives of the dynamics unless method is
    "ilqr". first: also check their shapes (the first iteration) and, with scan, that they
    are finite and the Hessians symmetric. kernel: give the compiled pass the model's
    Q-block kernel (`q_kernel`)."""
    one = np.ndim(X) == 2
    if one:
        costs, X, U = _Each(costs), np.asarray(X)[None], np.asarray(U)[None]
    A, N, m = U.shape
    n = X.shape[2]
    second = method != "ilqr"
    f_x, f_u, T_index, T_values = dynamics.derivatives(X[:, :N].reshape(A * N, n),
                                                       U.reshape(A * N, m), second, compiled)
    parts = costs.derivatives(X, U)  # l_x, l_u, l_xx, l_ux, l_uu, lN_x, lN_xx: by agent
    if first:
        _check_derivatives(dynamics, A, N, n, m, f_x, f_u, parts,
                           getattr(costs, "hint", ""), scan)
    if second:
        if first:
            check_entries(T_index, T_values, A * N, n, m, _name(dynamics))
            if scan and not np.all(np.isfinite(T_values)):
                raise ValueError(_not_finite_message(dynamics, "the second derivatives",
                                                     T_values, T_index))
        T_index = np.asarray(T_index, dtype=np.int64)
        T_values = np.asarray(T_values, dtype=float).reshape(A, N, -1)
    q = None
    f_x, f_u = np.asarray(f_x).reshape(A, N, n, n), np.asarray(f_u).reshape(A, N, n, m)
    l_x, l_u, l_xx, l_ux, l_uu, lN_x, lN_xx = parts
    out = [Expansion(l_x[a], l_u[a], l_xx[a], l_ux[a], l_uu[a], f_x[a], f_u[a],
                     np.asarray(lN_x[a], float), np.asarray(lN_xx[a], float),
                     T_index if second else None, T_values[a] if second else None, q)
           for a in range(A)]
    return out[0] if one else out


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
            f"differentiable there (or overflows){getattr(dynamics, 'hint', '')}")


def _not_finite(exp: Expansion, dynamics) -> str | None:
    """A reason naming the derivatives that are not finite, or None when all are."""
    for what, values, index in (("f_x", exp.f_x, None), ("f_u", exp.f_u, None),
                                ("the second derivatives", exp.T_values, exp.T_index)):
        if values is not None and not np.all(np.isfinite(values)):
            return "derivatives: " + _not_finite_message(dynamics, what, values, index)
    for what, values in (("l_x", exp.l_x), ("l_u", exp.l_u), ("l_xx", exp.l_xx),
                         ("l_ux", exp.l_ux), ("l_uu", exp.l_uu)):
        if not np.all(np.isfinite(values)):
            step = int(np.argwhere(~np.isfinite(values))[0][0])
            return f"derivatives: {what} from the cost is not finite at step {step}"
    for what, values in (("l_x", exp.Vx_N), ("l_xx", exp.Vxx_N)):
        if not np.all(np.isfinite(values)):
            return f"derivatives: the terminal {what} from the cost is not finite"
    return None


def _check_derivatives(dynamics, A, N, n, m, f_x, f_u, parts, cost_hint="", scan=True):
    """Shapes always (the compiled pass reads by them): f_x [A N, n, n], f_u [A N, n, m] and
    each agent's cost parts (l_x, l_u, l_xx, l_ux, l_uu, lN_x, lN_xx); with scan, finite
    values and symmetric Hessians too."""
    names = ("l_x", "l_u", "l_xx", "l_ux", "l_uu", "terminal l_x", "terminal l_xx")
    expected = ((N, n), (N, m), (N, n, n), (N, m, n), (N, m, m), (n,), (n, n))
    checks = [("f_x", np.asarray(f_x), (A * N, n, n)), ("f_u", np.asarray(f_u), (A * N, n, m))]
    checks += [(name, np.asarray(part[a]), shape) for a in range(A)
               for name, part, shape in zip(names, parts, expected)]
    for name, arr, shape in checks:
        if arr.shape != shape:
            raise ValueError(f"{name} from the model has shape {arr.shape}, expected {shape}")
        if scan and not np.all(np.isfinite(arr)):
            if name in ("f_x", "f_u"):
                raise ValueError(_not_finite_message(dynamics, name, arr))
            raise ValueError(f"{name} from the cost is not finite along the initial "
                             f"trajectory{cost_hint}")
    for name, block, _ in checks if scan else ():   # first and last step
        if name in ("l_xx", "l_uu", "terminal l_xx"):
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


def _checked_policy(policy: Policy, n, m, scan=True) -> Policy:
    """The warm-start policy with its arrays checked (float, shaped, and finite unless not
    `scan`; read only, so the caller's are not copied when they are float arrays already)."""
    U = finite_view(policy.U, "U0.U", ndim=2, scan=scan)
    N = U.shape[0]
    if U.shape[1] != m or N < 1:
        raise ValueError(f"U0.U must have shape (N, {m}), got {U.shape}")
    k = None if policy.k is None else finite_view(policy.k, "U0.k", shape=(N, m), scan=scan)
    return Policy(finite_view(policy.X, "U0.X", shape=(N + 1, n), scan=scan), U,
                  finite_view(policy.K, "U0.K", shape=(N, m, n), scan=scan), k,
                  policy.difference, policy.bounds)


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
# z = (x_1, ..., x_M) [M n], u = (u_1, ..., u_M) [M m], z+_r = f(x_r, u_r): the base
# model's derivatives for all copies in one batch, on the block diagonal (its sparse second
# derivatives shifted to each copy's block). Copies are coupled by the cost or by safety
# functions on the joint state (`core_ddp.barrier`), not by the dynamics.

class Stacked(Dynamics):
    """M copies of `base` (n states, m controls each): n = M base.n, m = M base.m."""

    def __init__(self, base: Dynamics, M: int):
        if not (isinstance(M, (int, np.integer)) and M >= 1):
            raise ValueError(f"M must be a positive integer, got {M!r}")
        if getattr(base, "timed", False):
            raise ValueError(f"Stacked needs a model that does not depend on time; "
                             f"{getattr(base, 'name', type(base).__name__)} does (its rows "
                             f"would be read as times)")
        self.base, self.M = base, int(M)
        self.n0, self.m0 = base.n, base.m
        self.n, self.m = self.M * base.n, self.M * base.m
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

    def step(self, z, u, t: int = 0):
        """z [M n], u [M m] -> z+ [M n]: one batched call of the base model."""
        Xr, Ur = self._rows(z[None], u[None])
        return self.base.f(Xr, Ur).reshape(self.n)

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


# --- robotarium_app/onboard/config.py ---
# The settings of what runs on the robot: [plan], [fleet] and [experiment], one
# documented, checked field each (`appkit.fields`). The upload's SETTINGS block lists
# them with their help texts and is checked whole (`apply`) before a robot exists.

MODES = ("ff", "ffb", "both")
PLANNER_CHOICES = ("auto", "joint", "consensus")   # fleet.planner
JOINT_UP_TO = 4          # robots: "auto" plans this many jointly, more by consensus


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
    robots: int = setting(1, "robots planned and run together (1: plan.start to "
                          "plan.goal)", positive=True, at_most=20)
    starts: tuple = setting((), "start poses [[x, y, theta], ...] ([]: a layout the testbed "
                            "reaches)", check=_poses)
    goals: tuple = setting((), "goal poses, given with fleet.starts ([]: the layout's, across "
                           "y = 0)", check=_poses)
    margin: float = setting(0.2, "m between two robots' centres (about 0.135 m collide)",
                            positive=True)
    planner: str = setting("auto", "\"joint\", \"consensus\" (a DDP per robot) or "
                           "\"auto\" (joint up to 4)", choices=PLANNER_CHOICES)


@dataclass(frozen=True)
class ExperimentConfig:
    mode: str = setting("both", "\"ff\", \"ffb\" or \"both\" (ff, drive back to the start, "
                        "ffb)", choices=MODES)
    return_N: int = setting(500, "steps of the drive back (mode both; several robots: "
                            "plan.N at least)", positive=True)

    def return_steps(self, plan_N: int, M: int) -> int:
        """The drive back's horizon: return_N, for several robots at least plan_N (they
        drive the way they came, around each other)."""
        return self.return_N if M == 1 else max(self.return_N, plan_N)


@dataclass(frozen=True)
class OnboardConfig:
    """What the upload's SETTINGS block sets."""

    plan: PlanConfig = field(default_factory=PlanConfig)
    fleet: FleetConfig = field(default_factory=FleetConfig)
    experiment: ExperimentConfig = field(default_factory=ExperimentConfig)


# --- robotarium_app/onboard/fleet.py ---
# The robots of a session: their starts and goals, from [fleet] (or [plan] for one robot),
# checked before any robot exists. The joint state is (x_1, y_1, theta_1, ..., theta_M) [3 M],
# the controls the 2 M wheel speeds (omega_l1, omega_r1, ...), in plans, data files and logs.
#
# The default layout (`layout`) spreads the robots in columns 0.5 m apart or more, so that the
# testbed's initializer can bring them from their chargers to their starts: Robotarium 2.1.0
# (rps/robotarium.py `initialize`) drives them there behind its unicycle barrier certificate
# until every robot is within 0.05 m and 0.2 rad of its pose, and starts it cannot reach are
# never reached (the constructor does not return; the user guide: "if your experiment cannot
# consistently reach the initial conditions, it will likely be rejected during verification").
# `check_reachable` refuses and warns before a robot exists.

# The default layout: (x, y) of each column's first robot, in the order robots take them,
# its partner at (x, -y). The last column's bottom robot comes first: alone there (19
# robots) the top one took the 2.1.0 initializer 3,427 steps in one of 8 seeds, it 2,075.
COLUMNS = ((-0.84, 0.75), (0.84, 0.75), (-0.28, 0.75), (0.28, 0.75), (-1.40, 0.75),
           (1.40, 0.75), (-0.56, 0.25), (0.56, 0.25), (-1.12, 0.25), (1.12, -0.25))

# The 2.1.0 initializer keeps the points INIT_PROJECTION ahead of two robots INIT_SEPARATION
# apart (`create_uni_barrier_certificate`'s defaults, rps/utilities/barrier_certificates.py).
INIT_PROJECTION = 0.05            # m
INIT_SEPARATION = 0.15 + 2 * INIT_PROJECTION   # m
INIT_TESTED_SPACING = 0.48        # m: the closest starts measured to arrive (a 5 x 4 grid of
                                  # 20: 60-69 s; two rows 0.3 m apart never did)


@dataclass(frozen=True)
class Fleet:
    """starts, goals: [M, 3] poses; margin: m between two robots' centres; keys: how an
    error names robot i's start and goal ("plan.start" for one robot, else
    "fleet.starts[i]"); warning: what `check_reachable` had to say, or None."""

    starts: np.ndarray
    goals: np.ndarray
    margin: float
    keys: tuple = ("plan.start", "plan.goal")
    warning: str | None = None

    @property
    def M(self) -> int:
        return self.starts.shape[0]

    def key(self, which: str, i: int) -> str:
        return self.keys[which == "goal"] if self.M == 1 and self.keys[0] == "plan.start" \
            else f"fleet.{which}s[{i}]"


def layout(M: int) -> tuple[np.ndarray, np.ndarray]:
    """The default (starts, goals) [M, 3] of M <= 20 robots: the first M slots of COLUMNS
    (each column's first robot, then its partner), each robot facing its goal, the slot
    across the horizontal centre line."""
    if not 1 <= M <= 2 * len(COLUMNS):
        raise ValueError(f"the default layout holds 1 to {2 * len(COLUMNS)} robots, not {M}")
    slots = [(x, s * y, -math.copysign(math.pi / 2, s * y)) for x, y in COLUMNS
             for s in (1.0, -1.0)]
    starts = np.array(slots[:M])
    goals = starts * (1.0, -1.0, 1.0)
    return starts, goals


def fleet(cfg) -> Fleet:
    """The session's robots (cfg: a config with [plan] and [fleet]): [plan] start and goal
    for one robot without [fleet] poses, else [fleet] (its default layout when empty).
    ValueError naming the key when they are not M poses each, or two robots are closer
    than fleet.margin at the start or the goal."""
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
        i, j, d = closest_pair(poses[:, :2])
        if d is not None and d <= f.margin:
            what = "the same position" if d == 0 else f"{d:.3f} m apart"
            raise ValueError(
                f"{key}[{i}] and {key}[{j}] are {what}, not more than fleet.margin = "
                f"{f.margin} m" + ("" if f.starts else
                                   f": {M} robots do not fit the default layout; "
                                   f"give fleet.starts and fleet.goals"))
    return Fleet(starts, goals, f.margin, ("fleet.starts", "fleet.goals"))


def check_reachable(f: Fleet) -> Fleet:
    """The fleet with its warning, or a ValueError naming the two starts the testbed's
    initializer can never bring to their poses (their points INIT_PROJECTION ahead closer
    than INIT_SEPARATION). Starts closer than INIT_TESTED_SPACING get a warning."""
    if f.M < 2:
        return f
    ahead = f.starts[:, :2] + INIT_PROJECTION * np.stack(
        [np.cos(f.starts[:, 2]), np.sin(f.starts[:, 2])], axis=1)
    i, j, d = closest_pair(ahead)
    a, b = f.key("start", i), f.key("start", j)
    if d < INIT_SEPARATION:
        raise ValueError(
            f"{a} and {b}: the points {INIT_PROJECTION} m ahead of the two robots are "
            f"{d:.3f} m apart, closer than the {INIT_SEPARATION:.2f} m the testbed's "
            f"initializer keeps them (Robotarium 2.1.0), so it cannot bring both there; "
            f"move them apart or turn them")
    i, j, d = closest_pair(f.starts[:, :2])
    if d >= INIT_TESTED_SPACING:
        return f
    return Fleet(f.starts, f.goals, f.margin, f.keys, warning=(
        f"{f.key('start', i)} and {f.key('start', j)} are {d:.3f} m apart, closer than "
        f"the {INIT_TESTED_SPACING} m of the layouts measured to reach their starts on the "
        f"testbed's initializer; it may take long to arrive, or not arrive"))


def closest_pair(P) -> tuple:
    """(i, j, distance) of the closest two of the points P [M, 2] (i < j), (0, 0, None)
    for one point."""
    P = np.asarray(P, dtype=float)
    if len(P) < 2:
        return 0, 0, None
    i, j = np.triu_indices(len(P), 1)
    d = np.hypot(*(P[i] - P[j]).T)
    k = int(np.argmin(d))
    return int(i[k]), int(j[k]), float(d[k])


def pair_distance(X) -> np.ndarray:
    """The closest two robots' centre distance at each time [T] of the poses X [T, 3 M]
    (M >= 2)."""
    P = np.asarray(X).reshape(len(X), -1, 3)[:, :, :2]
    i, j = np.triu_indices(P.shape[1], 1)
    return np.linalg.norm(P[:, i] - P[:, j], axis=2).min(axis=1)


def min_pair_distance(X) -> float | None:
    """The smallest distance between two robots' centres over the poses X [T, 3 M] (None:
    one robot)."""
    return None if np.asarray(X).shape[1] < 6 else float(pair_distance(X).min())


# --- core_ddp/generated.py ---
# Dynamics made of generated code (`core_ddp.codegen`): a `Code` and its parameter values.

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

    def step(self, x, u, t: int = 0):
        """x+ [n] of x [n], u [m] at step t (time t0 + t dt)."""
        out = np.empty(self.n)
        self.code.step(x, u, self.p, self.t0 + self._dt * t, out)
        return out

    def derivatives(self, X, U, second_order: bool = True, compiled: bool = True):
        """(f_x [B, n, n], f_u [B, n, m], hess_index [E, 3], values [B, E]) in one pass."""
        T = self.times(X.shape[0])
        f_x, f_u, values = self.code.derivatives(X, U, self.p, T)
        return f_x, f_u, self._index, values


# --- robotarium_app/onboard/generated_unicycle.py ---
# Generated by core_ddp.codegen from wheel_unicycle (continuous, euler).
#
# Do not edit: change the definition and generate again (core_ddp.codegen).
# key: 802b7f2492c3de7ffef41f5153d232fce76623afe322318d0ad848ef915444b5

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


WHEEL_UNICYCLE_EULER = Code(
    name='wheel_unicycle', kind='continuous', scheme='euler',
    key='802b7f2492c3de7ffef41f5153d232fce76623afe322318d0ad848ef915444b5',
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
)


# --- robotarium_app/onboard/model.py ---
# The robot as a unicycle driven by its wheel speeds: constants, the model from its
# generated code (`definition` writes it once), wheel-speed conversions, pose errors.
#
# Planning in wheel speeds makes the wheel-speed limit |omega_l|, |omega_r| <= limit a box,
# which is exactly the coupled (v, omega) limit of the robot ((2 v -+ L omega) / (2 r)
# within +-limit). The step is the simulator's own Euler step at its TIME_STEP:
#
#     x+ = x + dt (v cos theta, v sin theta, omega).

WHEEL_RADIUS = 0.016     # m
AXLE_LENGTH = 0.11       # m (the testbed's 2.1.0 value; the 2020 release says 0.105)
WHEEL_LIMIT = 12.5       # rad/s
COMMAND_LIMIT = 0.99 * WHEEL_LIMIT   # wheel speeds sent are clipped here (rad/s)
ROBOT_RADIUS = 0.055     # m (robot diameter 0.11)
TIME_STEP = 0.033        # s


def wheels_to_unicycle(U, r=WHEEL_RADIUS, L=AXLE_LENGTH):
    """U [..., 2] wheel speeds -> [..., 2] (v, omega)."""
    U = np.asarray(U, dtype=float)
    return np.stack([0.5 * r * (U[..., 0] + U[..., 1]), r / L * (U[..., 1] - U[..., 0])], axis=-1)


def body_velocities(U) -> np.ndarray:
    """Wheel speeds [..., 2 M] -> (v, omega) [..., 2 M], robot by robot."""
    U = np.asarray(U, dtype=float)
    return wheels_to_unicycle(U.reshape(U.shape[:-1] + (-1, 2))).reshape(U.shape)


def wrap(a):
    """Angles to (-pi, pi]."""
    return -np.remainder(-np.asarray(a) + math.pi, 2 * math.pi) + math.pi


def pose_difference(x, x_ref) -> np.ndarray:
    """x - x_ref of poses (x_1, y_1, theta_1, ..., theta_M) [..., 3 M], headings wrapped."""
    d = x - x_ref
    d[..., 2::3] = wrap(d[..., 2::3])
    return d


class WheelUnicycle(GeneratedDynamics):
    """The unicycle under the simulator's Euler step of dt (s), wheel radius r, axle L (m)."""

    def __init__(self, dt=TIME_STEP, r=WHEEL_RADIUS, L=AXLE_LENGTH):
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be positive, got {dt!r}")
        super().__init__(WHEEL_UNICYCLE_EULER,
                         WHEEL_UNICYCLE_EULER.parameters({"r": r, "L": L}, dt))


# --- robotarium_app/onboard/planner.py ---
# Plan unicycle paths with core_ddp: wheel-speed box limits, barrier states for the arena
# walls and the floor obstacles, and for several robots, planned jointly, one barrier state
# per pair on their squared centre distance.

# The initial guess of a joint plan: every robot turning slowly counter-clockwise on the spot
# (wheel speeds -ROUNDABOUT, +ROUNDABOUT rad/s). From standing still, robots placed
# symmetrically (the default layout) push on each other's barrier states equally from both
# sides and DDP stalls (mu_max); a common sense of turning breaks the tie, and the plans go
# round the centre like a roundabout. One robot, or robots planned without the pair
# constraint (margin None), start from standing still.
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
    """A joint plan of M robots: X [N+1, 3 M] poses, U [N, 2 M] wheel speeds (robot r at
    columns 3 r.. and 2 r..), K the feedback gains on the poses: [N, 2 M, 3 M], or [N, M,
    2, 3] for robots that do not react to each other (a `Policy`'s block gains)."""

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
    planner: str = "joint"            # "single" (one robot), "consensus", "independent"
    consensus: dict | None = None     # the consensus: iterations, pairs, residuals, times

    @property
    def M(self) -> int:
        return self.X.shape[1] // 3

    @property
    def V(self):
        """Planned body velocities (v, omega) [N, 2 M]."""
        return body_velocities(self.U)

    @property
    def policy(self) -> Policy:
        """The plan as the robots' controller: u = U_k + K_k (x - X_k), headings wrapped,
        wheel speeds clipped at COMMAND_LIMIT."""
        return Policy(self.X, self.U, self.K, difference=pose_difference,
                      bounds=(-COMMAND_LIMIT, COMMAND_LIMIT))

    def min_pair_distance(self) -> float | None:
        """The smallest distance between two robots' centres along the plan (None: M = 1)."""
        return min_pair_distance(self.X)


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
            return np.where(np.arange(n) == i, sign, 0.0)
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


def fit_clearances(cfg: PlanConfig, poses, arena: Arena) -> tuple[PlanConfig, list]:
    """cfg with plan.wall_clearance and plan.obstacle_clearance lowered to what the robots
    at poses [M, 3] have, less a millimetre, where one stands inside them (after a
    feed-forward run, say): a plan from where the robots are keeps what they have. Returns
    (cfg, the lines that say what was lowered); PlanError for a robot over a wall or a
    disc."""
    P = np.asarray(poses, dtype=float).reshape(-1, 3)[:, :2]
    M = len(P)
    edge = np.stack([P[:, 0] - arena.xmin, arena.xmax - P[:, 0], P[:, 1] - arena.ymin,
                     arena.ymax - P[:, 1]]).min(axis=0) - ROBOT_RADIUS
    off = np.array([min((float(np.hypot(*(p - (cx, cy)))) - r - ROBOT_RADIUS
                         for cx, cy, r in cfg.obstacles), default=np.inf) for p in P])
    notes, changes = [], {}
    for key, what, have in (("wall_clearance", "a wall", edge), ("obstacle_clearance",
                                                                  "an obstacle", off)):
        r = int(np.argmin(have))
        who = "the robot" if M == 1 else f"robot {r + 1}"
        if have[r] <= 0:
            raise PlanError(f"{who} stands over {what} ({-have[r]:.3f} m), where no plan "
                            f"starts: move it off before the next experiment")
        if have[r] <= getattr(cfg, key):
            changes[key] = max(float(have[r]) - 1e-3, 0.0)
            notes.append(f"{who} starts {have[r]:.3f} m from {what} (edge to edge), inside "
                         f"plan.{key} = {getattr(cfg, key)} m: this plan keeps "
                         f"{changes[key]:.3f} m")
    return (replace(cfg, **changes) if changes else cfg), notes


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


MAX_SESSION_S = 600.0   # s driven in one session at most: this project's bound (the rps
                        # package states no limit; a testbed slot is shared), ten minutes


def check_settings(cfg, arena: Arena = Arena(), dt: float = TIME_STEP) -> Fleet:
    """Everything that can be checked before a robot exists (cfg: a config with [plan],
    [fleet] and [experiment]): every start and goal safe and
    apart by fleet.margin, the horizons long enough for every robot (the drive back of
    mode "both" too), starts the testbed's initializer can reach (`fleet.check_reachable`),
    the memory. ValueError naming the key; returns the fleet, with its warning."""
    f = check_reachable(fleet(cfg))
    steps = cfg.plan.N if cfg.experiment.mode != "both" else \
        2 * cfg.plan.N + cfg.experiment.return_steps(cfg.plan.N, f.M)
    if steps * dt > MAX_SESSION_S:
        key = "plan.N" if cfg.experiment.mode != "both" else "plan.N and experiment.return_N"
        raise ValueError(f"{key}: the session would drive for {steps * dt / 60:.1f} minutes "
                         f"({steps} steps of {dt} s), longer than {MAX_SESSION_S / 60:.0f} "
                         f"minutes; a shorter horizon keeps it on the testbed's schedule")
    for i in range(f.M):
        start = check_pose(f.starts[i], f.key("start", i), cfg.plan, arena)
        goal = check_pose(f.goals[i], f.key("goal", i), cfg.plan, arena)
        check_horizon(start, goal, cfg.plan.N, cfg.plan, dt)
        if cfg.experiment.mode == "both":
            check_horizon(goal, start, cfg.experiment.return_steps(cfg.plan.N, f.M), cfg.plan,
                          dt, "experiment.return_N")
    n = 3 * f.M + len(safety_functions(cfg.plan, arena, f.M, f.margin if f.M > 1 else None))
    check_memory(cfg.plan.N, n, 2 * f.M, "plan.N")
    if cfg.experiment.mode == "both":
        check_memory(cfg.experiment.return_steps(cfg.plan.N, f.M), n, 2 * f.M,
                     "experiment.return_N")
    return f


def checked_poses(start, goal, cfg: PlanConfig, arena: Arena, dt: float, N: int,
                  key: str | None = None):
    """(starts [M, 3], goals [M, 3]) of poses [M, 3] (a pose [3]: one robot), each safe,
    the horizon long enough (key: the setting an error names, default "horizon N"), every
    goal heading the shorter turn from its start; ValueError otherwise."""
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
        check_horizon(starts[r], goals[r], N, cfg, dt, key or "horizon N")
        goals[r, 2] = starts[r, 2] + wrap(goals[r, 2] - starts[r, 2])   # the shorter turn
    return starts, goals


class Planner(Protocol):
    """Every planner of the app (`plan`, `consensus.plan_consensus`, on the laptop each robot
    alone): M robots from starts [M, 3] (one robot: M = 1) to goals [M, 3] in N steps of dt,
    pairs kept `margin` apart (None: not), as one Plan; executor: where work per robot
    runs; key: the setting of N an error names. ValueError, or PlanError before motion."""

    def __call__(self, starts, goals, cfg: PlanConfig, arena: Arena, dt: float, N: int,
                 margin: float | None, executor: Callable, key: str | None) -> Plan: ...


def plan(starts, goals, cfg: PlanConfig, arena: Arena = Arena(), dt: float = TIME_STEP,
         N: int | None = None, margin: float | None = None, executor=None,
         key: str | None = None, verbose=False) -> Plan:
    """The single and joint `Planner`: DDP from `starts` to `goals`, poses [M, 3] (a pose
    [3]: one robot) planned as one problem, kept `margin` apart (None: M independent plans
    in one problem); executor: unused (one problem runs here). A plan from standing still
    that stalls (a robot aimed straight at an obstacle's centre is a saddle) is tried once
    more from the roundabout guess."""
    N = cfg.N if N is None else N
    starts, goals = checked_poses(starts, goals, cfg, arena, dt, N, key)
    M = starts.shape[0]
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


GOAL_POSITION, GOAL_HEADING = 0.02, 0.05    # m, rad: a plan ending within these has arrived
REGULARIZATION = "state"     # every planner's: mu on V'_xx in Q_uu and Q_ux (eqs. 21-22)


def stages(cfg: PlanConfig, iterations: int) -> list:
    """Every planner's stages (terminal weights' scale, method, iterations at most): Gauss-
    Newton on a softer terminal cost finds the way around the obstacles, then DDP."""
    return [(cfg.warmup_scale, "ilqr", cfg.warmup_iterations), (1.0, "hybrid", iterations)]


def misses(ends, goals):
    """How far the plans' ends [M, >= 3] are from goals [M, >= 3]: (distance [M], turn [M])."""
    return np.hypot(*(ends[:, :2] - goals[:, :2]).T), np.abs(wrap(ends[:, 2] - goals[:, 2]))


def reached(err, turn):
    """[M]: which robots' plans arrive (`misses` within GOAL_POSITION and GOAL_HEADING)."""
    return (err <= GOAL_POSITION) & (turn <= GOAL_HEADING)


def _attempt(dyn, safety, combine, starts, goals, guess, cfg, N, verbose):
    """One solve from the `guess` ("standing still" or "roundabout"): (Plan, None) or
    (Plan, why it did not reach the goal)."""
    M = starts.shape[0]
    x0, x_goal = starts.reshape(-1), goals.reshape(-1)
    limit = cfg.wheel_margin * WHEEL_LIMIT
    eye = np.eye(M)
    t0 = time.perf_counter()
    compile_s = 0.0          # numba's one-time compilation (in the first solve), not clocked
    U0 = np.zeros((N, 2 * M))
    if guess == "roundabout":
        U0[:, 0::2], U0[:, 1::2] = -ROUNDABOUT, ROUNDABOUT
    iterations_total = 0
    for scale, method, iterations in stages(cfg, cfg.max_iter):
        if iterations == 0:
            continue
        cost = QuadraticCost(np.kron(eye, np.diag(cfg.Q)), np.kron(eye, np.diag(cfg.R)),
                             scale * np.kron(eye, np.diag(cfg.Qf)), x_ref=x_goal)
        g, total, z0 = barrier_problem(dyn, cost, safety, x0, x_goal, cfg.alpha,
                                       barrier=cfg.barrier, combine=combine)
        res = solve(g, total, z0, U0, control_bounds=(-limit, limit), max_iter=iterations,
                    method=method, regularization=REGULARIZATION, verbose=verbose)
        U0 = res.policy
        iterations_total += res.iterations
        compile_s += res.timings["compile"]
    elapsed = time.perf_counter() - t0 - compile_s
    X = res.X[:, : 3 * M]
    p = Plan(X, res.U, g.gains_on_x(res.K, res.X), res.cost, iterations_total, res.converged,
             res.reason, elapsed, res.info["min_h"], [s.name for s in safety], guess,
             "single" if M == 1 else "joint")
    err, turn = misses(X[-1].reshape(M, 3), goals)
    if not res.converged or not reached(err, turn).all():
        r = int(np.argmax(err))
        return p, (f"the plan did not reach the goal (converged {res.converged}: "
                   f"{res.reason}; final error {err[r] * 100:.1f} cm, "
                   f"{turn[r]:.3f} rad" + ("" if M == 1 else f", robot {r + 1}") + ")")
    return p, None


# --- robotarium_app/onboard/adapter.py ---
# Both Robotarium API generations behind one interface: every difference in one place.
#
# | what | 2020 release (package registry) | 2.1.0 (the testbed now) |
# | --- | --- | --- |
# | constructor | positional or keyword | keyword only (+ skip_initialization); drives |
# | | | the robots to initial_conditions first |
# | end of script | call_at_scripts_end() | debug() |
# | figure, axes | r.figure, r.axes | r._fig, r._axes_handle |
# | time step | r.time_step | r.TIME_STEP |
# | arena | r.boundaries = [x0, y0, width, height] | r.BOUNDARIES = [xmin, xmax, ymin, ymax] |
# | error counts | r._errors["boundary"], | r._errors["robots_outside_boundaries"], |
# | (ERROR_KEYS) | ["collision"], ["actuator"] | ["robots_too_close"], |
# | | | ["exceeded_actuator_limits"] |
# | counted | per robot outside, per pair at | per step with a robot outside, per pair |
# | | centres <= robot_diameter (0.11 m), | at points 0.025 m ahead <= 0.135 m, per |
# | | per step over the wheel limit | step over the wheel limit |
#
# The 2020 release's figure code fails under matplotlib >= 3.8 (it passes positional
# arguments to RegularPolygon): `open_robotarium` then carries on without a figure and says
# so. Its error counts live in a dict that is the mutable default argument of `_validate`,
# shared by every Robotarium object of the process: counts are relative to this object's.

# Each error the simulator counts, under its key in both generations' `_errors` (2020:
# rps/robotarium_abc.py `_validate`; 2.1.0: the same function and `Robotarium.debug`).
ERROR_KEYS = {"boundary": ("boundary", "robots_outside_boundaries"),
              "collision": ("collision", "robots_too_close"),
              "actuator": ("actuator", "exceeded_actuator_limits")}


class Robot:
    """The M robots of a Robotarium object as one joint system (poses [3 M], commands
    [2 M], robot by robot), with the API differences hidden."""

    def __init__(self, r, figure_note=""):
        self.r = r
        self.M = int(r.number_of_robots)
        self.figure_note = figure_note
        self._pose = None      # get_poses() may be called once per step(): cached
        shared = self._shared_counts()
        if shared is not None:  # so that this object's end-of-script print counts its own run
            shared.clear()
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

    def _shared_counts(self):
        """The 2020 release's error counts, which every object of the process adds to (a
        default argument of `_validate`), or None."""
        defaults = getattr(getattr(self.r, "_validate", None), "__defaults__", None) or ()
        return next((d for d in defaults if isinstance(d, dict)), None)

    def _raw_counts(self, shared=False) -> dict:
        errors = getattr(self.r, "_errors", None) or {}
        if shared:
            errors = self._shared_counts() or errors
        return {k: sum(int(errors.get(key, 0)) for key in keys)
                for k, keys in ERROR_KEYS.items()}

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


# --- core_ddp/agents.py ---
# M agents solved at once: one model shared by every agent, each agent with its own initial
# state, its own cost, its own regularization and its own line search.
#
# The agents' problems are independent: they run through the one loop of `core_ddp.solver`
# (`iterate`, Algorithm 2 of the course sheet, over an agent axis), each with its own mu,
# line search and stop. What is shared is the work: the model's derivatives, the costs and
# the rollouts are evaluated for all agents and steps in one batch ([A N] rows), and the
# backward recursion runs agent by agent in numba or batched over the agents in numpy. This
# is the robot step of a consensus (`core_ddp.consensus`), where each agent's cost carries
# its share of the coupling as a time-varying quadratic.
#
# Shapes: A agents, N steps, n states, m controls; X: [A, N+1, n], U: [A, N, m],
# K: [A, N, m, n], k: [A, N, m].

@dataclass
class AgentCosts:
    """Every agent's cost, a diagonal quadratic with time-varying weights and references:

        J_a = sum_{t<N} [0.5 sum_j q[a,t,j] (x_j - r[a,t,j])^2 + 0.5 u^T R u]
              + 0.5 sum_j q[a,N,j] (x_N,j - r[a,N,j])^2.

    q: [A, N+1, n] state weights >= 0 (row N: the terminal ones); r: [A, N+1, n] references;
    R: [m, m] control weights, shared. A consensus adds its pull on some states by raising
    their weights and moving their references (`with_pull`).
    """

    q: np.ndarray
    r: np.ndarray
    R: np.ndarray

    def __post_init__(self):
        self.q = as_finite_array(self.q, "q", ndim=3)
        self.r = as_finite_array(self.r, "r", shape=self.q.shape)
        if np.any(self.q < 0):
            raise ValueError("q must be >= 0")
        self.R = as_weight_matrix(self.R, "R")

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """(A, N, n, m)."""
        A, N1, n = self.q.shape
        return A, N1 - 1, n, self.R.shape[0]

    def with_pull(self, weight, target, states) -> "AgentCosts":
        """The costs plus 0.5 weight[a,t] |x_S - target[a,t]|^2 on the states S (indices):
        weight [A, N+1] >= 0, target [A, N+1, |S|]; for diagonal weights, the sum of two
        quadratics in x_S is one quadratic, about the weighted mean of the references."""
        q, r = self.q.copy(), self.r.copy()
        S = np.asarray(states)
        w = np.asarray(weight, dtype=float)[:, :, None]
        total = q[:, :, S] + w
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(total > 0, (q[:, :, S] * r[:, :, S] + w * target) / total,
                            r[:, :, S])
        q[:, :, S], r[:, :, S] = total, mean
        return AgentCosts(q, r, self.R)

    def select(self, agents) -> "AgentCosts":
        return AgentCosts(self.q[agents], self.r[agents], self.R)

    def totals(self, X, U) -> np.ndarray:
        """J_a [A] of X [A, N+1, n], U [A, N, m]."""
        d = X - self.r
        state = 0.5 * np.einsum("atj,atj->a", self.q * d, d)
        control = 0.5 * np.einsum("ati,ij,atj->a", U, self.R, U)
        return state + control

    def derivatives(self, X, U):
        """(l_x [A, N, n], l_u [A, N, m], l_xx [A, N, n, n], l_ux [A, N, m, n], l_uu [A, N,
        m, m], lN_x [A, n], lN_xx [A, n, n]); l_ux and l_uu are broadcast views."""
        A, N, n, m = self.shape
        g = self.q * (X - self.r)
        H = np.zeros((A, N + 1, n, n))
        H[:, :, np.arange(n), np.arange(n)] = self.q
        return (g[:, :N], U @ self.R, H[:, :N], np.broadcast_to(np.zeros((m, n)), (A, N, m, n)),
                np.broadcast_to(self.R, (A, N, m, m)), g[:, N], H[:, N])


@dataclass
class AgentsResult:
    """Outcome of `solve_agents`: X [A, N+1, n], U [A, N, m], K [A, N, m, n], k [A, N, m]
    (the last backward pass of each agent), cost [A], iterations [A], converged [A],
    reasons [A] (why each agent stopped), timings (s: 'derivatives', 'backward',
    'rollout', 'total', 'compile')."""

    X: np.ndarray
    U: np.ndarray
    K: np.ndarray
    k: np.ndarray
    cost: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray
    reasons: list
    timings: dict = field(default_factory=dict)

    def policy(self, a: int) -> Policy:
        """Agent a's tracking policy u_t = U_t + K_t (x_t - X_t)."""
        return Policy(self.X[a], self.U[a], self.K[a])


def solve_agents(dynamics: Dynamics, costs: AgentCosts, x0, U0, *, control_bounds=None,
                 options: Options | None = None, **overrides) -> AgentsResult:
    # Minimise every agent's cost J_a subject to X[a, t+1] = f(X[a, t], U[a, t]),
    # X[a, 0] = x0[a], each control within control_bounds: `core_ddp.solver.iterate` over A
    # agents.
    #
    # dynamics: one model for every agent (its f, derivatives and compiled step work on rows;
    # a model that depends on time is refused). x0: [A, n]. U0: [A, N, m], or a `Policy` whose
    # arrays carry the agent axis first (X [A, N+1, n], U, K, k): the warm start of each
    # agent. control_bounds: (lower, upper), each a scalar, [m] or [N, m], the same for every
    # agent. options: as `solve` (method, regularization, max_iter and the tolerances apply to
    # each agent).
    opts = options or Options()
    if overrides:
        opts = opts.updated(**overrides)
    if getattr(dynamics, "timed", False):
        raise ValueError("solve_agents needs a model that does not depend on time")
    A, N, n, m = costs.shape
    if (dynamics.n, dynamics.m) != (n, m):
        raise ValueError(f"the costs are for (n, m) = {(n, m)}, the model has "
                         f"{(dynamics.n, dynamics.m)}")
    x0 = as_finite_array(x0, "x0", shape=(A, n))
    if isinstance(U0, Policy):
        shapes = {"U0.X": (A, N + 1, n), "U0.U": (A, N, m), "U0.K": (A, N, m, n)}
        for name, arr in (("U0.X", U0.X), ("U0.U", U0.U), ("U0.K", U0.K)):
            as_finite_array(arr, name, shape=shapes[name])
    else:
        U0 = as_finite_array(U0, "U0", shape=(A, N, m))
    loop = iterate(dynamics, costs, x0, U0, _check_bounds(control_bounds, N, m), opts)
    return AgentsResult(np.stack(loop.X), np.stack(loop.U), np.stack(loop.K), np.stack(loop.k),
                        np.array(loop.J), np.array([len(log) for log in loop.log]),
                        np.array(loop.converged), loop.reasons, loop.timings)


# --- core_ddp/consensus.py ---
# Agents coupled by pairwise separation, one small DDP per agent coordinated by consensus
# (ADMM; the structure of Saravanos, Aoyama, Zhu and Theodorou, "Distributed Differential
# Dynamic Programming Architectures for Large-Scale Multi-Agent Control", IEEE T-RO 2023).
#
# Every agent a has its own dynamics, cost and barrier states; a pair (a, b) must keep the
# points p_a = x_a[P], p_b = x_b[P] (P: the position indices) at least d apart at every
# step. The pair holds its own copies (c_a, c_b) of the two trajectories, kept d + slack
# apart, and ADMM splits the problem into (scaled form, dual y per copy):
#
# 1. the agent step: every agent solves its own problem plus, for every pair it is in
#    and every step where the pair is near, (rho / 2) |p_a - (c - y)|^2 (a quadratic pull
#    towards the copies, `AgentCosts.with_pull`), a few DDP iterations warm started from
#    its last plan (`core_ddp.agents.solve_agents`, all agents of a group in one batch);
# 2. the pair step: each pair's copies are the projection of (p_a + y_a, p_b + y_b) onto
#    (c_a - c_b) . n >= d + slack, n the direction from b to a: the separation
#    linearised about the agents' arrangement (a convex set; the circle |c_a - c_b| >=
#    d itself made the copies swap sides from one iteration to the next), and into the
#    agents' free space when given;
# 3. the dual step: y += p - c.
#
# It stops when the primal residual max |p - c| and the dual residual max |c - c_prev|
# (both in the positions' units) are below their tolerances, and then checks every
# pair's distance on the agents' actual trajectories against d. Only pairs that can come
# within d of each other over the horizon are coupled (`reachable_pairs`: a bound from
# the starts, the goals and the largest speed), so the work per agent stays bounded as
# the number of agents grows. The agent step runs group by group (fixed groups, so the
# result does not depend on where they run): in this process, or on a Dask cluster
# through `executor` (any function mapping a function over argument tuples).

class ConsensusError(RuntimeError):
    """The consensus did not converge, or its plan breaks a pair's margin: nothing moves."""


@dataclass(frozen=True)
class ConsensusOptions:
    """The thresholds of `solve_consensus`, each with its default."""

    rho: float = 50.0              # initial penalty of the pull towards the copies
    rho_factor: float = 2.0        # residual balancing: rho times or divided by this ...
    rho_balance: float = 10.0      # ... when one residual is this many times the other
    rho_max: float = 1e5           # rho is kept at most this
    max_iter: int = 300            # consensus iterations at most
    inner_iter: int = 1            # DDP iterations of each agent step (docs/robotarium.md)
    tol_primal: float = 5e-3       # converged: max |p - c| below this (position units) ...
    tol_dual: float = 5e-3         # ... and max |c - c_prev| below this
    slack: float = 0.02            # the copies are kept d + slack apart
    near: float = 0.3              # a pair pulls at the steps where it is closer than d + this,
    prox: float = 0.1              # ... with rho, or with prox rho where its constraint holds
    relax: float = 1.3             # over-relaxation of the pair step, in [1, 2)
    stall: int = 20                # rho times rho_factor when the larger residual has not
                                   # fallen by a tenth in this many iterations
    group_size: int = 25           # agents per agent-step task

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("max_iter", "inner_iter", "group_size", "stall"):
                if not _integer(v) or v < 1:
                    raise ValueError(f"consensus {f.name} must be a positive integer, got {v!r}")
            elif not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"consensus {f.name} must be a positive number, got {v!r}")
        if self.rho_factor <= 1 or self.rho_balance <= 1:
            raise ValueError("consensus rho_factor and rho_balance must be > 1")
        if self.slack <= 2 * self.tol_primal:
            raise ValueError(f"consensus slack ({self.slack}) must exceed twice tol_primal "
                             f"({self.tol_primal}): the margin then holds on the trajectories")


@dataclass
class ConsensusRecord:
    """One consensus iteration: residuals (position units), rho, near (pair, step) entries,
    wall time since the start."""

    iteration: int
    primal: float
    dual: float
    rho: float
    near: int
    time_s: float


@dataclass
class ConsensusResult:
    """The agents' plans (`agents`: an `AgentsResult` of the last agent step, with the pull
    in its costs), the iterations, whether the residuals fell below their tolerances, why
    it stopped, the log (`ConsensusRecord` per iteration), the coupled pairs [E, 2], the
    closest distance of any pair on the agents' trajectories, and the timings (s: 'agents',
    'pairs', 'total')."""

    agents: AgentsResult
    iterations: int
    converged: bool
    reason: str
    log: list
    pairs: np.ndarray
    min_distance: float
    timings: dict = field(default_factory=dict)


def reachable_pairs(starts, goals, speed: float, horizon: float, distance: float) -> np.ndarray:
    """The pairs (a, b), a < b, of agents that can come within `distance` of each other at
    some time of the horizon: [E, 2]. starts, goals: [A, 2] positions; an agent moving at
    most `speed` is within speed t of its start and speed (horizon - t) of its goal at
    time t, so two agents can meet only if, at some t, the two bounds allow it for both
    discs around the starts, both around the goals and both crossings."""
    starts, goals = np.asarray(starts, float), np.asarray(goals, float)
    A = len(starts)
    a, b = np.triu_indices(A, 1)
    if a.size == 0:
        return np.zeros((0, 2), dtype=int)
    t = np.linspace(0.0, horizon, 41)[None, :]
    ss, gg, sg, gs = (np.sqrt(reduce_last((p[a] - q[b]) ** 2))[:, None] for p, q in
                      ((starts, starts), (goals, goals), (starts, goals), (goals, starts)))
    go = speed * (horizon - t)
    meet = (ss <= 2 * speed * t + distance) & (gg <= 2 * go + distance) & \
        (sg <= speed * t + go + distance) & (gs <= go + speed * t + distance)
    keep = meet.any(axis=1)
    return np.stack([a[keep], b[keep]], axis=1)


def in_process(fn, tasks):
    """The executor that runs every task here, in order."""
    return [fn(*task) for task in tasks]


def solve_consensus(dynamics, costs: AgentCosts, x0, warm: Policy, pairs, positions,
                    distance: float, *, control_bounds=None, options: Options | None = None,
                    consensus: ConsensusOptions | None = None, executor=in_process,
                    free=None, opening=None, callback=None) -> ConsensusResult:
    # Plan A agents kept `distance` apart (see the module docstring).
    #
    # dynamics: the agents' model; costs: their own costs (`AgentCosts`); x0: [A, n]; warm:
    # every agent's initial plan, a `Policy` with the agent axis first (X [A, N+1, n], U, K):
    # their plans alone, say; pairs: [E, 2] the coupled pairs (`reachable_pairs`); positions:
    # the indices P of the agent state kept apart; options: the DDP options of the agent steps
    # (max_iter is consensus.inner_iter); executor(fn, tasks) -> results: where the agent
    # steps run (`in_process`, or a Dask client's map and gather); free: the agents' free
    # space as a projection of points [..., k] into it (walls and obstacles), so that the
    # copies stay where the agents can go (None: everywhere); opening: [N+1], by how much a
    # pair that starts closer than `distance` (after a run that drifted) can have opened its
    # gap by each step (what the agents' speed allows, after they turn; None: the gap is asked
    # for at once); callback: called with each `ConsensusRecord`. Raises ConsensusError when
    # the residuals do not fall below their tolerances within max_iter, or when a pair is
    # closer than `distance` (or its opening gap) on the final plans.
    c = consensus or ConsensusOptions()
    opts = (options or Options()).updated(max_iter=c.inner_iter)
    t_start = time.perf_counter()
    A, N, n, m = costs.shape
    P = np.asarray(positions, dtype=int)
    pairs = np.asarray(pairs, dtype=int).reshape(-1, 2)
    if not (np.isfinite(distance) and distance > 0):
        raise ValueError(f"distance must be positive, got {distance!r}")
    X, U, K = (np.array(a, dtype=float) for a in (warm.X, warm.U, warm.K))
    groups = [np.arange(s, min(s + c.group_size, A)) for s in range(0, A, c.group_size)]
    E = len(pairs)
    ia, ib = pairs[:, 0], pairs[:, 1]
    y = np.zeros((E, N + 1, 2, len(P)))       # scaled duals of the copies of a and b
    rho = c.rho
    pa, pb = X[ia][:, :, P], X[ib][:, :, P]
    d, _ = gaps(X[:, 0][:, P], pairs, N, distance, opening, c, X[:, N][:, P])
    near = _near(pa, pb, y, distance + c.near)
    copies = np.stack([pa, pb], axis=2)       # a far pair's copies are its agents' points
    e, t = np.nonzero(near)
    copies[e, t] = _project(pa[e, t], pb[e, t], y[e, t], d[e, t],
                            _first_sides(pa, pb, distance + c.slack)[e, t], t == 0, free)
    log, timings = [], {"agents": 0.0, "pairs": 0.0}
    converged, reason = False, f"max_iter: the residuals stayed above their tolerances after " \
        f"{c.max_iter} iterations"
    result, best, since = None, math.inf, 0
    for it in range(1, c.max_iter + 1):
        # 1. the agent step: every agent's problem with its pull towards the copies
        weight, target = _pull(A, N, P, pairs, copies, y, near, rho, c.prox)
        t0 = time.perf_counter()
        pulled = costs.with_pull(weight, target, P)
        tasks = [(dynamics, pulled.select(g), x0[g], Policy(X[g], U[g], K[g]), control_bounds,
                  opts) for g in groups]
        parts = executor(agent_step, tasks)
        opts = opts.updated(check=False)   # the derivatives scanned in the first round only
        timings["agents"] += time.perf_counter() - t0
        result = _joined(parts, A)
        X, U, K = result.X, result.U, result.K
        # 2. the pair step and 3. the dual step, on the near (pair, step) entries
        t0 = time.perf_counter()
        XP = X[:, :, P]                            # the agents' points [A, N+1, k]
        pa, pb = XP[ia], XP[ib]
        near = _near(pa, pb, y, distance + c.near)
        e, t = np.nonzero(near)
        points = np.stack([pa[e, t], pb[e, t]], axis=1)            # [K, 2, k]
        dual_near, old = y[e, t], copies[e, t]
        # over-relaxation (Boyd et al. 2011, 3.4.3): the step projects a point between the
        # agents' and their last copies', relax of the way past the copies
        relaxed = c.relax * points + (1.0 - c.relax) * old
        new = _project(relaxed[:, 0], relaxed[:, 1], dual_near, d[e, t], _sides(old), t == 0,
                       free)
        y[e, t] = dual_near + relaxed - new        # (every other entry's dual is 0)
        primal = _largest(points - new)
        dual = _largest(new - old)
        copies = np.stack([pa, pb], axis=2)
        copies[e, t] = new
        timings["pairs"] += time.perf_counter() - t0
        record = ConsensusRecord(it, primal, dual, rho, int(near.sum()),
                                 time.perf_counter() - t_start)
        log.append(record)
        if callback is not None:
            callback(record)
        if primal <= c.tol_primal and dual <= c.tol_dual:
            converged, reason = True, "residuals: primal and dual residuals below tolerance"
            break
        # residual balancing (Boyd et al. 2011, 3.4.1), and a stiffer pull when the
        # residuals stall (the problem is not convex); the scaled duals follow rho
        worst = max(primal, dual)
        best, since = (worst, 0) if worst < 0.9 * best else (best, since + 1)
        if since >= c.stall and rho * c.rho_factor <= c.rho_max:
            rho *= c.rho_factor
            y /= c.rho_factor
            best, since = worst, 0
        elif primal > c.rho_balance * dual and rho * c.rho_factor <= c.rho_max:
            rho *= c.rho_factor
            y /= c.rho_factor
        elif dual > c.rho_balance * primal:
            rho /= c.rho_factor
            y *= c.rho_factor
    closest = min_distance(result.X[:, :, P], pairs)
    timings["total"] = time.perf_counter() - t_start
    out = ConsensusResult(result, len(log), converged, reason, log, pairs, closest, timings)
    if not converged:
        raise ConsensusError(f"the consensus did not converge: {reason} (primal "
                             f"{log[-1].primal:.3g}, dual {log[-1].dual:.3g})")
    broken = shortfall(result.X[:, :, P], pairs, distance, opening, c)
    if broken:
        raise ConsensusError(f"the consensus plan breaks the margin: {broken}")
    return out


def gaps(points0, pairs, N: int, distance: float, opening=None, c=ConsensusOptions(),
         points_N=None):
    # What every (pair, step) is asked [E, N+1] of the copies and of the plan: d + slack
    # and d. A pair that starts closer (points0 [A, k], the agents at step 0) is asked for
    # the gap it has plus opening[t] (see `solve_consensus`), and of the plan no less than
    # the gap it has until then (opening None: d + slack at once). A pair whose ends
    # (points_N [A, k], where the warm plans end at step N) are closer than d + slack
    # asks its copies, towards the end, for no more than d + 2 tol_primal or the ends'
    # gap, plus opening[N - t] (so that the agents can reach their ends and still keep
    # d).
    pairs = np.asarray(pairs, dtype=int).reshape(-1, 2)
    gap0 = np.linalg.norm(points0[pairs[:, 0]] - points0[pairs[:, 1]], axis=1)[:, None]
    if opening is None:
        ramp = np.full((len(pairs), N + 1), np.inf)
    else:
        opening = np.asarray(opening, dtype=float).reshape(1, N + 1)
        ramp = gap0 + opening
    copies = np.minimum(distance + c.slack, ramp)
    if points_N is not None and opening is not None:
        gapN = np.linalg.norm(points_N[pairs[:, 0]] - points_N[pairs[:, 1]], axis=1)[:, None]
        end = np.maximum(gapN, distance + 2 * c.tol_primal) + opening[:, ::-1]
        copies = np.minimum(copies, end)
    plan = np.where(ramp >= distance + c.slack, distance,
                    np.minimum(gap0, distance) - 2 * c.tol_primal)
    return copies, plan


def shortfall(points, pairs, distance: float, opening=None, c=ConsensusOptions()) -> str:
    """"" when every pair of agents keeps what `gaps` asks of the plan along points [A, T,
    k], else where it first does not, in words (agents numbered from 1)."""
    pairs = np.asarray(pairs, dtype=int).reshape(-1, 2)
    if len(pairs) == 0:
        return ""
    _, plan = gaps(points[:, 0], pairs, points.shape[1] - 1, distance, opening, c)
    gap = np.sqrt(reduce_last((points[pairs[:, 0]] - points[pairs[:, 1]]) ** 2))
    short = gap - plan
    if short.min() >= 0:
        return ""
    i, k = np.unravel_index(np.argmin(short), short.shape)
    return (f"agents {pairs[i, 0] + 1} and {pairs[i, 1] + 1} come {gap[i, k]:.4g} apart at "
            f"step {k}, less than {plan[i, k]:.4g}")


def agent_step(dynamics, costs: AgentCosts, x0, warm: Policy, control_bounds, options):
    """One group's agent step (a task of the executor): its agents' DDP from their plans."""
    return solve_agents(dynamics, costs, x0, warm, control_bounds=control_bounds,
                        options=options)


def min_distance(points, pairs) -> float:
    """The smallest distance between the two agents of any pair: points [A, T, d]."""
    if len(pairs) == 0:
        return math.inf
    pairs = np.asarray(pairs)
    d = np.sqrt(reduce_last((points[pairs[:, 0]] - points[pairs[:, 1]]) ** 2))
    return float(d.min())


def _project(pa, pb, y, d, side, start, free=None, rounds=3):
    # The copies [K, 2, k] of K (pair, step) entries: (pa + y_a, pb + y_b) (pa, pb: [K,
    # k], y: [K, 2, k]) on the half-space (c_a - c_b) . n >= d [K], n the direction from b to a
    # where the agents are apart (more than d / 2) and `side` [K, k] (the direction the
    # copies had) where they are not: the separation constraint linearised about the
    # agents' arrangement, so that the copies never ask two agents to pass through each
    # other, and the projection is convex (a shift of the two along n by half the
    # shortfall each). With `free`, the copies are also kept in the agents' free space,
    # alternating the two projections `rounds` times. Entries at the fixed start (`start`
    # [K]) keep the agents' points.
    d = np.asarray(d, dtype=float).reshape(-1, 1)
    gap = pa - pb
    g = np.sqrt(reduce_last(gap ** 2))[:, None]
    n = np.where(g > 0.5 * d, gap / np.where(g > 1e-12, g, 1.0), side)
    out = np.empty((len(pa), 2, pa.shape[1]))
    np.add(pa, y[:, 0], out=out[:, 0])
    np.add(pb, y[:, 1], out=out[:, 1])
    for _ in range(rounds if free is not None else 1):
        # half the shortfall of (c_a - c_b) . n below d each way along n (in place)
        half = d - reduce_last((out[:, 0] - out[:, 1]) * n)[:, None]
        np.maximum(half, 0.0, out=half)
        half *= 0.5
        half = half * n
        out[:, 0] += half
        out[:, 1] -= half
        if free is not None:
            out = free(out)
    out[start, 0], out[start, 1] = pa[start], pb[start]
    return out


def _first_sides(pa, pb, d):
    """The side each (pair, step) starts with [E, T, k]: where the two points are closer
    than d, the two pass each other with their relative velocity on the left (head-on,
    side by side, not one after the other); elsewhere the direction from b to a."""
    v = pa - pb
    n = np.sqrt(reduce_last(v ** 2))[..., None]
    away, tie = v / np.where(n > 1e-12, n, 1.0), np.eye(v.shape[-1])[0]   # tie: the first axis
    rel = np.gradient(v, axis=1)
    if v.shape[2] == 2:
        left = np.stack([rel[..., 1], -rel[..., 0]], axis=2)
        ln = np.sqrt(reduce_last(left ** 2))[..., None]
        left = np.where(ln > 1e-12, left / np.where(ln > 1e-12, ln, 1.0), tie)
    else:
        left = tie
    return np.where((n < d) | (n <= 1e-12), left, away)


def _sides(copies):
    """The side of each entry: the direction from b's copy to a's, copies [..., 2, k]."""
    v = copies[..., 0, :] - copies[..., 1, :]
    n = np.sqrt(reduce_last(v ** 2))[..., None]
    tie = np.eye(v.shape[-1])[0]         # two copies at one point: the first axis separates
    return np.where(n > 1e-12, v / np.where(n > 1e-12, n, 1.0), tie)


def _near(pa, pb, y, radius):
    """[E, T]: the (pair, step) entries that pull: closer than `radius`, or a dual left."""
    dual = reduce_last(np.abs(y).reshape(*y.shape[:2], -1) > 1e-12, np.logical_or)
    return (np.sqrt(reduce_last((pa - pb) ** 2)) < radius) | dual


def _pull(A, N, P, pairs, copies, y, near, rho, prox):
    """Every agent's pull: weight [A, N+1] and target [A, N+1, k], the weighted mean of its
    copies minus their duals over its near pairs; a pair whose constraint holds (no dual)
    pulls with prox rho only, one that pushes with rho (so that a robot near several
    robots follows the one that needs it to move, not the mean of all)."""
    T, k = N + 1, len(P)
    weight = np.zeros(A * T)
    total = np.zeros((A * T, k))
    e, t = np.nonzero(near)
    for end in (0, 1):
        dual = y[e, t, end]                                      # [K, k]
        w = np.where(reduce_last(np.abs(dual) > 1e-12, np.logical_or), rho, prox * rho)
        row = pairs[e, end] * T + t
        weight += np.bincount(row, w, A * T)
        for j in range(k):
            total[:, j] += np.bincount(row, w * (copies[e, t, end, j] - dual[:, j]), A * T)
    weight, total = weight.reshape(A, T), total.reshape(A, T, k)
    weight[:, 0] = 0.0                     # the start is fixed
    with np.errstate(invalid="ignore", divide="ignore"):
        target = np.where(weight[:, :, None] > 0, total / weight[:, :, None], 0.0)
    return weight, target


def _largest(diff) -> float:
    """The largest norm over the last axis (0 for no entries)."""
    return float(np.sqrt(reduce_last(diff * diff).max())) if diff.size else 0.0


def _joined(parts, A) -> AgentsResult:
    """The groups' results as one, agents in order."""
    cat = np.concatenate
    return AgentsResult(cat([p.X for p in parts]), cat([p.U for p in parts]),
                        cat([p.K for p in parts]), cat([p.k for p in parts]),
                        cat([p.cost for p in parts]), cat([p.iterations for p in parts]),
                        cat([p.converged for p in parts]),
                        [r for p in parts for r in p.reasons],
                        {k: sum(p.timings.get(k, 0.0) for p in parts)
                         for k in ("derivatives", "backward", "rollout", "total")})


# --- robotarium_app/onboard/consensus.py ---
# Several robots planned by consensus (`core_ddp.consensus`): one small DDP per robot (its
# pose, one barrier state on the product of its walls and obstacles), coordinated by ADMM
# on the pairs of robots that can meet, so that the work grows about linearly with the
# number of robots (the joint planner's state grows with the number of pairs).
#
# First every robot is planned alone, all in one batch (`core_ddp.agents.solve_agents`),
# as the joint planner is: a softer terminal cost for the first Gauss-Newton iterations,
# then DDP on the full cost, from the roundabout guess (a common sense of turning keeps
# the robots' paths from meeting head-on), a robot that stalls tried again from standing
# still. Then the consensus keeps every coupled pair fleet.margin apart, the copies of the
# robots' positions kept inside the arena and off the obstacles. The plan is checked
# against every pair's margin on the robots' trajectories before any robot moves.

FREE_SPACE_MARGIN = 0.01     # m: the copies stay this far inside the robots' free space
FINISH_STEPS = 150           # steps (5 s) of the second stage of a crossing
ALONE_ITERATIONS = 10        # DDP iterations of the plans alone after the warm-up (the
                             # consensus's agent steps carry them on)


def plan_consensus(starts, goals, cfg: PlanConfig, arena: Arena, dt: float, N: int,
                   margin: float, executor=in_process, key: str | None = "plan.N",
                   consensus: ConsensusOptions = ConsensusOptions(), stages: int = 2) -> Plan:
    # The consensus `Planner`: M robots from starts [M, 3] to goals [M, 3], kept `margin`
    # apart; executor: where the robots' DDP runs, consensus: its settings (`core_ddp.
    # consensus`). Robots that a crossing leaves short of their goals after N steps get there
    # in a second stage, a consensus of FINISH_STEPS from where the first ends (`stages`: how
    # many at most). key: the setting of N that an error advises to lengthen (None: no
    # advice). Raises ValueError for a bad pose or horizon and PlanError before any motion
    # when a robot's plan or the consensus fails.
    t_start = time.perf_counter()
    starts, goals = checked_poses(starts, goals, cfg, arena, dt, N, key)
    M = len(starts)
    safety = safety_functions(cfg, arena)
    g = BarrierDynamics(WheelUnicycle(dt), safety, goals[0], cfg.barrier, "product")
    z0 = np.stack([g.lift(s, f"start of robot {r + 1}") for r, s in enumerate(starts)])
    zg = np.stack([g.lift(s, f"goal of robot {r + 1}") for r, s in enumerate(goals)])
    limit = cfg.wheel_margin * WHEEL_LIMIT
    bounds = (-limit, limit)
    longer = f", or give a longer {key}" if key else ""
    X, U, K, iterations = _alone(g, costs(cfg, zg, N, cfg.warmup_scale), costs(cfg, zg, N),
                                 z0, zg, bounds, cfg, executor, consensus.group_size, longer)
    speed = cfg.wheel_margin * WHEEL_LIMIT * WHEEL_RADIUS
    pairs = reachable_pairs(starts[:, :2], goals[:, :2], speed, N * dt, margin)
    res, c, tried = _consensus(g, costs(cfg, zg, N), z0, Policy(X, U, K), pairs, margin,
                               bounds, consensus, executor, free_space(cfg, arena),
                               opening(cfg, dt, N))
    if res is None:
        raise PlanError(f"{'; then '.join(tried)}: the robots' paths cross too densely for "
                        f"{N} steps; spread the starts or the goals out{longer}, or plan fewer "
                        f"robots")
    a = res.agents
    Xs = a.X[:, :, :3].transpose(1, 0, 2).reshape(N + 1, 3 * M)
    Us = a.U.transpose(1, 0, 2).reshape(N, 2 * M)
    Ks = np.stack([g.gains_on_x(a.K[r], a.X[r]) for r in range(M)], axis=1)  # [N, M, 2, 3]
    p = Plan(Xs, Us, Ks, float(costs(cfg, zg, N).totals(a.X, a.U).sum()),
             int(iterations + res.iterations * c.inner_iter), True, res.reason, 0.0,
             [float(h) for r in range(M) for h in g.min_h(a.X[r])],
             [f"robot {r + 1}: {s.name}" for r in range(M) for s in safety], "roundabout",
             planner="consensus",
             consensus={"iterations": res.iterations, "pairs": int(len(pairs)),
                        "primal_m": res.log[-1].primal, "dual_m": res.log[-1].dual,
                        "rho": res.log[-1].rho, "agent_step_s": res.timings["agents"],
                        "pair_step_s": res.timings["pairs"], "note": None})
    err, turn = misses(a.X[:, -1], zg)
    late = np.flatnonzero(~reached(err, turn))
    if late.size and stages > 1:             # a crossing that needs longer: a second stage
        try:
            rest = plan_consensus(a.X[:, -1, :3], goals, cfg, arena, dt, FINISH_STEPS, margin,
                                  executor, None, consensus, stages - 1)
        except (PlanError, ValueError) as exc:
            raise PlanError(f"robot {late[0] + 1} ends {err[late[0]] * 100:.1f} cm from its "
                            f"goal after {N} steps, and a second stage of {FINISH_STEPS} "
                            f"steps fails ({exc}){longer.replace(', or', ':', 1)}") from None
        p = _in_turn(p, rest, f"robots {', '.join(str(r + 1) for r in late)} reach their "
                             f"goals in a second stage of {FINISH_STEPS} steps")
    elif late.size:
        r = int(late[0])
        raise PlanError(f"the consensus plan of robot {r + 1} ends {err[r] * 100:.1f} cm and "
                        f"{turn[r]:.3f} rad from its goal (at most {GOAL_POSITION * 100:.0f} "
                        f"cm and {GOAL_HEADING} rad)")
    p.plan_time_s = time.perf_counter() - t_start
    return p


def _in_turn(first: Plan, then: Plan, note: str) -> Plan:
    """The plan `first` followed by `then`, which starts where it ends."""
    c = dict(first.consensus, note=note)
    for k in ("iterations", "agent_step_s", "pair_step_s"):
        c[k] += then.consensus[k]
    return Plan(np.concatenate([first.X, then.X[1:]]), np.concatenate([first.U, then.U]),
                np.concatenate([first.K, then.K]), first.cost + then.cost,
                first.iterations + then.iterations, True, then.reason, 0.0,
                list(np.minimum(first.min_h, then.min_h)), first.safety_names, first.guess,
                planner="consensus", consensus=c)


def _consensus(g, own, z0, warm, pairs, margin, bounds, consensus, executor, free, gap):
    """The consensus, tried once more with twice the DDP iterations a round where it does
    not converge or its plan breaks the margin. Returns (ConsensusResult or None, the
    ConsensusOptions of the last try, what failed)."""
    tried = []
    every = np.stack(np.triu_indices(len(z0), 1), axis=1)      # every pair, coupled or not
    for c in (consensus, replace(consensus, inner_iter=2 * consensus.inner_iter)):
        try:
            res = solve_consensus(g, own, z0, warm, pairs, (0, 1), margin,
                                  control_bounds=bounds,
                                  options=Options(method="ilqr", regularization=REGULARIZATION),
                                  consensus=c, executor=executor, free=free, opening=gap)
        except ConsensusError as exc:
            tried.append(f"{exc} ({c.inner_iter} DDP iterations a round)")
            continue
        broken = shortfall(res.agents.X[:, :, :2], every, margin, gap, c)
        if not broken:
            return res, c, tried
        tried.append(f"the consensus plan does not keep fleet.margin = {margin} m: "
                     f"{broken.replace('agents', 'robots', 1)}")
    return None, c, tried


def opening(cfg: PlanConfig, dt: float, N: int) -> np.ndarray:
    """[N+1]: how far two robots that start too close can have moved apart by each step:
    one robot's top speed, after a quarter turn on the spot at the wheel limit (a robot
    facing across the gap turns before it can open it)."""
    limit = cfg.wheel_margin * WHEEL_LIMIT
    turn = (np.pi / 2) / (2 * WHEEL_RADIUS * limit / AXLE_LENGTH) / dt
    return limit * WHEEL_RADIUS * dt * np.maximum(np.arange(N + 1) - turn, 0.0)


def costs(cfg: PlanConfig, zg, N: int, scale: float = 1.0) -> AgentCosts:
    """Every robot's own cost: weights Q on x - goal, R on the wheel speeds, scale Qf on
    the final x - goal, alpha on its barrier state's distance from the goal's."""
    M, n = zg.shape
    q = np.zeros((M, N + 1, n))
    q[:, :N, :3] = cfg.Q
    q[:, N, :3] = scale * np.asarray(cfg.Qf)
    q[:, :, 3:] = 2.0 * cfg.alpha
    return AgentCosts(q, np.repeat(zg[:, None], N + 1, axis=1), np.diag(cfg.R))


def _alone(g, soft, full, z0, zg, bounds, cfg: PlanConfig, executor, size, longer=""):
    """Every robot planned alone, group by group as the consensus's agent steps: (X, U, K,
    iterations). A robot that has not reached its goal after ALONE_ITERATIONS goes on for
    plan.max_iter from its plan, then from standing still; PlanError naming it if none
    arrives."""
    M, N = soft.shape[0], soft.shape[1]
    U0 = np.zeros((M, N, 2))
    U0[:, :, 0], U0[:, :, 1] = -ROUNDABOUT, ROUNDABOUT
    X, U, K, iterations = _stages(g, soft, full, z0, U0, bounds, cfg, executor, size,
                                  min(cfg.max_iter, ALONE_ITERATIONS))
    for guess in ("its plan", "standing still"):
        late = np.flatnonzero(~reached(*misses(X[:, -1], zg)))
        if late.size == 0:
            break
        start = Policy(X[late], U[late], K[late]) if guess == "its plan" else \
            np.zeros((late.size, N, 2))
        Xb, Ub, Kb, more = _stages(g, None if guess == "its plan" else soft.select(late),
                                   full.select(late), z0[late], start, bounds, cfg, executor,
                                   size, cfg.max_iter)
        X[late], U[late], K[late] = Xb, Ub, Kb
        iterations += more
    err, turn = misses(X[:, -1], zg)
    late = np.flatnonzero(~reached(err, turn))
    if late.size:
        r = int(late[0])
        raise PlanError(f"the plan of robot {r + 1} alone does not reach its goal (final error "
                        f"{err[r] * 100:.1f} cm, {turn[r]:.3f} rad after {iterations} "
                        f"iterations): move its start or goal{longer}")
    return X, U, K, iterations


def _stages(g, soft, full, z0, start, bounds, cfg: PlanConfig, executor, size, count):
    """The planner's two stages from `start` (controls [A, N, 2] or a Policy): Gauss-Newton
    on the softer terminal cost `soft` (None: skipped), then at most `count` DDP iterations;
    each stage one task per group of `size` robots."""
    A = len(z0)
    groups = [np.arange(s, min(s + size, A)) for s in range(0, A, size)]
    X = U = K = None
    iterations = 0
    for cost, (_, method, most) in zip((soft, full), stages(cfg, count)):
        if most == 0 or cost is None:
            continue
        opts = Options(method=method, regularization=REGULARIZATION, max_iter=most)
        warm = start if X is None else Policy(X, U, K)      # controls [A, N, 2] or a Policy
        tasks = [(g, cost.select(grp), z0[grp], Policy(warm.X[grp], warm.U[grp], warm.K[grp])
                  if isinstance(warm, Policy) else warm[grp], bounds, opts) for grp in groups]
        parts = executor(agent_step, tasks)
        X, U, K = (np.concatenate([getattr(p, a) for p in parts]) for a in "XUK")
        iterations += max(int(p.iterations.max()) for p in parts)
    return X, U, K, iterations


def free_space(cfg: PlanConfig, arena: Arena):
    """The projection of points [..., 2] into where a robot's centre may be: inside the
    walls and off the obstacles, each with the robot radius, the clearance and
    FREE_SPACE_MARGIN."""
    wall = ROBOT_RADIUS + cfg.wall_clearance + FREE_SPACE_MARGIN
    discs = [(np.array([x, y]), r + ROBOT_RADIUS + cfg.obstacle_clearance + FREE_SPACE_MARGIN)
             for x, y, r in cfg.obstacles]

    def project(P):
        P = P.copy()
        np.clip(P[..., 0], arena.xmin + wall, arena.xmax - wall, out=P[..., 0])
        np.clip(P[..., 1], arena.ymin + wall, arena.ymax - wall, out=P[..., 1])
        for c, R in discs:            # the points inside a disc onto its circle
            v = P - c
            n = np.hypot(v[..., 0], v[..., 1])
            inside = n < R
            if inside.any():
                P[inside] = c + R * v[inside] / np.where(n[inside] > 1e-12, n[inside],
                                                         1.0)[:, None]
        return P
    return project


# --- robotarium_app/onboard/safety.py ---
# The safety layer between a fleet's planned wheel speeds and its robots: they go out as
# planned unless they would bring two robots, a robot and a wall, or a robot and a floor
# obstacle inside their limits; then the closest wheel speeds that do not, within the wheel
# limit, from a small QP (cvxopt, which the simulator needs). A feed-forward run stays
# feed-forward wherever the layer is idle. Each limit is a distance h >= 0 of the points
# p_i = (x_i, y_i) + d (cos theta_i, sin theta_i) (dp_i/dt = J_i w_i, linear in the wheel
# speeds w) kept by dh/dt >= -GAIN h, the control barrier function of the Robotarium's own
# certificates (rps.utilities.barrier_certificates). It keeps the centres SEPARATION - 2 d
# = 0.15 m apart (the user guide's 15 cm), the 2.1.0 simulator's collision points (0.025 m
# ahead, counted at <= 0.135 m) SEPARATION - 2 (0.025 - d) = 0.14 m apart, and every
# robot's edge inside the arena and off every disc.

PROJECTION = 0.01       # m: d, how far ahead of each robot its point is
SEPARATION = 0.17       # m between two robots' points: centres >= 0.15 m, and a pair at
                        # fleet.margin (0.2 m) never at it whatever the headings (0.19 m)
GAIN = 10.0             # 1/s: h shrinks at GAIN h at most (x 0.033 s = 0.33 < 1 a step), a
                        # broken limit not at all: standing still meets every condition
REACH = 0.45            # m/s: the fastest two points close in (2 x 0.2 m/s, turning); a
                        # condition with GAIN h above it cannot be active: left out
QP_OPTIONS = {"show_progress": False, "abstol": 1e-10, "reltol": 1e-10, "feastol": 1e-10,
              "maxiters": 100}     # per call: rps 2.1.0 sets cvxopt's global ones to 1e-2
WHEELS = np.array([[WHEEL_RADIUS / 2, WHEEL_RADIUS / 2],             # (v, omega) per
                   [-WHEEL_RADIUS / AXLE_LENGTH, WHEEL_RADIUS / AXLE_LENGTH]])  # wheel speeds


class SafetyLayer:
    """The layer of M robots in the arena (planner.Arena) among discs ((x, y, radius), ...).
    steps: how many times it changed the commands; robots [M]: in how many steps each."""

    def __init__(self, M: int, arena, discs=()):
        self.M, self.steps, self.robots = M, 0, np.zeros(M, dtype=int)
        self.walls = [((1.0, 0.0), arena.xmax), ((-1.0, 0.0), -arena.xmin),
                      ((0.0, 1.0), arena.ymax), ((0.0, -1.0), -arena.ymin)]
        self.discs = [(np.array([x, y], dtype=float), r + ROBOT_RADIUS + PROJECTION)
                      for x, y, r in discs]
        self.i, self.j = np.triu_indices(M, 1)

    def summary(self) -> dict:
        """{"steps": n, "robots": [the robots it changed, numbered from 1]}."""
        return {"steps": self.steps, "robots": [int(r) + 1 for r in np.flatnonzero(self.robots)]}

    def filter(self, x, w) -> np.ndarray:
        """The wheel speeds [2 M] to send at the poses x [3 M] for the planned ones w [2 M]."""
        w = np.asarray(w, dtype=float)
        G, h = self.conditions(np.asarray(x, dtype=float).reshape(self.M, 3))
        if np.all(G @ w <= h):
            return w
        safe = self._solve(w, G, h)
        self.steps += 1
        self.robots += np.abs(safe - w).reshape(self.M, 2).max(axis=1) > 1e-9
        return safe

    def conditions(self, poses):
        """G [k, 2 M], h [k]: the conditions -dh/dt = G w <= GAIN h (<= 0 where h < 0)
        that can be active at the poses [M, 3]."""
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        P = poses[:, :2] + PROJECTION * np.stack([c, s], axis=1)
        J = np.stack([np.stack([c, -PROJECTION * s], 1), np.stack([s, PROJECTION * c], 1)], 1)
        J = J @ WHEELS                                   # [M, 2, 2]: dp_i/dt per w_i
        G, h = [], []                                    # only the conditions near now

        def row(gap, *terms):                            # terms: (robot, -dh/dp_robot [2])
            g = np.zeros(2 * self.M)
            for r, a in terms:
                g[2 * r: 2 * r + 2] = a @ J[r]
            G.append(g)
            h.append(max(GAIN * gap, 0.0))
        if self.M > 1:
            e = P[self.i] - P[self.j]
            dist = np.hypot(*e.T)
            for k in np.flatnonzero(GAIN * (dist - SEPARATION) < REACH):
                n = e[k] / max(dist[k], 1e-12)
                row(dist[k] - SEPARATION, (self.i[k], -n), (self.j[k], n))
        edge = ROBOT_RADIUS + PROJECTION
        for a, b in self.walls:
            gaps = b - P @ np.array(a) - edge
            for r in np.flatnonzero(GAIN * gaps < REACH):
                row(gaps[r], (r, np.array(a)))
        for centre, limit in self.discs:
            d = P - centre
            n = np.hypot(*d.T)
            for r in np.flatnonzero(GAIN * (n - limit) < REACH):
                row(n[r] - limit, (r, -d[r] / max(n[r], 1e-12)))
        return np.reshape(G, (len(G), 2 * self.M)), np.array(h)

    def _solve(self, w, G, h) -> np.ndarray:
        """min ||v - w||^2 with G v <= h and |v| <= COMMAND_LIMIT (v = 0 meets them) over the
        robots of the conditions, the others as planned; where cvxopt finds no solution,
        the robots of the conditions stopped."""
        from cvxopt import matrix, solvers
        free = np.repeat(np.abs(G).reshape(len(G), -1, 2).sum(axis=(0, 2)) > 0, 2)
        n, out = int(free.sum()), w.copy()           # only the robots of the conditions
        Gs = np.vstack([G[:, free], np.eye(n), -np.eye(n)])
        hs = np.concatenate([h, np.full(2 * n, COMMAND_LIMIT)])
        try:
            sol = solvers.qp(matrix(2.0 * np.eye(n)), matrix(-2.0 * w[free]), matrix(Gs),
                             matrix(hs), options=QP_OPTIONS)
            out[free] = np.array(sol["x"]).reshape(-1) if sol["status"] == "optimal" else 0.0
        except (ValueError, ArithmeticError):
            out[free] = 0.0
        return out


# --- robotarium_app/onboard/session.py ---
# The experiments on the robots: feed-forward ("ff"), feed-forward + DDP feedback
# ("ffb"), and mode "both" (ff, drive back to the start, ffb) in one session. Each is
# planned from the poses measured at its start (before a robot moves), drawn on the
# floor, run and logged.

# The experiments of each mode, in order: (name, with feedback).
SESSIONS = {"ff": (("ff", False),), "ffb": (("ffb", True),),
            "both": (("ff", False), ("return", True), ("ffb", True))}
LABELS = {"ff": "feed-forward only", "ffb": "feed-forward + feedback",
          "return": "driving back to the start"}


# On the floor, one robot: the planned path blue, dashed, from a green start to a red goal,
# the executed path orange. Several: each robot in its own colour (planned dashed, executed
# solid).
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


@dataclass
class ExperimentLog:
    """One run of M robots side by side (robot r at columns 3 r.. of X and 2 r.. of wheels
    and V): its plan (None for a controller that plans nothing), goals [M, 3], and what was
    executed, the poses measured before each command."""

    name: str
    plan: Plan | None
    goals: np.ndarray
    t: np.ndarray                    # [T] s
    X: np.ndarray                    # [T, 3 M] measured poses
    wheels: np.ndarray               # [T-1, 2 M] commanded wheel speeds
    V: np.ndarray                    # [T-1, 2 M] commanded (v, omega)
    loop_ms: np.ndarray              # [T-1] this code's compute per loop iteration
    errors: dict = field(default_factory=dict)   # the simulator's counts during this run
    prefix: str = "robotarium"       # of the data file: robotarium_<name>.npz
    safety: dict | None = None       # where the safety layer acted: {"steps": n, "robots":
    #                                  [1-based]}; None: no layer (one robot, the peers)

    @property
    def M(self) -> int:
        return self.goals.shape[0]

    def final_errors(self):
        """(position [M] m, heading [M] rad) of every robot from its goal at the end."""
        P = self.X[-1].reshape(-1, 3)
        return (np.hypot(*(P[:, :2] - self.goals[:, :2]).T),
                np.abs(wrap(P[:, 2] - self.goals[:, 2])))

    def tracking_errors(self) -> np.ndarray:
        """[T, M] every robot's distance to its planned position (the plan is needed)."""
        P = self.X.reshape(len(self.X), -1, 3)[:, :, :2]
        return np.linalg.norm(P - self.plan.X.reshape(P.shape[0], -1, 3)[:, :, :2], axis=2)

    @property
    def file_name(self) -> str:
        return f"{self.prefix}_{self.name}.npz"

    def arrays(self) -> dict:
        """What the data file <prefix>_<name>.npz holds: {array name: array}."""
        planned = dict(goals=self.goals) if self.plan is None else dict(
            X_plan=self.plan.X, U_plan_wheels=self.plan.U, V_plan=self.plan.V, K=self.plan.K)
        return dict(t=self.t, X=self.X, wheels=self.wheels, V=self.V, loop_ms=self.loop_ms,
                    **planned)

    def save(self, folder: Path):
        np.savez(Path(folder) / self.file_name, **self.arrays())


def track(robot, plan_: Plan, name: str, feedback: bool, drawing=None, prefix="robotarium",
          layer: SafetyLayer | None = None) -> ExperimentLog:
    """Run one plan on the robots with its policy: u = U_k (ff) or U_k + K_k (x_k - X_k)
    (ffb), wheel-limited, through the safety layer where there is one."""
    N, M = plan_.U.shape[0], plan_.M
    law = plan_.policy if feedback else plan_.policy.open_loop()
    X = np.empty((N + 1, 3 * M))
    wheels = np.empty((N, 2 * M))
    V = np.empty((N, 2 * M))
    loop_ms = np.empty(N)
    before = robot.error_counts()
    dt = robot.time_step
    for k in range(N):
        x = robot.pose()
        t0 = time.perf_counter()
        u = law.action(k, x)
        if layer is not None:
            u = layer.filter(x, u)
        X[k], wheels[k], V[k] = x, u, body_velocities(u)
        if drawing is not None and k % 3 == 0:
            drawing.update(X[: k + 1])
        loop_ms[k] = 1e3 * (time.perf_counter() - t0)
        robot.command(V[k])
        robot.step()
    X[N] = robot.pose()
    after = robot.error_counts()
    log = ExperimentLog(name, plan_, plan_.X[-1].reshape(M, 3), dt * np.arange(N + 1), X,
                        wheels, V, loop_ms, {k: after[k] - before[k] for k in after}, prefix,
                        None if layer is None else layer.summary())
    if drawing is not None:
        drawing.update(X)
    return log


# The planners of the upload by name (`planner.Planner`); "single" is one robot, a fleet of
# one. The comparison's "independent" (`local.independent`) is passed as a function.
PLANNERS: dict[str, Planner] = {"single": plan, "joint": plan, "consensus": plan_consensus}
HOW = {"single": "", "joint": "jointly", "consensus": "by consensus",
       "independent": "each alone"}                 # a planner's name in a sentence


def planner_of(cfg, M: int, inside: bool = False) -> str:
    """The planner of M robots: fleet.planner, or for "auto" the joint one up to
    JOINT_UP_TO robots and consensus beyond (one robot: its own plan, "single"). Robots
    that start inside fleet.margin (`inside`) are planned by consensus, which opens their
    gap first (the joint plan keeps the margin from its first step)."""
    if M == 1:
        return "single"
    choice = cfg.fleet.planner
    if inside:
        return "consensus"
    return choice if choice != "auto" else ("joint" if M <= JOINT_UP_TO else "consensus")


def plan_from_here(robot, goals, cfg, N, say, margin=None, executor=in_process,
                   key="plan.N", planner: Planner | None = None) -> Plan:
    """Plan from the poses measured now to goals [M, 3], the robots kept `margin` apart, by
    `planner` (None: the one of PLANNERS that `planner_of` names); executor: where a
    consensus runs its robots' DDP; key: the setting of N an error names."""
    here = robot.pose().reshape(-1, 3)
    M = len(here)
    i, j, gap = closest_pair(here[:, :2])
    inside = margin is not None and gap is not None and gap < margin
    plan_cfg, notes = fit_clearances(cfg.plan, here, robot.arena)
    for note in notes:
        say(note)
    p = (planner or PLANNERS[planner_of(cfg, M, inside)])(
        here, goals, plan_cfg, robot.arena, robot.time_step, N, margin, executor, key)
    how = p.planner
    if M == 1:
        (x, y, th), (gx, gy, gth) = here[0], np.reshape(goals, 3)
        what = f"from ({x:.3f}, {y:.3f}, {th:.3f}) to ({gx:.3f}, {gy:.3f}, {gth:.3f})"
    elif how == "independent":
        what = f"{M} robots each alone (no margin kept)"
    elif inside:
        d = pair_distance(p.X)
        below = np.flatnonzero(d < margin)
        apart = int(below[-1]) + 1 if below.size else 0      # from here on, the margin
        what = (f"{M} robots by consensus from robots {i + 1} and {j + 1} {gap:.3f} m apart, "
                f"inside the {margin} m margin: separated first, every pair {margin} m apart "
                f"from {apart * robot.time_step:.1f} s on (closest after that "
                f"{d[apart:].min() if apart < len(d) else float('nan'):.3f} m)")
    else:
        what = (f"{M} robots {HOW[how]}, kept {margin} m apart (closest "
                f"{p.min_pair_distance():.3f} m)")
        if how == "consensus":
            c = p.consensus
            what += (f", {c['iterations']} consensus iterations on {c['pairs']} pairs, "
                     f"residuals {c['primal_m'] * 1000:.1f} / {c['dual_m'] * 1000:.1f} mm")
    steps = p.U.shape[0]
    note = (p.consensus or {}).get("note")
    say(f"planned {what} in {p.plan_time_s:.2f} s: {p.iterations} iterations, "
        f"cost {p.cost:.4g}, {steps} steps ({steps * robot.time_step:.1f} s)"
        + ("" if p.guess == "standing still" or how in ("joint", "consensus")
           else f"; from the guess: {p.guess}")
        + (f"; {note}" if note else ""))
    return p


def run_session(robot, cfg, mode="both", folder=None, say=print, executor=in_process) -> dict:
    """Plan and run the experiments of `mode` (cfg: a config with [plan], [fleet] and
    [experiment]); returns {name: ExperimentLog} in run order.

    Each experiment is planned from the pose measured at its start; a plan that fails raises
    PlanError before the robot moves. folder: where each experiment's robotarium_<name>.npz
    is saved as soon as it ends (the testbed run: the working directory), or None (the
    caller writes `log.arrays()`).
    """
    f = fleet(cfg)
    start = robot.pose().reshape(f.M, 3)
    goal, margin = f.goals, f.margin
    prefix = "robotarium" if f.M == 1 else "fleet"
    logs = {}
    drawing = None
    for name, feedback in SESSIONS[mode]:
        target, N = (start, cfg.experiment.return_steps(cfg.plan.N, f.M)) if name == "return" \
            else (goal, cfg.plan.N)
        p = plan_from_here(robot, target, cfg, N, say, margin, executor,
                           "experiment.return_N" if name == "return" else "plan.N")
        label = LABELS[name]
        if drawing is not None:         # the floor shows one experiment at a time
            drawing.remove()
        drawing = FloorDrawing(robot.axes, cfg, p, label)
        layer = None if f.M == 1 else SafetyLayer(f.M, robot.arena, cfg.plan.obstacles)
        say(f"experiment {name} ({label}) starts")
        log = track(robot, p, name, feedback, drawing, prefix, layer)
        position, heading = log.final_errors()
        rms = float(np.sqrt(np.mean(log.tracking_errors() ** 2)))
        acted = "" if log.safety is None else (
            f"; safety layer acted in {log.safety['steps']} of {len(log.wheels)} steps on "
            f"{len(log.safety['robots'])} robots")
        closest = "" if f.M == 1 else f"; closest pair {pair_distance(log.X).min():.3f} m"
        say(f"experiment {name} ends: final error {position.max() * 100:.2f} cm, "
            f"{heading.max():.3f} rad; RMS tracking error {rms * 100:.2f} cm; simulator "
            f"errors {log.errors}{closest}{acted}; loop compute p99 "
            f"{np.percentile(log.loop_ms, 99):.3f} ms")
        if folder is not None:
            log.save(folder)
        logs[name] = log
    return logs


# --- robotarium_app/onboard/testbed.py ---
# The entry point of the uploaded main.py: the experiments on the real testbed, the figure
# shown (the testbed projects it on the arena floor), data files in the working directory,
# the end-of-script call of the API generation at hand also when a plan fails.

def main(settings: dict, module=None) -> int:
    """Run the experiments of `settings` ({"experiment": {...}, "fleet": {...}, "plan": {...}}, the
    SETTINGS block of main.py); returns 0, 1 when a plan failed (robots idle), or 2
    with one line on stderr when a setting is wrong (checked before any robot exists).

    module: the `rps.robotarium` module (default: imported when the robot opens).
    """
    try:
        config = apply(OnboardConfig(), settings, "SETTINGS")
        f = check_settings(config)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if f.warning:
        print(f"warning: {f.warning}", flush=True)
    return run(config, module)


def run(config: OnboardConfig, module=None) -> int:
    """Open the robots at their starts (`fleet.fleet`) and run
    config.experiment.mode ("ff", "ffb" or "both"); returns 0, or 1 when a plan failed
    (the robots did not move)."""
    p, mode, f = config.plan, config.experiment.mode, fleet(config)
    where = (f"start {f.starts[0].tolist()}, goal {f.goals[0].tolist()}" if f.M == 1 else
             f"{f.M} robots planned {HOW[planner_of(config, f.M)]}, kept {f.margin} m apart")
    print(f"DDP unicycle on the Robotarium: mode {mode}, {where}, {p.N} steps "
          f"({p.N * TIME_STEP:.1f} s) per experiment", flush=True)
    robot = open_robotarium(f.starts, show_figure=True, sim_in_real_time=True, module=module)
    code = 0
    try:
        run_session(robot, config, mode, folder=".",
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
