"""Let numpy reuse freed memory instead of faulting in fresh pages (glibc only).

Every solver iteration allocates and frees arrays of a few MB (derivatives
along the horizon). glibc hands out blocks above its mmap threshold as fresh
pages from the kernel and returns them on free, so each iteration pays for
thousands of page faults: about 13 000 per part-1 solve and 65 000 per
part-3 solve on this project's machine (counted with getrusage). Raising the
mmap and trim thresholds keeps freed blocks in the heap for reuse.

The setting is process-wide, so importing core_ddp never changes it (nor
imports this module: the Robotarium upload carries no ctypes): the project's
command-line tools and benchmarks call `tune_allocator()`, and so can any
program that solves many problems.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

M_TRIM_THRESHOLD = -1           # mallopt parameter numbers (glibc malloc.h)
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 32 << 20       # bytes: blocks below this come from the heap (glibc's largest)
TRIM_THRESHOLD = 256 << 20      # bytes: free heap memory kept before returning it to the kernel


def tune_allocator() -> bool:
    """Raise glibc's mmap and trim thresholds; returns whether it applied (False off glibc)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").mallopt
    except (OSError, AttributeError):   # no C library found, or one without mallopt (musl)
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and \
        bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
