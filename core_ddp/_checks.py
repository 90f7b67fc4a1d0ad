"""Input checks shared by the models and the solver: each error names the
argument and what is wrong with it."""

from __future__ import annotations

import functools
import os

import numpy as np


class ModelError(ValueError):
    """A model definition that cannot work (`core_ddp.define`), or generated code that cannot
    be written (`core_ddp.codegen`); the message names the model."""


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
