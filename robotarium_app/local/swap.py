"""The barrier certificates' own scenario: the robots swap places across a circle with no
obstacle on the floor, where the planned fleet and the Robotarium's reactive controller
solve the same problem (in the main scenario the certificates do not know the obstacle).
Each run in a fresh simulator under the session's seeded disturbances."""

from __future__ import annotations

from appkit.fields import apply
from robotarium_app.onboard.adapter import open_robotarium
from robotarium_app.onboard.fleet import fleet, ring
from robotarium_app.onboard.session import plan_from_here, track

from . import certificates
from .disturbance import disturbed, offset

RADIUS = 0.8      # m: the circle, as wide as the arena's height allows with the walls' clearance
RUNS = ("swap", "swap_certificates")
STEPS_PER_ROBOT = 20   # every robot crosses the centre, where they pass one after another:
                       # the swap plans plan.N + 20 M steps (20 robots: 1000, 600 fail)


def steps(cfg) -> int:
    """The swap's horizon: plan.N + STEPS_PER_ROBOT per robot."""
    return cfg.plan.N + STEPS_PER_ROBOT * cfg.fleet.robots


def config(cfg):
    """cfg of the swap: cfg.fleet.robots on the circle, each to the point across it, the
    floor empty. ValueError naming fleet.margin when they do not fit."""
    M = cfg.fleet.robots
    starts, goals = ring(M, RADIUS)
    swap = apply(cfg, {"plan": {"obstacles": []},
                       "fleet": {"starts": starts.tolist(), "goals": goals.tolist()}})
    try:
        fleet(swap)
    except ValueError:
        raise ValueError(f"fleet.margin = {cfg.fleet.margin} m: {M} robots do not fit the swap "
                         f"scenario's circle (radius {RADIUS} m) that far apart") from None
    return swap


def run(cfg, say, executor) -> dict:
    """{"swap": the fleet planned and run with feedback, "swap_certificates": the
    certificates' run} (ExperimentLogs)."""
    swap = config(cfg)
    f = fleet(swap)
    logs = {}
    robot = open_robotarium(f.starts + offset(cfg.disturbance))
    try:
        p = plan_from_here(robot, f.goals, swap, steps(cfg), say, f.margin, executor)
        say("experiment swap (the robots swap places across a circle, planned) starts")
        logs["swap"] = track(disturbed(robot, cfg.disturbance), p, "swap", True, prefix="fleet")
    finally:
        robot.finish()
    robot = open_robotarium(f.starts + offset(cfg.disturbance))
    try:
        say("experiment swap_certificates (the same swap with the barrier certificates) starts")
        logs["swap_certificates"] = certificates.run(
            disturbed(robot, cfg.disturbance), f.goals, f.margin,
            int(certificates.TIME_LIMIT * steps(cfg)), name="swap_certificates")
    finally:
        robot.finish()
    return logs
