"""Figures and the video of a Robotarium session (local runs).

One colour per experiment in every figure and in the video (`COLORS`), the planned path
black and dashed, the obstacles and the clearances grey. The video is this app's own
drawing of the logged poses: the registry's 2020 simulator cannot draw its figure under
matplotlib >= 3.8; on the testbed the Robotarium records the real robots.
"""

from __future__ import annotations

import matplotlib.patches as patches
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D

from appkit.video import Video

from .model import ROBOT_RADIUS, WHEEL_LIMIT

LABELS = {"ff": "feed-forward only (ff)", "ffb": "feed-forward + feedback (ffb)",
          "return": "drive back to the start (with feedback)"}
COLORS = {"ff": "#a50f15", "ffb": "#006d2c", "return": "#3182bd"}
PLAN = dict(color="k", ls="--", lw=1.4)
OBSTACLE = "0.55"
ORDER = ("ff", "return", "ffb")


def _arena(ax, arena, cfg):
    ax.add_patch(patches.Rectangle((arena.xmin, arena.ymin), arena.xmax - arena.xmin,
                                   arena.ymax - arena.ymin, fill=False, lw=2))
    m = ROBOT_RADIUS + cfg.plan.wall_clearance
    ax.add_patch(patches.Rectangle((arena.xmin + m, arena.ymin + m),
                                   arena.xmax - arena.xmin - 2 * m, arena.ymax - arena.ymin - 2 * m,
                                   fill=False, ls=":", color=OBSTACLE))
    for x, y, r in cfg.plan.obstacles:
        ax.add_patch(patches.Circle((x, y), r, color=OBSTACLE, alpha=0.5, lw=0))
        ax.add_patch(patches.Circle((x, y), r + ROBOT_RADIUS + cfg.plan.obstacle_clearance,
                                    fill=False, ls=":", color=OBSTACLE))
    ax.set_xlim(arena.xmin - 0.05, arena.xmax + 0.05)
    ax.set_ylim(arena.ymin - 0.05, arena.ymax + 0.05)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _endpoints(ax, plan_X):
    ax.plot(*plan_X[0, :2], "o", color="k", mfc="w", ms=9, mew=1.5, zorder=6)
    ax.plot(*plan_X[-1, :2], "*", color="k", ms=15, zorder=6)


def _handles(names, extra=()):
    return ([Line2D([], [], color=COLORS[n], lw=2, label=LABELS[n]) for n in names]
            + [Line2D([], [], label="planned path", **PLAN)] + list(extra))


ENDPOINTS = (Line2D([], [], marker="o", color="k", mfc="w", ls="", label="start"),
             Line2D([], [], marker="*", color="k", ms=11, ls="", label="goal"),
             Line2D([], [], color=OBSTACLE, lw=6, alpha=0.6, label="obstacle"),
             Line2D([], [], color=OBSTACLE, ls=":", label="kept clear (robot radius + "
                    "clearance)"))


def paths(logs, arena, cfg, caption):
    names = [n for n in ("ff", "ffb") if n in logs]
    fig, axes = plt.subplots(1, len(names), figsize=(6.5 * len(names), 5.2), squeeze=False)
    for ax, name in zip(axes[0], names):
        log = logs[name]
        _arena(ax, arena, cfg)
        ax.plot(log.plan.X[:, 0], log.plan.X[:, 1], **PLAN)
        ax.plot(log.X[:, 0], log.X[:, 1], color=COLORS[name], lw=2)
        _endpoints(ax, log.plan.X)
        ax.set_title(f"{LABELS[name]}: final error "
                     f"{np.hypot(*(log.X[-1, :2] - log.plan.X[-1, :2])) * 100:.2f} cm",
                     fontsize=10)
    fig.legend(handles=_handles(names, ENDPOINTS), loc="lower center", ncol=3, fontsize=8,
               frameon=False)
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    return "robotarium_paths", fig, caption


