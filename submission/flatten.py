"""Flatten the project's modules that an entry point needs into one plain Python file.

`flatten(entry, root, packages)` follows the imports of the module `entry`
through the project's packages (`packages`, found under `root`) and returns
their code as real source lines, in dependency order, one section per source
module under a header `# --- core_ddp/solver.py ---`:

- imports between the project's modules are removed (the namespace is one);
  `from pkg import name` counts as an import of the submodule that defines
  `name`, so a package's `__init__` is carried only for what it defines itself;
- the other top-level imports are merged into one block (`Flat.imports`), and
  each must name the standard library or one of `allowed` (imports inside
  functions stay where they are, and are checked the same way);
- an optional import (`try: from ._compiled import f / except ImportError:
  f = None`) of a module that needs a package outside `allowed` (numba) takes
  its fallback: the names are None, and every `if` whose test that decides is
  reduced to the branch that runs;
- only what the entry needs goes in: top-level definitions that no kept code
  names, and methods whose name no kept code uses as an attribute (or names
  in getattr, hasattr, setattr or delattr), are left out; so is a module left
  empty, and the default of an abstract base that no object can reach (the
  class is never instantiated, no super() reads the method, and every
  instantiated class that inherits from it overrides it first: the
  finite-difference fallbacks of a base model, say), and pickling hooks
  (`__getstate__`, ...) in a file that never pickles nor copies. A class none
  of whose methods is left keeps the first line of its docstring only;
- module docstrings become comments under the section header, and so do
  docstrings over `MAX_STRING` characters.

Everything is line surgery on the original text, guided by `ast`: comments
and formatting survive. `check(lines)` then refuses a wrong file. Each
refusal is a `BuildError` that names the places (file and line).
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

MAX_STRING = 500          # characters: longer string constants (docstrings) become comments
MAX_LINE = 100            # characters per line of the output
FORBIDDEN_CALLS = ("exec", "eval", "compile", "__import__")
PICKLING_HOOKS = ("__getstate__", "__setstate__", "__reduce__", "__reduce_ex__")
PICKLERS = {"pickle", "copy", "deepcopy", "multiprocessing", "concurrent"}   # who reads them


class BuildError(ValueError):
    """The flattened file would be wrong; the message names the places."""


@dataclass(frozen=True)
class Line:
    """One output line and where it comes from ("core_ddp/solver.py:42", "settings", ...)."""

    text: str
    origin: str


@dataclass
class Flat:
    """The flattened code: `imports` (the merged import block) and `body` (the sections)."""

    imports: list[Line]
    body: list[Line]
    modules: list[str]              # source files carried, in order
    omitted: list[str]              # files in the import closure with nothing the entry needs
    absent: dict[str, str]          # name -> the optional module it would come from (None here)


# ---- modules and their imports -----------------------------------------------------------
@dataclass
class Module:
    name: str                       # dotted: "core_ddp.solver"
    rel: str                        # "core_ddp/solver.py"
    lines: list[str]
    tree: ast.Module
    is_package: bool
    deps: set = field(default_factory=set)        # modules whose definitions this one uses
    top_deps: set = field(default_factory=set)    # ... imported at module level (order matters)
    absent: dict = field(default_factory=dict)    # None names of optional imports -> module


class _Project:
    def __init__(self, root: Path, packages, allowed):
        self.root, self.packages, self.allowed = Path(root), tuple(packages), set(allowed)
        self.modules: dict[str, Module] = {}

    # -- names and files ------------------------------------------------------------------
    def is_project(self, dotted: str) -> bool:
        return dotted.split(".")[0] in self.packages

    def external_ok(self, dotted: str) -> bool:
        top = dotted.split(".")[0]
        return top in self.allowed or top in sys.stdlib_module_names or top == "__future__"

    def path_of(self, dotted: str):
        base = self.root.joinpath(*dotted.split("."))
        if (base / "__init__.py").is_file():
            return base / "__init__.py", True
        if base.with_suffix(".py").is_file():
            return base.with_suffix(".py"), False
        return None, False

    def load(self, dotted: str) -> Module:
        if dotted in self.modules:
            return self.modules[dotted]
        path, is_package = self.path_of(dotted)
        if path is None:
            raise BuildError(f"no module {dotted} under {self.root}")
        text = path.read_text()
        rel = path.relative_to(self.root).as_posix()
        try:
            tree = ast.parse(text, rel)
        except SyntaxError as exc:
            raise BuildError(f"{rel}:{exc.lineno}: {exc.msg}") from None
        mod = Module(dotted, rel, text.splitlines(), tree, is_package)
        self.modules[dotted] = mod
        return mod

    def absolute(self, mod: Module, node: ast.ImportFrom) -> str:
        if node.level == 0:
            return node.module
        parts = mod.name.split(".")
        base = parts if mod.is_package else parts[:-1]
        base = base[: len(base) - (node.level - 1)]
        return ".".join(base + ([node.module] if node.module else []))

    def needs_outside(self, dotted: str, seen=None) -> str | None:
        """The first import outside the allowed set that module `dotted` makes at its top
        level, directly or through the project's modules (None if there is none)."""
        seen = set() if seen is None else seen
        if dotted in seen:
            return None
        seen.add(dotted)
        if not self.is_project(dotted):
            return None if self.external_ok(dotted) else dotted
        mod = self.load(dotted)
        for node in mod.tree.body:
            for target in self._import_targets(mod, node):
                bad = self.needs_outside(target, seen)
                if bad:
                    return bad
        return None

    def _import_targets(self, mod, node):
        if isinstance(node, ast.Import):
            return [a.name for a in node.names]
        if isinstance(node, ast.ImportFrom):
            return [self.absolute(mod, node)]
        return []

    def defining_module(self, dotted: str, name: str, where: str) -> str:
        """The module that defines `name` imported from `dotted` (through package re-exports)."""
        path, _ = self.path_of(f"{dotted}.{name}")
        if path is not None:
            raise BuildError(f"{where}: `from {dotted} import {name}` imports a module object; "
                             f"import the names it defines instead")
        mod = self.load(dotted)
        if not mod.is_package:
            return dotted
        for node in mod.tree.body:
            if isinstance(node, ast.ImportFrom) and any(
                    (a.asname or a.name) == name for a in node.names):
                source = self.absolute(mod, node)
                if self.is_project(source):
                    return self.defining_module(source, name, f"{mod.rel}:{node.lineno}")
        return dotted


