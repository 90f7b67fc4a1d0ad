"""Figures of parts 1 and 2. Each function returns (name, figure, caption)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

GROUPS = (
    ("Position", (0, 1, 2), ("x", "y", "z"), "m"),
    ("Velocity", (3, 4, 5), (r"$\dot x$", r"$\dot y$", r"$\dot z$"), "m/s"),
    ("Euler angles", (6, 7, 8), (r"$\phi$", r"$\theta$", r"$\psi$"), "rad"),
    ("Body rates", (9, 10, 11), ("p", "q", "r"), "rad/s"),
)
COLORS = {"plan": "0.55", "open_loop": "tab:red", "feedback": "tab:orange", "mpc": "tab:blue"}
LABELS = {"plan": "part-1 plan", "open_loop": "open loop", "feedback": "plan + DDP feedback",
          "mpc": "recursive MPC"}


def states(t, X, title, name="states", caption="", extra=None):
    """The 12 states against time in four groups; extra: {label: (t, X)} drawn dashed."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for ax, (group, idx, labels, unit) in zip(axes.flat, GROUPS):
        for i, lab in zip(idx, labels):
            line, = ax.plot(t, X[:, i], label=lab)
            for elab, (te, Xe) in (extra or {}).items():
                ax.plot(te, Xe[:, i], "--", color=line.get_color(), lw=1, alpha=0.7)
        ax.set_title(group)
        ax.set_ylabel(f"{group.lower()} ({unit})")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    for ax in axes[1]:
        ax.set_xlabel("time (s)")
    fig.suptitle(title)
    fig.tight_layout()
    return name, fig, caption


