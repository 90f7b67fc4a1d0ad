"""The safety layer between a fleet's planned wheel speeds and its robots: they go out as
planned unless they would bring two robots, a robot and a wall, or a robot and a floor
obstacle inside their limits; then the closest wheel speeds that do not, within the wheel
limit, from a small QP (cvxopt, which the simulator needs). A feed-forward run stays
feed-forward wherever the layer is idle. Each limit is a distance h >= 0 of the points
p_i = (x_i, y_i) + d (cos theta_i, sin theta_i) (dp_i/dt = J_i w_i, linear in the wheel
speeds w) kept by dh/dt >= -GAIN h, the control barrier function of the Robotarium's own
certificates (rps.utilities.barrier_certificates). It keeps the centres SEPARATION - 2 d
= 0.15 m apart (the user guide's 15 cm), the 2.1.0 simulator's collision points (0.025 m
ahead, counted at <= 0.135 m) SEPARATION - 2 (0.025 - d) = 0.14 m apart, and every
robot's edge inside the arena and off every disc.
"""

from __future__ import annotations

import numpy as np

from .model import AXLE_LENGTH, COMMAND_LIMIT, ROBOT_RADIUS, WHEEL_RADIUS

PROJECTION = 0.01       # m: d, how far ahead of each robot its point is
SEPARATION = 0.17       # m between two robots' points: centres >= 0.15 m, and a pair at
                        # fleet.margin (0.2 m) never at it whatever the headings (0.19 m)
GAIN = 10.0             # 1/s: h shrinks at GAIN h at most (x 0.033 s = 0.33 < 1 a step), a
                        # broken limit not at all: standing still meets every condition
REACH = 0.45            # m/s: the fastest two points close in (2 x 0.2 m/s, turning); a
                        # condition with GAIN h above it cannot be active: left out
QP_OPTIONS = {"show_progress": False, "abstol": 1e-10, "reltol": 1e-10, "feastol": 1e-10,
              "maxiters": 100}     # per call: rps 2.1.0 sets cvxopt's global ones to 1e-2
WHEELS = np.array([[WHEEL_RADIUS / 2, WHEEL_RADIUS / 2],             # (v, omega) per
                   [-WHEEL_RADIUS / AXLE_LENGTH, WHEEL_RADIUS / AXLE_LENGTH]])  # wheel speeds


class SafetyLayer:
    """The layer of M robots in the arena (planner.Arena) among discs ((x, y, radius), ...).
    steps: how many times it changed the commands; robots [M]: in how many steps each."""

    def __init__(self, M: int, arena, discs=()):
        self.M, self.steps, self.robots = M, 0, np.zeros(M, dtype=int)
        self.walls = [((1.0, 0.0), arena.xmax), ((-1.0, 0.0), -arena.xmin),
                      ((0.0, 1.0), arena.ymax), ((0.0, -1.0), -arena.ymin)]
        self.discs = [(np.array([x, y], dtype=float), r + ROBOT_RADIUS + PROJECTION)
                      for x, y, r in discs]
        self.i, self.j = np.triu_indices(M, 1)

    def summary(self) -> dict:
        """{"steps": n, "robots": [the robots it changed, numbered from 1]}."""
        return {"steps": self.steps, "robots": [int(r) + 1 for r in np.flatnonzero(self.robots)]}

    def filter(self, x, w) -> np.ndarray:
        """The wheel speeds [2 M] to send at the poses x [3 M] for the planned ones w [2 M]."""
        w = np.asarray(w, dtype=float)
        G, h = self.conditions(np.asarray(x, dtype=float).reshape(self.M, 3))
        if np.all(G @ w <= h):
            return w
        safe = self._solve(w, G, h)
        self.steps += 1
        self.robots += np.abs(safe - w).reshape(self.M, 2).max(axis=1) > 1e-9
        return safe

    def conditions(self, poses):
        """G [k, 2 M], h [k]: the conditions -dh/dt = G w <= GAIN h (<= 0 where h < 0)
        that can be active at the poses [M, 3]."""
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        P = poses[:, :2] + PROJECTION * np.stack([c, s], axis=1)
        J = np.stack([np.stack([c, -PROJECTION * s], 1), np.stack([s, PROJECTION * c], 1)], 1)
        J = J @ WHEELS                                   # [M, 2, 2]: dp_i/dt per w_i
        G, h = [], []                                    # only the conditions near now

        def row(gap, *terms):                            # terms: (robot, -dh/dp_robot [2])
            g = np.zeros(2 * self.M)
            for r, a in terms:
                g[2 * r: 2 * r + 2] = a @ J[r]
            G.append(g)
            h.append(max(GAIN * gap, 0.0))
        if self.M > 1:
            e = P[self.i] - P[self.j]
            dist = np.hypot(*e.T)
            for k in np.flatnonzero(GAIN * (dist - SEPARATION) < REACH):
                n = e[k] / max(dist[k], 1e-12)
                row(dist[k] - SEPARATION, (self.i[k], -n), (self.j[k], n))
        edge = ROBOT_RADIUS + PROJECTION
        for a, b in self.walls:
            gaps = b - P @ np.array(a) - edge
            for r in np.flatnonzero(GAIN * gaps < REACH):
                row(gaps[r], (r, np.array(a)))
        for centre, limit in self.discs:
            d = P - centre
            n = np.hypot(*d.T)
            for r in np.flatnonzero(GAIN * (n - limit) < REACH):
                row(n[r] - limit, (r, -d[r] / max(n[r], 1e-12)))
        return np.reshape(G, (len(G), 2 * self.M)), np.array(h)

    def _solve(self, w, G, h) -> np.ndarray:
        """min ||v - w||^2 with G v <= h and |v| <= COMMAND_LIMIT (v = 0 meets them) over the
        robots of the conditions, the others as planned; where cvxopt finds no solution,
        the robots of the conditions stopped."""
        from cvxopt import matrix, solvers
        free = np.repeat(np.abs(G).reshape(len(G), -1, 2).sum(axis=(0, 2)) > 0, 2)
        n, out = int(free.sum()), w.copy()           # only the robots of the conditions
        Gs = np.vstack([G[:, free], np.eye(n), -np.eye(n)])
        hs = np.concatenate([h, np.full(2 * n, COMMAND_LIMIT)])
        try:
            sol = solvers.qp(matrix(2.0 * np.eye(n)), matrix(-2.0 * w[free]), matrix(Gs),
                             matrix(hs), options=QP_OPTIONS)
            out[free] = np.array(sol["x"]).reshape(-1) if sol["status"] == "optimal" else 0.0
        except (ValueError, ArithmeticError):
            out[free] = 0.0
        return out
