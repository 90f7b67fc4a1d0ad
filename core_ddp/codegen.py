"""Code generated from a definition: the step, exact first and sparse second derivatives.

`generate(definition, scheme)` returns the `core_ddp.generated.Code` of a model
and scheme, from an in-memory cache, a disk cache, or a new module. Each module
is plain Python and numpy (so the Robotarium upload can carry one) with four
functions for a model `ident`:

* ``{ident}_step(x, u, p, t, out)``: x+ one state at a time (floats; numba
  compiles it for the rollout), NaN where a domain expression is <= 0;
* ``{ident}_f(X, U, P, T)``: x+ batched over rows, numpy;
* ``{ident}_derivatives(X, U, P, T)``: (f_x [B, n, n], f_u [B, n, m], values
  [B, E]), the second derivatives d2 f_i / dz_j dz_k at `hess_index` [E, 3]
  (j <= k, z = (x, u)), numpy;
* ``{ident}_derivatives_loop(X, U, P, T, f_x, f_u, values)``: the same row by
  row into zeroed arrays (numba compiles it).

How: sympy differentiates F of the definition once (Jacobian and sparse
Hessian, with common subexpressions eliminated) and the discretization is
differentiated by the chain rule, stage by stage (forward mode over the sparse
derivative patterns, every intermediate a named temporary): explicit Euler
f = x + dt F(x); semi-implicit Euler (the velocity states first, then the others
with the new velocities); RK4 with its four stages. The second derivatives are
exact (no Gauss-Newton term is dropped); a full symbolic RK4 would be exact too,
but its expressions grow past what sympy differentiates in minutes.

Caches: `CACHE_DIR` (default ~/.cache/core_ddp, or $CORE_DDP_CACHE) holds each
module, named by a hash of the traced expressions and the scheme, so a machine
generates a model once and numba's cache of the compiled kernels sits beside it. Its
`index/` maps a hash of the definition's source (`source_key`: its functions' source
and code objects, the helper functions and plain values they read) to that name, so a
later process finds the module without tracing (no sympy); a definition that reads
something the key cannot see into (a module of one's own, an object) is traced.
`write_module` writes a module into a package instead (the project's own models,
committed, checked for staleness by the tests).
"""

from __future__ import annotations

import copyreg
import hashlib
import importlib.util
import inspect
import os
import re
import sys
import tempfile
import time
import types
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._checks import ModelError
from .generated import GENERATION_SECONDS, Code

GENERATOR_VERSION = "4"
CACHE_DIR = Path(os.environ.get("CORE_DDP_CACHE", Path.home() / ".cache" / "core_ddp"))
RK4_C = (0, 1, 1, 2)      # stage offsets c_s, in halves of dt
RK4_B = (1, 2, 2, 1)      # stage weights w_s, in sixths of dt
_memory: dict[str, object] = {}


# ---- a value with its sparse first and second derivatives with respect to z = (x, u) -----
@dataclass
class _Dual:
    v: object
    d: dict = field(default_factory=dict)       # a -> d v / dz_a
    dd: dict = field(default_factory=dict)      # (a, b), a <= b -> d2 v / dz_a dz_b


def _add(terms: dict, key, value):
    value = terms.get(key, 0) + value
    if value == 0:
        terms.pop(key, None)
    else:
        terms[key] = value


class _Program:
    """Straight-line code: named temporaries in order, then the outputs."""

    def __init__(self, second_order=True):
        import sympy
        self.sympy = sympy
        self.body: list = []          # [(Symbol, expression)]
        self.second_order = second_order
        self._n = 0
        self._named: dict = {}

    def name(self, expr, prefix="_"):
        """A symbol for expr; numbers, symbols and c * symbol stay as they are, and an
        expression named before keeps its name."""
        expr = self.sympy.sympify(expr)
        if expr.is_Number or expr.is_Symbol or (
                expr.is_Mul and len(expr.args) == 2 and expr.args[0].is_Number
                and expr.args[1].is_Symbol):
            return expr
        if expr in self._named:
            return self._named[expr]
        s = self.sympy.Symbol(f"{prefix}{self._n}", real=True)
        self._n += 1
        self.body.append((s, expr))
        self._named[expr] = s
        return s

    def dual(self, v, d=None, dd=None, prefix="_"):
        return _Dual(self.name(v, prefix), {a: self.name(e, prefix) for a, e in (d or {}).items()},
                     {ab: self.name(e, prefix) for ab, e in (dd or {}).items()})

    def affine(self, base: _Dual, terms, prefix):
        """base + sum c * dual over terms [(c, dual)]."""
        v, d, dd = base.v, dict(base.d), dict(base.dd)
        for c, x in terms:
            v = v + c * x.v
            for a, e in x.d.items():
                _add(d, a, c * e)
            for ab, e in x.dd.items():
                _add(dd, ab, c * e)
        return self.dual(v, d, dd, prefix)