def thrusts(t, U, hover, title, name="thrusts", caption="", limits=None):
    fig, ax = plt.subplots(figsize=(10, 4.5))
    for j in range(U.shape[1]):
        ax.plot(t[: U.shape[0]], U[:, j], label=f"$u_{j + 1}$")
    ax.axhline(hover, color="k", ls=":", label=f"hover thrust m g / 4 = {hover:.4f} N")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("rotor thrust (N)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8, ncol=5)
    fig.tight_layout()
    return name, fig, caption


def _draw3d(ax, paths, start, goal, spheres, limits=None):
    for label, (X, style) in paths.items():
        ax.plot(X[:, 0], X[:, 1], X[:, 2], label=label, **style)
    ax.scatter(*start[:3], color="green", s=60, marker="o", label="start", depthshade=False)
    ax.scatter(*goal[:3], color="red", s=90, marker="*", label="goal", depthshade=False)
    uu, vv = np.meshgrid(np.linspace(0, 2 * np.pi, 30), np.linspace(0, np.pi, 16))
    for i, (c, r) in enumerate(spheres):
        ax.plot_surface(c[0] + r * np.cos(uu) * np.sin(vv), c[1] + r * np.sin(uu) * np.sin(vv),
                        c[2] + r * np.cos(vv), color=f"C{i + 3}", alpha=0.35, linewidth=0)
    if limits is not None:
        ax.set_xlim(*limits[0])
        ax.set_ylim(*limits[1])
        ax.set_zlim(*limits[2])
        ax.set_box_aspect([hi - lo for lo, hi in limits])
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")


def path3d(paths, start, goal, title, name="path3d", caption="", spheres=(), zoom_on=None):
    """paths: {label: (X, style dict)}; spheres: [(center [3], radius)] drawn as surfaces.

    zoom_on: a trajectory [T, >=3]; when given, a second panel zooms on its
    bounding box (1 m margin), for paths that wander far away.
    """
    panels = 1 if zoom_on is None else 2
    fig = plt.figure(figsize=(8 * panels, 7))
    everything = np.vstack([X[:, :3] for X, _ in paths.values()]
                           + [start[None, :3], goal[None, :3]])
    lim_all = [(lo - 0.1, hi + 0.1) for lo, hi in zip(everything.min(0), everything.max(0))]
    ax = fig.add_subplot(1, panels, 1, projection="3d")
    _draw3d(ax, paths, start, goal, spheres, lim_all)
    ax.set_title(title if panels == 1 else f"{title}: all paths")
    ax.legend(loc="upper left", fontsize=8)
    if zoom_on is not None:
        lo, hi = zoom_on[:, :3].min(0) - 1.0, zoom_on[:, :3].max(0) + 1.0
        lim = list(zip(lo, hi))
        clipped = {k: (X[np.all((X[:, :3] >= lo) & (X[:, :3] <= hi), axis=1)], st)
                   for k, (X, st) in paths.items()}
        ax2 = fig.add_subplot(1, 2, 2, projection="3d")
        _draw3d(ax2, clipped, start, goal, spheres, lim)
        ax2.set_title("zoom on the plan (paths clipped to the box)")
    fig.tight_layout()
    return name, fig, caption


def convergence(result, title, name="convergence", caption=""):
    """Cost per iteration (log scale), accepted step size eps and mu."""
    log = result.log
    it = np.arange(len(result.costs))
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    axes[0].semilogy(it, result.costs, "o-")
    axes[0].set_ylabel("cost J")
    axes[0].set_title(title)
    iters = [r.iteration for r in log]
    axes[1].semilogy(iters, [max(r.eps, 1e-4) for r in log], "s-", color="tab:green")
    axes[1].set_ylabel(r"step size $\epsilon$")
    axes[1].set_ylim(5e-5, 2)
    mus = [r.mu for r in log]
    axes[2].semilogy(iters, [max(m, 1e-8) for m in mus], "^-", color="tab:purple")
    axes[2].set_ylabel(r"regularization $\mu$ (0 shown as 1e-8)")
    gn = [r.iteration for r in log if r.gauss_newton]
    if gn:
        axes[2].scatter(gn, [1e-8] * len(gn), marker="x", color="k",
                        label="Gauss-Newton pass", zorder=3)
        axes[2].legend(loc="best", fontsize=8)
    axes[2].set_xlabel("iteration")
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    return name, fig, caption


def compare_positions(t, runs, plan_X, title, name="part2_positions", caption=""):
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for i, (ax, lab) in enumerate(zip(axes, ("x", "y", "z"))):
        ax.plot(t, plan_X[:, i], color=COLORS["plan"], lw=3, alpha=0.6, label=LABELS["plan"])
        for key, (X, _) in runs.items():
            ax.plot(t[: X.shape[0]], X[:, i], color=COLORS[key], label=LABELS[key])
        ax.set_ylabel(f"{lab} (m)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[0].set_title(title)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    return name, fig, caption


def tracking_error(t, runs, plan_X, goal, title, name="part2_tracking_error", caption=""):
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for key, (X, _) in runs.items():
        n = X.shape[0]
        axes[0].semilogy(t[:n], np.linalg.norm(X[:, :3] - plan_X[:n, :3], axis=1) + 1e-6,
                         color=COLORS[key], label=LABELS[key])
        axes[1].semilogy(t[:n], np.linalg.norm(X[:, :3] - goal[:3], axis=1) + 1e-6,
                         color=COLORS[key], label=LABELS[key])
    axes[0].set_ylabel("distance to plan (m)")
    axes[1].set_ylabel("distance to goal (m)")
    axes[1].set_xlabel("time (s)")
    axes[0].set_title(title)
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
        ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return name, fig, caption


def compare_controls(t, runs, hover, title, name="part2_controls", caption=""):
    fig, axes = plt.subplots(len(runs), 1, figsize=(10, 2.6 * len(runs)), sharex=True,
                             squeeze=False)
    for ax, (key, (_, U)) in zip(axes[:, 0], runs.items()):
        for j in range(4):
            ax.plot(t[: U.shape[0]], U[:, j], lw=1, label=f"$u_{j + 1}$")
        ax.axhline(hover, color="k", ls=":", lw=1, label="nominal hover")
        ax.set_ylabel("thrust (N)")
        ax.set_title(LABELS[key], fontsize=10)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize=8, ncol=5)
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle(title)
    fig.tight_layout()
    return name, fig, caption


def step_times(step_time_s, dt, title, name="part2_step_times", caption=""):
    ms = 1e3 * np.asarray(step_time_s)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.hist(ms, bins=50, color="tab:blue", alpha=0.8)
    for q, ls in ((50, "--"), (99, ":")):
        ax.axvline(np.percentile(ms, q), color="k", ls=ls,
                   label=f"p{q} = {np.percentile(ms, q):.2f} ms")
    ax.axvline(1e3 * dt, color="tab:red", label=f"real-time budget dt = {1e3 * dt:.0f} ms")
    ax.set_xlabel("planning time per MPC step (ms)")
    ax.set_ylabel("steps")
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return name, fig, caption


def sphere_distances(t, runs, spheres, title, name="part3_distances", caption=""):
    """Distance of the position to each sphere's surface, ||p - c|| - r; runs: {label: X}."""
    fig, axes = plt.subplots(len(spheres), 1, figsize=(10, 2.4 * len(spheres)), sharex=True)
    for ax, (c, r, hname) in zip(axes, spheres):
        for j, (label, X) in enumerate(runs.items()):
            d = np.linalg.norm(X[:, :3] - np.asarray(c), axis=1) - r
            ax.plot(t[: X.shape[0]], d, color=f"C{j}", label=label)
        ax.axhline(0.0, color="k", lw=1.5, label="sphere surface")
        ax.set_ylabel(f"distance to {hname} (m)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[0].set_title(title)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    return name, fig, caption


def barrier_states(t, W_runs, title, name="part3_barrier_states", caption=""):
    """W_runs: {label: W [T, q]}, one line per barrier state."""
    fig, ax = plt.subplots(figsize=(10, 4.5))
    for j, (label, W) in enumerate(W_runs.items()):
        for i in range(W.shape[1]):
            ax.plot(t[: W.shape[0]], W[:, i], color=f"C{j}", ls=("-", "--", ":")[i % 3],
                    label=f"{label}: w{i + 1}" if W.shape[1] > 1 else f"{label}: w")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("barrier state w = B(h(x)) - B(h(x_eq))")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return name, fig, caption