# ---- the pieces of one module -------------------------------------------------------------
def _optional_import(node) -> list | None:
    """For `try: <imports> / except ImportError: <names> = None`, the names; else None."""
    if not (isinstance(node, ast.Try) and len(node.handlers) == 1 and not node.orelse
            and not node.finalbody and all(isinstance(s, (ast.Import, ast.ImportFrom))
                                           for s in node.body)):
        return None
    handler = node.handlers[0]
    if not (isinstance(handler.type, ast.Name) and handler.type.id == "ImportError"):
        return None
    names = [a.asname or a.name.split(".")[0] for s in node.body for a in s.names]
    fallback = set()
    for s in handler.body:
        if not (isinstance(s, ast.Assign) and isinstance(s.value, ast.Constant)
                and s.value.value is None and all(isinstance(t, ast.Name) for t in s.targets)):
            return None
        fallback |= {t.id for t in s.targets}
    return names if fallback == set(names) else None


def _is_main_guard(node) -> bool:
    return (isinstance(node, ast.If) and isinstance(node.test, ast.Compare)
            and isinstance(node.test.left, ast.Name) and node.test.left.id == "__name__")


def _bindings(node) -> list[str]:
    """Top-level names a module-level statement binds (imports excluded)."""
    if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
        return [node.name]
    targets = []
    if isinstance(node, ast.Assign):
        targets = node.targets
    elif isinstance(node, (ast.AnnAssign, ast.AugAssign)):
        targets = [node.target]
    elif isinstance(node, (ast.For, ast.With)):
        targets = [node.target] if isinstance(node, ast.For) else \
            [i.optional_vars for i in node.items if i.optional_vars is not None]
    names = []
    for t in targets:
        names += [n.id for n in ast.walk(t) if isinstance(n, ast.Name)]
    return names


def _docstring_node(body):
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
            and isinstance(body[0].value.value, str):
        return body[0]
    return None


def _annotation_nodes(node):
    """The annotation expressions of a function or assignment."""
    if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
        a = node.args
        for arg in a.posonlyargs + a.args + a.kwonlyargs + [a.vararg, a.kwarg]:
            if arg is not None and arg.annotation is not None:
                yield arg.annotation
        if node.returns is not None:
            yield node.returns
    elif isinstance(node, ast.AnnAssign):
        yield node.annotation


