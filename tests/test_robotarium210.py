"""The upload and the app's adapter on Robotarium 2.1.0, the simulator the testbed runs
(../shared/robotarium-2.1.0), each in a child process with that folder ahead of the
registry's release on the path, sim_in_real_time off. The oracles are the simulator's:
its initializer (the constructor returns only once the robots are at their starts), its
own error counts, its end-of-script call and the axes it projects on the floor. Skipped,
saying why, where the folder is absent."""

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from robotarium_app.onboard.model import ROBOT_RADIUS, TIME_STEP

ROOT = Path(__file__).resolve().parents[1]
RPS_210 = ROOT.parent / "shared" / "robotarium-2.1.0"
MAIN = (ROOT / "submission" / "main.py").read_text()
TESTBED_LIMIT_S = 15 * 60          # the user guide: an experiment may take up to 15 minutes
SEPARATION = 0.15                  # m between robot centres, the user guide asks

pytestmark = pytest.mark.skipif(
    not (RPS_210 / "rps" / "robotarium.py").is_file(),
    reason=f"the testbed's simulator (Robotarium 2.1.0) is not at {RPS_210}")

# Runs main.py as the testbed would, on 2.1.0 (seeded: the chargers are drawn with
# `random`, the deadlock waypoints with numpy), and keeps what the simulator saw at its
# end-of-script call: its step count, its own error counts, the floor's lines and texts.
RUNNER = '''
import json, random, runpy, sys
sys.path.insert(0, sys.argv[1])
sys.path.insert(0, ".")
import numpy as np
random.seed(int(sys.argv[2]))
np.random.seed(int(sys.argv[2]))
import rps.robotarium
assert rps.robotarium.__file__.startswith(sys.argv[1]), rps.robotarium.__file__
Real = rps.robotarium.Robotarium


class Robotarium(Real):
    def __init__(self, **kwargs):
        print("ROBOTARIUM OBJECT CREATED", flush=True)
        super().__init__(**dict(kwargs, sim_in_real_time=False))
        self.initialized_after = self._iteration

    def debug(self):
        super().debug()
        ax = self._axes_handle
        json.dump({"steps": self._iteration, "initialized_after": self.initialized_after,
                   "errors": self._errors, "texts": [t.get_text() for t in ax.texts],
                   "lines": [l.get_xydata().tolist() for l in ax.lines]},
                  open("floor.json", "w"))
        self._fig.savefig("floor.png", dpi=60)


rps.robotarium.Robotarium = Robotarium
runpy.run_path("main.py", run_name="__main__")
'''


def run_main(folder: Path, text: str, seed=0, timeout=900):
    (folder / "main.py").write_text(text)
    (folder / "runner.py").write_text(RUNNER)
    return subprocess.run([sys.executable, "-I", "runner.py", str(RPS_210), str(seed)],
                          cwd=folder, capture_output=True, text=True, timeout=timeout,
                          env={"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin"})


def edited(text, old, new):
    assert text.count(old) == 1, old
    return text.replace(old, new)


def time_on_the_testbed(out: str, steps: int) -> float:
    """The testbed's time of a run: its steps at TIME_STEP, and the planning between them
    (the robots wait while the next experiment is planned)."""
    planning = sum(float(s) for s in re.findall(r"^planned .* in ([\d.]+) s:", out, re.M))
    return steps * TIME_STEP + planning


def check_run(proc, folder: Path, prefix: str, M: int) -> dict:
    """What every run of the upload on 2.1.0 must show; returns the floor's record."""
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    out = proc.stdout
    assert "Your simulation took approximately" in out        # debug() was called
    assert "Your script will run on the Robotarium!" in out
    floor = json.loads((folder / "floor.json").read_text())
    assert floor["errors"] == {}                               # the simulator's own counts
    assert floor["texts"] == ["feed-forward + feedback"]       # one label: the last one's
    assert time_on_the_testbed(out, floor["steps"]) < TESTBED_LIMIT_S
    drawn = [np.array(line) for line in floor["lines"] if len(line) > 1]
    for name in ("ff", "return", "ffb"):
        with np.load(folder / f"{prefix}_{name}.npz") as z:
            X, X_plan = z["X"], z["X_plan"]
        P = X.reshape(len(X), M, 3)[:, :, :2]
        for r in range(M):                       # the plan drawn, and off the obstacle
            plan = X_plan[:, 3 * r: 3 * r + 2]
            if name == "ffb":
                assert any(d.shape == plan.shape and np.allclose(d, plan) for d in drawn), r
            assert (np.hypot(*P[:, r].T) - 0.25 - ROBOT_RADIUS).min() > 0, (name, r)
        if M > 1:                                # every pair 15 cm apart at every step
            i, j = np.triu_indices(M, 1)
            assert np.linalg.norm(P[:, i] - P[:, j], axis=2).min() >= SEPARATION, name
    return floor


