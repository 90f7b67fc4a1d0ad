"""Figures and the video of a Robotarium session (local runs)."""

from __future__ import annotations

import matplotlib.patches as patches
import matplotlib.pyplot as plt
import numpy as np

from .model import ROBOT_RADIUS, WHEEL_LIMIT

LABELS = {"ff": "feed-forward only", "ffb": "feed-forward + feedback",
          "return": "drive back to the start"}
COLORS = {"ff": "tab:red", "ffb": "tab:green", "return": "tab:purple"}


def _arena(ax, arena, cfg):
    ax.add_patch(patches.Rectangle((arena.xmin, arena.ymin), arena.xmax - arena.xmin,
                                   arena.ymax - arena.ymin, fill=False, lw=2))
    m = ROBOT_RADIUS + cfg.plan.wall_clearance
    ax.add_patch(patches.Rectangle((arena.xmin + m, arena.ymin + m),
                                   arena.xmax - arena.xmin - 2 * m, arena.ymax - arena.ymin - 2 * m,
                                   fill=False, ls=":", color="0.5"))
    for x, y, r in cfg.plan.obstacles:
        ax.add_patch(patches.Circle((x, y), r, color="tab:red", alpha=0.35))
        ax.add_patch(patches.Circle((x, y), r + ROBOT_RADIUS + cfg.plan.obstacle_clearance,
                                    fill=False, ls=":", color="tab:red"))
    ax.set_xlim(arena.xmin - 0.05, arena.xmax + 0.05)
    ax.set_ylim(arena.ymin - 0.05, arena.ymax + 0.05)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def paths(logs, arena, cfg, caption):
    names = [n for n in ("ff", "ffb") if n in logs]
    fig, axes = plt.subplots(1, len(names), figsize=(7 * len(names), 5), squeeze=False)
    for ax, name in zip(axes[0], names):
        log = logs[name]
        _arena(ax, arena, cfg)
        ax.plot(log.plan.X[:, 0], log.plan.X[:, 1], "--", color="tab:blue", lw=2, label="planned")
        ax.plot(log.X[:, 0], log.X[:, 1], color=COLORS[name], lw=2, label="executed")
        ax.plot(*log.plan.X[0, :2], "o", color="tab:green", ms=9, label="start")
        ax.plot(*log.plan.X[-1, :2], "*", color="tab:red", ms=14, label="goal")
        ax.set_title(f"{LABELS[name]}: final error "
                     f"{np.hypot(*(log.X[-1, :2] - log.plan.X[-1, :2])) * 100:.1f} cm")
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    return "robotarium_paths", fig, caption


def tracking_error(logs, caption):
    fig, ax = plt.subplots(figsize=(10, 4))
    for name in ("ff", "ffb"):
        if name in logs:
            log = logs[name]
            err = np.linalg.norm(log.X[:, :2] - log.plan.X[:, :2], axis=1)
            ax.plot(log.t, 100 * err, color=COLORS[name], label=LABELS[name])
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance to the planned position (cm)")
    ax.set_title("Robotarium: tracking error")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return "robotarium_tracking_error", fig, caption


def commands(logs, cfg, caption):
    names = [n for n in ("ff", "ffb") if n in logs]
    fig, axes = plt.subplots(3, len(names), figsize=(7 * len(names), 8), sharex="col",
                             squeeze=False)
    for j, name in enumerate(names):
        log = logs[name]
        t = log.t[:-1]
        axes[0, j].plot(t, log.V[:, 0], color=COLORS[name])
        axes[0, j].plot(t, log.plan.V[:, 0], "--", color="tab:blue", lw=1, label="planned")
        axes[0, j].set_ylabel("v (m/s)")
        axes[1, j].plot(t, log.V[:, 1], color=COLORS[name])
        axes[1, j].plot(t, log.plan.V[:, 1], "--", color="tab:blue", lw=1, label="planned")
        axes[1, j].set_ylabel(r"$\omega$ (rad/s)")
        axes[2, j].plot(t, log.wheels[:, 0], label="left wheel")
        axes[2, j].plot(t, log.wheels[:, 1], label="right wheel")
        for s in (-1, 1):
            axes[2, j].axhline(s * WHEEL_LIMIT, color="k", lw=1.5,
                               label="wheel-speed limit" if s > 0 else None)
            axes[2, j].axhline(s * cfg.plan.wheel_margin * WHEEL_LIMIT, color="k", ls=":", lw=1,
                               label="planning limit" if s > 0 else None)
        axes[2, j].set_ylabel("wheel speed (rad/s)")
        axes[2, j].set_xlabel("time (s)")
        axes[0, j].set_title(f"{LABELS[name]}: commands")
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return "robotarium_commands", fig, caption


def video(logs, arena, cfg, path, every=12, fps=10, dpi=75):
    """A GIF (or MP4, by the suffix of `path`, with ffmpeg) of the session, plans drawn."""
    from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter
    order = [n for n in ("ff", "return", "ffb") if n in logs]
    frames = [(n, k) for n in order for k in range(0, logs[n].X.shape[0], every)]
    fig, ax = plt.subplots(figsize=(8, 5.4))
    _arena(ax, arena, cfg)
    plan_line, = ax.plot([], [], "--", color="tab:blue", lw=2, label="planned path")
    trail, = ax.plot([], [], color="tab:orange", lw=2, label="executed")
    robot = patches.Circle((0, 0), ROBOT_RADIUS, color="gold", ec="k", zorder=3)
    ax.add_patch(robot)
    heading, = ax.plot([], [], "k-", lw=2, zorder=4)
    title = ax.set_title("")
    ax.legend(loc="lower right", fontsize=8)

    def draw(frame):
        name, k = frame
        log = logs[name]
        plan_line.set_data(log.plan.X[:, 0], log.plan.X[:, 1])
        trail.set_data(log.X[: k + 1, 0], log.X[: k + 1, 1])
        trail.set_color(COLORS[name])
        x, y, th = log.X[k]
        robot.center = (x, y)
        heading.set_data([x, x + 0.08 * np.cos(th)], [y, y + 0.08 * np.sin(th)])
        title.set_text(f"{LABELS[name]}   t = {log.t[k]:5.1f} s")
        return plan_line, trail, robot, heading, title

    anim = FuncAnimation(fig, draw, frames=frames, blit=False)
    writer = FFMpegWriter(fps=fps) if str(path).endswith(".mp4") else PillowWriter(fps=fps)
    anim.save(path, writer=writer, dpi=dpi)
    plt.close(fig)
    return path
