"""The experiments on the robots: feed-forward ("ff"), feed-forward + DDP feedback
("ffb"), and mode "both" (ff, drive back to the start, ffb) in one session. Each is
planned from the poses measured at its start (before a robot moves), drawn on the
floor, run and logged."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from core_ddp.consensus import in_process

from .config import JOINT_UP_TO
from .consensus import plan_consensus
from .fleet import closest_pair, fleet, pair_distance
from .model import body_velocities, wrap
from .planner import Plan, Planner, fit_clearances, plan
from .safety import SafetyLayer

# The experiments of each mode, in order: (name, with feedback).
SESSIONS = {"ff": (("ff", False),), "ffb": (("ffb", True),),
            "both": (("ff", False), ("return", True), ("ffb", True))}
LABELS = {"ff": "feed-forward only", "ffb": "feed-forward + feedback",
          "return": "driving back to the start"}


# On the floor, one robot: the planned path blue, dashed, from a green start to a red goal,
# the executed path orange. Several: each robot in its own colour (planned dashed, executed
# solid).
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


@dataclass
class ExperimentLog:
    """One run of M robots side by side (robot r at columns 3 r.. of X and 2 r.. of wheels
    and V): its plan (None for a controller that plans nothing), goals [M, 3], and what was
    executed, the poses measured before each command."""

    name: str
    plan: Plan | None
    goals: np.ndarray
    t: np.ndarray                    # [T] s
    X: np.ndarray                    # [T, 3 M] measured poses
    wheels: np.ndarray               # [T-1, 2 M] commanded wheel speeds
    V: np.ndarray                    # [T-1, 2 M] commanded (v, omega)
    loop_ms: np.ndarray              # [T-1] this code's compute per loop iteration
    errors: dict = field(default_factory=dict)   # the simulator's counts during this run
    prefix: str = "robotarium"       # of the data file: robotarium_<name>.npz
    safety: dict | None = None       # where the safety layer acted: {"steps": n, "robots":
    #                                  [1-based]}; None: no layer (one robot, the peers)

    @property
    def M(self) -> int:
        return self.goals.shape[0]

    def final_errors(self):
        """(position [M] m, heading [M] rad) of every robot from its goal at the end."""
        P = self.X[-1].reshape(-1, 3)
        return (np.hypot(*(P[:, :2] - self.goals[:, :2]).T),
                np.abs(wrap(P[:, 2] - self.goals[:, 2])))

    def tracking_errors(self) -> np.ndarray:
        """[T, M] every robot's distance to its planned position (the plan is needed)."""
        P = self.X.reshape(len(self.X), -1, 3)[:, :, :2]
        return np.linalg.norm(P - self.plan.X.reshape(P.shape[0], -1, 3)[:, :, :2], axis=2)

    @property
    def file_name(self) -> str:
        return f"{self.prefix}_{self.name}.npz"

    def arrays(self) -> dict:
        """What the data file <prefix>_<name>.npz holds: {array name: array}."""
        planned = dict(goals=self.goals) if self.plan is None else dict(
            X_plan=self.plan.X, U_plan_wheels=self.plan.U, V_plan=self.plan.V, K=self.plan.K)
        return dict(t=self.t, X=self.X, wheels=self.wheels, V=self.V, loop_ms=self.loop_ms,
                    **planned)

    def save(self, folder: Path):
        np.savez(Path(folder) / self.file_name, **self.arrays())


def track(robot, plan_: Plan, name: str, feedback: bool, drawing=None, prefix="robotarium",
          layer: SafetyLayer | None = None) -> ExperimentLog:
    """Run one plan on the robots with its policy: u = U_k (ff) or U_k + K_k (x_k - X_k)
    (ffb), wheel-limited, through the safety layer where there is one."""
    N, M = plan_.U.shape[0], plan_.M
    law = plan_.policy if feedback else plan_.policy.open_loop()
    X = np.empty((N + 1, 3 * M))
    wheels = np.empty((N, 2 * M))
    V = np.empty((N, 2 * M))
    loop_ms = np.empty(N)
    before = robot.error_counts()
    dt = robot.time_step
    for k in range(N):
        x = robot.pose()
        t0 = time.perf_counter()
        u = law.action(k, x)
        if layer is not None:
            u = layer.filter(x, u)
        X[k], wheels[k], V[k] = x, u, body_velocities(u)
        if drawing is not None and k % 3 == 0:
            drawing.update(X[: k + 1])
        loop_ms[k] = 1e3 * (time.perf_counter() - t0)
        robot.command(V[k])
        robot.step()
    X[N] = robot.pose()
    after = robot.error_counts()
    log = ExperimentLog(name, plan_, plan_.X[-1].reshape(M, 3), dt * np.arange(N + 1), X,
                        wheels, V, loop_ms, {k: after[k] - before[k] for k in after}, prefix,
                        None if layer is None else layer.summary())
    if drawing is not None:
        drawing.update(X)
    return log


# The planners of the upload by name (`planner.Planner`); "single" is one robot, a fleet of
# one. The comparison's "independent" (`local.independent`) is passed as a function.
PLANNERS: dict[str, Planner] = {"single": plan, "joint": plan, "consensus": plan_consensus}
HOW = {"single": "", "joint": "jointly", "consensus": "by consensus",
       "independent": "each alone"}                 # a planner's name in a sentence