@dataclass
class _Template:
    """F of a definition and its derivatives in the definition's own symbols, with common
    subexpressions eliminated: instantiated once per stage."""

    temps: list                 # [(Symbol, expression)]
    F: list                     # [expression] per output
    J: dict                     # (i, l) -> expression, l indexes w = (x, u)
    H: dict                     # (i, l, q), l <= q -> expression
    domain: list
    inputs: list                # the symbols of w, then t


def _template(d, second_order: bool) -> _Template:
    import sympy
    outputs, domain, s = d.trace()
    w = list(s.x) + list(s.u)
    J, H = {}, {}
    for i, e in enumerate(outputs):
        for l_, wl in enumerate(w):
            de = sympy.diff(e, wl)
            if de == 0:
                continue
            J[(i, l_)] = de
            if second_order:
                for q in range(l_, len(w)):
                    dde = sympy.diff(de, w[q])
                    if dde != 0:
                        H[(i, l_, q)] = dde
    exprs = list(outputs) + list(J.values()) + list(H.values()) + list(domain)
    temps, reduced = sympy.cse(exprs, symbols=sympy.numbered_symbols("_c", real=True),
                               optimizations="basic", order="none")
    k = len(outputs)
    F, rest = reduced[:k], reduced[k:]
    Jr = dict(zip(J, rest[: len(J)]))
    Hr = dict(zip(H, rest[len(J): len(J) + len(H)]))
    return _Template(temps, F, Jr, Hr, rest[len(J) + len(H):], w + [s.t])


def _evaluate(prog: _Program, tpl: _Template, w: list, t, rows, stage: str):
    """F[rows] at the duals w = (y, u) and time t: [dual per row], and the domain there."""
    sub = dict(zip(tpl.inputs, [x.v for x in w] + [t]))
    for sym_, e in tpl.temps:
        sub[sym_] = prog.name(e.xreplace(sub), f"_{stage}")
    out = []
    for i in rows:
        v = tpl.F[i].xreplace(sub)
        Ji = {l_: e.xreplace(sub) for (r, l_), e in tpl.J.items() if r == i}
        d = {}
        for l_, e in Ji.items():
            for a, da in w[l_].d.items():
                _add(d, a, e * da)
        dd = {}
        if prog.second_order:
            # d2 F_i / dz_a dz_b = sum_l dw_l/dz_a A_l[b] + sum_l J_il d2 w_l / dz_a dz_b with
            # A_l[b] = sum_q H_ilq dw_q/dz_b (H_i full, symmetric): fewer products than
            # summing H_ilq dw_l/dz_a dw_q/dz_b entry by entry.
            H = {}
            for (r, l_, q), e in tpl.H.items():
                if r == i:
                    e = e.xreplace(sub)
                    H.setdefault(l_, {})[q] = e
                    if l_ != q:
                        H.setdefault(q, {})[l_] = e
            for l_, row in H.items():
                A = {}
                for q, e in row.items():
                    for b, db in w[q].d.items():
                        _add(A, b, e * db)
                A = {b: prog.name(v, f"_{stage}a") for b, v in A.items()}
                for a, da in w[l_].d.items():
                    for b, Ab in A.items():
                        if a <= b:
                            _add(dd, (a, b), da * Ab)
            for l_, e in Ji.items():
                for ab, dda in w[l_].dd.items():
                    _add(dd, ab, e * dda)
        out.append(prog.dual(v, d, dd, f"_{stage}"))
    return out, [e.xreplace(sub) for e in tpl.domain]


