"""The Q-function of one step as straight-line machine code for one sparsity pattern.

For a model whose [f_x, f_u] has a known pattern of nonzeros (`Dynamics.jacobian_pattern`),
the backward pass's heaviest part, Qz = l_z + J^T V'_x and Qzz = l_zz + J^T V'_xx J with
J = [f_x, f_u] (`_compiled._q_blocks`), is written out as LLVM IR with one multiply-add per
structural nonzero and compiled by numba's own LLVM: no loops, no tests of J's entries, every
intermediate in a register. The sums run in the order of `_q_blocks`, so both give the same
bits (the tests check it). Part 1's quadrotor (62 nonzeros of 192): the Q blocks of 800
steps in 0.30 ms instead of 0.81 ms, a whole backward pass in 0.79 ms instead of 1.30 ms.

Numba's own compiler takes minutes on such a function (its passes grow with the statement
count), so the IR is written here and handed to LLVM, which takes 0.2 s for the quadrotor
and 1.3 s at `Q_KERNEL_MAX_MADS`. The object code is kept beside numba's cache of
this module (`FOLDER`), keyed by the IR and the machine, so a later process loads it in
milliseconds.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import pickle
import tempfile
from pathlib import Path

import numba
import numpy as np

from .options import Q_KERNEL_MAX_MADS

ARGS = ("lx", "lu", "lxx", "lux", "luu", "fx", "fu", "Vx", "Vxx", "Qz", "Qzz")   # addresses
SIGNATURE = numba.types.void(*([numba.uintp] * len(ARGS)))
TYPE = numba.types.FunctionType(SIGNATURE)


@numba.cfunc(SIGNATURE, cache=True)
def _none(lx, lu, lxx, lux, luu, fx, fu, Vx, Vxx, Qz, Qzz):   # pragma: no cover - never run
    """The placeholder the backward pass is given when a model has no kernel."""


class Kernel:
    """A compiled Q-block function, callable from numba by its type and address (numba's
    `__wrapper_address__` protocol); holds its code library alive."""

    def __init__(self, library, address: int, shape=(0, 0)):
        self._library, self.shape = library, shape          # shape: the pattern's [n, p]
        self._numba_type_ = TYPE
        self.__wrapper_address__ = lambda: address


NONE = Kernel(None, _none.address)
_kernels: dict = {}
# Where numba keeps this module's compiled code (its __pycache__, or NUMBA_CACHE_DIR).
FOLDER = Path(getattr(getattr(_none, "_cache", None), "_cache_path", tempfile.gettempdir())) \
    / "q_kernels"


def work(pattern: np.ndarray) -> int:
    """The multiply-adds of one step for pattern [n, p]: nnz n for M = V'_xx J, then nnz
    times J's nonzero columns for J^T M."""
    n, p = pattern.shape
    nnz = int(pattern.sum())
    return nnz * n + nnz * int(pattern.any(axis=0).sum())


def kernel(pattern, folder=None) -> Kernel | None:
    """The kernel of pattern [n, n+m] (bool), compiled once per process and kept in
    `folder` (default: `FOLDER`) for the next; None for no pattern or one past
    `Q_KERNEL_MAX_MADS` (the loops of `_q_blocks` then)."""
    if pattern is None:
        return None
    key = (pattern.shape, pattern.tobytes())
    if key not in _kernels:
        _kernels[key] = _build(pattern, FOLDER if folder is None else folder) \
            if work(pattern) <= Q_KERNEL_MAX_MADS else None
    return _kernels[key]


def ir_text(pattern: np.ndarray, name: str = "q_blocks") -> str:
    """LLVM IR of `void name(i64 addresses of ARGS)`: arrays of doubles, C order, lx [n],
    lu [m], lxx [n, n], lux [m, n], luu [m, m], fx [n, n], fu [n, m], Vx [n], Vxx [n, n]
    -> Qz [p], Qzz [p, p] (both triangles), p = n + m. The sums are those of `_q_blocks`:
    M[i, c] = sum_r J[r, c] V'_xx[r, i] (eq. 6's J^T V'_xx J), then each entry of Qz and Qzz
    from l_z, over r ascending."""
    n, p = pattern.shape
    m = p - n
    lines, loaded, count = [], {}, [0]

    def fresh():
        count[0] += 1
        return f"%t{count[0]}"

    def address(array, index):
        g = fresh()
        lines.append(f"  {g} = getelementptr inbounds double, ptr %{array}.p, i64 {index}")
        return g

    def load(array, index):
        if (array, index) not in loaded:
            g, v = address(array, index), fresh()
            lines.append(f"  {v} = load double, ptr {g}, align 8")
            loaded[array, index] = v
        return loaded[array, index]

    def store(array, index, value):
        lines.append(f"  store double {value}, ptr {address(array, index)}, align 8")

    def op(name, a, b):
        v = fresh()
        lines.append(f"  {v} = {name} double {a}, {b}")
        return v

    def J(r, c):
        return load("fx", r * n + c) if c < n else load("fu", r * m + c - n)

    def l_zz(c, b):
        if c < n:
            return load("lxx", c * n + b) if b < n else load("lux", (b - n) * n + c)
        return load("lux", (c - n) * n + b) if b < n else load("luu", (c - n) * m + b - n)

    for a in ARGS:
        lines.append(f"  %{a}.p = inttoptr i64 %{a} to ptr")
    rows = [np.flatnonzero(pattern[:, c]).tolist() for c in range(p)]
    M = {}
    for c in range(p):
        for i in range(n if rows[c] else 0):
            terms = [op("fmul", J(r, c), load("Vxx", r * n + i)) for r in rows[c]]
            M[i, c] = terms[0]
            for t in terms[1:]:
                M[i, c] = op("fadd", M[i, c], t)
    for c in range(p):
        acc = load("lx", c) if c < n else load("lu", c - n)
        for r in rows[c]:
            acc = op("fadd", acc, op("fmul", J(r, c), load("Vx", r)))
        store("Qz", c, acc)
    for c in range(p):
        for b in range(p):
            acc = l_zz(c, b)
            for r in rows[c] if rows[b] else ():
                acc = op("fadd", acc, op("fmul", J(r, c), M[r, b]))
            store("Qzz", c * p + b, acc)
    return (f"define void @{name}(" + ", ".join(f"i64 %{a}" for a in ARGS) + ") {\nentry:\n"
            + "\n".join(lines) + "\n  ret void\n}\n")


def _build(pattern: np.ndarray, folder) -> Kernel:
    import llvmlite
    import llvmlite.binding as llvm
    from numba.core.compiler_lock import global_compiler_lock
    from numba.core.registry import cpu_target
    text = ir_text(pattern)
    codegen = cpu_target.target_context.codegen()
    stamp = hashlib.sha256(repr((text, codegen.magic_tuple(), numba.__version__,
                                 llvmlite.__version__)).encode())
    path = folder / f"{stamp.hexdigest()[:24]}.pkl"
    with global_compiler_lock:
        library = None
        try:
            library = codegen.unserialize_library(pickle.loads(path.read_bytes()))
        except Exception:   # noqa: BLE001 - missing or damaged: compiled again
            library = codegen.create_library("q_blocks")
            library.enable_object_caching()
            library.add_llvm_module(llvm.parse_assembly(text))
            library.finalize()
            _write(path, pickle.dumps(library.serialize_using_object_code()))
        address = library.get_pointer_to_function("q_blocks")
    return Kernel(library, address, pattern.shape)


def _write(path, data: bytes):
    """Best effort: a cache that cannot be written only costs the compile next time."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError:
        pass
    finally:                # nothing half-written left behind (an error, Ctrl-C)
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
