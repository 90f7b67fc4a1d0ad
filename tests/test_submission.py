"""The single-file upload: plain code, fresh, editable, and it runs alone against the
installed simulator (the registry's 2020 release) with zero simulator errors (the
simulator's own counts and output); on 2.1.0, the testbed's: tests/test_robotarium210.py."""

import ast
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from submission.build import build

ROOT = Path(__file__).resolve().parents[1]
MAIN = (ROOT / "submission" / "main.py").read_text()
ALLOWED = {"numpy", "scipy", "matplotlib", "rps", "cvxopt"} | set(sys.stdlib_module_names)

RUNNER = '''
import runpy, sys

class RefuseProjectPackages:
    """main.py must not import the project's packages from disk."""
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("core_ddp", "robotarium_app", "quadrotor", "submission", "tests"):
            raise ImportError(f"main.py tried to import {name} from outside itself")
        return None

sys.meta_path.insert(0, RefuseProjectPackages())
sys.path.insert(0, ".")             # the script's folder, as `python main.py` has it
import rps.robotarium
_Robotarium = rps.robotarium.Robotarium
def robotarium(*args, **kwargs):   # says when the robot object (which moves robots) is made
    print("ROBOTARIUM OBJECT CREATED", flush=True)
    return _Robotarium(*args, **kwargs)
rps.robotarium.Robotarium = robotarium
runpy.run_path("main.py", run_name="__main__")
'''


def run_main(folder, text, timeout=300):
    (folder / "main.py").write_text(text)
    (folder / "runner.py").write_text(RUNNER)
    return subprocess.run([sys.executable, "-I", "runner.py"], cwd=folder, capture_output=True,
                          text=True, env={"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin"},
                          timeout=timeout)


def edited(text, old, new):
    assert text.count(old) == 1, old
    return text.replace(old, new)


def test_committed_main_py_is_the_default_build():
    assert MAIN == build("both"), \
        "submission/main.py is stale: run `python -m submission` and commit it"


def test_main_py_is_plain_code():
    tree = ast.parse(MAIN)
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            assert node.func.id not in ("exec", "eval", "compile", "__import__"), node.lineno
        if isinstance(node, ast.Attribute):
            assert node.attr != "meta_path", node.lineno
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            assert len(node.value) <= 500, node.lineno
        if isinstance(node, (ast.Name, ast.Attribute)):    # no numba path is carried
            assert "numba" not in getattr(node, "id", getattr(node, "attr", "")), node.lineno
        if isinstance(node, ast.Import):
            imported |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, node.lineno
            imported.add(node.module.split(".")[0])
    assert imported <= ALLOWED, imported - ALLOWED
    assert "importlib" not in imported
    for rel in ("core_ddp/solver.py", "core_ddp/backward.py", "robotarium_app/onboard/planner.py",
                "robotarium_app/onboard/testbed.py"):
        assert f"# --- {rel} ---" in MAIN
    assert max(len(line) for line in MAIN.splitlines()) <= 100
    # about 2,950 lines before the consensus planner of several robots (core_ddp.agents and
    # .consensus, onboard/consensus.py: some 1,300 lines) came into the upload
    assert len(MAIN.splitlines()) < 4500
    # The first screen after the docstring is the settings block.
    body = tree.body
    assert isinstance(body[0], ast.Expr) and isinstance(body[1], ast.ImportFrom)
    assert isinstance(body[2], ast.Assign) and body[2].targets[0].id == "SETTINGS"
    assert body[2].lineno < 60


def test_the_contents_point_at_every_section_and_the_banner_at_the_sources():
    lines = MAIN.splitlines()
    banner = next(i for i, t in enumerate(lines) if t.startswith("# ---- generated code"))
    settings = next(i for i, t in enumerate(lines) if t.startswith("SETTINGS = {"))
    assert settings < banner < 70
    rows = [t for t in lines[banner:banner + 40] if re.match(r"#\s+\d+  ", t)]
    sections = [t for t in lines if t.startswith("# --- ") and t.endswith(" ---")]
    assert len(rows) == len(sections) + 1                     # and the imports
    for row in rows[1:]:
        number, where = re.match(r"#\s+(\d+)  (\S+(?: \S+)?)\s{2,}", row).groups()
        header = lines[int(number) - 1]
        assert header.startswith("# --- ") and header.rstrip(" -").endswith(where), row
    assert lines[int(rows[0].split()[1]) - 1].startswith("import ")


def test_main_py_carries_no_local_only_code():
    for local in ("DisturbanceConfig", "ReportConfig", "summary.json", "TOML", "--set",
                  "robotarium_app/local", "plan_alone", "appkit/settings.py",
                  "appkit/document.py", "sympy"):
        assert local not in MAIN, local