@dataclass
class _Refs:
    names: set = field(default_factory=set)
    attrs: set = field(default_factory=set)
    calls: set = field(default_factory=set)        # names called: the classes instantiated
    inherited: set = field(default_factory=set)    # attributes read through super()

    def add(self, node, skip=frozenset()):
        """Every name and attribute `node` refers to (not descending into the node ids
        in `skip`)."""
        stack = [node]
        while stack:
            n = stack.pop()
            if id(n) in skip:
                continue
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for ann in _annotation_nodes(n):
                    self._annotation(ann)
            if isinstance(n, ast.AnnAssign):
                self._annotation(n.annotation)
            if isinstance(n, ast.Name) and not isinstance(n.ctx, ast.Store):
                self.names.add(n.id)
            elif isinstance(n, ast.Attribute):
                self.attrs.add(n.attr)
                if isinstance(n.value, ast.Call) and isinstance(n.value.func, ast.Name) \
                        and n.value.func.id == "super":
                    self.inherited.add(n.attr)
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Name):
                self.calls.add(n.func.id)
                if n.func.id == "object" or n.args and isinstance(n.args[0], ast.Name):
                    self.calls.update(a.id for a in n.args[:1] if isinstance(a, ast.Name))
                self.calls.update(k.value.id for k in n.keywords      # field(default_factory=C)
                                  if k.arg == "default_factory" and isinstance(k.value, ast.Name))
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) \
                    and n.func.id in ("getattr", "hasattr", "setattr", "delattr") \
                    and len(n.args) > 1 and isinstance(n.args[1], ast.Constant) \
                    and isinstance(n.args[1].value, str):
                self.attrs.add(n.args[1].value)          # getattr(obj, "name")
            stack.extend(ast.iter_child_nodes(n))

    def _annotation(self, ann):
        for n in ast.walk(ann):
            if isinstance(n, ast.Constant) and isinstance(n.value, str):
                try:
                    self.add(ast.parse(n.value, mode="eval"))
                except SyntaxError:
                    pass


def _mro(name, units) -> list:
    """The class `name` and its bases defined in the file, depth first (an MRO for the
    single inheritance of the sources)."""
    unit = units.get(name)
    if unit is None or not isinstance(unit[1], ast.ClassDef):
        return []
    bases = [b.id for b in unit[1].bases if isinstance(b, ast.Name)]
    return [unit[1]] + [c for b in bases for c in _mro(b, units)]


def _overridden(cls, method, units, kept_nodes, refs) -> bool:
    """Whether no object can reach cls.method: cls is never instantiated, no super() reads
    the method, and every instantiated class of the file that inherits from cls defines it
    on the way (an abstract base's default that every concrete model overrides)."""
    if method.startswith("__") or cls in refs.calls or method in refs.inherited:
        return False
    for name in refs.calls:
        mro = _mro(name, units)
        if id(mro[0]) in kept_nodes if mro else False:
            owners = [c.name for c in mro if any(
                isinstance(m, (ast.FunctionDef, ast.AsyncFunctionDef)) and m.name == method
                for m in c.body)]
            if owners and owners[0] == cls:
                return False
    return True


def _evaluate(test, none_names) -> bool | None:
    """The value of an `if` test when the names in `none_names` are None, or None if open."""
    if isinstance(test, ast.Name):
        return False if test.id in none_names else None
    if isinstance(test, ast.Compare) and len(test.ops) == 1 and isinstance(test.left, ast.Name) \
            and test.left.id in none_names and isinstance(test.comparators[0], ast.Constant) \
            and test.comparators[0].value is None:
        if isinstance(test.ops[0], ast.Is):
            return True
        if isinstance(test.ops[0], ast.IsNot):
            return False
    if isinstance(test, ast.UnaryOp) and isinstance(test.op, ast.Not):
        value = _evaluate(test.operand, none_names)
        return None if value is None else not value
    if isinstance(test, ast.BoolOp):
        values = [_evaluate(v, none_names) for v in test.values]
        if isinstance(test.op, ast.And):
            return False if False in values else (True if all(values) else None)
        return True if True in values else (False if all(v is False for v in values) else None)
    return None


