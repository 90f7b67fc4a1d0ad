"""A progress bar with the rate and the time left (tqdm), on stderr, only on a terminal."""

from __future__ import annotations

import sys


def progress(total: int, desc: str, unit: str = "step", enabled: bool = True):
    """A tqdm bar of `total` items (a no-op object when disabled or not on a terminal)."""
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=False,
                disable=(not enabled) or None, dynamic_ncols=True)
