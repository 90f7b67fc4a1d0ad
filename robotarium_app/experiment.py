"""The experiments on a robot: feed-forward ("ff"), feed-forward + DDP feedback
("ffb"), and mode "both" (ff, drive back to the start, ffb) in one session."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .config import AppConfig
from .fleet import FleetMetrics, fleet, fleet_metrics
from .model import WHEEL_LIMIT, unicycle_to_wheels, wheels_to_unicycle, wrap
from .planner import Plan, body_velocities, plan, plan_alone

COMMAND_LIMIT = 0.99 * WHEEL_LIMIT   # wheel speeds sent are clipped here (rad/s)
# The experiments of each mode, in order: (name, with feedback).
SESSIONS = {"ff": (("ff", False),), "ffb": (("ffb", True),),
            "both": (("ff", False), ("return", True), ("ffb", True))}


class Disturbance:
    """What an ideal simulator lacks: wheel-speed asymmetry and bias, velocity noise (the
    same for every robot, drawn robot by robot)."""

    def __init__(self, cfg, rng):
        self.scale = np.array(cfg.wheel_scale)
        self.bias = np.array(cfg.wheel_bias)
        self.noise = np.array(cfg.velocity_noise)
        self.rng = rng

    def __call__(self, wheels):
        """Commanded wheel speeds [2 M] -> executed (v, omega) [2 M], within the wheel limit."""
        W = np.asarray(wheels, dtype=float).reshape(-1, 2)
        executed = np.clip(self.scale * W + self.bias, -COMMAND_LIMIT, COMMAND_LIMIT)
        V = wheels_to_unicycle(executed) + self.noise * self.rng.standard_normal(W.shape)
        return wheels_to_unicycle(np.clip(unicycle_to_wheels(V), -COMMAND_LIMIT,
                                          COMMAND_LIMIT)).reshape(-1)


# One robot: the planned path blue, dashed, from a green start to a red goal, the executed
# path orange. Several: each robot in its own colour (planned dashed, executed solid).
ROBOT_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink",
                "tab:olive", "tab:cyan", "tab:red", "tab:gray")


def robot_color(i: int) -> str:
    return ROBOT_COLORS[i % len(ROBOT_COLORS)]


class FloorDrawing:
    """The planned paths, starts, goals, obstacles and the executed paths on the simulator's
    axes (the testbed projects them on the arena floor). A no-op without axes."""

    def __init__(self, axes, cfg, plan_: Plan, label):
        self.ax = axes
        self.lines = []
        if axes is None:
            return
        import matplotlib.patches as patches
        self.artists = []
        for x, y, r in cfg.plan.obstacles:
            self.artists.append(axes.add_patch(patches.Circle((x, y), r, color="tab:red",
                                                              alpha=0.4, zorder=0)))
        M = plan_.M
        for i in range(M):
            X = plan_.X[:, 3 * i: 3 * i + 3]
            plan_c, start_c, goal_c, exec_c = (("tab:blue", "tab:green", "tab:red", "tab:orange")
                                               if M == 1 else (robot_color(i),) * 4)
            self.artists += axes.plot(X[:, 0], X[:, 1], "--", color=plan_c, lw=2, zorder=1)
            self.artists += axes.plot(X[0, 0], X[0, 1], "o", color=start_c, ms=10, zorder=1)
            self.artists += axes.plot(X[-1, 0], X[-1, 1], "*", color=goal_c, ms=16, zorder=1)
            line, = axes.plot([], [], "-", color=exec_c, lw=2, zorder=1)
            self.lines.append(line)
        self.artists.append(axes.text(-1.55, 0.92, label, fontsize=12, zorder=1))
        self.artists += self.lines

    def update(self, X_exec):
        """X_exec [k, 3 M]: the poses measured so far."""
        for i, line in enumerate(self.lines):
            line.set_data(X_exec[:, 3 * i], X_exec[:, 3 * i + 1])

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
    # Several robots (the errors above are then the largest over the robots, the RMS over
    # all of them); left out of summary.json for one (appkit.results.omit_if_none).
    fleet: FleetMetrics | None = field(default=None, metadata={"omit_if_none": True})


def loop_time(ms) -> LoopTime:
    return LoopTime(float(np.percentile(ms, 50)), float(np.percentile(ms, 99)), float(ms.max()))


@dataclass
class ExperimentLog:
    """One experiment: the plan and what was executed (poses measured before each command);
    M robots side by side, robot r at columns 3 r.. of X and 2 r.. of wheels and V."""

    name: str
    plan: Plan
    t: np.ndarray = None             # [N+1] s
    X: np.ndarray = None             # [N+1, 3 M] measured poses
    wheels: np.ndarray = None        # [N, 2 M] commanded wheel speeds
    V: np.ndarray = None             # [N, 2 M] commanded (v, omega)
    loop_ms: np.ndarray = None       # [N] this code's compute per loop iteration
    errors: dict = field(default_factory=dict)   # the simulator's counts during this experiment
    prefix: str = "robotarium"       # of the data file: robotarium_<name>.npz

    def summary(self, cfg: AppConfig | None = None) -> ExperimentSummary:
        """cfg: the session's settings, needed for several robots (the obstacles of the
        fleet metrics)."""
        P, G = self.X.reshape(len(self.X), -1, 3), self.plan.X[-1].reshape(-1, 3)
        err = np.linalg.norm(P[:, :, :2] - self.plan.X.reshape(P.shape)[:, :, :2], axis=2)
        M = P.shape[1]
        if M > 1 and cfg is None:
            raise ValueError("summary of several robots needs cfg (their obstacles)")
        return ExperimentSummary(
            final_position_error_m=float(np.hypot(*(P[-1, :, :2] - G[:, :2]).T).max()),
            final_heading_error_rad=float(np.abs(wrap(P[-1, :, 2] - G[:, 2])).max()),
            rms_tracking_error_m=float(np.sqrt(np.mean(err**2))),
            max_tracking_error_m=float(err.max()),
            simulator_errors=dict(self.errors),
            loop_time_ms=loop_time(self.loop_ms),
            plan_time_s=self.plan.plan_time_s, plan_cost=self.plan.cost,
            plan_iterations=self.plan.iterations,
            fleet=None if M == 1 else fleet_metrics(self.t, self.X, G, cfg))

    @property
    def file_name(self) -> str:
        return f"{self.prefix}_{self.name}.npz"

    def arrays(self) -> dict:
        """What robotarium_<name>.npz holds: {array name: array}."""
        return dict(t=self.t, X_plan=self.plan.X, U_plan_wheels=self.plan.U, V_plan=self.plan.V,
                    K=self.plan.K, X=self.X, wheels=self.wheels, V=self.V, loop_ms=self.loop_ms)

    def save(self, folder: Path):
        np.savez(Path(folder) / self.file_name, **self.arrays())


def track(robot, plan_: Plan, name: str, feedback: bool, disturbance=None, drawing=None,
          prefix="robotarium"):
    """Run one plan on the robots: u = U_k (ff) or U_k + K_k (x_k - X_k) (ffb),
    wheel-limited."""
    N, M = plan_.U.shape[0], plan_.M
    X = np.empty((N + 1, 3 * M))
    wheels = np.empty((N, 2 * M))
    V = np.empty((N, 2 * M))
    loop_ms = np.empty(N)
    before = robot.error_counts()
    dt = robot.time_step
    for k in range(N):
        x = robot.pose()
        t0 = time.perf_counter()
        u = plan_.U[k]
        if feedback:
            dx = x - plan_.X[k]
            dx[2::3] = wrap(dx[2::3])
            u = u + plan_.K[k] @ dx
        u = np.clip(u, -COMMAND_LIMIT, COMMAND_LIMIT)
        v = body_velocities(u) if disturbance is None else disturbance(u)
        X[k], wheels[k], V[k] = x, u, body_velocities(u)
        if drawing is not None and k % 3 == 0:
            drawing.update(X[: k + 1])
        loop_ms[k] = 1e3 * (time.perf_counter() - t0)
        robot.command(v)
        robot.step()
    X[N] = robot.pose()
    after = robot.error_counts()
    log = ExperimentLog(name, plan_, dt * np.arange(N + 1), X, wheels, V, loop_ms,
                        {k: after[k] - before[k] for k in after}, prefix)
    if drawing is not None:
        drawing.update(X)
    return log


def plan_from_here(robot, goals, cfg: AppConfig, N, say, margin=None):
    """Plan from the poses measured now to goals [M, 3] (one robot: [3]), robots kept
    `margin` apart (None: each robot as if alone)."""
    here = robot.pose()
    M = here.size // 3
    if M > 1 and margin is None:
        p = plan_alone(here.reshape(M, 3), goals, cfg.plan, robot.arena, robot.time_step, N)
    else:
        p = plan(here if M == 1 else here.reshape(M, 3), goals, cfg.plan, robot.arena,
                 robot.time_step, N=N, margin=margin)
    if M == 1:
        what = (f"from ({here[0]:.3f}, {here[1]:.3f}, {here[2]:.3f}) to ({goals[0]:.3f}, "
                f"{goals[1]:.3f}, {goals[2]:.3f})")
    else:
        what = (f"{M} robots " + ("jointly" if margin is not None else "each alone")
                + ("" if margin is None else f", kept {margin} m apart (closest "
                   f"{p.min_pair_distance():.3f} m)"))
    say(f"planned {what} in {p.plan_time_s:.2f} s: {p.iterations} iterations, "
        f"cost {p.cost:.4g}, {N} steps ({N * robot.time_step:.1f} s)"
        + ("" if p.guess == "standing still" or margin is not None
           else f"; from the guess: {p.guess}"))
    return p


def run_session(robot, cfg: AppConfig, mode="both", disturbance=None, folder=None, say=print):
    """Plan and run the experiments of `mode`; returns {name: ExperimentLog} in run order.

    Each experiment is planned from the pose measured at its start; a plan
    that fails raises PlanError before the robot moves. folder: where each
    experiment's robotarium_<name>.npz is saved as soon as it ends (the testbed
    run: the working directory), or None (the caller writes `log.arrays()`).
    """
    f = fleet(cfg)
    start = np.array(robot.pose()).reshape(f.M, 3)
    goal, margin = (f.goals, f.margin) if f.M > 1 else (f.goals[0], None)
    if f.M == 1:
        start = start[0]
    prefix = "robotarium" if f.M == 1 else "fleet"
    logs = {}
    order = SESSIONS[mode]
    for name, feedback in order:
        target, N = (start, cfg.experiment.return_N) if name == "return" else (goal, cfg.plan.N)
        p = plan_from_here(robot, target, cfg, N, say, margin)
        label = {"ff": "feed-forward only", "ffb": "feed-forward + feedback",
                 "return": "driving back to the start"}[name]
        drawing = FloorDrawing(robot.axes, cfg, p, label)
        say(f"experiment {name} ({label}) starts")
        log = track(robot, p, name, feedback, disturbance, drawing, prefix)
        s = log.summary(cfg)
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
