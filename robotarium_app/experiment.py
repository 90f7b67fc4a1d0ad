"""The experiments on a robot: feed-forward ("ff"), feed-forward + DDP feedback
("ffb"), and mode "both" (ff, drive back to the start, ffb) in one session."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .config import AppConfig
from .model import WHEEL_LIMIT, unicycle_to_wheels, wheels_to_unicycle, wrap
from .planner import Plan, plan

COMMAND_LIMIT = 0.99 * WHEEL_LIMIT   # wheel speeds sent are clipped here (rad/s)
# The experiments of each mode, in order: (name, with feedback).
SESSIONS = {"ff": (("ff", False),), "ffb": (("ffb", True),),
            "both": (("ff", False), ("return", True), ("ffb", True))}


class Disturbance:
    """What an ideal simulator lacks: wheel-speed asymmetry and bias, velocity noise."""

    def __init__(self, cfg, rng):
        self.scale = np.array(cfg.wheel_scale)
        self.bias = np.array(cfg.wheel_bias)
        self.noise = np.array(cfg.velocity_noise)
        self.rng = rng

    def __call__(self, wheels):
        """Commanded wheel speeds [2] -> executed (v, omega) [2], within the wheel limit."""
        executed = np.clip(self.scale * wheels + self.bias, -COMMAND_LIMIT, COMMAND_LIMIT)
        V = wheels_to_unicycle(executed) + self.noise * self.rng.standard_normal(2)
        return wheels_to_unicycle(np.clip(unicycle_to_wheels(V), -COMMAND_LIMIT, COMMAND_LIMIT))


class FloorDrawing:
    """The planned path, start, goal, obstacles and the executed path on the simulator's axes
    (the testbed projects them on the arena floor). A no-op without axes."""

    def __init__(self, axes, cfg, plan_: Plan, label):
        self.ax = axes
        self.line = None
        if axes is None:
            return
        import matplotlib.patches as patches
        self.artists = []
        for x, y, r in cfg.plan.obstacles:
            self.artists.append(axes.add_patch(patches.Circle((x, y), r, color="tab:red",
                                                              alpha=0.4, zorder=0)))
        X = plan_.X
        self.artists += axes.plot(X[:, 0], X[:, 1], "--", color="tab:blue", lw=2, zorder=1)
        self.artists += axes.plot(X[0, 0], X[0, 1], "o", color="tab:green", ms=10, zorder=1)
        self.artists += axes.plot(X[-1, 0], X[-1, 1], "*", color="tab:red", ms=16, zorder=1)
        self.artists.append(axes.text(-1.55, 0.92, label, fontsize=12, zorder=1))
        self.line, = axes.plot([], [], "-", color="tab:orange", lw=2, zorder=1)
        self.artists.append(self.line)

    def update(self, X_exec):
        if self.line is not None:
            self.line.set_data(X_exec[:, 0], X_exec[:, 1])

    def remove(self):
        if self.ax is not None:
            for a in self.artists:
                a.remove()


@dataclass(frozen=True)
class LoopTime:
    """This code's compute per loop iteration (ms): median, 99th percentile, maximum."""

    p50: float
    p99: float
    max: float


@dataclass(frozen=True)
class ExperimentSummary:
    """How one experiment went (the numbers of its summary.json entry)."""

    final_position_error_m: float
    final_heading_error_rad: float
    rms_tracking_error_m: float
    max_tracking_error_m: float
    simulator_errors: dict          # {"boundary": n, "collision": n, "actuator": n}
    loop_time_ms: LoopTime
    plan_time_s: float
    plan_cost: float
    plan_iterations: int


@dataclass
class ExperimentLog:
    """One experiment: the plan and what was executed (poses measured before each command)."""

    name: str
    plan: Plan
    t: np.ndarray = None             # [N+1] s
    X: np.ndarray = None             # [N+1, 3] measured poses
    wheels: np.ndarray = None        # [N, 2] commanded wheel speeds
    V: np.ndarray = None             # [N, 2] commanded (v, omega)
    loop_ms: np.ndarray = None       # [N] this code's compute per loop iteration
    errors: dict = field(default_factory=dict)   # the simulator's counts during this experiment

    def summary(self) -> ExperimentSummary:
        goal = self.plan.X[-1]
        err = np.linalg.norm(self.X[:, :2] - self.plan.X[:, :2], axis=1)
        ms = self.loop_ms
        return ExperimentSummary(
            final_position_error_m=float(np.hypot(*(self.X[-1, :2] - goal[:2]))),
            final_heading_error_rad=float(abs(wrap(self.X[-1, 2] - goal[2]))),
            rms_tracking_error_m=float(np.sqrt(np.mean(err**2))),
            max_tracking_error_m=float(err.max()),
            simulator_errors=dict(self.errors),
            loop_time_ms=LoopTime(float(np.percentile(ms, 50)), float(np.percentile(ms, 99)),
                                  float(ms.max())),
            plan_time_s=self.plan.plan_time_s, plan_cost=self.plan.cost,
            plan_iterations=self.plan.iterations)

    @property
    def file_name(self) -> str:
        return f"robotarium_{self.name}.npz"

    def arrays(self) -> dict:
        """What robotarium_<name>.npz holds: {array name: array}."""
        return dict(t=self.t, X_plan=self.plan.X, U_plan_wheels=self.plan.U, V_plan=self.plan.V,
                    K=self.plan.K, X=self.X, wheels=self.wheels, V=self.V, loop_ms=self.loop_ms)

    def save(self, folder: Path):
        np.savez(Path(folder) / self.file_name, **self.arrays())


