"""The Robotarium app against the real simulator (the registry's rps release):
its own step and error counts are the oracles."""

import math

import numpy as np
import pytest
import rps.robotarium as rps_robotarium

from appkit.fields import apply
from core_ddp import assert_derivatives, check_dynamics
from robotarium_app.local import config
from robotarium_app.local.disturbance import Disturbance, DisturbedRobot
from robotarium_app.local.metrics import summarize
from robotarium_app.onboard import planner, session
from robotarium_app.onboard.adapter import Robot, open_robotarium
from robotarium_app.onboard.model import (
    AXLE_LENGTH,
    WHEEL_LIMIT,
    WheelUnicycle,
    unicycle_to_wheels,
    wheels_to_unicycle,
)

CFG = config.AppConfig()


def sim(pose):
    return open_robotarium(np.array(pose, float), show_figure=False)


def test_unicycle_derivatives():
    rng = np.random.default_rng(0)
    X, U = rng.standard_normal((6, 3)), 8 * rng.standard_normal((6, 2))
    assert_derivatives(check_dynamics(WheelUnicycle(), X, U), tol=1e-7)


def test_the_model_is_the_simulators_own_step():
    robot = sim([0.1, -0.2, 0.4])
    model = WheelUnicycle(robot.time_step)
    x = robot.pose()
    rng = np.random.default_rng(1)
    for _ in range(50):
        u = rng.uniform(-10, 10, 2)
        v, w = wheels_to_unicycle(u)
        robot.command([v, w])
        robot.step()
        x_model = model.step(x, u)
        x = robot.pose()
        np.testing.assert_allclose(x[:2], x_model[:2], atol=1e-12)
        assert math.isclose(math.remainder(x[2] - x_model[2], 2 * math.pi), 0.0, abs_tol=1e-12)


def test_the_wheel_box_is_the_simulators_actuator_limit():
    rng = np.random.default_rng(2)
    robot = sim([0.0, 0.0, 0.0])
    inside = rng.uniform(-WHEEL_LIMIT, WHEEL_LIMIT, (200, 2)) * 0.999
    before = robot.error_counts()["actuator"]
    for u in inside:
        robot.command(wheels_to_unicycle(u))
        robot.step()
    assert robot.error_counts()["actuator"] == before
    # Just outside the box on one wheel (pure rotation is capped by set_velocities, so
    # take a forward speed): the simulator counts every step.
    outside = np.array([[WHEEL_LIMIT * 1.05, WHEEL_LIMIT * 0.9]] * 10)
    for u in outside:
        robot.command(wheels_to_unicycle(u))
        robot.step()
    assert robot.error_counts()["actuator"] == before + 10


def test_wheel_mapping_round_trip():
    V = np.array([[0.1, 1.0], [-0.05, -2.0]])
    np.testing.assert_allclose(wheels_to_unicycle(unicycle_to_wheels(V)), V)
    assert AXLE_LENGTH == 0.11


@pytest.fixture(scope="module")
def default_plan():
    return planner.plan(CFG.plan.start, CFG.plan.goal, CFG.plan)


def test_default_plan(default_plan):
    p = default_plan
    goal = np.array(CFG.plan.goal)
    assert np.hypot(*(p.X[-1, :2] - goal[:2])) < 0.02
    assert abs(p.X[-1, 2] - goal[2]) < 0.05
    assert p.U.shape[0] * 0.033 < 30.0
    assert np.abs(p.U).max() <= CFG.plan.wheel_margin * WHEEL_LIMIT + 1e-12
    assert min(p.min_h) > 0
    # Clearly curved: far from the straight segment start-goal somewhere.
    a, b = np.array(CFG.plan.start[:2]), goal[:2]
    e = b - a
    rel = p.X[:, :2] - a
    d = np.abs(e[0] * rel[:, 1] - e[1] * rel[:, 0]) / np.linalg.norm(e)
    assert d.max() > 0.2
    # The obstacle, grown by the robot radius, is avoided at every step.
    ox, oy, r = CFG.plan.obstacles[0]
    assert np.min(np.hypot(p.X[:, 0] - ox, p.X[:, 1] - oy)) > r + 0.055


@pytest.mark.parametrize("start, goal, match", [
    ((1.7, 0.0, 0.0), (1.1, 0.55, 0.0), "start .* is not safe: right wall"),
    ((-1.2, -0.6, 0.0), (0.05, 0.0, 0.0), "goal .* is not safe: obstacle 1"),
    ((np.nan, 0.0, 0.0), (1.1, 0.55, 0.0), "start must be 3 finite numbers"),
])
def test_bad_poses_are_refused_before_planning(start, goal, match):
    with pytest.raises(ValueError, match=match):
        planner.plan(start, goal, CFG.plan)


def test_unreachable_horizon_is_refused():
    with pytest.raises(ValueError, match="horizon N = 100 .* is too short"):
        planner.plan(CFG.plan.start, CFG.plan.goal, CFG.plan, N=100)


def test_a_plan_that_does_not_converge_stops_the_run():
    cfg = apply(CFG, {"plan": {"max_iter": 1, "warmup_iterations": 1}})
    robot = sim(cfg.plan.start)
    with pytest.raises(planner.PlanError, match="did not reach the goal"):
        session.run_session(robot, cfg, "ff", folder="/tmp")
    assert robot.r._iterations == 0, "the robot must not have moved"


