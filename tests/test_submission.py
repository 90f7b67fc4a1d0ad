"""The single-file upload: fresh, self-contained, and it runs to completion
against the installed simulator with zero simulator errors."""

import subprocess
import sys
from pathlib import Path

import numpy as np

from submission.build import build

ROOT = Path(__file__).resolve().parents[1]

RUNNER = '''
import runpy, sys

class RefuseProjectPackages:
    """main.py must not import the project's packages from disk."""
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("core_ddp", "robotarium_app", "quadrotor", "submission", "tests"):
            raise ImportError(f"main.py tried to import {name} from outside itself")
        return None

sys.meta_path.insert(0, RefuseProjectPackages())
runpy.run_path("main.py", run_name="__main__")
'''


def test_committed_main_py_is_the_default_build():
    committed = (ROOT / "submission" / "main.py").read_text()
    assert committed == build("both"), \
        "submission/main.py is stale: run `python -m submission` and commit it"


def test_main_py_imports_only_the_allowed_libraries():
    import ast
    tree = ast.parse(build("both"))
    allowed = {"importlib", "sys", "numpy", "scipy", "matplotlib", "rps", "math", "time",
               "dataclasses", "pathlib", "__future__", "tomllib", "tomli", "typing"}
    sources = [tree] + [ast.parse(v.value) for node in ast.walk(tree) if isinstance(node, ast.Dict)
                        for v in node.values if isinstance(v, ast.Constant)
                        and isinstance(v.value, str) and "\n" in v.value]
    assert len(sources) > 10
    for t in sources:
        for node in ast.walk(t):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module]
            else:
                continue
            for name in names:
                root = name.split(".")[0]
                assert root in allowed or root in ("core_ddp", "robotarium_app"), name


def test_main_py_runs_alone_against_the_simulator(tmp_path):
    (tmp_path / "main.py").write_text((ROOT / "submission" / "main.py").read_text())
    (tmp_path / "runner.py").write_text(RUNNER)
    proc = subprocess.run([sys.executable, "-I", "runner.py"], cwd=tmp_path, capture_output=True,
                          text=True, env={"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin"},
                          timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    out = proc.stdout
    for line in ("experiment ff (feed-forward only) starts", "experiment ff ends",
                 "experiment return", "experiment ffb ends", "planned from",
                 "No errors in your simulation!"):
        assert line in out, line
    assert "carrying on without a figure" in out    # 2020 release under matplotlib >= 3.8
    with np.load(tmp_path / "robotarium_ffb.npz") as z:
        goal = z["X_plan"][-1]
        assert np.hypot(*(z["X"][-1, :2] - goal[:2])) < 0.05
    for name in ("ff", "return", "ffb"):
        assert (tmp_path / f"robotarium_{name}.npz").exists()


def test_cli_builds_other_modes(tmp_path):
    out = tmp_path / "m.py"
    proc = subprocess.run([sys.executable, "-m", "submission", "--mode", "ffb", "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert 'MODE = "ffb"' in out.read_text()