def _program(d, scheme: str, velocities=(), second_order=True):
    """(program, f duals [n], domain expressions) of a definition under a scheme."""
    import sympy
    tpl = _template(d, second_order)
    _, _, s = d.trace()
    prog = _Program(second_order)
    n = d.n
    x = [_Dual(xi, {i: sympy.Integer(1)}) for i, xi in enumerate(s.x)]
    u = [_Dual(uj, {n + j: sympy.Integer(1)}) for j, uj in enumerate(s.u)]
    t = s.t
    if scheme in ("discrete", "function"):
        f, domain = _evaluate(prog, tpl, x + u, t, range(len(tpl.F)), "s")
        return prog, f, domain, s
    dt = sympy.Symbol("p_dt", real=True)
    if scheme == "euler":
        k, domain = _evaluate(prog, tpl, x + u, t, range(n), "s")
        f = [prog.affine(x[i], [(dt, k[i])], "_f") for i in range(n)]
    elif scheme == "semi-implicit":
        V = [d.states.index(v) for v in velocities]
        Q = [i for i in range(n) if i not in V]
        k1, domain = _evaluate(prog, tpl, x + u, t, V, "s1")
        y = list(x)
        for idx, i in enumerate(V):
            y[i] = prog.affine(x[i], [(dt, k1[idx])], "_v")
        k2, dom2 = _evaluate(prog, tpl, y + u, t, Q, "s2")
        domain = domain + dom2
        f = list(y)
        for idx, i in enumerate(Q):
            f[i] = prog.affine(x[i], [(dt, k2[idx])], "_f")
    elif scheme == "rk4":
        ks, domain, y = [], [], x
        for stage, c in enumerate(RK4_C):
            if stage:
                y = [prog.affine(x[i], [(c * dt / 2, ks[-1][i])], f"_y{stage}") for i in range(n)]
            k, dom = _evaluate(prog, tpl, y + u, t + c * dt / 2, range(n), f"s{stage + 1}")
            ks.append(k)
            domain += dom
        f = [prog.affine(x[i], [(b * dt / 6, ks[s_][i]) for s_, b in enumerate(RK4_B)], "_f")
             for i in range(n)]
    else:
        raise ModelError(f"unknown scheme {scheme!r}")
    return prog, f, domain, s


# ---- printing --------------------------------------------------------------------------------
def _printers():
    from sympy.printing.numpy import NumPyPrinter
    from sympy.printing.pycode import PythonCodePrinter

    class Scalar(PythonCodePrinter):
        def _print_Pow(self, expr, rational=False):
            if expr.exp.is_Integer and 2 <= int(expr.exp) <= 4:      # x*x is faster than x**2
                return "(" + "*".join([self.parenthesize(expr.base, 100)] * int(expr.exp)) + ")"
            return super()._print_Pow(expr, rational)

        def _print_DiracDelta(self, expr):   # d2|x|/dx2: 0, and undefined (NaN) at 0
            return f"(0.0 if {self._print(expr.args[0])} != 0 else math.nan)"

    class Batched(NumPyPrinter):
        def _module_format(self, fqn, register=True):
            return super()._module_format(fqn, register).replace("numpy.", "np.")

        def _print_DiracDelta(self, expr):
            return f"np.where({self._print(expr.args[0])} != 0, 0.0, np.nan)"

    return Scalar({"standard": "python3"}), Batched({"standard": "python3"})


def _code(prog: _Program, targets, printer, indent) -> tuple[list[str], set]:
    """Lines computing `targets` [(left-hand side, expression)] from the program's body,
    temporaries used once written into their single use; and the input symbols used."""
    want = set()
    for _, e in targets:
        want |= e.free_symbols
    needed = []
    for s, e in reversed(prog.body):
        if s in want:
            needed.append((s, e))
            want |= e.free_symbols
    needed.reverse()
    uses: dict = {}
    for _, e in needed + list(targets):
        for s in e.free_symbols:
            uses[s] = uses.get(s, 0) + e.count(s)
    inline, lines = {}, []
    for s, e in needed:
        e = e.xreplace(inline)
        if uses.get(s, 0) == 1:
            inline[s] = e
        else:
            lines += _wrap(f"{s} = {printer.doprint(e)}", indent)
    for lhs, e in targets:
        lines += _wrap(f"{lhs} = {printer.doprint(e.xreplace(inline))}", indent)
    inputs = set()
    for _, e in needed + list(targets):
        inputs |= {x for x in e.free_symbols if not str(x).startswith("_")}
    return lines, inputs


