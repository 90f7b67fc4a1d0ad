"""Reductions over a short last axis written out slice by slice, in numpy's order (its bits):
numpy reduces an axis of 2 to 7 entries ten times slower ([E, T, 2]: 1.3 ms against 0.09)."""

from __future__ import annotations

import numpy as np


def reduce_last(a: np.ndarray, op=np.add) -> np.ndarray:
    """op.reduce(a, axis=-1) (np.add: the sum; np.logical_or: any): [...] of a [..., k]."""
    if not 0 < a.shape[-1] < 8:          # numpy's own order from 8 entries on
        return op.reduce(a, axis=-1)
    out = a[..., 0].copy()
    for j in range(1, a.shape[-1]):
        op(out, a[..., j], out=out)
    return out
