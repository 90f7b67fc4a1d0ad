"""Figures and the video of a session of several robots: one colour per robot
(`experiment.ROBOT_COLORS`, as on the floor), planned paths dashed, executed paths solid,
the arena drawn as for one robot (`figures`)."""

from __future__ import annotations

import matplotlib.patches as patches
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D

from appkit.video import Video

from .experiment import robot_color
from .figures import _arena
from .fleet import pair_distance as closest_pair
from .model import ROBOT_RADIUS

RUN_COLORS = {"independent": "#a50f15", "ff": "#fd8d3c", "ffb": "#006d2c",
              "return": "#3182bd", "certificates": "#6a51a3"}
COLLISION = 2 * ROBOT_RADIUS       # the simulator's robot diameter: closer is a collision


def _poses(X):
    return np.asarray(X).reshape(len(X), -1, 3)


def paths(logs, arena, cfg, runs, caption):
    from .fleet_local import LABELS
    cols = 2
    rows = -(-len(runs) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(6.5 * cols, 5.0 * rows), squeeze=False)
    for ax, name in zip(axes.flat, runs):
        log = logs[name]
        _arena(ax, arena, cfg)
        P = _poses(log.X)
        plan = None if getattr(log, "plan", None) is None else _poses(log.plan.X)
        for i in range(P.shape[1]):
            c = robot_color(i)
            if plan is not None:
                ax.plot(plan[:, i, 0], plan[:, i, 1], "--", color=c, lw=1.2, alpha=0.8)
            ax.plot(P[:, i, 0], P[:, i, 1], "-", color=c, lw=2)
            ax.plot(*P[0, i, :2], "o", color=c, mfc="w", ms=8, mew=1.5, zorder=6)
            goal = plan[-1, i, :2] if plan is not None else log.goals[i, :2]
            ax.plot(*goal, "*", color=c, ms=13, zorder=6)
        hit = closest_pair(log.X) <= COLLISION
        for k in np.flatnonzero(hit)[::5]:
            d = np.linalg.norm(P[k, :, None, :2] - P[k, None, :, :2], axis=2)
            d[np.diag_indices_from(d)] = np.inf
            a, b = np.unravel_index(np.argmin(d), d.shape)
            ax.plot(*(P[k, a, :2] + P[k, b, :2]) / 2, "x", color="red", ms=9, mew=2, zorder=7)
        ax.set_title(f"{LABELS[name]}\nclosest pair {closest_pair(log.X).min():.3f} m, "
                     f"collision steps {log.errors.get('collision', 0)}", fontsize=9)
    for ax in axes.flat[len(runs):]:
        ax.set_visible(False)
    handles = [Line2D([], [], color=robot_color(i), lw=2, label=f"robot {i + 1}")
               for i in range(_poses(logs[runs[0]].X).shape[1])]
    handles += [Line2D([], [], color="k", ls="--", lw=1.2, label="planned"),
                Line2D([], [], color="k", lw=2, label="executed"),
                Line2D([], [], marker="x", color="red", ls="", mew=2, label="collision")]
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 8), fontsize=8,
               frameon=False)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    return "fleet_paths", fig, caption


def pair_distance(logs, cfg, runs, caption):
    from .fleet_local import LABELS
    fig, ax = plt.subplots(figsize=(10, 4.8))
    for name in runs:
        log = logs[name]
        ax.plot(log.t, closest_pair(log.X), color=RUN_COLORS[name], lw=1.8,
                label=LABELS[name])
    ax.axhline(cfg.fleet.margin, color="k", ls="--", lw=1,
               label=f"margin of the joint plan, {cfg.fleet.margin} m")
    ax.axhline(COLLISION, color="red", ls=":", lw=1.5,
               label=f"collision (simulator), {COLLISION:.2f} m")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("closest pair of robots (m)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    fig.legend(*ax.get_legend_handles_labels(), loc="lower center", ncol=3, fontsize=8,
               frameon=False)
    ax.set_title("Distance between the closest two robots", fontsize=10)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    return "fleet_pair_distance", fig, caption


def video(logs, arena, cfg, path, dt, every=6, fps=15, dpi=90):
    """The runs one after the other (.mp4 or .gif): every robot as a disc in its colour with
    its heading, its planned path dashed and its executed path growing."""
    from .fleet_local import LABELS
    order = [n for n in ("independent", "ff", "return", "ffb", "certificates") if n in logs]
    M = _poses(logs[order[0]].X).shape[1]
    fig, ax = plt.subplots(figsize=(8.0, 5.6), dpi=dpi)
    _arena(ax, arena, cfg)
    planned = [ax.plot([], [], "--", color=robot_color(i), lw=1.2)[0] for i in range(M)]
    trails = [ax.plot([], [], "-", color=robot_color(i), lw=2)[0] for i in range(M)]
    goals = [ax.plot([], [], "*", color=robot_color(i), ms=13, zorder=6)[0] for i in range(M)]
    discs = [ax.add_patch(patches.Circle((0, 0), ROBOT_RADIUS, color=robot_color(i), ec="k",
                                         zorder=7)) for i in range(M)]
    heads = [ax.plot([], [], "k-", lw=2, zorder=8)[0] for _ in range(M)]
    title = ax.set_title("", fontsize=10)
    fig.text(0.01, 0.01, f"{every * dt * fps:.1f}x real time; drawn by this app from the "
             f"logged poses", fontsize=8, color="0.3")
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    with Video(path, fps=fps) as v:
        for name in order:
            log = logs[name]
            P = _poses(log.X)
            plan = None if getattr(log, "plan", None) is None else _poses(log.plan.X)
            for i in range(M):
                planned[i].set_data(*(plan[:, i, :2].T if plan is not None else ([], [])))
                g = plan[-1, i, :2] if plan is not None else log.goals[i, :2]
                goals[i].set_data([g[0]], [g[1]])
            d = closest_pair(log.X)
            for k in list(range(0, len(P), every)) + [len(P) - 1]:
                for i in range(M):
                    x, y, th = P[k, i]
                    trails[i].set_data(P[: k + 1, i, 0], P[: k + 1, i, 1])
                    discs[i].center = (x, y)
                    heads[i].set_data([x, x + 0.08 * np.cos(th)], [y, y + 0.08 * np.sin(th)])
                title.set_text(f"{LABELS[name]}   t = {log.t[k]:5.1f} s   closest pair "
                               f"{d[k]:.3f} m")
                v.add(fig)
    plt.close(fig)
    return path