def _unpack(symbols, used, batched, loop=False) -> list[str]:
    """Lines reading the inputs the code uses: x, u (rows of X, U when batched), p, t."""
    lines = []
    row = "b, " if loop else ":, "
    groups = (("x", "X", symbols.x), ("u", "U", symbols.u), ("p", "P", symbols.p))
    for small, big, syms in groups:
        names = [(str(s), i) for i, s in enumerate(syms) if s in used]
        if not names:
            continue
        if big == "P":
            src = [f"P[{i}]" if (batched or loop) else f"p[{i}]" for _, i in names]
        elif batched or loop:
            src = [f"{big}[{row}{i}]" for _, i in names]
        else:
            src = [f"{small}[{i}]" for _, i in names]
        lines += _assign([n for n, _ in names], src)
    if symbols.t in used:
        lines.append("t = T[b]" if loop else ("t = T" if batched else "t = t"))
    return [ln for ln in lines if ln != "t = t"]


def _assign(names, sources, width=88) -> list[str]:
    """`a, b = x[0], x[1]` lines of at most `width` characters."""
    lines, left, right = [], [], []
    for n, src in zip(names, sources):
        if left and len(", ".join(left + [n])) + len(", ".join(right + [src])) + 3 > width:
            lines.append(f"{', '.join(left)} = {', '.join(right)}")
            left, right = [], []
        left.append(n)
        right.append(src)
    if left:
        lines.append(f"{', '.join(left)} = {', '.join(right)}")
    return lines


def _wrap(line: str, indent: str, width=96) -> list[str]:
    """One `name = expression` broken before + and - (outside parentheses) to fit `width`."""
    if len(indent) + len(line) <= width:
        return [indent + line]
    lhs, _, rhs = line.partition(" = ")
    pieces, depth, cur = [], 0, ""
    for tok in re.findall(r"\*\*|[-+*/(),]|[^-+*/(),]+", rhs):
        if tok in "+-" and depth == 0 and cur.strip():
            pieces.append(cur)
            cur = ""
        depth += tok.count("(") - tok.count(")")
        cur += tok
    pieces.append(cur)
    out, cur = [], f"{lhs} = ("
    for piece in pieces:
        if len(indent) + len(cur) + len(piece) > width and cur.strip() not in (f"{lhs} = (",):
            out.append(indent + cur.rstrip())
            cur = "    " + piece.lstrip()
        else:
            cur += piece
    out.append(indent + cur + ")")
    return out


@dataclass
class _Parts:
    f: list
    guards: list
    jac: list                   # [(i, a, expr)]
    hess: list                  # [(i, a, b, expr)]


