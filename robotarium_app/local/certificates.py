"""The Robotarium's own answer to several robots, as the peer of the joint DDP plan: the
simulator's pose controller (a control Lyapunov function) filtered at every step by its
unicycle barrier certificates with the arena boundary (a QP on the commands keeping the
robots `margin` apart and inside the arena). Reactive: nothing is planned, and the
floor obstacles are unknown to it.

| | 2020 release (package registry) | 2.1.0 (the testbed now) |
| --- | --- | --- |
| pose controller | create_clf_unicycle_pose_controller | create_pose_controller_clf |
| certificate | create_unicycle_barrier_certificate_with_boundary | create_uni_barrier_ |
| | | certificate_with_boundary |

Both are called with the keywords they share (safety_radius, boundary_points); the
commands they give are clipped to the same wheel-speed limit as this app's own.
"""

from __future__ import annotations

import contextlib
import io
import time

import numpy as np

from robotarium_app.onboard.model import COMMAND_LIMIT, unicycle_to_wheels, wheels_to_unicycle
from robotarium_app.onboard.session import ExperimentLog

STOP_ERROR = 0.01          # m: the run ends once every robot is this close to its goal ...
TIME_LIMIT = 2.0           # ... or after this many times the plan's horizon


MIN_MARGIN = 0.12          # m: rps's barrier certificates need safety_radius >= this
                           # (the robot's diameter; they assert it)


def check_margin(margin: float):
    """ValueError naming fleet.margin when the certificates cannot keep it."""
    if margin < MIN_MARGIN:
        raise ValueError(f"fleet.margin = {margin} m is below the {MIN_MARGIN} m the "
                         f"Robotarium's barrier certificates need (the comparison run of "
                         f"several robots); use fleet.margin >= {MIN_MARGIN}")


def functions(margin: float, arena):
    """(pose controller, certificate) of the installed rps, either generation."""
    from rps.utilities import barrier_certificates as bc
    from rps.utilities import controllers
    pose = getattr(controllers, "create_pose_controller_clf", None) or \
        controllers.create_clf_unicycle_pose_controller
    certificate = getattr(bc, "create_uni_barrier_certificate_with_boundary", None) or \
        bc.create_unicycle_barrier_certificate_with_boundary
    boundary = np.array([arena.xmin, arena.xmax, arena.ymin, arena.ymax])
    return pose(), certificate(safety_radius=float(margin), boundary_points=boundary)


def run(robot, goals, margin: float, steps: int, name="certificates") -> ExperimentLog:
    """Drive the robots to goals [M, 3] with the certificate-filtered pose controller for at
    most `steps` steps, stopping once every robot is within STOP_ERROR of its goal; the
    log is called `name`."""
    controller, certificate = functions(margin, robot.arena)
    goals = np.asarray(goals, dtype=float)
    M = goals.shape[0]
    X, V, W, loop_ms = [], [], [], []
    before = robot.error_counts()
    quiet = io.StringIO()                   # the 2020 pose controller prints at every call
    for _ in range(steps):
        x = robot.pose()
        X.append(x)
        poses = x.reshape(M, 3).T
        if np.hypot(*(poses[:2] - goals[:, :2].T)).max() < STOP_ERROR:
            break
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(quiet):
            dxu = controller(poses, goals.T.copy())
        dxu = certificate(np.asarray(dxu, dtype=float), poses)
        wheels = np.clip(unicycle_to_wheels(np.asarray(dxu).T), -COMMAND_LIMIT, COMMAND_LIMIT)
        v = wheels_to_unicycle(wheels).reshape(-1)
        loop_ms.append(1e3 * (time.perf_counter() - t0))
        V.append(v)
        W.append(wheels.reshape(-1))
        quiet.seek(0)
        quiet.truncate()
        robot.command(v)
        robot.step()
    else:
        X.append(robot.pose())
    after = robot.error_counts()
    X = np.array(X)
    return ExperimentLog(name, None, goals, robot.time_step * np.arange(len(X)), X,
                         np.array(W).reshape(-1, 2 * M), np.array(V).reshape(-1, 2 * M),
                         np.array(loop_ms), {k: after[k] - before[k] for k in after}, "fleet")
