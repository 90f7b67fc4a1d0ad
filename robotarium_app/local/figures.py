"""Figures and the video of a local session of M robots (one robot: M = 1).

One colour per run in every figure and in the video (`COLORS`); with one robot its path
takes the run's colour and the plan is black and dashed; with several, each robot has
its own colour (as on the floor), planned dashed and executed solid. Obstacles and
clearances are grey. The video is this app's own drawing of the logged poses: the
registry's 2020 simulator cannot draw its figure under matplotlib >= 3.8; on the testbed
the Robotarium records the real robots.
"""

from __future__ import annotations

import matplotlib.patches as patches
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import to_rgb
from matplotlib.legend_handler import HandlerTuple
from matplotlib.lines import Line2D

from appkit.report import FIGURE_WIDTH_IN as W
from appkit.report import PRINT_STYLE, legend_under
from appkit.video import Video
from robotarium_app.onboard.fleet import pair_distance as closest_pair
from robotarium_app.onboard.model import ROBOT_RADIUS, WHEEL_LIMIT
from robotarium_app.onboard.safety import PROJECTION, SEPARATION
from robotarium_app.onboard.session import robot_color

from .swap import RUNS  # the swap scenario's runs: no obstacle on the floor

ONE = {"ff": "feed-forward only (ff)", "ffb": "feed-forward + feedback (ffb)",
       "return": "drive back to the start (with feedback)"}
MANY = {"independent": "each planned alone (ffb)",
        "ff": "planned together (ff)",
        "ffb": "planned together (ffb)",
        "return": "planned together, drive back",
        "certificates": "barrier certificates, obstacle not modelled",
        "swap": "swap, planned together (ffb)",
        "swap_certificates": "swap, barrier certificates"}
COLORS = {"ff": "#a50f15", "ffb": "#006d2c", "return": "#3182bd", "independent": "#fd8d3c",
          "certificates": "#6a51a3", "swap": "#41ab5d", "swap_certificates": "#9e9ac8"}
ORDER = ("independent", "ff", "return", "ffb", "certificates") + RUNS   # the runs' order
PANELS = ("independent", "ff", "ffb", "certificates")            # of the paths figure
PLAN = dict(color="k", ls="--", lw=1.4)
OBSTACLE = "0.55"
COLLISION = 2 * ROBOT_RADIUS       # the simulator's robot diameter: closer is a collision
plt.rcParams.update(PRINT_STYLE)   # figures are drawn at the size they are printed


def shade(name: str, i: int, M: int):
    """Robot i of M in run `name`: the run's colour, darker for the first robots and
    lighter for the last (the report tells runs apart by colour, robots by shade)."""
    s = -0.5 + (i / (M - 1) if M > 1 else 0.5)          # -0.5 (dark) .. 0.5 (light)
    rgb = np.array(to_rgb(COLORS[name]))
    return tuple(rgb * (1 + s) if s < 0 else rgb + (1 - rgb) * s)


def label(name: str, M: int) -> str:
    """A run's name in figures and tables."""
    return (ONE if M == 1 else MANY)[name]


def _poses(X):
    return np.asarray(X).reshape(len(X), -1, 3)


def draw_arena(ax, arena, cfg) -> list:
    """The arena, its walls and the floor obstacles, each with the clearance kept (dotted);
    returns the obstacles' patches."""
    ax.add_patch(patches.Rectangle((arena.xmin, arena.ymin), arena.xmax - arena.xmin,
                                   arena.ymax - arena.ymin, fill=False, lw=2))
    m = ROBOT_RADIUS + cfg.plan.wall_clearance
    ax.add_patch(patches.Rectangle((arena.xmin + m, arena.ymin + m),
                                   arena.xmax - arena.xmin - 2 * m, arena.ymax - arena.ymin - 2 * m,
                                   fill=False, ls=":", color=OBSTACLE))
    obstacles = []
    for x, y, r in cfg.plan.obstacles:
        obstacles.append(ax.add_patch(patches.Circle((x, y), r, color=OBSTACLE, alpha=0.5,
                                                     lw=0)))
        obstacles.append(ax.add_patch(patches.Circle(
            (x, y), r + ROBOT_RADIUS + cfg.plan.obstacle_clearance, fill=False, ls=":",
            color=OBSTACLE)))
    ax.set_xlim(arena.xmin - 0.05, arena.xmax + 0.05)
    ax.set_ylim(arena.ymin - 0.05, arena.ymax + 0.05)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return obstacles


ENDPOINTS = (Line2D([], [], marker="o", color="k", mfc="w", ls="", label="start"),
             Line2D([], [], marker="*", color="k", ms=11, ls="", label="goal"),
             Line2D([], [], color=OBSTACLE, lw=6, alpha=0.6, label="obstacle"),
             Line2D([], [], color=OBSTACLE, ls=":", label="kept clear (robot radius + "
                    "clearance)"))


