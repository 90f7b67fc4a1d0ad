"""The robots of a session: their starts and goals, from [fleet] (or [plan] for one robot),
checked before any robot exists. The joint state is (x_1, y_1, theta_1, ..., theta_M) [3 M],
the controls the 2 M wheel speeds (omega_l1, omega_r1, ...), in plans, data files and logs.

The default layout (`layout`) spreads the robots in columns 0.5 m apart or more, so that the
testbed's initializer can bring them from their chargers to their starts: Robotarium 2.1.0
(rps/robotarium.py `initialize`) drives them there behind its unicycle barrier certificate
until every robot is within 0.05 m and 0.2 rad of its pose, and starts it cannot reach are
never reached (the constructor does not return; the user guide: "if your experiment cannot
consistently reach the initial conditions, it will likely be rejected during verification").
`check_reachable` refuses and warns before a robot exists.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# The default layout: (x, y) of each column's first robot, in the order robots take them,
# its partner at (x, -y). The last column's bottom robot comes first: alone there (19
# robots) the top one took the 2.1.0 initializer 3,427 steps in one of 8 seeds, it 2,075.
COLUMNS = ((-0.84, 0.75), (0.84, 0.75), (-0.28, 0.75), (0.28, 0.75), (-1.40, 0.75),
           (1.40, 0.75), (-0.56, 0.25), (0.56, 0.25), (-1.12, 0.25), (1.12, -0.25))

# The 2.1.0 initializer keeps the points INIT_PROJECTION ahead of two robots INIT_SEPARATION
# apart (`create_uni_barrier_certificate`'s defaults, rps/utilities/barrier_certificates.py).
INIT_PROJECTION = 0.05            # m
INIT_SEPARATION = 0.15 + 2 * INIT_PROJECTION   # m
INIT_TESTED_SPACING = 0.48        # m: the closest starts measured to arrive (a 5 x 4 grid of
                                  # 20: 60-69 s; two rows 0.3 m apart never did)


@dataclass(frozen=True)
class Fleet:
    """starts, goals: [M, 3] poses; margin: m between two robots' centres; keys: how an
    error names robot i's start and goal ("plan.start" for one robot, else
    "fleet.starts[i]"); warning: what `check_reachable` had to say, or None."""

    starts: np.ndarray
    goals: np.ndarray
    margin: float
    keys: tuple = ("plan.start", "plan.goal")
    warning: str | None = None

    @property
    def M(self) -> int:
        return self.starts.shape[0]

    def key(self, which: str, i: int) -> str:
        return self.keys[which == "goal"] if self.M == 1 and self.keys[0] == "plan.start" \
            else f"fleet.{which}s[{i}]"


def layout(M: int) -> tuple[np.ndarray, np.ndarray]:
    """The default (starts, goals) [M, 3] of M <= 20 robots: the first M slots of COLUMNS
    (each column's first robot, then its partner), each robot facing its goal, the slot
    across the horizontal centre line."""
    if not 1 <= M <= 2 * len(COLUMNS):
        raise ValueError(f"the default layout holds 1 to {2 * len(COLUMNS)} robots, not {M}")
    slots = [(x, s * y, -math.copysign(math.pi / 2, s * y)) for x, y in COLUMNS
             for s in (1.0, -1.0)]
    starts = np.array(slots[:M])
    goals = starts * (1.0, -1.0, 1.0)
    return starts, goals


def ring(M: int, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """(starts, goals) [M, 3] on a circle of `radius` (m) around the arena's centre, the
    first at 45 degrees, each robot facing the centre, its goal across it."""
    phi = math.pi / 4 + 2 * math.pi * np.arange(M) / M
    heading = np.arctan2(np.sin(phi + math.pi), np.cos(phi + math.pi))
    starts = np.stack([radius * np.cos(phi), radius * np.sin(phi), heading], axis=1)
    return starts, starts * (-1.0, -1.0, 1.0)


def fleet(cfg) -> Fleet:
    """The session's robots (cfg: a config with [plan] and [fleet]): [plan] start and goal
    for one robot without [fleet] poses, else [fleet] (its default layout when empty).
    ValueError naming the key when they are not M poses each, or two robots are closer
    than fleet.margin at the start or the goal."""
    f = cfg.fleet
    M = f.robots
    if M == 1 and not f.starts and not f.goals:
        return Fleet(np.array([cfg.plan.start]), np.array([cfg.plan.goal]), f.margin)
    if bool(f.starts) != bool(f.goals):
        raise ValueError("fleet.starts and fleet.goals are given together or not at all")
    if f.starts:
        starts, goals = np.array(f.starts), np.array(f.goals)
        for key, poses in (("fleet.starts", starts), ("fleet.goals", goals)):
            if poses.shape[0] != M:
                raise ValueError(f"{key} has {poses.shape[0]} poses for fleet.robots = {M}")
    else:
        starts, goals = layout(M)
    for key, poses in (("fleet.starts", starts), ("fleet.goals", goals)):
        i, j, d = closest_pair(poses[:, :2])
        if d is not None and d <= f.margin:
            what = "the same position" if d == 0 else f"{d:.3f} m apart"
            raise ValueError(
                f"{key}[{i}] and {key}[{j}] are {what}, not more than fleet.margin = "
                f"{f.margin} m" + ("" if f.starts else
                                   f": {M} robots do not fit the default layout; "
                                   f"give fleet.starts and fleet.goals"))
    return Fleet(starts, goals, f.margin, ("fleet.starts", "fleet.goals"))


def check_reachable(f: Fleet) -> Fleet:
    """The fleet with its warning, or a ValueError naming the two starts the testbed's
    initializer can never bring to their poses (their points INIT_PROJECTION ahead closer
    than INIT_SEPARATION). Starts closer than INIT_TESTED_SPACING get a warning."""
    if f.M < 2:
        return f
    ahead = f.starts[:, :2] + INIT_PROJECTION * np.stack(
        [np.cos(f.starts[:, 2]), np.sin(f.starts[:, 2])], axis=1)
    i, j, d = closest_pair(ahead)
    a, b = f.key("start", i), f.key("start", j)
    if d < INIT_SEPARATION:
        raise ValueError(
            f"{a} and {b}: the points {INIT_PROJECTION} m ahead of the two robots are "
            f"{d:.3f} m apart, closer than the {INIT_SEPARATION:.2f} m the testbed's "
            f"initializer keeps them (Robotarium 2.1.0), so it cannot bring both there; "
            f"move them apart or turn them")
    i, j, d = closest_pair(f.starts[:, :2])
    if d >= INIT_TESTED_SPACING:
        return f
    return Fleet(f.starts, f.goals, f.margin, f.keys, warning=(
        f"{f.key('start', i)} and {f.key('start', j)} are {d:.3f} m apart, closer than "
        f"the {INIT_TESTED_SPACING} m of the layouts measured to reach their starts on the "
        f"testbed's initializer; it may take long to arrive, or not arrive"))


def closest_pair(P) -> tuple:
    """(i, j, distance) of the closest two of the points P [M, 2] (i < j), (0, 0, None)
    for one point."""
    P = np.asarray(P, dtype=float)
    if len(P) < 2:
        return 0, 0, None
    i, j = np.triu_indices(len(P), 1)
    d = np.hypot(*(P[i] - P[j]).T)
    k = int(np.argmin(d))
    return int(i[k]), int(j[k]), float(d[k])


def pair_distance(X) -> np.ndarray:
    """The closest two robots' centre distance at each time [T] of the poses X [T, 3 M]
    (M >= 2)."""
    P = np.asarray(X).reshape(len(X), -1, 3)[:, :, :2]
    i, j = np.triu_indices(P.shape[1], 1)
    return np.linalg.norm(P[:, i] - P[:, j], axis=2).min(axis=1)


def min_pair_distance(X) -> float | None:
    """The smallest distance between two robots' centres over the poses X [T, 3 M] (None:
    one robot)."""
    return None if np.asarray(X).shape[1] < 6 else float(pair_distance(X).min())