def _module_text(d, scheme: str, ident: str, key: str, prog: _Program, parts: _Parts,
                 symbols, time_step: str) -> str:
    scalar, batched = _printers()
    n, m, E, k_out = d.n, d.m, len(parts.hess), len(parts.f)
    what = "x+" if d.kind != "function" else "y"

    def section(header, doc, targets, printer, guard_lines=None, batched_io=False):
        code, used = _code(prog, targets, printer, "    ")
        out = [header, f'    """{doc}"""']
        out += ["    " + ln for ln in _unpack(symbols, used, batched_io)]
        return out + (guard_lines or []) + code

    guard = parts.guards
    lines = [f'"""Generated by core_ddp.codegen from {d.name} ({d.kind}, {scheme}).', "",
             "Do not edit: change the definition and generate again (core_ddp.codegen).",
             f"key: {key}", '"""', "", "import math", "", "import numpy as np", "",
             "from core_ddp.generated import Code", "", ""]
    # the step, one state at a time
    targets = [(f"out[{i}]", e) for i, e in enumerate(parts.f)]
    if guard:
        gtargets = [(f"_g{i}", g) for i, g in enumerate(guard)]
        code, used = _code(prog, gtargets + targets, scalar, "    ")
        split = next(k for k, ln in enumerate(code) if ln.lstrip().startswith("out[")) \
            if targets else len(code)
        lines += [f"def {ident}_step(x, u, p, t, out):",
                  f'    """{what} = f(x, u) of one state ({scheme}); NaN outside the domain."""']
        lines += ["    " + ln for ln in _unpack(symbols, used, False)]
        lines += code[:split]
        lines += _wrap("inside = " + " and ".join(f"_g{i} > 0" for i in range(len(guard))),
                       "    ")
        lines += ["    if not inside:", "        out[:] = math.nan", "        return"]
        lines += code[split:]
    else:
        lines += section(f"def {ident}_step(x, u, p, t, out):",
                         f"{what} = f(x, u) of one state ({scheme}).", targets, scalar)
    lines += ["", ""]
    # f, batched over rows
    targets = [(f"out[:, {i}]", e) for i, e in enumerate(parts.f)]
    gtargets = [(f"_g{i}", g) for i, g in enumerate(guard)]
    code, used = _code(prog, gtargets + targets, batched, "    ")
    lines += [f"def {ident}_f(X, U, P, T):",
              f'    """{what} for the rows of X [B, {n}], U [B, {m}] at times T [B] ({scheme})."""']
    lines += ["    " + ln for ln in _unpack(symbols, used, True)]
    lines.append(f"    out = np.empty((X.shape[0], {k_out}))")
    lines += code
    if guard:
        lines += _wrap("out[" + " | ".join(f"~(_g{i} > 0)" for i in range(len(guard)))
                       + "] = np.nan", "    ")
    lines += ["    return out", "", ""]
    # derivatives, batched
    def target(i, a, row):
        return f"f_x[{row}, {i}, {a}]" if a < n else f"f_u[{row}, {i}, {a - n}]"

    dtargets = [(target(i, a, ":"), e) for i, a, e in parts.jac] + \
        [(f"h[:, {k}]", e) for k, (*_, e) in enumerate(parts.hess)]
    code, used = _code(prog, dtargets, batched, "    ")
    lines += [f"def {ident}_derivatives(X, U, P, T):",
              f'    """(f_x [B, {k_out}, {n}], f_u [B, {k_out}, {m}], second derivatives '
              f'[B, {E}] at',
              f'    {ident.upper()}.hess_index) for the rows of X, U at times T."""']
    lines += ["    " + ln for ln in _unpack(symbols, used, True)]
    lines += ["    B = X.shape[0]",
              f"    f_x, f_u = np.zeros((B, {k_out}, {n})), np.zeros((B, {k_out}, {m}))",
              f"    h = np.empty((B, {E}))"]
    lines += code + ["    return f_x, f_u, h", "", ""]
    # derivatives, row by row (for numba)
    dtargets = [(target(i, a, "b"), e) for i, a, e in parts.jac] + \
        [(f"h[b, {k}]", e) for k, (*_, e) in enumerate(parts.hess)]
    code, used = _code(prog, dtargets, scalar, "        ")
    unpack = _unpack(symbols, used, False, loop=True)
    params = [ln for ln in unpack if ln.split(" = ")[1].startswith("P[")]
    lines += [f"def {ident}_derivatives_loop(X, U, P, T, f_x, f_u, h):",
              f'    """{ident}_derivatives row by row into zeroed f_x, f_u and h."""']
    lines += ["    " + ln for ln in params]
    lines.append("    for b in range(X.shape[0]):")
    lines += ["        " + ln for ln in unpack if ln not in params]
    lines += code or ["        pass"]
    lines += ["", ""]
    # the descriptor
    names = tuple((p.name, p.default.shape) for p in d.params)
    if time_step == "dt":
        names += (("dt", ()),)
    defaults = tuple(float(v) for p in d.params for v in p.default.ravel())
    lines += [f"{ident.upper()} = Code(",
              f"    name={d.name!r}, kind={d.kind!r}, scheme={scheme!r},",
              f"    key={key!r},",
              f"    states={d.states!r},",
              f"    controls={d.controls!r},",
              f"    outputs={d.outputs!r},",
              f"    params={names!r},",
              f"    defaults={defaults!r},",
              f"    timed={d.timed!r}, time_step={time_step!r},",
              "    hess_index=("]
    row = "        "
    for i, a, b, _ in parts.hess:
        item = f"({i}, {a}, {b}), "
        if len(row) + len(item) > 97:
            lines.append(row.rstrip())
            row = "        "
        row += item
    if row.strip():
        lines.append(row.rstrip())
    lines += ["    ),",
              f"    step={ident}_step,",
              f"    f={ident}_f,",
              f"    derivatives={ident}_derivatives,", ")"]
    return "\n".join(lines) + "\n"