def track(robot, plan_: Plan, name: str, feedback: bool, disturbance=None, drawing=None):
    """Run one plan on the robot: u = U_k (ff) or U_k + K_k (x_k - X_k) (ffb), wheel-limited."""
    N = plan_.U.shape[0]
    X = np.empty((N + 1, 3))
    wheels = np.empty((N, 2))
    V = np.empty((N, 2))
    loop_ms = np.empty(N)
    before = robot.error_counts()
    dt = robot.time_step
    for k in range(N):
        x = robot.pose()
        t0 = time.perf_counter()
        u = plan_.U[k]
        if feedback:
            dx = x - plan_.X[k]
            dx[2] = wrap(dx[2])
            u = u + plan_.K[k] @ dx
        u = np.clip(u, -COMMAND_LIMIT, COMMAND_LIMIT)
        v = wheels_to_unicycle(u) if disturbance is None else disturbance(u)
        X[k], wheels[k], V[k] = x, u, wheels_to_unicycle(u)
        if drawing is not None and k % 3 == 0:
            drawing.update(X[: k + 1])
        loop_ms[k] = 1e3 * (time.perf_counter() - t0)
        robot.command(v[0], v[1])
        robot.step()
    X[N] = robot.pose()
    after = robot.error_counts()
    log = ExperimentLog(name, plan_, dt * np.arange(N + 1), X, wheels, V, loop_ms,
                        {k: after[k] - before[k] for k in after})
    if drawing is not None:
        drawing.update(X)
    return log


def _plan_from_here(robot, goal, cfg: AppConfig, N, say):
    here = robot.pose()
    p = plan(here, goal, cfg.plan, robot.arena, robot.time_step, N=N)
    say(f"planned from ({here[0]:.3f}, {here[1]:.3f}, {here[2]:.3f}) to ({goal[0]:.3f}, "
        f"{goal[1]:.3f}, {goal[2]:.3f}) in {p.plan_time_s:.2f} s: {p.iterations} iterations, "
        f"cost {p.cost:.4g}, {N} steps ({N * robot.time_step:.1f} s)")
    return p


def run_session(robot, cfg: AppConfig, mode="both", disturbance=None, folder=None, say=print):
    """Plan and run the experiments of `mode`; returns {name: ExperimentLog} in run order.

    Each experiment is planned from the pose measured at its start; a plan
    that fails raises PlanError before the robot moves. folder: where each
    experiment's robotarium_<name>.npz is saved as soon as it ends (the testbed
    run: the working directory), or None (the caller writes `log.arrays()`).
    """
    start = np.array(robot.pose())
    goal = np.array(cfg.plan.goal)
    logs = {}
    order = SESSIONS[mode]
    for name, feedback in order:
        target, N = (start, cfg.experiment.return_N) if name == "return" else (goal, cfg.plan.N)
        p = _plan_from_here(robot, target, cfg, N, say)
        label = {"ff": "feed-forward only", "ffb": "feed-forward + feedback",
                 "return": "driving back to the start"}[name]
        drawing = FloorDrawing(robot.axes, cfg, p, label)
        say(f"experiment {name} ({label}) starts")
        log = track(robot, p, name, feedback, disturbance, drawing)
        s = log.summary()
        say(f"experiment {name} ends: final error {s.final_position_error_m * 100:.2f} cm, "
            f"{s.final_heading_error_rad:.3f} rad; RMS tracking error "
            f"{s.rms_tracking_error_m * 100:.2f} cm; simulator errors {s.simulator_errors}; "
            f"loop compute p99 {s.loop_time_ms.p99:.3f} ms")
        if folder is not None:
            log.save(folder)
        logs[name] = log
        if name == "return":
            drawing.remove()
    return logs