def _run_handles(names, M):
    return [Line2D([], [], color=COLORS[n], lw=2, label=label(n, M)) for n in names]


# Several robots: thin lines and small markers, so that twenty robots stay apart at print
# size (one robot keeps the bold ones).
MANY_PLAN = dict(ls="--", lw=0.8, alpha=0.9)
MANY_EXECUTED = dict(ls="-", lw=1.1)
MANY_START = dict(ms=4.5, mew=0.9)
MANY_GOAL = dict(ms=7.5)
ZOOM_MARGIN = 0.1        # m around every path, the view of an empty floor


def paths(logs, arena, cfg, prefix, caption, panels=PANELS):
    """One panel per run of `panels`: every robot's planned and executed path, its start
    and goal; with several robots, red crosses where two collided, and on an empty floor
    the view cut to the paths (the walls are far from them)."""
    runs = [n for n in panels if n in logs]
    M = logs[runs[0]].M
    cols = min(len(runs), 2)
    rows = -(-len(runs) // cols)
    if M == 1:
        fig, axes = plt.subplots(rows, cols, figsize=(W, 3.3), squeeze=False)
    else:
        fig, axes = plt.subplots(rows, cols, figsize=(W, 3.8 if rows == 1 else 4.5),
                                 squeeze=False, sharex=True, sharey=True)
    for ax, name in zip(axes.flat, runs):
        log = logs[name]
        draw_arena(ax, arena, cfg)
        P = _poses(log.X)
        plan = None if log.plan is None else _poses(log.plan.X)
        for i in range(M):
            c = COLORS[name] if M == 1 else shade(name, i, M)
            start = plan[0, i, :2] if plan is not None else P[0, i, :2]
            if M == 1:
                if plan is not None:
                    ax.plot(plan[:, i, 0], plan[:, i, 1], **PLAN)
                ax.plot(P[:, i, 0], P[:, i, 1], "-", color=c, lw=2)
                ax.plot(*start, "o", color="k", mfc="w", ms=9, mew=1.5, zorder=6)
                ax.plot(*log.goals[i, :2], "*", color="k", ms=15, zorder=6)
                continue
            if plan is not None:
                ax.plot(plan[:, i, 0], plan[:, i, 1], color=c, **MANY_PLAN)
            ax.plot(P[:, i, 0], P[:, i, 1], color=c, **MANY_EXECUTED)
            ax.plot(*start, "o", color=c, mfc="w", zorder=6, **MANY_START)
            ax.plot(*log.goals[i, :2], "*", color=c, zorder=6, **MANY_GOAL)
        if M == 1:
            final = log.final_errors()[0].max()
            ax.set_title(f"{label(name, M)}\nfinal error {final * 100:.2f} cm")  # fits
            continue
        d = closest_pair(log.X)
        for k in np.flatnonzero(d <= COLLISION)[::5]:
            dist = np.linalg.norm(P[k, :, None, :2] - P[k, None, :, :2], axis=2)
            dist[np.diag_indices_from(dist)] = np.inf
            a, b = np.unravel_index(np.argmin(dist), dist.shape)
            ax.plot(*(P[k, a, :2] + P[k, b, :2]) / 2, "x", color="red", ms=6, mew=1.5,
                    zorder=7)
        ax.set_title(label(name, M))        # its numbers are in the section's table
    for ax in axes.flat[len(runs):]:
        ax.set_visible(False)
    if M == 1:
        for ax in axes[:-1].flat:
            ax.set_xlabel("")                # the row below has it; room for its titles
        handles = _run_handles(runs, M) + [Line2D([], [], label="planned path", **PLAN)] + \
            list(ENDPOINTS)
        fig.tight_layout(rect=(0, legend_under(fig, handles, 2), 1, 1))
        return f"{prefix}_paths", fig, caption
    if not cfg.plan.obstacles:               # an empty floor: the view of the paths alone
        xy = np.concatenate([_poses(logs[n].X)[..., :2].reshape(-1, 2) for n in runs] + [
            _poses(logs[n].plan.X)[..., :2].reshape(-1, 2) for n in runs
            if logs[n].plan is not None])
        low, high = xy.min(axis=0) - ZOOM_MARGIN, xy.max(axis=0) + ZOOM_MARGIN
        axes[0, 0].set_xlim(max(low[0], arena.xmin - 0.05), min(high[0], arena.xmax + 0.05))
        axes[0, 0].set_ylim(max(low[1], arena.ymin - 0.05), min(high[1], arena.ymax + 0.05))
    for ax in axes.flat:
        ax.label_outer()                     # the shared axes labelled once
    collided = any((closest_pair(logs[n].X) <= COLLISION).any() for n in runs)
    handles = [Line2D([], [], color="k", lw=MANY_PLAN["lw"], ls="--", label="planned"),
               Line2D([], [], color="k", lw=MANY_EXECUTED["lw"], label="executed")] + [
               Line2D([], [], marker="x", color="red", ls="", ms=6, mew=1.5,
                      label="collision")] * collided + [
               Line2D([], [], marker="o", color="k", mfc="w", ls="", label="start",
                      **MANY_START),
               Line2D([], [], marker="*", color="k", ls="", label="goal", **MANY_GOAL)]
    fig.tight_layout(rect=(0, legend_under(fig, handles, len(handles)), 1, 1), w_pad=2.0,
                     h_pad=1.2)
    return f"{prefix}_paths", fig, caption


def tracking_error(logs, prefix, caption):
    """Distance between the measured and the planned position over time (the largest over
    the robots) in ff and ffb."""
    names = [n for n in ("ff", "ffb") if n in logs]
    M = logs[names[0]].M
    fig, ax = plt.subplots(figsize=(W, 3.0))
    for name in names:
        log = logs[name]
        ax.plot(log.t, 100 * log.tracking_errors().max(axis=1), color=COLORS[name], lw=1.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance to the plan (cm)" if M == 1 else "largest over the robots (cm)")
    ax.set_title("Robotarium: tracking error")
    ax.grid(alpha=0.3)
    ax.legend(handles=_run_handles(names, M))
    fig.tight_layout()
    return f"{prefix}_tracking_error", fig, caption


def commands(logs, cfg, prefix, caption):
    """One robot's commanded v, omega and wheel speeds against the plan and the limits."""
    names = [n for n in ("ff", "ffb") if n in logs]
    fig, axes = plt.subplots(3, len(names), figsize=(W, 4.6), sharex="col", squeeze=False,
                             gridspec_kw={"height_ratios": (1, 1, 1.5)})
    wheels = [logs[n].wheels for n in names if logs[n].wheels.size]
    low = min(min((w.min() for w in wheels), default=0.0) - 1.0, 0.0)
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
        for s in (-1, 1):                  # the limits within the wheels' range
            for level, kw in ((WHEEL_LIMIT, dict(color="k", lw=1.5)),
                              (cfg.plan.wheel_margin * WHEEL_LIMIT, dict(color="k", ls=":",
                                                                          lw=1))):
                if low <= s * level:
                    axes[2, j].axhline(s * level, **kw)
        axes[2, j].set_ylim(low, 1.08 * WHEEL_LIMIT)     # the upper limit inside the frame
        axes[2, j].set_ylabel("wheels (rad/s)")
        axes[2, j].set_xlabel("time (s)")
        axes[0, j].set_title(label(name, 1))
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
    side = [tuple(Line2D([], [], color=COLORS[n], lw=1.3, ls=ls) for n in names)
            for ls in ("-", "-.")]
    extra = [Line2D([], [], color="k", lw=1.5, label=f"wheel-speed limit {WHEEL_LIMIT:g} rad/s"),
             Line2D([], [], color="k", ls=":", lw=1, label="planning limit")]
    handles = _run_handles(names, 1) + [
        Line2D([], [], label=r"planned $v$, $\omega$", **PLAN)] + extra
    labels = [h.get_label() for h in handles] + ["left wheel", "right wheel"]
    fig.tight_layout(rect=(0, legend_under(fig, handles + side, 2, labels=labels,
                                           handler_map={tuple: HandlerTuple(ndivide=None)},
                                           handlelength=4),
                           1, 1))
    fig.align_ylabels(axes[:, 0])
    return f"{prefix}_commands", fig, caption


def states(logs, prefix, caption):
    """One robot's measured x, y and heading against time in ff and ffb, each over its own
    plan (planned from the pose measured at its start)."""
    names = [n for n in ("ff", "ffb") if n in logs]
    fig, axes = plt.subplots(3, 1, figsize=(W, 4.6), sharex=True)
    for i, (ax, what) in enumerate(zip(axes, ("x (m)", "y (m)", r"heading $\psi$ (rad)"))):
        for name in names:
            ax.plot(logs[name].t, logs[name].X[:, i], color=COLORS[name], lw=1.6)
            ax.plot(logs[name].t, logs[name].plan.X[:, i], **PLAN)
        ax.set_ylabel(what)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title("Robotarium: the pose against time")
    handles = [Line2D([], [], label="its plan (each experiment's own)", **PLAN)] + \
        _run_handles(names, 1)
    fig.tight_layout(rect=(0, legend_under(fig, handles, 3), 1, 1))
    return f"{prefix}_states", fig, caption


def pair_distance(logs, cfg, prefix, caption):
    """The closest two robots' distance over time in every run (several robots)."""
    runs = [n for n in ORDER if n in logs and n != "return"]
    M = logs[runs[0]].M
    fig, ax = plt.subplots(figsize=(W, 3.6))
    for name in runs:
        log = logs[name]
        ax.plot(log.t, closest_pair(log.X), color=COLORS[name], lw=1.8, label=label(name, M))
    ax.axhline(cfg.fleet.margin, color="k", ls="--", lw=1,
               label=f"margin of the plans, {cfg.fleet.margin} m")
    kept = SEPARATION - 2 * PROJECTION
    ax.axhline(kept, color="0.4", ls="-.", lw=1, label=f"kept by the safety layer, {kept:.2f} m")
    ax.axhline(COLLISION, color="red", ls=":", lw=1.5,
               label=f"collision (simulator), {COLLISION:.2f} m")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("closest pair of robots (m)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    bottom = legend_under(fig, ax.get_legend_handles_labels()[0], 2)
    ax.set_title("Distance between the closest two robots")
    fig.tight_layout(rect=(0, bottom, 1, 1))
    return f"{prefix}_pair_distance", fig, caption


def video(logs, arena, cfg, path, dt, every=6, fps=15, dpi=90):
    """The runs one after the other (.mp4, or .gif): every robot as a disc with its
    heading, its planned path dashed and its executed path growing, the run's name, the
    time and the playback speed (every `every`-th step of dt s at `fps`)."""
    order = [n for n in ORDER if n in logs]
    M = logs[order[0]].M
    fig, ax = plt.subplots(figsize=(8.0, 5.6), dpi=dpi)
    obstacles = draw_arena(ax, arena, cfg)

    def colour(i):
        return "k" if M == 1 else robot_color(i)
    planned = [ax.plot([], [], **(PLAN if M == 1 else dict(ls="--", color=colour(i), lw=1.2)))[0]
               for i in range(M)]
    trails = [ax.plot([], [], "-", color=colour(i), lw=2.2 if M == 1 else 2)[0]
              for i in range(M)]
    starts = [ax.plot([], [], "o", color=colour(i), mfc="w", ms=9, mew=1.5, zorder=6)[0]
              for i in range(M)]
    goals = [ax.plot([], [], "*", color=colour(i), ms=15 if M == 1 else 13, zorder=6)[0]
             for i in range(M)]
    discs = [ax.add_patch(patches.Circle((0, 0), ROBOT_RADIUS,
                                         color="gold" if M == 1 else robot_color(i), ec="k",
                                         zorder=7)) for i in range(M)]
    heads = [ax.plot([], [], "k-", lw=2, zorder=8)[0] for _ in range(M)]
    title = ax.set_title("", fontsize=11 if M == 1 else 10)
    fig.text(0.01, 0.01, f"{every * dt * fps:.1f}x real time; drawn by this app from the logged "
             f"poses (the testbed records its own video)", fontsize=8, color="0.3")
    if M == 1:
        ax.legend(handles=_run_handles(order, M) + [Line2D([], [], label="planned path", **PLAN)]
                  + list(ENDPOINTS[:3]), loc="upper left", fontsize=7, ncol=2, framealpha=0.85)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    with Video(path, fps=fps) as v:
        for name in order:
            log = logs[name]
            for o in obstacles:
                o.set_visible(name not in RUNS)
            P = _poses(log.X)
            plan = None if log.plan is None else _poses(log.plan.X)
            for i in range(M):
                planned[i].set_data(*(plan[:, i, :2].T if plan is not None else ([], [])))
                s = plan[0, i] if plan is not None else P[0, i]
                starts[i].set_data([s[0]], [s[1]])
                goals[i].set_data([log.goals[i, 0]], [log.goals[i, 1]])
                if M == 1:
                    trails[i].set_color(COLORS[name])
            d = closest_pair(log.X) if M > 1 else None
            for k in list(range(0, len(P), every)) + [len(P) - 1]:
                for i in range(M):
                    x, y, th = P[k, i]
                    trails[i].set_data(P[: k + 1, i, 0], P[: k + 1, i, 1])
                    discs[i].center = (x, y)
                    heads[i].set_data([x, x + 0.08 * np.cos(th)], [y, y + 0.08 * np.sin(th)])
                title.set_text(f"{label(name, M)}   t = {log.t[k]:5.1f} s" + (
                    "" if d is None else f"   closest pair {d[k]:.3f} m"))
                v.add(fig)
    plt.close(fig)
    return path