def _local_names(func) -> set:
    """Names a function binds itself (parameters and assignments)."""
    a = func.args
    names = {arg.arg for arg in a.posonlyargs + a.args + a.kwonlyargs}
    names |= {arg.arg for arg in (a.vararg, a.kwarg) if arg is not None}
    for n in ast.walk(func):
        if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store):
            names.add(n.id)
    return names


class _Edits:
    """Line edits on one module: deletions win over everything, dedents add up."""

    def __init__(self, mod: Module):
        self.mod = mod
        self.deleted: set[int] = set()
        self.dedent: dict[int, int] = defaultdict(int)
        self.replaced: dict[int, list[str]] = {}

    def delete(self, first, last, attached=True):
        """Delete lines first..last (1-based), with the comment lines just above them."""
        self.deleted.update(range(first, last + 1))
        if attached:
            i = first - 1
            while i >= 1 and self.mod.lines[i - 1].strip().startswith("#"):
                self.deleted.add(i)
                i -= 1

    def delete_node(self, node):
        """Delete a statement with its comments: those just above it and those that carry
        on its end-of-line comment below it (indented past it)."""
        first = min([node.lineno] + [d.lineno for d in getattr(node, "decorator_list", [])])
        last, lines = node.end_lineno, self.mod.lines
        while last < len(lines) and lines[last].lstrip().startswith("#") and \
                len(lines[last]) - len(lines[last].lstrip()) > node.col_offset:
            last += 1
        self.delete(first, last)

    def replace(self, first, last, new_lines):
        self.replaced[first] = new_lines
        self.deleted.update(range(first + 1, last + 1))

    def lines(self):
        """[(1-based source line, text)] after the edits."""
        out = []
        for i, text in enumerate(self.mod.lines, start=1):
            if i in self.deleted:
                continue
            for t in self.replaced.get(i, [text]):
                k = self.dedent.get(i, 0)
                if k:
                    if t[:k].strip():
                        raise BuildError(f"{self.mod.rel}:{i}: cannot dedent this line by {k}")
                    t = t[k:]
                out.append((i, t))
        return out


def _comment_lines(text, indent):
    return [indent + ("# " + line if line else "#").rstrip() for line in text.splitlines()]