def tracking_error(logs, caption):
    fig, ax = plt.subplots(figsize=(10, 4.2))
    names = [n for n in ("ff", "ffb") if n in logs]
    for name in names:
        log = logs[name]
        err = np.linalg.norm(log.X[:, :2] - log.plan.X[:, :2], axis=1)
        ax.plot(log.t, 100 * err, color=COLORS[name], lw=1.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance to the planned position (cm)")
    ax.set_title("Robotarium: tracking error", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(handles=[Line2D([], [], color=COLORS[n], lw=2, label=LABELS[n]) for n in names],
              fontsize=8)
    fig.tight_layout()
    return "robotarium_tracking_error", fig, caption


def commands(logs, cfg, caption):
    names = [n for n in ("ff", "ffb") if n in logs]
    fig, axes = plt.subplots(3, len(names), figsize=(6.5 * len(names), 8), sharex="col",
                             squeeze=False)
    for j, name in enumerate(names):
        log, c = logs[name], COLORS[name]
        t = log.t[:-1]
        axes[0, j].plot(t, log.V[:, 0], color=c, lw=1.3)
        axes[0, j].plot(t, log.plan.V[:, 0], **PLAN)
        axes[0, j].set_ylabel("v (m/s)")
        axes[1, j].plot(t, log.V[:, 1], color=c, lw=1.3)
        axes[1, j].plot(t, log.plan.V[:, 1], **PLAN)
        axes[1, j].set_ylabel(r"$\omega$ (rad/s)")
        axes[2, j].plot(t, log.wheels[:, 0], color=c, lw=1.3)
        axes[2, j].plot(t, log.wheels[:, 1], color=c, lw=1.3, ls="-.")
        for s in (-1, 1):
            axes[2, j].axhline(s * WHEEL_LIMIT, color="k", lw=1.5)
            axes[2, j].axhline(s * cfg.plan.wheel_margin * WHEEL_LIMIT, color="k", ls=":",
                               lw=1)
        axes[2, j].set_ylabel("wheel speed (rad/s)")
        axes[2, j].set_xlabel("time (s)")
        axes[0, j].set_title(f"{LABELS[name]}: commands", fontsize=10)
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
    extra = [Line2D([], [], color="0.3", lw=1.3, label="commanded (v, omega; left wheel)"),
             Line2D([], [], color="0.3", lw=1.3, ls="-.", label="commanded right wheel"),
             Line2D([], [], color="k", lw=1.5, label="wheel-speed limit 12.5 rad/s"),
             Line2D([], [], color="k", ls=":", lw=1, label="planning limit")]
    fig.legend(handles=_handles(names, extra), loc="lower center", ncol=4, fontsize=8,
               frameon=False)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    return "robotarium_commands", fig, caption


def video(logs, arena, cfg, path, dt, every=6, fps=15, dpi=90):
    """The session as a video (.mp4, or .gif): the arena, start, goal and obstacle, the
    planned path of the experiment that runs, its executed path as it grows, its name,
    the time and the playback speed (every `every`-th step of dt s at `fps`)."""
    order = [n for n in ORDER if n in logs]
    speed = every * dt * fps
    fig, ax = plt.subplots(figsize=(8.0, 5.6), dpi=dpi)
    _arena(ax, arena, cfg)
    plan_line, = ax.plot([], [], **PLAN)
    trail, = ax.plot([], [], lw=2.2)
    start, = ax.plot([], [], "o", color="k", mfc="w", ms=9, mew=1.5, zorder=6)
    goal, = ax.plot([], [], "*", color="k", ms=15, zorder=6)
    robot = patches.Circle((0, 0), ROBOT_RADIUS, color="gold", ec="k", zorder=7)
    ax.add_patch(robot)
    heading, = ax.plot([], [], "k-", lw=2, zorder=8)
    title = ax.set_title("", fontsize=11)
    fig.text(0.01, 0.01, f"{speed:.1f}x real time; drawn by this app from the logged poses "
             f"(the testbed records its own video)", fontsize=8, color="0.3")
    ax.legend(handles=[Line2D([], [], color=COLORS[n], lw=2, label=LABELS[n]) for n in order]
              + [Line2D([], [], label="planned path", **PLAN)] + list(ENDPOINTS[:3]),
              loc="upper left", fontsize=7, ncol=2, framealpha=0.85)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    with Video(path, fps=fps) as v:
        for name in order:
            log = logs[name]
            plan_line.set_data(log.plan.X[:, 0], log.plan.X[:, 1])
            start.set_data([log.plan.X[0, 0]], [log.plan.X[0, 1]])
            goal.set_data([log.plan.X[-1, 0]], [log.plan.X[-1, 1]])
            trail.set_color(COLORS[name])
            for k in list(range(0, log.X.shape[0], every)) + [log.X.shape[0] - 1]:
                trail.set_data(log.X[: k + 1, 0], log.X[: k + 1, 1])
                x, y, th = log.X[k]
                robot.center = (x, y)
                heading.set_data([x, x + 0.08 * np.cos(th)], [y, y + 0.08 * np.sin(th)])
                title.set_text(f"{LABELS[name]}   t = {log.t[k]:5.1f} s")
                v.add(fig)
    plt.close(fig)
    return path
