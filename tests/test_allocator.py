"""tune_allocator against the kernel's own count of minor page faults (Linux only)."""

import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc mallopt")

LOOP = """
import resource, sys
import numpy as np
from core_ddp.allocator import tune_allocator
applied = tune_allocator() if sys.argv[1] == "tuned" else None
f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(100):     # the size of part 1's L: [800, 17, 17]
    a = np.ones((800, 17, 17))
    b = a * 2.0
    del a, b
print(applied, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
"""


def _faults(mode):
    out = subprocess.run([sys.executable, "-c", LOOP, mode], capture_output=True, text=True,
                         check=True).stdout.split()
    return out[0], int(out[1])


def test_tuned_allocator_reuses_freed_blocks():
    applied, tuned = _faults("tuned")
    if applied != "True":
        pytest.skip("this C library has no mallopt")
    _, plain = _faults("plain")   # imports core_ddp too: the import alone changes nothing
    # 200 blocks of 1.85 MB: about 90 000 fresh pages without the tuning
    assert plain > 20_000, f"expected the plain allocator to fault per block, got {plain}"
    assert tuned < plain / 20, (tuned, plain)
