"""Figures of parts 1 to 3. Each function returns (name, figure, caption).

One colour per run in every figure (`RUNS`), obstacles in one neutral grey, the
components of a vector told apart by line style, one legend per figure. A run that
leaves a plot's useful range is clipped there with a marker and says so in the legend;
a run that diverged ends in a marker with the time.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator, NullFormatter

from appkit.report import FIGURE_WIDTH_IN as W
from appkit.report import PRINT_STYLE, legend_under

plt.rcParams.update(PRINT_STYLE)     # figures are drawn at the size they are printed

RUNS = {   # key: (label, color[, line style of its paths; default solid])
    "plan": ("part 1: DDP plan", "#1f77b4"),
    "open_loop": ("plan, open loop", "#8c564b"),
    "feedback": ("plan + its DDP gains", "#ff7f0e"),
    "tracking_lqr": ("plan + time-varying LQR gains", "#6b6ecf", ":"),
    "mpc": ("offset-free MPC, disturbed plant", "#2ca02c"),
    "mpc_nominal": ("offset-free MPC, undisturbed plant", "#bcbd22", "--"),
    "mpc_plain": ("MPC without the disturbance estimate", "#7f7f7f", "-."),
    "mpc_goal": ("offset-free MPC aimed at the goal", "#d62728"),
    "inverse-product": ("DBaS, $B = 1/h$, one state on $\\prod h_i$", "#9467bd"),
    "inverse-each": ("DBaS, $B = 1/h$, one state per sphere", "#e377c2"),
    "log-product": ("DBaS, $B = -\\log h$, one state on $\\prod h_i$", "#17becf"),
    "log-each": ("DBaS, $B = -\\log h$, one state per sphere", "#0b5563"),
    "log-ratio-product": ("DBaS, $B = -\\log(h/(h+1))$, one state on $\\prod h_i$", "#d62728"),
    "log-ratio-each": ("DBaS, $B = -\\log(h/(h+1))$, one state per sphere", "#a6761d", "--"),
    "part3_mpc": ("recursive MPC with DBaS, disturbed plant", "#393b79", "--"),
    "constrained": ("constrained optimum from hover", "#222222", "-."),
}
OBSTACLE = "0.55"
LABEL_BOX = dict(fc="white", ec="none", alpha=0.75, pad=0.4)   # a label readable over lines
COMPONENT_STYLES = ("-", "--", ":")
ROTOR_STYLES = ("-", "--", "-.", ":")
ROTOR_COLORS = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a")   # u1..u4, told apart
GROUPS = (
    ("Position", (0, 1, 2), ("x", "y", "z"), "m"),
    ("Velocity", (3, 4, 5), (r"$\dot x$", r"$\dot y$", r"$\dot z$"), "m/s"),
    ("Euler angles", (6, 7, 8), (r"$\phi$", r"$\theta$", r"$\psi$"), "rad"),
    ("Body rates", (9, 10, 11), ("p", "q", "r"), "rad/s"),
)


def label(key) -> str:
    return RUNS[key][0]


def color(key) -> str:
    return RUNS[key][1]


def style(key) -> str:
    return RUNS[key][2] if len(RUNS[key]) > 2 else "-"


def _run_handles(keys, extra=(), styled=True):
    """Legend entries of the runs; styled: with their path line styles (not where line
    styles tell components apart)."""
    handles = [Line2D([], [], color=color(k), ls=style(k) if styled else "-", lw=2,
                      label=label(k)) for k in keys]
    return handles + list(extra)


def _legend(fig, handles, ncol=3) -> float:
    return legend_under(fig, handles, ncol)


def _end_markers(ax, t, X_by_key, i, diverged, lo=None, hi=None):
    """Mark where a run diverged (its last sample) or leaves [lo, hi] (clipped there)."""
    notes = {}
    for key, X in X_by_key.items():
        n = X.shape[0]
        y = X[:, i]
        if lo is not None:
            out = np.flatnonzero((y < lo) | (y > hi))
            if out.size:
                k = out[0]
                yk = np.clip(y[k], lo, hi)
                ax.plot(t[k], yk, marker="^" if y[k] > hi else "v", color=color(key), ms=8,
                        zorder=5, clip_on=False)
                notes[key] = f"leaves the range at {t[k]:.2f} s"
        if diverged.get(key) is not None:
            ax.plot(t[n - 1], np.clip(y[-1], lo, hi) if lo is not None else y[-1], marker="X",
                    color=color(key), ms=9, mec="k", zorder=6, clip_on=False)
            notes[key] = f"diverged at {diverged[key]:.2f} s"
    return notes


def states(t, runs: dict, title, name, caption="", diverged=None):
    """The 12 states in four panels; runs: {key: X [T, >=12]}, one color each, the
    components by line style."""
    diverged = diverged or {}
    fig, axes = plt.subplots(2, 2, figsize=(W, 4.5), sharex=True)
    for ax, (group, idx, names, unit) in zip(axes.flat, GROUPS):
        for key, X in runs.items():
            for i, ls in zip(idx, COMPONENT_STYLES):
                ax.plot(t[: X.shape[0]], X[:, i], ls, color=color(key), lw=1.4)
            for i in idx:
                _end_markers(ax, t, {key: X}, i, diverged)
        ax.set_title(f"{group}: {', '.join(names)}")
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time (s)")
    comps = [Line2D([], [], color="k", ls=ls, label=names)
             for ls, names in zip(COMPONENT_STYLES, (r"x, $\dot x$, $\phi$, p",
                                                     r"y, $\dot y$, $\theta$, q",
                                                     r"z, $\dot z$, $\psi$, r"))]
    bottom = _legend(fig, _run_handles(runs, styled=False) + comps, ncol=3)
    fig.suptitle(title)
    fig.tight_layout(rect=(0, bottom, 1, 0.97))
    return name, fig, caption


def thrusts(t, runs: dict, hover, title, name, caption="", smooth=None):
    """Rotor thrusts, one panel per run (named in its title), each rotor in its own color
    and line style (the four often lie close together); runs: {key: U}; smooth: {key:
    steps}, those runs' thrusts drawn thin and their centered moving average over `steps`
    bold on top (a feedback on noisy measurements). At most 4.6 in tall in all."""
    fig, axes = plt.subplots(len(runs), 1, figsize=(W, min(4.6, 1.1 + 1.6 * len(runs))),
                             sharex=True, squeeze=False)      # at most 4.6 in: printed at size
    for ax, (key, U) in zip(axes[:, 0], runs.items()):
        steps = (smooth or {}).get(key)
        for j, ls in enumerate(ROTOR_STYLES):
            ax.plot(t[: U.shape[0]], U[:, j], ls if steps is None else "-",
                    color=ROTOR_COLORS[j], lw=1.3 if steps is None else 0.5,
                    alpha=1.0 if steps is None else 0.35)
            if steps is not None and U.shape[0] >= steps:
                mean = np.convolve(U[:, j], np.ones(steps) / steps, mode="valid")
                ax.plot(t[steps // 2: steps // 2 + mean.size], mean, ls,
                        color=ROTOR_COLORS[j], lw=1.6)
        ax.axhline(hover, color="0.4", lw=0.9)
        lo_, hi_ = ax.get_ylim()                # the hover line inside the panel, not on its edge
        pad = 0.08 * (max(hi_, hover) - min(lo_, hover))
        ax.set_ylim(min(lo_, hover - pad), max(hi_, hover + pad))
        ax.set_ylabel("thrust (N)")
        ax.set_title(label(key))
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time (s)")
    rotors = [Line2D([], [], color=ROTOR_COLORS[j], ls=ls, label=f"$u_{j + 1}$")
              for j, ls in enumerate(ROTOR_STYLES)]
    hov = Line2D([], [], color="0.4", lw=0.9, label=f"hover thrust $m g / 4$ = {hover:.4f} N")
    bottom = _legend(fig, rotors + [hov], ncol=5)
    fig.suptitle(title)
    fig.tight_layout(rect=(0, bottom, 1, 0.96))
    return name, fig, caption


def sphere_wire(ax, c, r, name):
    uu, vv = np.meshgrid(np.linspace(0, 2 * np.pi, 25), np.linspace(0, np.pi, 13))
    ax.plot_wireframe(c[0] + r * np.cos(uu) * np.sin(vv), c[1] + r * np.sin(uu) * np.sin(vv),
                      c[2] + r * np.cos(vv), color=OBSTACLE, lw=0.5, alpha=0.45)
    ax.text(c[0], c[1], c[2] + r + 0.15, f"${name[0]}_{name[1:]}$", color="k", ha="center")


def limits(arrays, margin=0.3):
    allp = np.vstack(arrays)
    return [(lo - margin, hi + margin) for lo, hi in zip(allp.min(0), allp.max(0))]


PATHS_3D_WIDTH = (1.35, 1.0)   # the 3D view's share of the upper row, beside the legend ...
PATHS_3D_WIDE = (2.4, 1.0)     # ... and beside a short one (one run, start and goal)
PATHS_3D_ZOOM = 1.1           # its box within its axes (1: matplotlib's, with room to spare)


def paths(runs: dict, start, goal, title, name, caption="", spheres=(), focus=None,
          diverged=None, margin=0.3):
    """Positions in three views: 3D, top (x, y) and side (x, z); runs: {key: X}; spheres:
    [(centre [3], radius, name)]; focus: the keys whose paths set the axes (default all):
    another run is clipped where it leaves them, with a marker."""
    diverged = diverged or {}
    focus = list(runs) if focus is None else focus
    lim = limits([runs[k][:, :3] for k in focus] + [start[None, :3], goal[None, :3]]
                 + [np.array(c)[None] + r * np.array([[1, 1, 1], [-1, -1, -1]])
                    for c, r, _ in spheres], margin)
    lo, hi = np.array([a for a, _ in lim]), np.array([b for _, b in lim])
    short = len(runs) == 1 and not spheres               # a legend of three entries
    fig = plt.figure(figsize=(W, 5.1 if short else 4.6), layout="constrained")
    fig.get_layout_engine().set(h_pad=0.04, hspace=0.2)
    grid = fig.add_gridspec(2, 1, height_ratios=(1.5 if short else 1.15, 1))  # 3D, the views
    upper = grid[0].subgridspec(1, 2, width_ratios=PATHS_3D_WIDE if short else PATHS_3D_WIDTH)
    ax3 = fig.add_subplot(upper[0], projection="3d")
    key_ax = fig.add_subplot(upper[1])
    key_ax.axis("off")
    lower = grid[1].subgridspec(1, 2)
    top, side = fig.add_subplot(lower[0]), fig.add_subplot(lower[1])
    notes, marked = {}, set()

    def within(P, axes_):                 # the samples before P first leaves these axes
        inside = np.all((P[:, axes_] >= lo[axes_]) & (P[:, axes_] <= hi[axes_]), axis=1)
        return int(np.argmin(inside)) if not inside.all() else P.shape[0]

    for key, X in runs.items():
        P = X[:, :3]
        kw = dict(color=color(key), ls=style(key), lw=2.2 if key in focus else 1.4)
        if key == "plan" and len(runs) > 1:        # under the runs that follow it
            kw.update(lw=4.5, alpha=0.35, solid_capstyle="round")
        k3 = within(P, [0, 1, 2])
        ax3.plot(P[:k3, 0], P[:k3, 1], P[:k3, 2], **kw)
        clipped = k3 < P.shape[0]
        for ax, (a, b) in ((top, (0, 1)), (side, (0, 2))):
            k = within(P, [a, b])
            ax.plot(P[:k, a], P[:k, b], **kw)
            if k < P.shape[0]:
                ax.plot(P[k - 1, a], P[k - 1, b], marker="^", color=color(key), ms=9, mec="k",
                        clip_on=False)
                marked.add("^")
            elif diverged.get(key) is not None:
                ax.plot(P[-1, a], P[-1, b], marker="X", color=color(key), ms=9, mec="k",
                        clip_on=False)
                marked.add("X")
        if clipped:
            notes[key] = "clipped at the axes"
        if diverged.get(key) is not None:
            notes[key] = f"diverged at {diverged[key]:.2f} s" + (", clipped" if clipped else "")
    for c, r, nm in spheres:
        sphere_wire(ax3, c, r, nm)
        for ax, (a, b) in ((top, (0, 1)), (side, (0, 2))):
            ax.add_patch(plt.Circle((c[a], c[b]), r, color=OBSTACLE, alpha=0.35, lw=0))
            ax.text(c[a], c[b], f"${nm[0]}_{nm[1:]}$", ha="center", va="center", bbox=LABEL_BOX)
    for ax, (a, b) in ((top, (0, 1)), (side, (0, 2))):
        ax.plot(start[a], start[b], "o", color="k", mfc="w", ms=8, zorder=6, clip_on=False)
        ax.plot(goal[a], goal[b], "*", color="k", ms=13, zorder=6, clip_on=False)  # whole
        ax.set_xlim(*lim[a])
        ax.set_ylim(*lim[b])
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.set_xlabel(f"{'xyz'[a]} (m)")
        ax.set_ylabel(f"{'xyz'[b]} (m)")
    top.set_title("top view (x, y)", pad=10)         # above the markers on the frame
    side.set_title("side view (x, z)", pad=10)
    ax3.scatter(*start[:3], color="w", edgecolor="k", s=50, depthshade=False, clip_on=False)
    ax3.scatter(*goal[:3], color="k", marker="*", s=110, depthshade=False, clip_on=False)
    ax3.set_xlim(*lim[0])
    ax3.set_ylim(*lim[1])
    ax3.set_zlim(*lim[2])
    ax3.set_box_aspect([b - a for a, b in lim], zoom=PATHS_3D_ZOOM)
    for axis, n in ((ax3.xaxis, 3), (ax3.yaxis, 3), (ax3.zaxis, 4)):   # few: no crowding
        axis.set_major_locator(MaxNLocator(n))
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("z (m)", labelpad=-1)
    wide = dict(lw=4.5, alpha=0.35) if len(runs) > 1 else dict(lw=2)     # as drawn
    handles = [Line2D([], [], color=color(k), ls=style(k), **(wide if k == "plan" else
                                                              dict(lw=2)),
                      label=label(k) + (f" ({notes[k]})" if k in notes else "")) for k in runs]
    handles += [Line2D([], [], marker="o", color="k", mfc="w", ls="", label="start"),
                Line2D([], [], marker="*", color="k", ms=10, ls="", label="goal")]
    handles += [Line2D([], [], marker=mk, color="0.5", mec="k", ls="", label=what)
                for mk, what in (("^", "leaves the axes"), ("X", "diverged")) if mk in marked]
    if spheres:
        handles.append(Line2D([], [], color=OBSTACLE, lw=6, alpha=0.5,
                              label="obstacles (spheres h1, h2, h3)"))
    key_ax.legend(handles=handles, loc="center right", frameon=False, borderaxespad=0,
                  fontsize="small")               # beside the 3D view, clear of its z label
    fig.suptitle(title)
    return name, fig, caption


def compare_positions(t, runs: dict, plan_X, title, name, caption="", diverged=None):
    """x, y, z against time; the axes follow the plan (2 m margin); runs that leave them
    are clipped with a marker."""
    diverged = diverged or {}
    fig, axes = plt.subplots(3, 1, figsize=(W, 4.5), sharex=True)
    notes, leaves = {}, {}               # leaves: where each run leaves each panel's range
    for i, (ax, nm) in enumerate(zip(axes, "xyz")):
        lo, hi = plan_X[:, i].min() - 2.0, plan_X[:, i].max() + 2.0
        ax.plot(t, plan_X[:, i], color=color("plan"), lw=3, alpha=0.6)
        for key, X in runs.items():
            y = X[:, i].copy()
            out = np.flatnonzero((y < lo) | (y > hi))
            if out.size:                       # drawn up to where it leaves the range
                y[out[0]:] = np.nan
                leaves.setdefault(key, []).append(f"{nm} at {t[out[0]]:.1f} s")
            ax.plot(t[: X.shape[0]], y, color=color(key), ls=style(key), lw=1.5)
        notes.update(_end_markers(ax, t, runs, i, diverged, lo, hi))
        ax.set_ylim(lo - 0.1, hi + 0.1)
        ax.set_ylabel(f"{nm} (m)")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    handles = [Line2D([], [], color=color("plan"), lw=3, alpha=0.6, label=label("plan"))]
    for k, where in leaves.items():       # every panel's time, not the last panel's
        if not notes.get(k, "").startswith("diverged"):
            notes[k] = "leaves " + ", ".join(where)
    handles += [Line2D([], [], color=color(k), ls=style(k), lw=2, label=label(k)
                       + (f" ({notes[k]})" if k in notes else "")) for k in runs]
    handles += [Line2D([], [], marker="^", color="k", ls="", label="leaves the range above"),
                Line2D([], [], marker="v", color="k", ls="", label="leaves the range below"),
                Line2D([], [], marker="X", color="k", ls="", label="diverged")]
    bottom = _legend(fig, handles, ncol=2)
    fig.suptitle(title)
    fig.tight_layout(rect=(0, bottom, 1, 0.96))
    return name, fig, caption


ZOOM_S = 0.2        # tracking_error's last panel: the final seconds, where the seeds part


TRACKING_FLOOR_M = 1e-5    # tracking_error's log panels start here (the runs start at 0)
OVERLAPPING = {"tracking_lqr": "o", "mpc_plain": "s"}   # drawn over the others, with marks


def _overlap_style(key, n, legend=False) -> dict:
    """tracking_error's line of a run: the runs that lie on others' lines drawn on top,
    with hollow marks every n / 14 samples, and the others under them, wider."""
    if key not in OVERLAPPING:
        return dict(lw=2.4 if legend else 2.0, zorder=2)
    return dict(lw=1.8, zorder=3, marker=OVERLAPPING[key], ms=5, mfc="white",
                markevery=None if legend else max(1, n // 14))


def tracking_error(t, runs: dict, plan_X, goal, title, name, caption="", diverged=None,
                   bands=None):
    """The distance of each run's position to the plan and to the goal against time (log
    scale); bands: {run key: its repeats' states [S, N+1, n]}, their range shaded, and
    below, each repeat's distance to the goal over the last ZOOM_S seconds in cm, where
    the repeats part."""
    diverged = diverged or {}
    if bands:
        fig, (*axes, zoom) = plt.subplots(3, 1, figsize=(W, 5.4),
                                          gridspec_kw={"height_ratios": (1.5, 1.5, 0.8)})
        axes[1].sharex(axes[0])
        axes[0].tick_params(labelbottom=False)
    else:
        fig, axes = plt.subplots(2, 1, figsize=(W, 4.0), sharex=True)
    for key, Xs in (bands or {}).items():
        P = Xs[:, :, :3]
        for ax, e in ((axes[0], np.linalg.norm(P - plan_X[None, :P.shape[1], :3], axis=2)),
                      (axes[1], np.linalg.norm(P - goal[:3], axis=2))):
            with np.errstate(invalid="ignore"):
                lo_, hi_ = np.nanmin(e, axis=0) + 1e-6, np.nanmax(e, axis=0) + 1e-6
            ax.fill_between(t[:P.shape[1]], lo_, hi_, color=color(key), alpha=0.3, lw=0)
            for edge in (lo_, hi_):           # the band's edges, where it is thin
                ax.plot(t[:P.shape[1]], edge, color=color(key), lw=0.6, alpha=0.8)
        last = t[:P.shape[1]] >= t[P.shape[1] - 1] - ZOOM_S
        for e in np.linalg.norm(P - goal[:3], axis=2):
            zoom.plot(t[:P.shape[1]][last], 100 * e[last], color=color(key), lw=0.7,
                      alpha=0.6)
        zoom.set_ylabel("goal (cm)")
        zoom.text(0.98, 0.9, f"each of the {len(Xs)} seeds, the last {ZOOM_S:g} s",
                  transform=zoom.transAxes, ha="right", va="top")
        zoom.grid(alpha=0.3)
        zoom.set_ylim(bottom=0)
    for key, X in runs.items():
        n = X.shape[0]
        e_plan = np.linalg.norm(X[:, :3] - plan_X[:n, :3], axis=1) + 1e-6
        e_goal = np.linalg.norm(X[:, :3] - goal[:3], axis=1) + 1e-6
        for ax, e in ((axes[0], e_plan), (axes[1], e_goal)):
            ax.semilogy(t[:n], e, color=color(key), ls=style(key), **_overlap_style(key, n))
            if diverged.get(key) is not None:
                ax.plot(t[n - 1], e[-1], "X", color=color(key), ms=9, mec="k")
    axes[0].set_ylabel("plan (m)" if bands else "to the plan (m)")
    axes[1].set_ylabel("goal (m)" if bands else "to the goal (m)")
    (zoom if bands else axes[1]).set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3, which="major")
        ax.set_ylim(bottom=max(ax.get_ylim()[0], TRACKING_FLOOR_M))   # a few decades only
        ax.yaxis.set_major_locator(LogLocator(base=10, numticks=12))   # every decade labelled
        ax.yaxis.set_minor_formatter(NullFormatter())
    handles = [Line2D([], [], color=color(k), ls=style(k), **_overlap_style(k, 1, legend=True),
                      label=label(k)
                      + (f" (diverged at {diverged[k]:.2f} s)" if diverged.get(k) is not None
                         else "")) for k in runs]
    handles += [Patch(color=color(k), alpha=0.3, label=f"{label(k)}: range over "
                      f"{len(Xs)} seeds") for k, Xs in (bands or {}).items()]
    bottom = _legend(fig, handles, ncol=2)
    fig.suptitle(title)
    fig.tight_layout(rect=(0, bottom, 1, 0.96))
    return name, fig, caption


def convergence(results: dict, title, name, caption=""):
    """Per iteration: J - J* (J* each run's own final cost), the accepted
    step size and, when some run raised it, mu, each run in its colour; the pass kind as
    the marker."""
    show_mu = any(r.mu > 0 for res in results.values() for r in res.log)
    fig, axes = plt.subplots(3 if show_mu else 2, 1, figsize=(W, 4.8 if show_mu else 3.8),
                             sharex=True, gridspec_kw={"height_ratios": (
                                 (1.8, 1, 1) if show_mu else (1.8, 1))})   # the gap's decades
    for key, res in results.items():       # each against its own final cost J*, whose
        c = color(key)                     # own gap (0 by construction) is left out
        it = np.arange(len(res.costs) - 1)
        floor = max(1e-14 * abs(res.cost), 1e-300)
        axes[0].semilogy(it, np.maximum(np.asarray(res.costs[:-1]) - res.cost, floor), "-",
                         color=c)
        log = res.log
        iters = np.array([r.iteration for r in log])
        gn = np.array([r.gauss_newton for r in log], dtype=bool)
        eps = np.array([r.eps for r in log])
        mu = np.array([r.mu for r in log])
        panels = [(axes[1], eps, 1e-4)] + ([(axes[2], mu, 1e-9)] if show_mu else [])
        for ax, y, at_zero in panels:
            ax.semilogy(iters, np.where(y > 0, y, np.nan), "-", color=c, lw=1)
            y = np.where(y > 0, y, at_zero)
            ax.plot(iters[gn], y[gn], "x", color=c, ms=6)
            ax.plot(iters[~gn], y[~gn], "o", color=c, ms=4, mfc="none")
    axes[0].set_ylabel(r"$J - J^*$")
    axes[0].yaxis.set_major_locator(LogLocator(base=10, numticks=7))   # every 2nd decade or so
    axes[0].yaxis.set_minor_locator(LogLocator(base=10, subs=(1.0,), numticks=40))
    axes[0].yaxis.set_minor_formatter(NullFormatter())                 # the rest unlabelled
    axes[1].set_ylabel(r"step $\epsilon$")
    axes[1].set_ylim(5e-5, 2)
    caption += (" A rejected iteration's step is drawn at $10^{-4}$"
                + ("; the lowest panel is each pass's regularization $\\mu$, zero drawn at "
                   "$10^{-9}$." if show_mu else "."))
    if show_mu:
        axes[2].set_ylabel(r"$\mu$")
        axes[2].yaxis.set_major_locator(LogLocator(base=10, numticks=5))   # every 4-5 decades
        axes[2].yaxis.set_minor_locator(LogLocator(base=10, subs=(1.0,), numticks=40))
        axes[2].yaxis.set_minor_formatter(NullFormatter())
    else:
        passes = sum(r.gauss_newton for res in results.values() for r in res.log)
        caption += (" The regularization $\\mu$ stayed zero in every pass"   # the crosses: GN
                    + (", every $Q_{uu}$ positive definite" if passes == 0 else "")
                    + ", so it has no panel.")
    axes[-1].set_xlabel("iteration")
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
    any_gn = any(r.gauss_newton for res in results.values() for r in res.log)
    handles = _run_handles(results) + [
        Line2D([], [], marker="o", mfc="none", color="k", ls="", label="full DDP pass")] + (
        [Line2D([], [], marker="x", color="k", ls="", label="Gauss-Newton pass")]
        if any_gn else [])
    bottom = _legend(fig, handles, ncol=2)
    one = next(iter(results.values())) if len(results) == 1 else None
    fig.suptitle(title + (f"  ($J^*$ = {one.cost:.8g})" if one is not None else ""))
    fig.tight_layout(rect=(0, bottom, 1, 0.96))
    fig.align_ylabels(axes)
    return name, fig, caption


GROUP_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd")   # position .. body rates
GAINS_ZOOM_S = 0.5      # s: the end of the flight the gains figure draws again, wider


def gains(t, K, title, name, caption=""):
    """The norms of the gains K [N, m, n] acting on each group of states (`GROUPS`),
    against t [N]: the whole flight, and its last GAINS_ZOOM_S beside it; a colour and a
    line style per group, each group's last step marked."""
    fig, (ax, end) = plt.subplots(1, 2, figsize=(W, 3.4), sharey=True,
                                  gridspec_kw={"width_ratios": (2.3, 1)})
    last = t >= t[-1] - GAINS_ZOOM_S
    for (group, idx, _, unit), ls, mk, c in zip(GROUPS, ROTOR_STYLES, "osD^", GROUP_COLORS):
        norm = np.linalg.norm(K[:, :, list(idx)], axis=(1, 2))
        words = group if group.startswith("Euler") else group.lower()
        for a, keep in ((ax, slice(None)), (end, last)):
            a.semilogy(t[keep], norm[keep], ls, color=c, label=f"{words} (N per {unit})",
                       marker=mk, markevery=[len(t[keep]) - 1], ms=6, mfc="w")
    ax.set_xlabel("time (s)")
    end.set_xlabel("time (s)")
    ax.set_ylabel(r"$\|K_t\|$ of the columns")
    end.set_title(f"the last {GAINS_ZOOM_S:g} s")
    for a in (ax, end):
        a.grid(alpha=0.3, which="both")
    fig.suptitle(title)
    bottom = _legend(fig, ax.get_legend_handles_labels()[0], ncol=2)   # under: covers nothing
    fig.tight_layout(rect=(0, bottom, 1, 1))
    return name, fig, caption


def step_times(step_time_s, dt, title, name, caption="", key="mpc"):
    ms = 1e3 * np.asarray(step_time_s)
    fig, ax = plt.subplots(figsize=(W, 3.2))
    # log-spaced bins on a log axis: the steps' spread and the budget, decades apart, both
    bins = np.geomspace(0.9 * ms.min(), 1.1 * max(ms.max(), 1e3 * dt), 60)
    ax.hist(ms, bins=bins, color=color(key), alpha=0.8, label=label(key))
    ax.set_xscale("log")
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.xaxis.set_minor_formatter(FuncFormatter(      # 0.2, 0.3, 0.5 ... where the steps lie
        lambda v, _: f"{v:g}" if f"{v:g}".lstrip("0.")[:1] in ("2", "3", "5") else ""))
    for q, ls in ((50, "--"), (99, ":")):
        ax.axvline(np.percentile(ms, q), color="k", ls=ls,
                   label=f"{'median' if q == 50 else '99th percentile'} = "
                         f"{np.percentile(ms, q):.2f} ms")
    ax.axvline(1e3 * dt, color="k", lw=2, label=f"real-time budget, one step: {1e3 * dt:.0f} ms")
    ax.set_yscale("log")                  # the tail's few steps show beside the bulk
    ax.set_xlabel("planning time per MPC step (ms)")
    ax.set_ylabel("steps (log scale)")
    ax.set_title(title)
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return name, fig, caption


def tradeoff(rows, horizon, iterations, title, name, caption="", key="mpc"):
    """Final error against the median time per step, one point per row (window as label,
    iterations as marker), the range of its repeated timings as a bar; the run of part 2
    itself circled."""
    fig, ax = plt.subplots(figsize=(W, 3.7))
    markers = dict(zip(sorted({r.iterations for r in rows}), "os^Dv<>p"))
    for it, mk in markers.items():
        pts = sorted((r.step_p50_ms, r.final_position_error_m * 100, r.horizon,
                      r.step_p50_runs_ms or [r.step_p50_ms]) for r in rows if r.iterations == it)
        ax.plot([p[0] for p in pts], [p[1] for p in pts], marker=mk, color=color(key),
                ls=":", lw=0.8, label=f"{it} {'iteration' if it == 1 else 'iterations'} "
                "per step")
        ax.errorbar([p[0] for p in pts], [p[1] for p in pts], fmt="none", ecolor=color(key),
                    elinewidth=1.2, capsize=3, xerr=[[p[0] - min(p[3]) for p in pts],
                                                     [max(p[3]) - p[0] for p in pts]])
        for x, y, H, _ in pts:     # up and right, off the line falling from left to right
            ax.annotate(f"H = {H}", (x, y), textcoords="offset points", xytext=(10, 6),
                        fontsize=8.75, annotation_clip=False,
                        bbox=dict(fc="white", ec="none", alpha=0.85, pad=0.6))
    for r in rows:
        if (r.horizon, r.iterations) == (horizon, iterations):
            ax.plot(r.step_p50_ms, r.final_position_error_m * 100, "o", ms=13, mfc="none",
                    color="k", label="the pair of this part's run")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.margins(x=0.2, y=0.15)             # room for the last point's label
    ax.set_xlabel("median time per re-plan (ms)")
    ax.set_ylabel("final distance to the goal (cm)")
    ax.grid(alpha=0.3, which="both")
    # below the axes: wherever the timings put the points, it covers none of their labels
    fig.legend(*ax.get_legend_handles_labels(), loc="lower center", ncol=3, frameon=False)
    ax.set_title(title)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    return name, fig, caption


SAFETY_LINEAR_M = 1.0   # the clearance figure's scale: linear within this of the surface


def safety(t, runs: dict, spheres, title, name, caption=""):
    """The clearance ||(x, y, z) - o_i|| - rho_i (m, negative inside) against time, one
    panel per sphere (at most 4.6 in tall in all: printed at its size); runs: {key: X}.
    Each closest approach inside a sphere is labelled with its value."""
    fig, axes = plt.subplots(len(spheres), 1, figsize=(W, min(4.6, 1.1 + 1.2 * len(spheres))),
                             sharex=True)
    for ax, (c, r, nm) in zip(axes, spheres):
        closest = []
        for key, X in runs.items():
            d = np.linalg.norm(X[:, :3] - np.asarray(c), axis=1) - r
            kw = dict(lw=4.5, alpha=0.35) if key == "plan" else dict(lw=1.6)
            ax.plot(t[: X.shape[0]], d, color=color(key), ls=style(key), **kw)
            k = int(np.argmin(d))
            ax.plot(t[k], d[k], "o", color=color(key), ms=5, zorder=5)
            closest.append((d[k], t[k], key))
        # symmetric log: linear within SAFETY_LINEAR_M of the surface, logarithmic beyond
        # it, so that centimeters inside and meters of approach both read
        ax.set_yscale("symlog", linthresh=SAFETY_LINEAR_M, linscale=0.6)
        lo = min(ax.get_ylim()[0], -0.3)
        ax.axhspan(lo, 0.0, color=OBSTACLE, alpha=0.3)
        ax.set_ylim(lo, None)
        top = ax.get_ylim()[1]
        ax.set_yticks([v for v in (-1.0, 0.0, 1.0, 3.0, 10.0, 30.0)
                       if lo <= v <= top])          # every tick labelled, the log part too
        ax.yaxis.set_minor_locator(plt.NullLocator())
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.axhline(0.0, color="k", lw=1)
        # a closest approach inside the sphere, labelled with its value in its run's color
        for dk, tk, key in closest:
            if dk < -5e-4:
                ax.annotate(f"{dk:.3f} m", (tk, dk), xytext=(10, -2), textcoords="offset points",
                            color=color(key), va="center", ha="left", zorder=6,
                            bbox=dict(fc="white", ec=color(key), lw=0.6, pad=1.5))
        ax.set_ylabel(f"to ${nm[0]}_{nm[1:]}$ (m)")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    handles = [Line2D([], [], color=color(k), ls=style(k), label=label(k),
                      **(dict(lw=4.5, alpha=0.35) if k == "plan" else dict(lw=2)))   # as drawn
               for k in runs] + [
        Line2D([], [], marker="o", color="k", ls="", ms=5, label="closest approach"),
        Line2D([], [], color=OBSTACLE, lw=6, alpha=0.5, label="inside the sphere")]
    bottom = _legend(fig, handles, ncol=2)
    fig.suptitle(title)
    fig.tight_layout(rect=(0, bottom, 1, 0.96))
    return name, fig, caption


def barrier_states(t, W_runs: dict, title, name, caption=""):
    """W_runs: {key: W [T, q]}, each run in its color, its states by line style."""
    fig, ax = plt.subplots(figsize=(W, 4.2))
    for key, Wk in W_runs.items():
        for i in range(Wk.shape[1]):
            ax.plot(t[: Wk.shape[0]], Wk[:, i], COMPONENT_STYLES[i % 3], color=color(key))
    ax.set_yscale("symlog", linthresh=1e-3, linscale=0.5)   # small and large states both
    ax.set_xlabel("time (s)")
    ax.set_ylabel("$w_t = B(h(x_t)) - B(h(x_g))$")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    handles = _run_handles(W_runs) + [
        Line2D([], [], color="k", ls=ls,
               label=f"state $w_{i + 1}$ (sphere $h_{i + 1}$, per sphere)")
        for i, ls in enumerate(COMPONENT_STYLES)]
    bottom = _legend(fig, handles, ncol=2)      # under the axes: it covers no curve
    fig.tight_layout(rect=(0, bottom, 1, 1))
    return name, fig, caption


def barrier_comparison(runs: dict, rows: list, start, goal, spheres, title, name, caption="",
                       main=None):
    """The barrier variants side by side: their paths seen from the top, and a dot for the
    part-1 cost of each path; runs: {key: X}, rows: [(key, part-1
    cost, min h over the spheres)]; main: the key drawn wide and light under the others."""
    fig, (ax, bars) = plt.subplots(1, 2, figsize=(W, 4.4),
                                   gridspec_kw={"width_ratios": [1.3, 1]})
    for c, r, nm in spheres:
        ax.add_patch(plt.Circle((c[0], c[1]), r, color=OBSTACLE, alpha=0.35, lw=0))
        ax.text(c[0], c[1], f"${nm[0]}_{nm[1:]}$", ha="center", va="center", bbox=LABEL_BOX)
    for key, X in sorted(runs.items(), key=lambda kv: kv[0] != main):    # the main first
        wide = dict(lw=5, alpha=0.4, solid_capstyle="round") if key == main else dict(lw=1.6)
        ax.plot(X[:, 0], X[:, 1], color=color(key), ls=style(key) if key != main else "-",
                **wide)
    ax.plot(start[0], start[1], "o", color="k", mfc="w", ms=8)
    ax.plot(goal[0], goal[1], "*", color="k", ms=13)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("paths, top view")
    keys = [k for k, _, _ in rows]
    y = np.arange(len(rows))
    for yi, (k, c, _) in zip(y, rows):       # dots: on a log axis a bar's length is arbitrary
        bars.plot(c, yi, "o", color=color(k), ms=8)
        bars.annotate(f"{c:.4g}", (c, yi), xytext=(7, 0), textcoords="offset points",
                      va="center")
    bars.set_yticks(y, [k.replace("-product", ", product").replace("-each", ", per sphere")
                        for k in keys])
    bars.set_xscale("log")
    bars.set_xlabel("part-1 cost of the path")
    bars.set_xlim(min(c for _, c, _ in rows) * 0.6, max(c for _, c, _ in rows) * 12)
    bars.set_title("part-1 cost of each path")
    bars.grid(alpha=0.3, axis="x")
    bars.set_ylim(len(rows) - 0.5, -0.5)
    bottom = _legend(fig, _run_handles(runs), ncol=2)     # the paths' colors, named
    fig.suptitle(title)
    fig.tight_layout(rect=(0, bottom, 1, 0.96))
    return name, fig, caption
