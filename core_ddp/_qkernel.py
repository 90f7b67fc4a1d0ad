"""The Q-function of one step as straight-line machine code for one sparsity pattern.

For a model whose [f_x, f_u] has a known pattern of nonzeros (`Dynamics.jacobian_pattern`),
the backward pass's heaviest part, Qz = l_z + J^T V'_x and Qzz = l_zz + J^T V'_xx J with
J = [f_x, f_u] (`_compiled._q_blocks`), is written out as LLVM IR with one multiply-add per
structural nonzero and compiled by numba's own LLVM: no loops, no tests of J's entries, every
intermediate in a register. The sums run in the order of `_q_blocks`, so both give the same
bits (the tests check it), but for the sign of a zero and where V' is infinite (the loops
skip J's entries that are exactly zero, the kernel multiplies them). Both sum Qzz's upper
triangle only and mirror it (a fifth off the pass). Part 1's quadrotor (62 nonzeros of
192): a Gauss-Newton backward pass of 800 steps in 0.70 ms against the loops' 1.21 ms.

Numba's own compiler takes minutes on such a function (its passes grow with the statement
count), so the IR is written here and handed to LLVM, which takes 0.2 s for the quadrotor
and about 1.5 s at most (`Q_KERNEL_MAX_WORK`). The object code is kept beside numba's cache of
this module (`FOLDER`), keyed by the IR and the machine, so a later process loads it in
milliseconds.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import pickle
import signal
import tempfile
import threading
import warnings
from pathlib import Path

import numba
import numpy as np
from llvmlite.binding import llvm_version_info

from .options import Q_KERNEL_MAX_WORK

ARGS = ("lx", "lu", "lxx", "lux", "luu", "fx", "fu", "Vx", "Vxx", "Qz", "Qzz")   # addresses
# LLVM's pointer type: opaque from LLVM 16 (typed pointers were removed in 17), typed before
PTR = "ptr" if llvm_version_info[0] >= 16 else "double*"
SIGNATURE = numba.types.void(*([numba.uintp] * len(ARGS)))


@numba.cfunc(SIGNATURE, cache=True)
def _none(lx, lu, lxx, lux, luu, fx, fu, Vx, Vxx, Qz, Qzz):   # pragma: no cover - never run
    """The placeholder the backward pass is given when a model has no kernel."""


class Kernel:
    """A compiled Q-block function of SIGNATURE at `address`, which the backward pass calls
    (`core_ddp._compiled._call_q`); holds its code library alive."""

    def __init__(self, library, address: int, pattern=None):
        self._library, self.pattern, self.address = library, pattern, address
        self.shape = (0, 0) if pattern is None else pattern.shape    # the pattern's [n, p]

    def __reduce__(self):
        """Pickled (or copied) as its pattern: the process that loads it finds its own."""
        return (kernel, (self.pattern,)) if self.pattern is not None else (_no_kernel, ())


def _no_kernel() -> Kernel:
    return NONE


NONE = Kernel(None, _none.address)
_kernels: dict = {}     # (shape, bytes) of a pattern -> its kernel; id -> (pattern, kernel)
# Where numba keeps this module's compiled code (its __pycache__, or NUMBA_CACHE_DIR).
FOLDER = Path(getattr(getattr(_none, "_cache", None), "_cache_path", tempfile.gettempdir())) \
    / "q_kernels"


def work(pattern: np.ndarray) -> int:
    """The size of the kernel of pattern [n, p], in units of about 0.1 ms of LLVM's time:
    the multiply-adds of one step (nnz n for M = V'_xx J, then nnz times J's nonzero
    columns for J^T M), and 6 for each of the p^2 entries of Qzz it loads and writes
    (measured: 40 states and 30 controls with J = 0 take 3 s, as long as 30 000 MADs)."""
    n, p = pattern.shape
    nnz = int(pattern.sum())
    return nnz * n + nnz * int(pattern.any(axis=0).sum()) + 6 * p * p


def kernel(pattern, folder=None) -> Kernel | None:
    """The kernel of pattern [n, n+m] (bool), compiled once per process and kept in
    `folder` (default: `FOLDER`) for the next; None for no pattern, one whose `work` is
    past `Q_KERNEL_MAX_WORK`, or a kernel that cannot be built (an LLVM that refuses the IR,
    a numba whose internals moved: one `KernelFallback` warning; the loops of `_q_blocks`
    then)."""
    if pattern is None:
        return None
    seen = _kernels.get(id(pattern))     # the same pattern object as before: no tobytes
    if seen is not None and seen[0] is pattern:
        return seen[1]
    key = (pattern.shape, pattern.tobytes())
    if key not in _kernels:
        _kernels[key] = _built(pattern, FOLDER if folder is None else folder) \
            if work(pattern) <= Q_KERNEL_MAX_WORK else None
    if len(_kernels) < 256:              # (a model that makes a new pattern per call)
        _kernels[id(pattern)] = (pattern, _kernels[key])
    return _kernels[key]


class KernelFallback(RuntimeWarning):
    """The Q-block kernel could not be built or loaded: the compiled loops serve instead."""


def _built(pattern, folder) -> Kernel | None:
    """`_build`, or None with one warning when anything in it fails: it reaches into numba's
    and llvmlite's internals (`cpu_target`, `create_library`, `unserialize_library`), which
    a release may move; the loops of `_q_blocks` give the same result."""
    try:
        return _build(pattern, folder)
    except KeyboardInterrupt:
        raise
    except Exception as exc:   # noqa: BLE001 - any failure: the loops, said once
        first = (str(exc).strip().splitlines() or [""])[0]
        warnings.warn(f"core_ddp: the compiled Q-block kernel is not available "
                      f"({type(exc).__name__}: {first}); the backward pass runs its compiled "
                      f"loops (numba {numba.__version__})", KernelFallback, stacklevel=2)
        return None


def ir_text(pattern: np.ndarray, name: str = "q_blocks") -> str:
    """LLVM IR of `void name(i64 addresses of ARGS)`: arrays of doubles, C order, lx [n],
    lu [m], lxx [n, n], lux [m, n], luu [m, m], fx [n, n], fu [n, m], Vx [n], Vxx [n, n]
    -> Qz [p], Qzz [p, p] (both triangles), p = n + m. The sums are those of `_q_blocks`:
    M[i, c] = sum_r J[r, c] V'_xx[r, i] (eq. 6's J^T V'_xx J), then each entry of Qz and of
    Qzz's upper triangle (the lower is its mirror) from l_z, over r ascending."""
    n, p = pattern.shape
    m = p - n
    lines, loaded, count = [], {}, [0]

    def fresh():
        count[0] += 1
        return f"%t{count[0]}"

    def address(array, index):
        g = fresh()
        lines.append(f"  {g} = getelementptr inbounds double, {PTR} %{array}.p, i64 {index}")
        return g

    def load(array, index):
        if (array, index) not in loaded:
            g, v = address(array, index), fresh()
            lines.append(f"  {v} = load double, {PTR} {g}, align 8")
            loaded[array, index] = v
        return loaded[array, index]

    def store(array, index, value):
        lines.append(f"  store double {value}, {PTR} {address(array, index)}, align 8")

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
        lines.append(f"  %{a}.p = inttoptr i64 %{a} to {PTR}")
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
    for c in range(p):          # the upper triangle, mirrored (Qzz is symmetric)
        for b in range(c, p):
            acc = l_zz(c, b)
            for r in rows[c] if rows[b] else ():
                acc = op("fadd", acc, op("fmul", J(r, c), M[r, b]))
            store("Qzz", c * p + b, acc)
            if b != c:
                store("Qzz", b * p + c, acc)
    return (f"define void @{name}(" + ", ".join(f"i64 %{a}" for a in ARGS) + ") {\nentry:\n"
            + "\n".join(lines) + "\n  ret void\n}\n")