# ---- generation and the caches -----------------------------------------------------------------
def ident_of(d, scheme: str) -> str:
    base = re.sub(r"\W+", "_", d.name).strip("_").lower() or "model"
    return f"{base}_{scheme.replace('-', '_')}" if scheme not in ("discrete", "function") else base


def key_of(d, scheme: str, velocities=()) -> str:
    """A hash of what the generated code depends on: the traced expressions, the names,
    the scheme and this generator's version."""
    import sympy
    outputs, domain, s = d.trace()
    parts = [GENERATOR_VERSION, d.kind, scheme, repr(tuple(velocities)), repr(d.states),
             repr(d.controls), repr(d.outputs),
             repr([(p.name, p.default.shape, p.default.tolist()) for p in d.params]),
             repr(d.timed)] + [sympy.srepr(e) for e in outputs + domain]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


# ---- finding a cached module without tracing: a key of the definition's source ---------------
_PLAIN = (int, float, complex, str, bool, type(None))
_STABLE_MODULES = ("math", "cmath", "numpy")   # read through, keyed by name (not hashed)


def _value_text(value, seen):
    """A text standing for a value a definition reads (its repr, a function's source), or
    None when it cannot be written down faithfully (then the definition is traced)."""
    if isinstance(value, _PLAIN):
        return repr(value)
    if isinstance(value, (tuple, list)):
        items = [_value_text(v, seen) for v in value]
        return None if None in items else f"{type(value).__name__}({', '.join(items)})"
    if isinstance(value, np.ndarray) and value.dtype.kind in "biuf":
        return f"array({value.dtype}, {value.shape}, {value.tolist()!r})"
    if type(value).__module__ == "core_ddp.define" and type(value).__name__ == "_Sym":
        return "core_ddp sym"                  # define.py's hash is in the key
    if isinstance(value, types.ModuleType):   # what is read from a module of one's own is
        return f"module {value.__name__}" if value.__name__ in _STABLE_MODULES else None
    if isinstance(value, types.FunctionType):
        if (value.__module__ or "").startswith("core_ddp."):
            return f"core_ddp function {value.__module__}.{value.__qualname__}"
        parts = _function_texts(value, seen)
        return None if parts is None else "\n".join(parts)
    return None


def _function_texts(fn, seen) -> list[str] | None:
    """The source of fn and what it reads: its defaults, closure, and the globals its code
    names (helper functions recursively, by their source); None when any has no text."""
    if fn in seen:
        return []
    seen.add(fn)
    try:
        parts = [inspect.getsource(fn)]
    except (OSError, TypeError):
        return None
    names, stack = set(), [fn.__code__]
    while stack:       # the code's names and bytecode (a file edited since the import has
        code = stack.pop()                # a new source but the old bytecode), nested too
        names |= set(code.co_names)
        parts += [code.co_code.hex(), repr((code.co_names, code.co_varnames,
                                            code.co_freevars, code.co_cellvars))]
        parts += [repr(c) for c in code.co_consts if not isinstance(c, types.CodeType)]
        stack += [c for c in code.co_consts if isinstance(c, types.CodeType)]
    values = [("default", v) for v in fn.__defaults__ or ()]
    values += [(f"default {k}", v) for k, v in sorted((fn.__kwdefaults__ or {}).items())]
    values += [(f"free {n}", c.cell_contents) for n, c in
               zip(fn.__code__.co_freevars, fn.__closure__ or ())]
    values += [(n, fn.__globals__[n]) for n in sorted(names) if n in fn.__globals__]
    for name, value in values:
        text = _value_text(value, seen)
        if text is None:
            return None
        parts.append(f"{name} = {text}")
    return parts


