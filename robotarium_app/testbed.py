"""The entry point of the uploaded main.py: the experiments on the real testbed.

No disturbances (the testbed has real ones), the figure shown (the testbed
projects it on the arena floor), data files in the working directory, and the
end-of-script call of the API generation at hand, also when a plan fails.
"""

from __future__ import annotations

import sys

from .adapter import open_robotarium
from .config import AppConfig
from .experiment import run_session
from .planner import PlanError


def run(mode: str = "both", config: AppConfig = AppConfig(), module=None) -> int:
    """Run `mode` ("ff", "ffb" or "both"); returns 0, or 1 when a plan failed (robots idle)."""
    print(f"DDP unicycle on the Robotarium: mode {mode}, start {config.plan.start}, "
          f"goal {config.plan.goal}, {config.plan.N} steps per experiment", flush=True)
    robot = open_robotarium(config.plan.start, show_figure=True, sim_in_real_time=True,
                            module=module)
    code = 0
    try:
        run_session(robot, config, mode, disturbance=None, folder=".",
                    say=lambda s: print(s, flush=True))
    except (PlanError, ValueError) as exc:
        print(f"not run: {exc}", flush=True)
        code = 1
    finally:
        robot.finish()
    return code


if __name__ == "__main__":
    sys.exit(run(sys.argv[1] if len(sys.argv) > 1 else "both"))