def _build(pattern: np.ndarray, folder) -> Kernel | None:
    """The kernel of `pattern` from `folder`, or compiled (and written there); None when
    this LLVM refuses the IR."""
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
        try:
            library = codegen.unserialize_library(pickle.loads(path.read_bytes()))
        except Exception:   # noqa: BLE001 - missing or damaged: compiled again below
            library = None
        if library is None:
            try:
                with _signals_held():
                    library = codegen.create_library("q_blocks")
                    library.enable_object_caching()
                    library.add_llvm_module(llvm.parse_assembly(text))
                    library.finalize()
                    data = pickle.dumps(library.serialize_using_object_code())
            except RuntimeError as exc:        # an LLVM that reads the IR otherwise
                raise RuntimeError(f"LLVM refused the IR: {exc}") from None
            _write(path, data)
        address = library.get_pointer_to_function("q_blocks")
    return Kernel(library, address, pattern.copy())


@contextlib.contextmanager
def _signals_held():
    """Ctrl-C and SIGTERM recorded while LLVM compiles and handed to their own handlers
    after: llvmlite's object-cache callback would swallow the KeyboardInterrupt and fail
    in its place. (Only the main thread can set handlers; elsewhere nothing changes.)"""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    arrived = []
    held = {sig: signal.signal(sig, lambda sig, frame: arrived.append((sig, frame)))
            for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in held.items():
            signal.signal(sig, handler)
        for sig, frame in arrived[:1]:
            if callable(held[sig]):
                held[sig](sig, frame)
            elif held[sig] == signal.SIG_DFL:
                signal.raise_signal(sig)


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