def source_key(d, scheme: str, velocities=()) -> str | None:
    """A hash of the definition's source (its functions and what they read), names,
    parameters, scheme, this generator and sympy's version: the cache entry of a
    definition found without tracing it; None where some part has no source (a
    definition made in an interactive session, a callable object), then it is traced."""
    seen: set = set()
    texts = []
    for fn in (d.fn, d.domain):
        if fn is not None:
            part = _function_texts(fn, seen) if isinstance(fn, types.FunctionType) else None
            if part is None:
                return None
            texts += part
    try:
        from importlib.metadata import version
        sympy_version = version("sympy")
    except Exception:       # noqa: BLE001 - no version: no key, the definition is traced
        return None
    here = Path(__file__).parent
    own = [hashlib.sha256((here / f).read_bytes()).hexdigest() for f in ("define.py",
                                                                          "codegen.py")]
    parts = [GENERATOR_VERSION, sympy_version, *own, d.kind, scheme, repr(tuple(velocities)),
             repr(d.states), repr(d.controls), repr(d.outputs), d.name,
             repr([(p.name, p.default.shape, p.default.tolist()) for p in d.params]), *texts]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


def _indexed(skey: str | None) -> str | None:
    """The traced key a source key was found to have, from the cache's index."""
    if skey is None:
        return None
    try:
        key = (CACHE_DIR / "index" / skey).read_text().strip()
    except (OSError, ValueError):          # missing, unreadable, not text: trace
        return None
    return key if re.fullmatch(r"[0-9a-f]{64}", key) else None


def _index(skey: str | None, key: str):
    """Remember skey -> key (best effort: an index that cannot be written costs a trace)."""
    if skey is None:
        return
    folder = CACHE_DIR / "index"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tmp = folder / f".{skey}.{os.getpid()}.tmp"
        tmp.write_text(key)
        os.replace(tmp, folder / skey)
    except OSError:
        pass


def module_text(d, scheme: str, velocities=(), ident=None) -> str:
    """The text of the generated module of `d` under `scheme`."""
    if scheme == "discrete" and d.kind != "discrete" or \
            scheme == "function" and d.kind != "function" or \
            scheme not in ("discrete", "function") and d.kind != "continuous":
        raise ModelError(f"{d.name} ({d.kind}) cannot be generated as {scheme}")
    ident = ident or ident_of(d, scheme)
    key = key_of(d, scheme, velocities)
    prog, f, domain, symbols = _program(d, scheme, velocities)
    if scheme not in ("discrete", "function"):
        import sympy
        symbols = type(symbols)(symbols.x, symbols.u,
                                symbols.p + (sympy.Symbol("p_dt", real=True),), symbols.t)
    jac = [(i, a, e) for i, fi in enumerate(f) for a, e in sorted(fi.d.items())]
    hess = [(i, a, b, e) for i, fi in enumerate(f) for (a, b), e in sorted(fi.dd.items())]
    parts = _Parts([fi.v for fi in f], domain, jac, hess)
    time_step = "dt" if scheme not in ("discrete", "function") else "1"
    return _module_text(d, scheme, ident, key, prog, parts, symbols, time_step)


