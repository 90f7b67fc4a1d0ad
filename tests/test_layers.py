"""The layers of ARCHITECTURE.md, read from the sources: what each package imports (at any
depth, relative imports resolved), that no package's modules import each other in a loop,
and that the shared kit names no app."""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROJECT = ("core_ddp", "appkit", "quadrotor", "robotarium_app", "submission", "benchmarks")
ALLOWED = {                      # ARCHITECTURE.md, "Layers": a module prefix -> what it may import
    "core_ddp": (),
    "appkit": ("core_ddp",),
    "quadrotor": ("core_ddp", "appkit"),
    "robotarium_app.onboard": ("core_ddp", "appkit.fields"),     # what runs on the robot
    "robotarium_app": ("core_ddp", "appkit", "robotarium_app.onboard"),
    "submission": ("core_ddp", "appkit", "robotarium_app"),
    "benchmarks": ("core_ddp", "appkit", "quadrotor", "robotarium_app"),
}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path) -> set[str]:
    """Every project module `path` imports, anywhere in the file, as absolute names."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([node.module] if node.module else []))
            found.add(base)
            found |= {f"{base}.{a.name}" for a in node.names
                      if (ROOT / Path(*f"{base}.{a.name}".split("."))).with_suffix(".py").is_file()}
    return {m for m in found if m.split(".")[0] in PROJECT}


def sources():
    for package in PROJECT:
        for path in sorted((ROOT / package).rglob("*.py")):
            if path.name != "main.py" or package != "submission":      # main.py is built
                yield path


def layer(name: str) -> str:
    """The most specific layer of ALLOWED a module belongs to."""
    return max((p for p in ALLOWED if name == p or name.startswith(p + ".")), key=len)


def test_each_layer_imports_only_the_layers_below_it():
    wrong = []
    for path in sources():
        own = layer(module_name(path))
        for other in imports(path):
            if layer(other) == own or other == own:
                continue
            if not any(other == a or other.startswith(a + ".") for a in ALLOWED[own]):
                wrong.append(f"{path.relative_to(ROOT)} imports {other}")
    assert not wrong, wrong


def test_no_package_imports_itself_in_a_loop():
    graph = {module_name(p): imports(p) for p in sources()}
    loops, done = set(), set()

    def visit(node, path):
        for nxt in sorted(graph.get(node, ())):
            if nxt in path:
                cycle = path[path.index(nxt):]
                start = cycle.index(min(cycle))
                loops.add(" -> ".join(cycle[start:] + cycle[:start] + [min(cycle)]))
            elif nxt in graph and nxt not in done:
                visit(nxt, path + [nxt])
        done.add(node)
    for start in sorted(graph):
        visit(start, [start])
    assert not loops, sorted(loops)


def test_the_shared_kit_names_no_app():
    apps = re.compile(r"quadrotor|robotarium|\brps\b|part[123]\b", re.IGNORECASE)
    found = [f"{p.relative_to(ROOT)}:{i}: {line.strip()}"
             for p in sorted((ROOT / "appkit").rglob("*.py"))
             for i, line in enumerate(p.read_text().splitlines(), 1) if apps.search(line)]
    assert not found, found


def test_architecture_names_every_module_of_every_package():
    """Each module of the packages (the files themselves are the oracle) is named, with its
    job, in its package's row of ARCHITECTURE.md's table."""
    rows = {}
    for line in (ROOT / "ARCHITECTURE.md").read_text().splitlines():
        m = re.match(r"\| `([\w.]+)` \| (.*) \|$", line)
        if m:
            rows[m.group(1)] = set(re.findall(r"`(\w+)`", m.group(2)))
    missing = []
    for package in ("core_ddp", "appkit", "quadrotor", "robotarium_app.onboard",
                    "robotarium_app.local", "submission"):
        folder = ROOT / package.replace(".", "/")
        for path in sorted(folder.glob("*.py")):
            if path.stem != "__init__" and path.stem not in rows.get(package, set()) and not (
                    package == "submission" and path.stem in ("main", "__main__")):
                missing.append(f"{package}.{path.stem}")
    assert not missing, f"ARCHITECTURE.md does not name: {', '.join(missing)}"