def test_bad_app_config_is_refused():
    with pytest.raises(ValueError, match="unknown key plan.speed"):
        apply(CFG, {"plan": {"speed": 1}})
    with pytest.raises(ValueError, match=r"plan.wheel_margin must be at most 1.0"):
        apply(CFG, {"plan": {"wheel_margin": 1.2}})
    with pytest.raises(ValueError, match="plan.obstacles must be a list"):
        apply(CFG, {"plan": {"obstacles": [[0, 0]]}})


def test_session_ffb_beats_ff_under_the_default_disturbances(tmp_path):
    d = CFG.disturbance
    robot = sim(np.array(CFG.plan.start) + np.array(d.pose_offset))
    dist = DisturbedRobot(robot, Disturbance(d, np.random.default_rng(d.seed)))
    logs = session.run_session(dist, CFG, "both", tmp_path, say=lambda s: None)
    ff, ffb = (summarize(logs[n], CFG.plan.obstacles) for n in ("ff", "ffb"))
    assert ffb.final_position_error_m < 0.05
    assert ff.final_position_error_m > 5 * ffb.final_position_error_m
    assert ff.rms_tracking_error_m > 3 * ffb.rms_tracking_error_m
    for log in logs.values():
        assert log.errors == {"boundary": 0, "collision": 0, "actuator": 0}
        # The wheel limit is never exceeded by what was sent.
        assert np.abs(unicycle_to_wheels(log.V)).max() <= WHEEL_LIMIT
    for name in ("ff", "return", "ffb"):
        with np.load(tmp_path / f"robotarium_{name}.npz") as z:
            assert z["X"].shape[1] == 3 and z["K"].shape[1:] == (2, 3)
            assert z["t"].shape[0] == z["X"].shape[0]


def test_adapter_on_the_2020_release_without_a_figure():
    robot = open_robotarium([0.1, 0.2, 0.3], show_figure=True, module=rps_robotarium)
    # Under matplotlib >= 3.8 the 2020 figure code fails: the adapter carries on without it.
    assert robot.axes is None and "could not build its figure" in robot.figure_note
    a = robot.arena
    assert (a.xmin, a.xmax, a.ymin, a.ymax) == (-1.6, 1.6, -1.0, 1.0)
    robot.finish()


class RobotWithFloor(Robot):
    """The real 2020 simulator, with a real matplotlib Axes standing for the floor figure."""

    def __init__(self, r, ax):
        super().__init__(r)
        self._ax = ax

    @property
    def axes(self):
        return self._ax


def test_the_plan_and_the_executed_path_are_drawn_on_the_axes(tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots()
    r = rps_robotarium.Robotarium(number_of_robots=1, show_figure=False, sim_in_real_time=False,
                                  initial_conditions=np.array(CFG.plan.start, float).reshape(3, 1))
    robot = RobotWithFloor(r, ax)
    logs = session.run_session(robot, CFG, "both", folder=tmp_path, say=lambda s: None)
    lines = {tuple(np.round(line.get_xydata()[-1], 6)) for line in ax.lines
             if len(line.get_xydata())}
    # The last experiment's planned path and its executed path end at the goal; the
    # earlier experiments' drawings were removed (one at a time on the floor).
    goal = tuple(np.round(logs["ffb"].plan.X[-1, :2], 6))
    assert goal in lines
    executed = [line for line in ax.lines if line.get_color() == "tab:orange"]
    assert len(executed) == 1          # ffb's: ff's and the return leg's were removed
    np.testing.assert_allclose(executed[-1].get_xydata(), logs["ffb"].X[:, :2])
    assert len(ax.patches) == len(CFG.plan.obstacles)
    assert [t.get_text() for t in ax.texts] == ["feed-forward + feedback"]
    plt.close(fig)


def test_the_error_counts_see_a_collision_the_robots_cause():
    # Two robots driven into each other: the 2020 release counts the steps where their
    # centres are within its robot diameter (0.11 m); on 2.1.0: tests/test_robotarium210.py.
    r = rps_robotarium.Robotarium(number_of_robots=2, show_figure=False, sim_in_real_time=False,
                                  initial_conditions=np.array([[-0.3, 0.3], [0.0, 0.0],
                                                               [0.0, np.pi]]))
    robot = Robot(r)
    before = dict(robot._shared_counts())
    for _ in range(120):
        robot.pose()
        robot.command([0.1, 0.0, 0.1, 0.0])
        robot.step()
    counted = robot._shared_counts()["collision"] - before.get("collision", 0)
    assert counted > 0
    assert robot.error_counts() == {"boundary": 0, "collision": counted, "actuator": 0}
    robot.finish()


def test_settings_are_checked_before_a_robot_exists():
    cfg = apply(CFG, {"experiment": {"return_N": 20}})
    with pytest.raises(ValueError, match="experiment.return_N = 20 .* is too short"):
        planner.check_settings(cfg)
    with pytest.raises(ValueError, match="plan.wall_clearance must be >= 0"):
        apply(CFG, {"plan": {"wall_clearance": -1.0}})
    planner.check_settings(CFG)