def planner_of(cfg, M: int, inside: bool = False) -> str:
    """The planner of M robots: fleet.planner, or for "auto" the joint one up to
    JOINT_UP_TO robots and consensus beyond (one robot: its own plan, "single"). Robots
    that start inside fleet.margin (`inside`) are planned by consensus, which opens their
    gap first (the joint plan keeps the margin from its first step)."""
    if M == 1:
        return "single"
    choice = cfg.fleet.planner
    if inside:
        return "consensus"
    return choice if choice != "auto" else ("joint" if M <= JOINT_UP_TO else "consensus")


def plan_from_here(robot, goals, cfg, N, say, margin=None, executor=in_process,
                   key="plan.N", planner: Planner | None = None) -> Plan:
    """Plan from the poses measured now to goals [M, 3], the robots kept `margin` apart, by
    `planner` (None: the one of PLANNERS that `planner_of` names); executor: where a
    consensus runs its robots' DDP; key: the setting of N an error names."""
    here = robot.pose().reshape(-1, 3)
    M = len(here)
    i, j, gap = closest_pair(here[:, :2])
    inside = margin is not None and gap is not None and gap < margin
    plan_cfg, notes = fit_clearances(cfg.plan, here, robot.arena)
    for note in notes:
        say(note)
    p = (planner or PLANNERS[planner_of(cfg, M, inside)])(
        here, goals, plan_cfg, robot.arena, robot.time_step, N, margin, executor, key)
    how = p.planner
    if M == 1:
        (x, y, th), (gx, gy, gth) = here[0], np.reshape(goals, 3)
        what = f"from ({x:.3f}, {y:.3f}, {th:.3f}) to ({gx:.3f}, {gy:.3f}, {gth:.3f})"
    elif how == "independent":
        what = f"{M} robots each alone (no margin kept)"
    elif inside:
        d = pair_distance(p.X)
        below = np.flatnonzero(d < margin)
        apart = int(below[-1]) + 1 if below.size else 0      # from here on, the margin
        what = (f"{M} robots by consensus from robots {i + 1} and {j + 1} {gap:.3f} m apart, "
                f"inside the {margin} m margin: separated first, every pair {margin} m apart "
                f"from {apart * robot.time_step:.1f} s on (closest after that "
                f"{d[apart:].min() if apart < len(d) else float('nan'):.3f} m)")
    else:
        what = (f"{M} robots {HOW[how]}, kept {margin} m apart (closest "
                f"{p.min_pair_distance():.3f} m)")
        if how == "consensus":
            c = p.consensus
            what += (f", {c['iterations']} consensus iterations on {c['pairs']} pairs, "
                     f"residuals {c['primal_m'] * 1000:.1f} / {c['dual_m'] * 1000:.1f} mm")
    steps = p.U.shape[0]
    note = (p.consensus or {}).get("note")
    say(f"planned {what} in {p.plan_time_s:.2f} s: {p.iterations} iterations, "
        f"cost {p.cost:.4g}, {steps} steps ({steps * robot.time_step:.1f} s)"
        + ("" if p.guess == "standing still" or how in ("joint", "consensus")
           else f"; from the guess: {p.guess}")
        + (f"; {note}" if note else ""))
    return p


def run_session(robot, cfg, mode="both", folder=None, say=print, executor=in_process) -> dict:
    """Plan and run the experiments of `mode` (cfg: a config with [plan], [fleet] and
    [experiment]); returns {name: ExperimentLog} in run order.

    Each experiment is planned from the pose measured at its start; a plan that fails raises
    PlanError before the robot moves. folder: where each experiment's robotarium_<name>.npz
    is saved as soon as it ends (the testbed run: the working directory), or None (the
    caller writes `log.arrays()`).
    """
    f = fleet(cfg)
    start = robot.pose().reshape(f.M, 3)
    goal, margin = f.goals, f.margin
    prefix = "robotarium" if f.M == 1 else "fleet"
    logs = {}
    drawing = None
    for name, feedback in SESSIONS[mode]:
        target, N = (start, cfg.experiment.return_steps(cfg.plan.N, f.M)) if name == "return" \
            else (goal, cfg.plan.N)
        p = plan_from_here(robot, target, cfg, N, say, margin, executor,
                           "experiment.return_N" if name == "return" else "plan.N")
        label = LABELS[name]
        if drawing is not None:         # the floor shows one experiment at a time
            drawing.remove()
        drawing = FloorDrawing(robot.axes, cfg, p, label)
        layer = None if f.M == 1 else SafetyLayer(f.M, robot.arena, cfg.plan.obstacles)
        say(f"experiment {name} ({label}) starts")
        log = track(robot, p, name, feedback, drawing, prefix, layer)
        position, heading = log.final_errors()
        rms = float(np.sqrt(np.mean(log.tracking_errors() ** 2)))
        acted = "" if log.safety is None else (
            f"; safety layer acted in {log.safety['steps']} of {len(log.wheels)} steps on "
            f"{len(log.safety['robots'])} robots")
        closest = "" if f.M == 1 else f"; closest pair {pair_distance(log.X).min():.3f} m"
        say(f"experiment {name} ends: final error {position.max() * 100:.2f} cm, "
            f"{heading.max():.3f} rad; RMS tracking error {rms * 100:.2f} cm; simulator "
            f"errors {log.errors}{closest}{acted}; loop compute p99 "
            f"{np.percentile(log.loop_ms, 99):.3f} ms")
        if folder is not None:
            log.save(folder)
        logs[name] = log
    return logs