def test_main_py_passes_py_compile_and_pyflakes(tmp_path):
    (tmp_path / "main.py").write_text(MAIN)
    subprocess.run([sys.executable, "-m", "py_compile", str(tmp_path / "main.py")], check=True)
    proc = subprocess.run([sys.executable, "-m", "ruff", "check", "--isolated", "--no-cache",
                           "--select", "F", str(tmp_path / "main.py")],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout


def test_main_py_runs_alone_against_the_simulator(tmp_path):
    proc = run_main(tmp_path, MAIN)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    out = proc.stdout
    for line in ("experiment ff (feed-forward only) starts", "experiment ff ends",
                 "experiment return", "experiment ffb ends", "planned from",
                 "No errors in your simulation!"):
        assert line in out, line
    assert "carrying on without a figure" in out    # 2020 release under matplotlib >= 3.8
    assert "Traceback" not in proc.stderr
    with np.load(tmp_path / "robotarium_ffb.npz") as z:
        goal = z["X_plan"][-1]
        assert np.hypot(*(z["X"][-1, :2] - goal[:2])) < 0.05
    for name in ("ff", "return", "ffb"):
        assert (tmp_path / f"robotarium_{name}.npz").exists()


def test_an_edited_settings_block_runs_another_experiment(tmp_path):
    text = edited(MAIN, '"mode": "both",', '"mode": "ffb",')
    text = edited(text, '"goal": [1.1, 0.55, 0.0],', '"goal": [1.2, -0.5, 1.0],')
    text = edited(text, '"obstacles": [[0.0, 0.0, 0.25]],', '"obstacles": [[0.0, -0.55, 0.2]],')
    proc = run_main(tmp_path, text)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "No errors in your simulation!" in proc.stdout
    assert "experiment ff " not in proc.stdout and not (tmp_path / "robotarium_ff.npz").exists()
    with np.load(tmp_path / "robotarium_ffb.npz") as z:
        X, X_plan = z["X"], z["X_plan"]
    assert np.hypot(X[-1, 0] - 1.2, X[-1, 1] + 0.5) < 0.05           # the new goal
    # The new obstacle (grown by the robot radius, 0.055 m) was avoided by the plan and the run.
    for path in (X, X_plan):
        assert np.min(np.hypot(path[:, 0], path[:, 1] + 0.55)) > 0.2 + 0.055


@pytest.mark.parametrize("old, new, message", [
    ('"goal": [1.1, 0.55, 0.0],', '"goal": [1.9, 0.0, 0.0],',
     "error: plan.goal (1.900, 0.000) is not safe: right wall"),
    ('"start": [-1.2, -0.6, 0.0],', '"start": [float("nan"), -0.6, 0.0],',
     "error: plan.start must hold finite numbers, got [nan, -0.6, 0.0]"),
    ('"obstacles": [[0.0, 0.0, 0.25]],', '"obstacles": [[0.0, 0.0, -0.25]],',
     "error: plan.obstacles must be a list of [x, y, radius] with radius > 0"),
    ('"N": 600,', '"N": 60,', "error: plan.N = 60 (2.0 s) is too short"),
    ('"return_N": 500,', '"return_N": 10,', "error: experiment.return_N = 10 (0.3 s) is too short"),
])
def test_a_bad_setting_stops_the_file_before_the_robot_moves(tmp_path, old, new, message):
    proc = run_main(tmp_path, edited(MAIN, old, new), timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert proc.stderr.startswith(message) and proc.stderr.count("\n") == 1, proc.stderr
    assert "ROBOTARIUM OBJECT CREATED" not in proc.stdout
    assert not list(tmp_path.glob("robotarium_*.npz"))


def test_cli_builds_other_modes(tmp_path):
    out = tmp_path / "m.py"
    proc = subprocess.run([sys.executable, "-m", "submission", "--mode", "ffb", "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert '"mode": "ffb",' in out.read_text()
    assert out.read_text() == build("ffb")


def _fleet_main(robots, mode="ffb"):
    return edited(edited(MAIN, '"mode": "both",', f'"mode": "{mode}",'),
                  '"robots": 1,', f'"robots": {robots},')


def test_the_settings_block_runs_a_fleet(tmp_path):
    proc = run_main(tmp_path, _fleet_main(4))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "No errors in your simulation!" in proc.stdout
    assert "4 robots planned jointly" in proc.stdout
    with np.load(tmp_path / "fleet_ffb.npz") as z:
        X, X_plan = z["X"].reshape(-1, 4, 3), z["X_plan"].reshape(-1, 4, 3)
    assert np.hypot(*(X[-1, :, :2] - X_plan[-1, :, :2]).T).max() < 0.05
    i, j = np.triu_indices(4, 1)
    assert np.linalg.norm(X_plan[:, i, :2] - X_plan[:, j, :2], axis=2).min() > 0.2


def test_a_fleet_with_two_identical_goals_stops_before_the_robots_move(tmp_path):
    text = edited(_fleet_main(2), '"goals": [],', '"goals": [[1.0, 0.5, 0.0], [1.0, 0.5, 0.0]],')
    text = edited(text, '"starts": [],', '"starts": [[-1.0, -0.5, 0.0], [-1.0, 0.5, 0.0]],')
    proc = run_main(tmp_path, text, timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert proc.stderr.startswith("error: fleet.goals[0] and fleet.goals[1] are the same "
                                  "position"), proc.stderr
    assert "ROBOTARIUM OBJECT CREATED" not in proc.stdout