def _load(path: Path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def _code_of(module, ident):
    return getattr(module, ident.upper())


def _reduce_code(code: Code):
    """A `Code` pickled as where it lives, for another process (a Dask worker): the module
    of a package by its name, a module generated into the cache with its text (loaded
    there from the same file, or from a copy on another machine)."""
    module = sys.modules[code.step.__module__]
    attr = next(k for k, v in vars(module).items() if v is code)
    if module.__name__.startswith("core_ddp_generated_"):
        return _code_from_text, (module.__name__, attr, module.__file__,
                                 Path(module.__file__).read_text())
    return _code_from_module, (module.__name__, attr)


def _code_from_module(module_name: str, attr: str) -> Code:
    copyreg.pickle(Code, _reduce_code)       # this process may pass it on (worker to worker)
    return getattr(importlib.import_module(module_name), attr)


def _code_from_text(module_name: str, attr: str, path: str, text: str) -> Code:
    """The Code `attr` of the generated module `module_name`: already loaded, or loaded
    from `path` when that file holds `text`, else from a copy of `text` of its own."""
    copyreg.pickle(Code, _reduce_code)       # this process may pass it on (worker to worker)
    module = sys.modules.get(module_name)
    if module is None:
        file = Path(path)
        if not (file.is_file() and file.read_text() == text):
            file = Path(tempfile.mkdtemp(prefix="core_ddp_")) / file.name
            file.write_text(text)
        module = _load(file, module_name)
    return getattr(module, attr)


def generate(d, scheme: str, velocities=(), _again=False):
    """The `Code` of `d` under `scheme` (see the module docstring), generated at most once
    per machine."""
    copyreg.pickle(Code, _reduce_code)       # so that a Dask worker can load what this makes
    ident = ident_of(d, scheme)
    skey = source_key(d, scheme, velocities)
    key = _indexed(skey)                     # found by its source: no tracing
    if key is not None:
        if key in _memory:
            return _memory[key]
        code = _cached_code(CACHE_DIR / f"{ident}_{key[:16]}.py", ident)
        if code is not None and code.key == key and _matches(code, d):
            _memory[key] = code
            return code
    key = key_of(d, scheme, velocities)
    _index(skey, key)
    if key in _memory:
        return _memory[key]
    name = f"{ident}_{key[:16]}"
    path = CACHE_DIR / f"{name}.py"
    if not path.is_file():
        t0 = time.perf_counter()
        text = module_text(d, scheme, velocities, ident)
        GENERATION_SECONDS[key] = time.perf_counter() - t0
        try:
            CACHE_DIR.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
            tmp.write_text(text)
            os.replace(tmp, path)
        except OSError as exc:
            raise ModelError(f"cannot write generated code for {d.name} to {CACHE_DIR} "
                             f"({exc.strerror}); set CORE_DDP_CACHE to a writable folder") \
                from None
    code = _cached_code(path, ident)
    if code is None or code.key != key:   # damaged, or from another version under that name
        if _again:
            raise ModelError(f"the generated code of {d.name} in {path} does not load")
        path.unlink(missing_ok=True)
        return generate(d, scheme, velocities, _again=True)
    _memory[key] = code
    return code


def _cached_code(path: Path, ident: str):
    """The `Code` of a generated module in the cache, or None where the file is missing or
    damaged (empty, cut short, not Python)."""
    if not path.is_file():
        return None
    try:
        return _code_of(_load(path, f"core_ddp_generated_{path.stem}"), ident)
    except Exception:       # noqa: BLE001 - any failure to load it: generate it again
        return None


def _matches(code, d) -> bool:
    """Whether a cached module is of this definition's shape (names and parameters): an
    index entry pointing elsewhere is traced past."""
    return (tuple(code.states) == tuple(d.states) and tuple(code.controls) == tuple(d.controls)
            and [name for name, _ in code.params if name != "dt"] == [p.name for p in d.params])


def write_module(d, scheme: str, path: Path, velocities=(), ident=None) -> bool:
    """Write the generated module of `d` to `path` (in a package); returns whether it
    changed."""
    text = module_text(d, scheme, velocities, ident)
    path = Path(path)
    if path.is_file() and path.read_text() == text:
        return False
    path.write_text(text)
    return True




# ---- committed modules: python -m core_ddp.codegen write|check MODULE ... ----------------------
def registered(module_name: str):
    """[(path, definition, scheme)] of a module's GENERATED = {file: (definition, scheme)}, the
    files beside the module."""
    import importlib
    module = importlib.import_module(module_name)
    folder = Path(module.__file__).parent
    return [(folder / rel, d, scheme) for rel, (d, scheme) in module.GENERATED.items()]


def stale(module_name: str) -> list[str]:
    """The committed generated files of `module_name` that differ from a new generation."""
    return [str(path) for path, d, scheme in registered(module_name)
            if not path.is_file() or path.read_text() != module_text(d, scheme)]


def cli(argv=None) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog="python -m core_ddp.codegen",
                                 description="Write or check the generated code that modules "
                                             "commit (their GENERATED = {file: (definition, "
                                             "scheme)}).")
    ap.add_argument("action", choices=("write", "check"))
    ap.add_argument("modules", nargs="+", help="e.g. robotarium_app.model")
    args = ap.parse_args(argv)
    code = 0
    for name in args.modules:
        for path, d, scheme in registered(name):
            if args.action == "write":
                changed = write_module(d, scheme, path)
                print(f"{'wrote' if changed else 'unchanged'} {path}")
            elif path.is_file() and path.read_text() == module_text(d, scheme):
                print(f"fresh {path}")
            else:
                print(f"stale {path}: run python -m core_ddp.codegen write {name}")
                code = 1
    return code


if __name__ == "__main__":
    sys.exit(cli())