# ---- the flattener -------------------------------------------------------------------------
class _Flattener:
    def __init__(self, project: _Project, entry: str, reserved, entry_code: str):
        self.p = project
        self.entry = entry
        self.reserved = dict(reserved)      # name -> where (the builder's own code)
        self.entry_code = entry_code
        self.order: list[str] = []
        self.absent: dict[str, str] = {}    # None name -> "optional module (at file:line)"
        self.dead: set[int] = set()         # ids of the nodes folding removed

    # 1. the import closure and the dependency order
    def closure(self):
        seen, stack, visiting = set(), [], set()

        def visit(name):
            if name in seen:
                return
            if name in visiting:
                cycle = " -> ".join(stack[stack.index(name):] + [name])
                raise BuildError(f"import cycle at module level: {cycle}")
            visiting.add(name)
            stack.append(name)
            mod = self.p.load(name)
            self._scan_imports(mod)
            for dep in sorted(mod.top_deps):
                visit(dep)
            visiting.discard(name)
            stack.pop()
            seen.add(name)
            self.order.append(name)
            pending.extend(sorted(mod.deps - mod.top_deps))   # used inside functions only

        pending = [self.entry]
        while pending:                   # the lazily imported modules after the others
            visit(pending.pop(0))

    def _scan_imports(self, mod: Module):
        top_level = {id(n) for n in mod.tree.body}
        for node in ast.walk(mod.tree):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            where = f"{mod.rel}:{node.lineno}"
            if isinstance(node, ast.Import):
                for a in node.names:
                    if self.p.is_project(a.name):
                        raise BuildError(f"{where}: `import {a.name}` binds a module object; "
                                         f"use `from ... import name`")
                continue
            source = self.p.absolute(mod, node)
            if not self.p.is_project(source):
                continue
            for a in node.names:
                if a.asname and a.asname != a.name:
                    raise BuildError(f"{where}: `import {a.name} as {a.asname}`: renaming a "
                                     f"project name does not survive flattening")
        for node in mod.tree.body:
            names = _optional_import(node)
            if names is not None:
                targets = [t for s in node.body for t in self.p._import_targets(mod, s)]
                missing = [self.p.needs_outside(t) for t in targets]
                if all(missing):
                    for n in names:
                        self.absent[n] = f"{targets[0]} (needs {missing[0]}), at " \
                                         f"{mod.rel}:{node.lineno}"
                        mod.absent[n] = targets[0]
                    continue
                raise BuildError(f"{mod.rel}:{node.lineno}: optional import of {targets}, which "
                                 f"the file can carry: import it plainly")
        for node in ast.walk(mod.tree):
            if isinstance(node, ast.ImportFrom) and self.p.is_project(self.p.absolute(mod, node)):
                if any(n is node for t in mod.tree.body if _optional_import(t) is not None
                       for n in t.body):
                    continue
                source = self.p.absolute(mod, node)
                for a in node.names:
                    dep = self.p.defining_module(source, a.name, f"{mod.rel}:{node.lineno}")
                    if dep != mod.name:
                        mod.deps.add(dep)
                        if id(node) in top_level:
                            mod.top_deps.add(dep)

    # 2. one namespace: no name bound twice
    def check_collisions(self):
        places: dict[str, list] = defaultdict(list)
        for name, where in self.reserved.items():
            places[name].append(("reserved", where))
        for dotted in self.order:
            mod = self.p.modules[dotted]
            for node in mod.tree.body:
                where = f"{mod.rel}:{node.lineno}"
                if isinstance(node, (ast.Import, ast.ImportFrom)):
                    if isinstance(node, ast.ImportFrom) and node.module == "__future__":
                        continue
                    for key, bound in self._external_names(mod, node):
                        places[bound].append((key, where))
                    continue
                if _optional_import(node) is not None:
                    for n in _optional_import(node):
                        places[n].append(("None", where))
                    continue
                for n in set(_bindings(node)):
                    places[n].append((f"def {where}", where))
            for func in ast.walk(mod.tree):       # `global x` in a function binds x too
                if isinstance(func, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    for n in ast.walk(func):
                        if isinstance(n, ast.Global):
                            for g in n.names:
                                places[g].append((f"def {mod.rel}", f"{mod.rel}:{n.lineno}"))
        problems = []
        for name, found in places.items():
            keys = {k for k, _ in found}
            by_file = {w.split(":")[0] for _, w in found}
            if len(keys) > 1 and len(by_file) > 1:
                problems.append(f"`{name}` is defined in " + " and in ".join(
                    sorted({w for _, w in found})))
        if problems:
            raise BuildError("two modules define the same top-level name; the flattened "
                             "namespace would keep only one:\n  " + "\n  ".join(problems))

    def _external_names(self, mod, node):
        """[(what is imported, the name it binds)] of an import of something outside."""
        if isinstance(node, ast.Import):
            return [(f"import {a.name}" + (f" as {a.asname}" if a.asname else ""),
                     a.asname or a.name.split(".")[0])
                    for a in node.names if not self.p.is_project(a.name)]
        source = self.p.absolute(mod, node)
        if self.p.is_project(source):
            return []
        return [(f"from {source} import {a.name}", a.asname or a.name) for a in node.names]

    # 3. fold, shake and emit
    def edits(self):
        none_names = set(self.absent)
        edits = {d: _Edits(self.p.modules[d]) for d in self.order}
        for dotted in self.order:
            mod, e = self.p.modules[dotted], edits[dotted]
            self._fold_block(mod, e, mod.tree.body, none_names)
            for node in ast.walk(mod.tree):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    local = none_names - _local_names(node)
                    self._fold_block(mod, e, node.body, local, recurse=True)
                elif isinstance(node, ast.ClassDef):
                    self._fold_block(mod, e, node.body, none_names)
        return edits

    def _fold_block(self, mod, e, body, none_names, recurse=False):
        for node in body:
            if isinstance(node, ast.If):
                value = _evaluate(node.test, none_names)
                if value is not None:
                    self._fold_if(mod, e, node, value)
                    kept = node.body if value else node.orelse
                    self._fold_block(mod, e, kept, none_names, recurse)
                    continue
            if recurse:
                for attr in ("body", "orelse", "finalbody"):
                    if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                        break       # nested definitions are folded on their own
                    self._fold_block(mod, e, getattr(node, attr, []) or [], none_names, True)
                for h in getattr(node, "handlers", []):
                    self._fold_block(mod, e, h.body, none_names, True)

    def _fold_if(self, mod, e, node, value):
        where = f"{mod.rel}:{node.lineno}"
        header_end = node.test.end_lineno
        self.dead.add(id(node.test))
        self.dead.update(id(n) for n in (node.orelse if value else node.body))
        if node.body[0].lineno == header_end:
            raise BuildError(f"{where}: a one-line `if` cannot be folded; split it")
        body_end = node.body[-1].end_lineno
        indent = node.col_offset
        if value:                                    # keep the body
            e.delete(node.lineno, header_end, attached=False)
            shift = node.body[0].col_offset - indent
            for i in range(header_end + 1, body_end + 1):
                e.dedent[i] += shift
            if node.orelse:
                e.delete(body_end + 1, node.end_lineno, attached=False)
            return
        if not node.orelse:                          # nothing runs
            self.dead.add(id(node))
            e.delete_node(node)
            return
        first = node.orelse[0]
        line = mod.lines[first.lineno - 1]
        if isinstance(first, ast.If) and len(node.orelse) == 1 and line.lstrip().startswith("elif"):
            e.delete(node.lineno, first.lineno - 1, attached=False)
            e.replaced[first.lineno] = [line.replace("elif", "if", 1)]
            return
        else_line = next(i for i in range(body_end + 1, first.lineno)
                         if mod.lines[i - 1].strip().startswith("else"))
        if first.lineno == else_line:
            raise BuildError(f"{where}: a one-line `else` cannot be folded; split it")
        e.delete(node.lineno, else_line, attached=False)
        shift = first.col_offset - indent
        for i in range(else_line + 1, node.end_lineno + 1):
            e.dedent[i] += shift

    def shake(self):
        """Which definitions the entry needs: ({module: kept top-level nodes}, kept methods)."""
        units = {}            # name -> (module, node)
        roots = []            # (module, node) always kept
        for dotted in self.order:
            mod = self.p.modules[dotted]
            for node in mod.tree.body:
                if self._dropped(mod, node) or id(node) in self.dead:
                    continue
                names = _bindings(node)
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef,
                                     ast.Assign, ast.AnnAssign)) and names:
                    for n in names:
                        units[n] = (dotted, node)
                else:
                    roots.append((dotted, node))
        refs = _Refs()
        refs.add(ast.parse(self.entry_code))
        kept_nodes, kept_methods = set(), set()

        def keep(node, skip=()):
            kept_nodes.add(id(node))
            refs.add(node, self.dead | {id(n) for n in skip})

        for _, node in roots:
            keep(node)
        changed = True
        while changed:
            changed = False
            for name, (dotted, node) in units.items():
                if id(node) in kept_nodes or name not in refs.names:
                    continue
                if isinstance(node, ast.ClassDef):
                    methods = [m for m in node.body
                               if isinstance(m, (ast.FunctionDef, ast.AsyncFunctionDef))]
                    keep(node, skip=methods)
                else:
                    keep(node)
                changed = True
            for dotted, node in set((d, n) for d, n in units.values()):
                if not isinstance(node, ast.ClassDef) or id(node) not in kept_nodes:
                    continue
                for m in node.body:
                    if isinstance(m, (ast.FunctionDef, ast.AsyncFunctionDef)) \
                            and id(m) not in kept_methods and (
                                m.name.startswith("__") or m.name in refs.attrs) \
                            and not (m.name in PICKLING_HOOKS and not refs.names & PICKLERS) \
                            and not _overridden(node.name, m.name, units, kept_nodes, refs):
                        kept_methods.add(id(m))
                        refs.add(m, self.dead)
                        changed = True
        used = sorted(refs.names & set(self.absent))
        if used:
            raise BuildError("kept code still uses names that are None in the file: " + "; ".join(
                f"{n} (from the optional import of {self.absent[n]})" for n in used))
        self.refs = refs
        return kept_nodes, kept_methods

    def _dropped(self, mod, node) -> bool:
        """Statements that never go into the file as they are."""
        return (isinstance(node, (ast.Import, ast.ImportFrom)) or _optional_import(node) is not None
                or _is_main_guard(node) or node is _docstring_node(mod.tree.body))

    def emit(self, edits, kept_nodes, kept_methods) -> Flat:
        body, carried, omitted = [], [], []
        imports = defaultdict(dict)     # module -> {(name, asname, bound): where}; "" for import x
        for dotted in self.order:
            mod, e = self.p.modules[dotted], edits[dotted]
            kept_any = False
            for node in mod.tree.body:
                if isinstance(node, (ast.Import, ast.ImportFrom)):
                    self._hoist(mod, node, imports)
                    e.delete_node(node)
                elif self._dropped(mod, node):
                    e.delete_node(node)
                elif id(node) not in kept_nodes:
                    e.delete_node(node)
                else:
                    kept_any = True
                    if isinstance(node, ast.ClassDef):
                        self._shake_class(mod, e, node, kept_methods)
            for node in ast.walk(mod.tree):          # project imports inside functions
                if isinstance(node, ast.ImportFrom) and node not in mod.tree.body \
                        and self.p.is_project(self.p.absolute(mod, node)):
                    e.delete_node(node)
            self._long_docstrings(mod, e)
            if not kept_any:
                omitted.append(mod.rel)
                continue
            carried.append(mod.rel)
            if body:
                body += [Line("", ""), Line("", "")]
            body += self._section(mod, e)
        return Flat(self._import_block(imports), body, carried, omitted, dict(self.absent))

    def _shake_class(self, mod, e, node, kept_methods):
        left = [s for s in node.body if not isinstance(s, (ast.FunctionDef, ast.AsyncFunctionDef))
                or id(s) in kept_methods]
        for s in node.body:
            if s not in left:
                e.delete_node(s)
        doc = _docstring_node(node.body)
        methods = [s for s in node.body if isinstance(s, (ast.FunctionDef, ast.AsyncFunctionDef))]
        if doc is not None and methods and not any(id(m) in kept_methods for m in methods):
            # an interface none of whose methods is here: its docstring's first line only
            first = ast.get_docstring(node).splitlines()[0]
            e.replace(doc.lineno, doc.end_lineno, [" " * doc.col_offset + f'"""{first}"""'])
            doc.value.value = first
        if not left:
            first = node.body[0]
            e.replace(first.lineno, first.lineno, [" " * first.col_offset + "pass"])
            e.deleted.discard(first.lineno)

    def _long_docstrings(self, mod, e):
        for node in ast.walk(mod.tree):
            if isinstance(node, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
                doc = _docstring_node(node.body)
                if doc is not None and len(doc.value.value) > MAX_STRING:
                    text = _comment_lines(ast.get_docstring(node), " " * doc.col_offset)
                    if all(st.lineno in e.deleted for st in node.body if st is not doc):
                        text.append(" " * doc.col_offset + "pass")
                    e.replace(doc.lineno, doc.end_lineno, text)

    def _section(self, mod, e) -> list[Line]:
        out = [Line(f"# --- {mod.rel} ---", f"{mod.rel}")]
        doc = ast.get_docstring(mod.tree)
        if doc:
            out += [Line(t, f"{mod.rel}:1") for t in _comment_lines(doc, "")]
        out.append(Line("", mod.rel))
        for i, text in _normalise_blank_lines(e.lines()):
            out.append(Line(text, f"{mod.rel}:{i}"))
        while out and not out[-1].text.strip():
            out.pop()
        return out

    def _hoist(self, mod, node, imports):
        if isinstance(node, ast.ImportFrom) and node.module == "__future__":
            return
        where = f"{mod.rel}:{node.lineno}"
        for key, bound in self._external_names(mod, node):
            if key.startswith("import "):
                name, _, asname = key[len("import "):].partition(" as ")
                imports[name].setdefault(("", asname or None, bound), where)
            else:
                source, _, name = key[len("from "):].partition(" import ")
                alias = next(a.asname for a in node.names if a.name == name)
                imports[source].setdefault((name, alias, bound), where)

    def _import_block(self, imports) -> list[Line]:
        used = self.refs.names
        groups = {True: [], False: []}          # standard library?
        for source in sorted(imports):
            entries = {(n, a): w for (n, a, bound), w in imports[source].items() if bound in used}
            if not entries:
                continue
            std = source.split(".")[0] in sys.stdlib_module_names
            plain = sorted((a, w) for (n, a), w in entries.items() if n == "")
            names = sorted((n, a) for (n, a) in entries if n != "")
            for a, w in plain:
                groups[std].append((0, source, f"import {source}" + (f" as {a}" if a else ""), w))
            if names:
                text = ", ".join(n + (f" as {a}" if a else "") for n, a in names)
                w = min(entries[k] for k in names)
                groups[std].append((1, source, f"from {source} import {text}", w))
        out = []
        for std in (True, False):
            if groups[std]:
                out += [Line(t, w) for _, _, t, w in sorted(groups[std])] + [Line("", "")]
        return out


def _normalise_blank_lines(lines):
    """No blank line at the start, at most 2 in a row before top-level code, 1 elsewhere."""
    out, blanks = [], []
    for i, text in lines:
        if not text.strip():
            blanks.append((i, ""))
            continue
        if out:
            out += blanks[: 2 if not text.startswith((" ", "\t")) else 1]
        blanks = []
        out.append((i, text))
    return out


# What the upload may import besides the standard library: what the testbed's Python has
# (the Robotarium simulator and what it needs: cvxopt for its certificates' QPs).
ALLOWED = ("numpy", "scipy", "matplotlib", "rps", "cvxopt")


def flatten(entry: str, root: Path, packages, *, allowed=ALLOWED,
            reserved=None, entry_code: str = "") -> Flat:
    """The code module `entry` needs from `packages` (under `root`), flattened.

    reserved: {name: where} names the caller binds itself (its settings, say);
    entry_code: the caller's own code after the sections (its references count).
    """
    f = _Flattener(_Project(root, packages, allowed), entry, reserved or {}, entry_code)
    f.closure()
    f.check_collisions()
    edits = f.edits()
    kept_nodes, kept_methods = f.shake()
    return f.emit(edits, kept_nodes, kept_methods)


# ---- checks on the output --------------------------------------------------------------------
def check(lines: list[Line], allowed=ALLOWED):
    """Refuse a wrong file: syntax, undefined names and the other pyflakes rules (ruff F),
    lines over MAX_LINE, exec / eval / compile / import hooks, long strings, imports
    outside the standard library and `allowed`. BuildError naming the lines."""
    text = "\n".join(line.text for line in lines) + "\n"

    def place(lineno):
        return f"main.py:{lineno} ({lines[lineno - 1].origin})" if 0 < lineno <= len(lines) \
            else f"main.py:{lineno}"

    try:
        tree = compile(text, "main.py", "exec", ast.PyCF_ONLY_AST)
        compile(tree, "main.py", "exec")
    except SyntaxError as exc:
        raise BuildError(f"{place(exc.lineno or 0)}: {exc.msg}") from None
    problems = [f"{place(i)}: {len(line.text)} characters (at most {MAX_LINE})"
                for i, line in enumerate(lines, start=1) if len(line.text) > MAX_LINE]
    for node in ast.walk(tree):
        where = place(getattr(node, "lineno", 0))
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                and node.func.id in FORBIDDEN_CALLS:
            problems.append(f"{where}: calls {node.func.id}()")
        if isinstance(node, ast.Attribute) and node.attr in ("meta_path", "path_hooks"):
            problems.append(f"{where}: touches sys.{node.attr}")
        if isinstance(node, ast.Constant) and isinstance(node.value, str) \
                and len(node.value) > MAX_STRING:
            problems.append(f"{where}: a string of {len(node.value)} characters")
        modules = []
        if isinstance(node, ast.Import):
            modules = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            modules = [node.module or ""]
        for m in modules:
            top = m.split(".")[0]
            if top == "importlib" or not (top in allowed or top in sys.stdlib_module_names):
                problems.append(f"{where}: imports {m}")
    problems += [f"{place(lineno)}: {message}" for lineno, message in _pyflakes(text)]
    if problems:
        raise BuildError("the flattened file is wrong:\n  " + "\n  ".join(problems))


def _pyflakes(text) -> list[tuple[int, str]]:
    """ruff's pyflakes rules (F) on `text`: [(line, message)]."""
    try:
        proc = subprocess.run([sys.executable, "-m", "ruff", "check", "--isolated", "--select",
                               "F", "--no-cache", "--output-format", "concise",
                               "--stdin-filename", "main.py", "-"],
                              input=text, capture_output=True, text=True, timeout=120)
    except FileNotFoundError:  # pragma: no cover - no interpreter
        raise BuildError("cannot run ruff") from None
    if proc.returncode not in (0, 1) or "No module named ruff" in proc.stderr:
        raise BuildError("the build checks its output with ruff, which is not installed "
                         "(pip install ruff; `make test` installs it): " + proc.stderr.strip())
    found = []
    for line in proc.stdout.splitlines():
        m = re.match(r".*?main\.py:(\d+):\d+: (.*)", line)
        if m:
            found.append((int(m.group(1)), m.group(2)))
    return found