def test_one_robot_runs_mode_both_with_zero_errors(tmp_path):
    proc = run_main(tmp_path, MAIN)
    floor = check_run(proc, tmp_path, "robotarium", 1)
    assert floor["initialized_after"] * TIME_STEP < 100


def test_twenty_robots_run_mode_both_by_consensus_with_zero_errors(tmp_path):
    # lean: 400 steps (13.2 s) per experiment, which the default layout's crossing needs,
    # where the settings say 600 (docs/robotarium.md has the default's runs on 2.1.0)
    text = edited(MAIN, '"robots": 1, ', '"robots": 20,')
    text = edited(edited(text, '"N": 600, ', '"N": 400, '), '"return_N": 500, ', '"return_N": 400,')
    proc = run_main(tmp_path, text, seed=1)
    floor = check_run(proc, tmp_path, "fleet", 20)
    assert "20 robots planned by consensus" in proc.stdout
    assert floor["initialized_after"] * TIME_STEP < 100     # the default layout arrives


def test_starts_the_initializer_cannot_reach_stop_the_file_before_a_robot_exists(tmp_path):
    text = edited(MAIN, '"robots": 1, ', '"robots": 2,')
    text = edited(text, '"starts": [], ', '"starts": [[0.0, 0.5, 0.0], [0.3, 0.5, 3.1416]],')
    text = edited(text, '"goals": [], ', '"goals": [[0.0, -0.5, 0.0], [0.3, -0.5, 3.1416]],')
    proc = run_main(tmp_path, text, timeout=120)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert proc.stderr.startswith("error: fleet.starts[0] and fleet.starts[1]: the points "
                                  "0.05 m ahead of the two robots are 0.200 m apart"), proc.stderr
    assert proc.stderr.count("\n") == 1
    assert "ROBOTARIUM OBJECT CREATED" not in proc.stdout


# Two robots driven into each other and a third out of the arena at a speed over the
# wheel limit, through the adapter of the app and the one of the upload.
COLLIDE = '''
import json, random, runpy, sys
sys.path.insert(0, sys.argv[1])
import numpy as np
random.seed(0)
np.random.seed(0)
import rps.robotarium as module
assert module.__file__.startswith(sys.argv[1]), module.__file__
if sys.argv[2] == "upload":
    open_robotarium = runpy.run_path("main.py", run_name="upload")["open_robotarium"]
else:
    from robotarium_app.onboard.adapter import open_robotarium
robot = open_robotarium(np.array([[-0.3, 0.0, 0.0], [0.3, 0.0, np.pi], [1.3, 0.6, 0.0]]),
                        show_figure=False, module=module)
for _ in range(120):
    robot.pose()
    robot.command([0.1, 0.0, 0.1, 0.0, 0.25, 0.0])
    robot.step()
print(json.dumps({"ours": robot.error_counts(), "theirs": robot.r._errors}))
'''


@pytest.mark.parametrize("adapter", ["app", "upload"])
def test_the_error_counts_see_a_collision_the_robots_cause(tmp_path, adapter):
    (tmp_path / "main.py").write_text(MAIN)
    (tmp_path / "collide.py").write_text(COLLIDE)
    proc = subprocess.run([sys.executable, "collide.py", str(RPS_210), adapter], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300,
                          env={"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin",
                               "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr[-3000:]
    counts = json.loads(proc.stdout.strip().splitlines()[-1])
    theirs = counts["theirs"]
    assert theirs["robots_too_close"] > 0 and theirs["robots_outside_boundaries"] > 0
    assert theirs["exceeded_actuator_limits"] == 120
    assert counts["ours"] == {"boundary": theirs["robots_outside_boundaries"],
                              "collision": theirs["robots_too_close"],
                              "actuator": theirs["exceeded_actuator_limits"]}
