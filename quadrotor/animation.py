"""A video of the quadrotor flying a trajectory: its body (arms, rotors, thrust axis, drawn
enlarged) moving along the path, the spheres of part 3, the time and the playback speed."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from appkit.video import Video

from . import plots
from .model import S2, Params, rotation_matrix

ROTORS = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]]) * S2   # u1..u4 in body x, y (x l)
BODY_SCALE = 4.0            # the body is drawn this many times its size


def animate(path, t, X, key, title, spheres=(), others=None, rotation="transposed",
            params: Params = Params(), seconds: float = 6.0, fps: int = 15):
    """Write the video of X [T, 12] (run `key` of `plots.RUNS`) to `path` (.mp4 or .gif):
    about `seconds` long, at `fps` frames a second; others: {key: X} drawn as thin paths."""
    n_frames = int(seconds * fps)
    ks = np.unique(np.linspace(0, X.shape[0] - 1, n_frames).astype(int))
    speed = (t[ks[-1]] - t[0]) / (len(ks) / fps)
    fig = plt.figure(figsize=(8.0, 6.0), dpi=100)
    ax = fig.add_axes((-0.06, -0.06, 1.1, 1.02), projection="3d")
    corners = np.array([[1, 1, 1], [-1, -1, -1]])
    lim = plots.limits([X[:, :3]] + [Y[:, :3] for Y in (others or {}).values()]
                       + [np.array(c)[None] + r * corners for c, r, _ in spheres], margin=0.5)
    ax.set_xlim(*lim[0])
    ax.set_ylim(*lim[1])
    ax.set_zlim(*lim[2])
    ax.set_box_aspect([b - a for a, b in lim])
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    for c, r, nm in spheres:
        plots.sphere_wire(ax, c, r, nm)
    for okey, Y in (others or {}).items():
        ax.plot(Y[:, 0], Y[:, 1], Y[:, 2], color=plots.color(okey), lw=1, alpha=0.6,
                label=plots.label(okey))
    ax.plot(X[:, 0], X[:, 1], X[:, 2], color=plots.color(key), lw=0.8, alpha=0.35)
    ax.scatter(*X[0, :3], color="w", edgecolor="k", s=40, depthshade=False, label="start")
    ax.scatter(*X[-1, :3], color="k", marker="*", s=90, depthshade=False, label="end")
    trail, = ax.plot([], [], [], color=plots.color(key), lw=2.2, label=plots.label(key))
    arms = [ax.plot([], [], [], color="k", lw=2)[0] for _ in range(2)]
    rotors = ax.plot([], [], [], "o", color=plots.color(key), mec="k", ms=6)[0]
    thrust, = ax.plot([], [], [], color="tab:red", lw=1.5, label="thrust axis (body z)")
    clock = fig.text(0.02, 0.95, "", fontsize=11)
    fig.text(0.02, 0.91, f"{speed:.1f}x real time; body drawn {BODY_SCALE:g}x its size",
             fontsize=9, color="0.3")
    fig.text(0.5, 0.95, title, fontsize=12, ha="center")
    ax.legend(loc="upper right", fontsize=7, bbox_to_anchor=(0.95, 0.9))
    arm = params.l * BODY_SCALE
    with Video(path, fps=fps) as video:
        for k in ks:
            p, (phi, theta, psi) = X[k, :3], X[k, 6:9]
            R = np.asarray(rotation_matrix(phi, theta, psi, rotation), dtype=float)
            tips = p + arm * (R[:, :2] @ ROTORS.T).T                      # [4, 3]
            trail.set_data_3d(X[: k + 1, 0], X[: k + 1, 1], X[: k + 1, 2])
            for line, (a, b) in zip(arms, ((0, 3), (1, 2))):           # the X of the frame
                line.set_data_3d(*np.stack([tips[a], tips[b]]).T)
            rotors.set_data_3d(*tips.T)
            axis = np.stack([p, p + 0.8 * arm * R[:, 2]])
            thrust.set_data_3d(*axis.T)
            clock.set_text(f"t = {t[k]:5.2f} s")
            video.add(fig)
    plt.close(fig)
    return path
