"""The layers of ARCHITECTURE.md, read from the sources: what each package imports."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROJECT = {"core_ddp", "appkit", "quadrotor", "robotarium_app", "submission", "benchmarks"}
ALLOWED = {                      # ARCHITECTURE.md, "Layers"
    "core_ddp": set(),
    "appkit": {"core_ddp"},
    "quadrotor": {"core_ddp", "appkit"},
    "robotarium_app": {"core_ddp", "appkit"},
    "submission": {"core_ddp", "appkit", "robotarium_app"},
    "benchmarks": {"core_ddp", "appkit", "quadrotor", "robotarium_app"},
}


def imported_packages(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module.split(".")[0])
    return found & PROJECT


def test_each_package_imports_only_the_layers_below_it():
    wrong = []
    for package, allowed in ALLOWED.items():
        for path in sorted((ROOT / package).rglob("*.py")):
            for other in imported_packages(path) - allowed - {package}:
                wrong.append(f"{path.relative_to(ROOT)} imports {other}")
    assert not wrong, wrong
