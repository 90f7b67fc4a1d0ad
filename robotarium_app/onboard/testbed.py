"""The entry point of the uploaded main.py: the experiments on the real testbed, the figure
shown (the testbed projects it on the arena floor), data files in the working directory,
the end-of-script call of the API generation at hand also when a plan fails.
"""

from __future__ import annotations

import sys

from appkit.fields import apply

from .adapter import open_robotarium
from .config import OnboardConfig
from .fleet import fleet
from .model import TIME_STEP
from .planner import PlanError, check_settings
from .session import HOW, planner_of, run_session


def main(settings: dict, module=None) -> int:
    """Run the experiments of `settings` ({"experiment": {...}, "fleet": {...}, "plan": {...}}, the
    SETTINGS block of main.py); returns 0, 1 when a plan failed (robots idle), or 2
    with one line on stderr when a setting is wrong (checked before any robot exists).

    module: the `rps.robotarium` module (default: imported when the robot opens).
    """
    try:
        config = apply(OnboardConfig(), settings, "SETTINGS")
        f = check_settings(config)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if f.warning:
        print(f"warning: {f.warning}", flush=True)
    return run(config, module)


def run(config: OnboardConfig, module=None) -> int:
    """Open the robots at their starts (`fleet.fleet`) and run
    config.experiment.mode ("ff", "ffb" or "both"); returns 0, or 1 when a plan failed
    (the robots did not move)."""
    p, mode, f = config.plan, config.experiment.mode, fleet(config)
    where = (f"start {f.starts[0].tolist()}, goal {f.goals[0].tolist()}" if f.M == 1 else
             f"{f.M} robots planned {HOW[planner_of(config, f.M)]}, kept {f.margin} m apart")
    print(f"DDP unicycle on the Robotarium: mode {mode}, {where}, {p.N} steps "
          f"({p.N * TIME_STEP:.1f} s) per experiment", flush=True)
    robot = open_robotarium(f.starts, show_figure=True, sim_in_real_time=True, module=module)
    code = 0
    try:
        run_session(robot, config, mode, folder=".",
                    say=lambda s: print(s, flush=True))
    except (PlanError, ValueError) as exc:
        print(f"not run: {exc}", flush=True)
        code = 1
    finally:
        robot.finish()
    return code
